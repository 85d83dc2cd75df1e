//! `halo`: thin edge; everything lives in the library.

// Frame arenas serve per-frame allocations of third-party code (see
// halo_hal::alloc), everything else goes to the system allocator; its
// counters give `halo bench` the heap allocations per frame.
#[global_allocator]
static ALLOC: halo_hal::alloc::HaloAlloc = halo_hal::alloc::HaloAlloc;

fn main() -> std::process::ExitCode {
    halo::cli::main()
}
