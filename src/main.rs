//! The `lams` binary: everything is in the library's `cli` module.

fn main() -> color_eyre::eyre::Result<()> {
    lams::cli::main()
}
