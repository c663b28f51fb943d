//! `hil-bridge`: see [`hil_bridge::cli`]; the program is the library.

fn main() -> std::process::ExitCode {
    links::supervision::exit_status(hil_bridge::cli::main_from(std::env::args_os()))
}
