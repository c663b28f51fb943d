//! The `controller` command line: the DP controller process. Wiring only; the program is the library.

use std::path::PathBuf;

use crate::ControllerConfig;
use crate::process::{Links, run};
use anyhow::{Context, Result};
use clap::Parser;
use protocol::LinkAddress;

/// The platform's dynamic-positioning controller (Vlachos & Papadopoulos 2015, §4 and §6.1).
///
/// Reads GPS position (GGA, or RMC) and true heading (HDT or THS) as NMEA 0183 from one or two
/// links, filters and differentiates them, runs the model-based law and the thrust allocation,
/// and sends one jet-command frame (thrust and azimuth of jets A, B, C) per position fix.
/// It takes its time from the GPS sentences only, so it runs the same against the simulated
/// plant, recorded data, or real receivers.
#[derive(Parser, Debug)]
#[command(name = "controller", version, about, long_about, after_help = protocol::address::LINKS_HELP)]
struct Cli {
    /// Position input (a link: see below): udp://HOST:PORT (bound and listened on),
    /// serial:///dev/PATH?baud=N, tcp://HOST:10110, tcp-server://HOST:PORT, gpsd://HOST (TPV
    /// and ATT) or file://LOG?rate=R (a replay; the controller stops at its end).
    #[arg(long)]
    position: LinkAddress,
    /// Heading input, when a second receiver sends it on its own port; default: the position
    /// link carries HDT/THS too.
    #[arg(long)]
    heading: Option<LinkAddress>,
    /// Jet-command output: udp://HOST:PORT (sent to), a serial device, or any link.
    #[arg(long)]
    jets: LinkAddress,
    /// Controller configuration (TOML): model, target, site, filter, antenna lever arm,
    /// timeouts. Defaults: the paper's platform and target, the NESTOR site.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Closed-loop natural frequency ω_n of (22), rad/s; overrides the config.
    #[arg(long)]
    omega_n: Option<f64>,
    /// Write a CSV line per fix (measured, filtered, demanded and achieved force, commands).
    #[arg(long)]
    log: Option<PathBuf>,
    /// Once the links are open, write {"ready": true} here (for a supervisor such as `hil`).
    #[arg(long)]
    ready_file: Option<PathBuf>,
    /// At the end, write the counters (JSON) here.
    #[arg(long)]
    summary_file: Option<PathBuf>,
    /// At the end, print the counters (what was taken and refused, and why) as one JSON object
    /// on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs the `controller` program with `args` (the program name first), as its binary does and as
/// `hil controller …` does.
pub fn main_from<I, T>(args: I) -> Result<()>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    protocol::shell::init_tracing("info");
    let cli = Cli::parse_from(args);
    protocol::shell::exit_with_parent();
    let mut cfg = match &cli.config {
        Some(p) => ControllerConfig::load(p)?,
        None => ControllerConfig::default(),
    };
    if let Some(w) = cli.omega_n {
        cfg.omega_n = w;
    }
    cfg.validate()?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    rt.block_on(async {
        let links = Links::open(&cli.position, cli.heading.as_ref(), &cli.jets).await?;
        protocol::shell::announce_ready(cli.ready_file.as_deref(), &[])
            .context("writing --ready-file")?;
        let counters = run(cfg, links, cli.log, protocol::shell::shutdown_signal()).await?;
        let json = serde_json::to_string(&counters)?;
        if let Some(p) = &cli.summary_file {
            protocol::shell::write_file_atomically(p, &json)
                .with_context(|| format!("writing {}", p.display()))?;
        }
        if cli.json {
            protocol::shell::print_out(&(json + "\n")).context("writing the counters to stdout")?;
        }
        Ok(())
    })
}
