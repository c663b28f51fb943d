//! `controller`: see [`controller::cli`]; the program is the library.

fn main() -> std::process::ExitCode {
    links::supervision::exit_status(controller::cli::main_from(std::env::args_os()))
}
