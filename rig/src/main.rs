//! `hil`: the whole rig with one command. Wiring only: parse, set up logging and fixtures,
//! dispatch; the commands are `rig::cmd`.

use std::ffi::OsString;
use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Parser, Subcommand};
use rig::cmd::RigCommand;
use rig::cmd::bench_ipc::NodeArgs;
use rig::cmd::run::RunArgs;

/// Hardware-in-the-loop rig for the DP controller of the triangular pump-jet platform.
///
/// With no arguments: `hil run` of the paper's HIL case (paper-fig16: disturbance set B,
/// 3600 s, start (5 m, 5 m, 10°)) with the ZED-F9P recording's real GPS noise, lockstep, UDP:
/// plant, hil-bridge and controller as three processes.
#[derive(Parser, Debug)]
#[command(name = "hil", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Cmd>,
    /// The fixtures directory (scenarios/, controller/, gps-noise/). Default: $DP_HIL_FIXTURES,
    /// else the source tree hil was built from, else the copies built into hil.
    #[arg(long, global = true)]
    fixtures: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    #[command(flatten)]
    Rig(Box<RigCommand>),
    /// The plant process (`hil plant --help`): the same program as the `plant` binary, so one
    /// installed `hil` is the whole rig.
    Plant(Passthrough),
    /// The controller process, as the `controller` binary (`hil controller --help`).
    Controller(Passthrough),
    /// The bridge process, as the `hil-bridge` binary (`hil hil-bridge --help`).
    #[command(name = "hil-bridge")]
    HilBridge(Passthrough),
    /// `hil run --controller-cmd`'s program, started by it: asks the kernel to end the program
    /// with hil, then becomes it (PROGRAM ARGS…).
    #[command(name = "exec-supervised", hide = true)]
    ExecSupervised(Passthrough),
    /// One relay of `hil bench-ipc` (LISTEN_PORT TO_PORT REPLY_BYTES); started by it.
    #[command(name = "bench-ipc-node", hide = true)]
    BenchIpcNode(NodeArgs),
}

/// Every argument goes to the program as is.
#[derive(Args, Debug)]
struct Passthrough {
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    args: Vec<OsString>,
}

impl Passthrough {
    /// The program's own argv: its name, then what followed it on hil's command line.
    fn with_name(self, name: &str) -> Vec<OsString> {
        std::iter::once(name.into()).chain(self.args).collect()
    }
}

fn main() -> std::process::ExitCode {
    let result = run(Cli::parse());
    match rig::acceptance::exit_code(&result) {
        2 => {
            links::supervision::say(&format!("error: {:#}", result.unwrap_err()));
            std::process::ExitCode::from(2)
        }
        _ => links::supervision::exit_status(result),
    }
}

fn run(cli: Cli) -> Result<()> {
    // The three programs set up their own logging.
    let cmd = match cli.command {
        None => RigCommand::Run(RunArgs::default()),
        Some(Cmd::Rig(c)) => *c,
        Some(Cmd::Plant(p)) => return plant::cli::main_from(p.with_name("plant")),
        Some(Cmd::Controller(p)) => return controller::cli::main_from(p.with_name("controller")),
        Some(Cmd::HilBridge(p)) => return hil_bridge::cli::main_from(p.with_name("hil-bridge")),
        Some(Cmd::BenchIpcNode(a)) => return rig::cmd::bench_ipc::node(a),
        Some(Cmd::ExecSupervised(p)) => return exec_supervised(p.args),
    };
    // The in-process controller's refusal warnings come at simulated time, thousands of
    // times faster than a person reads: its counters are in the summary's `controller`
    // instead (RUST_LOG=controller=warn brings them back).
    // A proving trial's warnings (the alarms, the refusals, the feedback) are what its table
    // reports, forty runs at once: only errors are printed.
    let filter = if matches!(cmd, RigCommand::Fmea(_)) {
        "error"
    } else {
        "warn,controller::control_loop=error"
    };
    links::supervision::init_tracing(filter);
    rig::fixtures::init(cli.fixtures.as_deref())?;
    cmd.run()
}

/// Becomes `argv` (PROGRAM ARGS…, after an optional `--`) with the parent-death signal set
/// (`links::supervision::exit_with_parent`), which an exec keeps: the user's controller ends
/// with the `hil run` that started it, however that ends.
fn exec_supervised(argv: Vec<OsString>) -> Result<()> {
    use anyhow::Context;
    use std::os::unix::process::CommandExt;
    links::supervision::exit_with_parent();
    let mut words = argv.into_iter().skip_while(|a| a == "--");
    let program = words.next().context("exec-supervised: no program to run")?;
    let e = std::process::Command::new(&program).args(words).exec();
    Err(e).with_context(|| format!("starting {}", program.to_string_lossy()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn help_says_what_hil_alone_runs() {
        let help = Cli::command().render_long_help().to_string();
        assert!(
            help.contains("With no arguments: `hil run` of the paper's HIL case"),
            "{help}"
        );
    }

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn bare_hil_runs_with_clap_s_defaults() {
        let a = RunArgs::default();
        assert_eq!(a.common.noise.heading_noise_scale, 1.0);
        assert_eq!(a.clock, "lockstep");
    }
}
