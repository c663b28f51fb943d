//! `plant`: see [`plant::cli`]; the program is the library.

fn main() -> anyhow::Result<()> {
    plant::cli::main_from(std::env::args_os())
}
