//! The `plant` command line: the simulated platform, jets, sea and GPS receivers as a process. Wiring only.

use std::path::PathBuf;
use std::time::Duration;

use crate::Scenario;
use crate::process::{Clock, Links, Options, Unanswered, run};
use anyhow::{Context, Result};
use clap::Parser;
use links::LinkAddress;

/// The plant of the HIL rig: integrates the platform, its three pump-jets and the sea, wind
/// and waves of a scenario, publishes what the GPS receivers would (NMEA GGA, RMC, HDT at
/// 5 Hz) and applies the jet-command frames it receives through the actuator dynamics.
/// At the end (or on SIGINT/SIGTERM) the truth log is flushed and a summary printed.
#[derive(Parser, Debug)]
#[command(name = "plant", version, about, long_about, after_help = links::address::LINKS_HELP)]
struct Cli {
    /// Scenario file (TOML), e.g. fixtures/scenarios/paper-fig16.toml.
    #[arg(long)]
    scenario: PathBuf,
    /// Where the position receiver's sentences go (a link: see below), e.g. udp://HOST:PORT,
    /// serial:///dev/PATH?baud=N or tcp-server://0.0.0.0:10110. Without --heading-gps the
    /// heading sentences go here too.
    #[arg(long)]
    gps: LinkAddress,
    /// A second link for the heading receiver (the paper's two-receiver setup).
    #[arg(long)]
    heading_gps: Option<LinkAddress>,
    /// A suite sensor's own link, NAME=ADDR (repeatable): where the scenario's `[sensors]`
    /// sensor NAME (`gnss2`, `gnss3`, …, `gyro`, `wind`) sends, e.g.
    /// gnss2=udp://127.0.0.1:10112. Its sentences of a fix go out before the primary's. A
    /// sensor without one sends nowhere.
    #[arg(long = "sensor", value_name = "NAME=ADDR", value_parser = parse_sensor)]
    sensors: Vec<(String, LinkAddress)>,
    /// Where jet-command frames arrive: udp://HOST:PORT (bound), a serial device, or any link.
    #[arg(long)]
    commands: LinkAddress,
    /// What the commands are: `frame` (the rig's jet-command frames), `adam4024` (ASCII
    /// commands to emulated ADAM-4024 analog-output modules, laid out by the scenario's
    /// `[adam4024]`; their replies go back on the same link), `trc` (IEC 61162-1 TRC thruster
    /// demands to emulated drives, numbered by the scenario's `[trc]`; TRD responses go back on
    /// the same link) or `modbus` (the plant is the jets' Modbus server, unit `[modbus]
    /// unit_id`: Modbus TCP on `tcp-server://HOST:PORT`, RTU on a serial line; README "Standard
    /// jet interfaces: Modbus").
    #[arg(long, default_value = "frame")]
    commands_format: protocol::jets::JetsFormat,
    /// lockstep: deterministic, as fast as the loop goes; realtime: paced by the wall clock.
    #[arg(long, value_enum, default_value = "lockstep")]
    clock: Clock,
    /// Real time: start the receivers' clock at the wall clock's UTC, not at the scenario's
    /// `[gps] start_date` and `start_time_s`, so that a real receiver beside the plant's (a
    /// controller's `--reference`) is voted with the plant's fixes of the same epoch.
    #[arg(long)]
    utc_now: bool,
    /// Write the truth record (one CSV row per integration step) here.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    json: bool,
    /// Override the scenario's duration, s.
    #[arg(long)]
    duration: Option<f64>,
    /// Lockstep: wall-clock seconds to wait for the command answering a fix.
    #[arg(long, default_value_t = 5.0)]
    lockstep_timeout: f64,
    /// Lockstep: what to do when that wait runs out.
    #[arg(long, value_enum, default_value = "fail")]
    unanswered: Unanswered,
    /// A controller that says it is ready only by answering (an external one): the first
    /// fix is sent again every 0.5 s until a command answers it, for at most this many
    /// seconds, whatever --unanswered says; in real time the clock starts then.
    #[arg(long, value_name = "SECONDS")]
    first_answer_within: Option<f64>,
    /// Real time: seconds without a valid command before the jets go to idle.
    #[arg(long, default_value_t = 2.0)]
    command_timeout: f64,
    /// Write the plant's part of an MCAP log here (Foxglove opens it): every step's truth and
    /// pose, the sentences as published, every command as applied.
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// Once the links are open, write {"ready": true} here (for a supervisor such as `hil`).
    #[arg(long)]
    ready_file: Option<PathBuf>,
    /// At the end, also write the summary (JSON) here.
    #[arg(long)]
    summary_file: Option<PathBuf>,
    /// The key shared with the controller (its `auth_key_file`): only command frames tagged
    /// under it (HMAC-SHA-256, frame version 2) are applied.
    #[arg(long)]
    auth_key_file: Option<PathBuf>,
}

