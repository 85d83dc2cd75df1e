//! `halo`: thin edge; everything lives in the library.

/// Counts allocations for `halo bench` (one relaxed atomic add per call).
#[global_allocator]
static ALLOC: halo::bench::alloc::CountingAlloc = halo::bench::alloc::CountingAlloc;

fn main() -> std::process::ExitCode {
    halo::cli::main()
}
