//! `hil-bridge`: see [`hil_bridge::cli`]; the program is the library.

fn main() -> anyhow::Result<()> {
    hil_bridge::cli::main_from(std::env::args_os())
}