/// `NAME=ADDR`: a suite sensor's name and its link (shared with the bridge's and the
/// controller's flags of the same form).
pub fn parse_sensor(s: &str) -> Result<(String, LinkAddress), String> {
    links::address::parse_named_link(s, "gnss2=udp://127.0.0.1:10112")
}

fn seconds(name: &str, v: f64) -> Result<Duration> {
    Duration::try_from_secs_f64(v)
        .ok()
        .filter(|d| !d.is_zero())
        .with_context(|| format!("--{name} must be a positive number of seconds, got {v}"))
}

/// Parses `args` (the program name first) as the `plant` program would, and does nothing else:
/// a supervisor that writes this program's command line as text (the `hil` launcher's plan)
/// checks it against the program's own parser, so the two cannot drift apart.
pub fn check_args<I, T>(args: I) -> Result<(), clap::Error>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    Cli::try_parse_from(args).map(|_| ())
}

/// Runs the `plant` program with `args` (the program name first), as its binary does and as
/// `hil plant …` does.
pub fn main_from<I, T>(args: I) -> Result<()>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    links::supervision::init_tracing("info");
    let cli = Cli::parse_from(args);
    links::supervision::exit_with_parent();
    // Checked before the run: a summary file that cannot be written is said now, not after.
    if let Some(p) = &cli.summary_file {
        links::supervision::check_output_path(p)
            .with_context(|| format!("--summary-file {}: cannot be written", p.display()))?;
    }
    let mut scenario = Scenario::load(&cli.scenario)?;
    if let Some(d) = cli.duration {
        crate::scenario::check_duration("--duration", d)?;
        scenario.duration_s = d;
    }
    if cli.utc_now {
        anyhow::ensure!(
            cli.clock == Clock::Realtime,
            "--utc-now needs --clock realtime: in lockstep the plant's time runs ahead of the \
             wall clock"
        );
        // The receivers' time of day starts at the wall clock's, read once here, as a real
        // receiver's comes from its satellites.
        #[allow(clippy::disallowed_methods)]
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .context("--utc-now: the system clock is before 1970")?;
        let (date, time_s) = crate::gps::start_of_unix(now.as_secs_f64())
            .context("--utc-now: the system clock is outside 1980-2079")?;
        tracing::info!("the receivers' clock starts at {date} {time_s:.2} s UTC (--utc-now)");
        scenario.gps.start_date = date;
        scenario.gps.start_time_s = time_s;
    }
    let opts = Options {
        clock: cli.clock,
        lockstep_timeout: seconds("lockstep-timeout", cli.lockstep_timeout)?,
        command_timeout: seconds("command-timeout", cli.command_timeout)?,
        unanswered: cli.unanswered,
        truth_log: cli.log.clone(),
        commands_format: cli.commands_format,
        mcap: cli.mcap.clone(),
        first_answer_within: cli
            .first_answer_within
            .map(|s| seconds("first-answer-within", s))
            .transpose()?,
        frame_key: match &cli.auth_key_file {
            Some(p) => Some(links::supervision::load_frame_key(p)?),
            None => None,
        },
    };
    if opts.frame_key.is_some()
        && let Some(why) = cli.commands_format.refuses_a_key()
    {
        anyhow::bail!("{why}");
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    let summary = rt.block_on(async {
        let links = Links::open_for(
            &cli.gps,
            cli.heading_gps.as_ref(),
            &cli.commands,
            cli.commands_format,
        )
        .await?;
        let mut links = links;
        links.open_sensors(&scenario, &cli.sensors).await?;
        links::supervision::announce_ready(cli.ready_file.as_deref(), &[])
            .context("writing --ready-file")?;
        run(
            &scenario,
            opts,
            links,
            links::supervision::shutdown_signal(),
        )
        .await
    });
    // Not waited for: a replay's read of a FIFO whose writer stays open blocks a thread of
    // the runtime's blocking pool for ever, and a runtime dropped waits for those.
    rt.shutdown_background();
    let summary = summary?;
    let text = if cli.json {
        serde_json::to_string(&summary)?
    } else {
        summary.human()
    };
    // stdout first: a summary file that cannot be written must not lose the summary.
    links::supervision::print_out(&(text + "\n")).context("writing the summary to stdout")?;
    if let Some(p) = &cli.summary_file {
        links::supervision::write_file_atomically(p, &serde_json::to_string(&summary)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    // After the summary: a run that failed, lost a log, or never applied a frame its key
    // could verify is an error for a supervisor, not a run that kept station.
    if let Some(e) = &summary.failed {
        anyhow::bail!("{e}");
    }
    if let Some(e) = &summary.log_error {
        anyhow::bail!("{e} (said above): the run went on, its log is incomplete");
    }
    if let Some(e) = summary.commands.key_mismatch() {
        anyhow::bail!("{e}");
    }
    Ok(())
}
