//! `plant`: see [`plant::cli`]; the program is the library.

fn main() -> std::process::ExitCode {
    links::supervision::exit_status(plant::cli::main_from(std::env::args_os()))
}
