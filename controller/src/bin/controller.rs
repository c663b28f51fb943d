//! `controller`: see [`controller::cli`]; the program is the library.

fn main() -> anyhow::Result<()> {
    controller::cli::main_from(std::env::args_os())
}
