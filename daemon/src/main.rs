//! `halo`: thin edge; everything lives in the library.

fn main() -> std::process::ExitCode {
    halo::cli::main()
}
