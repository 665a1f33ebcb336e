//! The `lams` binary: everything is in the library's `cli` module; how it ends (a user error's
//! one line, its exit code) is `cli::edge`.

fn main() -> std::process::ExitCode {
    lams::cli::edge::exit(lams::cli::main())
}
