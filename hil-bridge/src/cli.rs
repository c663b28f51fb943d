//! The `hil-bridge` command line: real recorded GPS noise and faults between the plant and the controller.

use std::path::PathBuf;

use crate::faults::FaultConfig;
use crate::process::{Options, announce_ready, run};
use crate::sensor_faults::{
    DEFAULT_HEADING_SENSOR, DEFAULT_POSITION_SENSOR, DEFAULT_WIND_SENSOR, SensorFaultEntry,
    SensorNames,
};
use anyhow::{Context, Result};
use clap::Parser;
use links::LinkAddress;

/// Sits on the GPS path of the rig (the paper's §6.2): adds to each position (GGA, RMC) the
/// noise of a real stationary receiver's recording at that time, and to each heading (HDT,
/// THS) the noise of a heading recording, re-encodes the sentences with correct checksums,
/// and can inject faults: dropouts, latency, corrupted bytes, a position jump, duplicated and
/// reordered datagrams, a baud-rate limit with a bounded queue, and faults of its named
/// sensors on a timeline (--sensor-fault). With --pty it makes a pseudo-terminal, prints
/// "pty: /dev/pts/N" on stderr and writes there, for the controller to open as a serial port.
#[derive(Parser, Debug)]
#[command(name = "hil-bridge", version, about, long_about, after_help = links::address::LINKS_HELP)]
struct Cli {
    /// Where sentences come from (a link: see below), e.g. udp://HOST:PORT (bound),
    /// serial:///dev/PATH?baud=N, tcp://HOST:10110, gpsd://HOST?nmea or file://LOG?rate=1.
    #[arg(long)]
    from: LinkAddress,
    /// Where they go: udp://HOST:PORT, a serial device, tcp-server://HOST:PORT, … (see below).
    #[arg(long, conflicts_with = "pty", required_unless_present = "pty")]
    to: Option<LinkAddress>,
    /// Create a pty and write to it instead of --to.
    #[arg(long)]
    pty: bool,
    /// A recording of a stationary receiver (NMEA); "none" (the default) adds no position noise.
    #[arg(long, default_value = "none")]
    noise: String,
    /// A recording with heading (HDT/THS or $PTNL,AVR). Default: the position recording's own
    /// heading, else the Trimble recording next to it, else none.
    #[arg(long)]
    heading_noise: Option<PathBuf>,
    /// Multiply the heading noise by this (1 = the recording's own, unscaled).
    #[arg(long, default_value_t = 1.0)]
    heading_noise_scale: f64,
    /// Seed for the noise's starting offset and for every fault decision.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Fault options as a TOML file (the keys of a scenario's [faults] table); flags override.
    #[arg(long)]
    faults: Option<PathBuf>,
    /// Probability that an epoch is dropped.
    #[arg(long)]
    dropout: Option<f64>,
    /// Scheduled dropout START:END (seconds of GPS time from the first fix); repeatable.
    #[arg(long, value_parser = parse_window)]
    dropout_window: Vec<[f64; 2]>,
    /// Added latency, ms.
    #[arg(long)]
    latency_ms: Option<f64>,
    /// Probability that a byte gets a bit flipped.
    #[arg(long)]
    corrupt_rate: Option<f64>,
    /// Position jump: METRES@START+DURATION (e.g. 10@300+20), toward --jump-direction-deg.
    #[arg(long, value_parser = parse_jump)]
    jump: Option<[f64; 3]>,
    /// Direction of the jump in the local frame, degrees from east counter-clockwise.
    #[arg(long)]
    jump_direction_deg: Option<f64>,
    /// A lie: GGA/RMC times moved by SECONDS@START+DURATION (e.g. 3600@300+0.2: one fix an
    /// hour ahead), as a receiver's clock gone wrong or a spoofer would.
    #[arg(long, value_parser = parse_jump)]
    time_shift: Option<[f64; 3]>,
    /// A lie: headings turned by 180° (the dual-antenna ambiguity) within START:END s of GPS
    /// time; may be repeated.
    #[arg(long, value_parser = parse_window)]
    heading_flip: Vec<[f64; 2]>,
    /// Probability that a datagram is duplicated.
    #[arg(long)]
    duplicate: Option<f64>,
    /// Probability that a datagram is held back behind the next.
    #[arg(long)]
    reorder: Option<f64>,
    /// Serial line rate limit, baud (8N1).
    #[arg(long)]
    baud: Option<u32>,
    /// Bound of the baud-limited queue, bytes.
    #[arg(long)]
    queue_bytes: Option<usize>,
    /// A fault of a named sensor on a timeline, SENSOR:KIND@AT[+FOR][,KEY=VALUE…]: kinds
    /// drift (rate=M/S,dir=DEG or dps=°/S), freeze, offset (m=M,dir=DEG or deg=DEG), noise
    /// (factor=K), loss, talker (talker=GN), quality (quality=0); e.g.
    /// gnss1:drift@300,rate=0.05,dir=0 or compass:freeze@300+60. Repeatable; added to the
    /// --faults file's [[sensor]] entries. Entries for sensors this bridge does not carry are
    /// ignored.
    #[arg(long, value_parser = SensorFaultEntry::from_flag)]
    sensor_fault: Vec<SensorFaultEntry>,
    /// The name of the position receiver whose GGA, RMC and GNS this bridge carries.
    #[arg(long, default_value = DEFAULT_POSITION_SENSOR)]
    position_sensor: String,
    /// The name of the heading sensor whose HDT, THS and $PTNL,AVR this bridge carries.
    #[arg(long, default_value = DEFAULT_HEADING_SENSOR)]
    heading_sensor: String,
    /// The name of the wind sensor whose MWV this bridge carries.
    #[arg(long, default_value = DEFAULT_WIND_SENSOR)]
    wind_sensor: String,
    /// A suite sensor's path, NAME=IN,OUT (repeatable): the sentences of the scenario's
    /// sensor NAME (`gnss2`, `gnss3`, …, `gyro`, `wind`) from link IN to link OUT, through a
    /// path of its own: a further receiver's with the position recording from its own offset
    /// (spread by the order the receivers are given in, as the scenario lists them), the
    /// gyro's and wind sensor's without noise; each with its --sensor-fault entries. The
    /// datagrams waiting on these inputs go on before each of --from's, so a reader that takes
    /// its suite inputs first has an epoch's suite by its primary fix.
    #[arg(long = "path", value_name = "NAME=IN,OUT", value_parser = parse_path)]
    paths: Vec<crate::process::SuitePath>,
    /// Pass jet commands through from this link (with the same faults)...
    #[arg(long, requires = "commands_to")]
    commands_from: Option<LinkAddress>,
    /// ...to this one.
    #[arg(long, requires = "commands_from")]
    commands_to: Option<LinkAddress>,
    /// Print the summary as one JSON object on stdout at exit.
    #[arg(long)]
    json: bool,
    /// Once the links are open, write {"ready": true} here, with "pty" under --pty (for a
    /// supervisor such as `hil`).
    #[arg(long)]
    ready_file: Option<PathBuf>,
    /// At exit, also write the summary (JSON) here.
    #[arg(long)]
    summary_file: Option<PathBuf>,
    /// Log every sentence passed on (after the noise and faults, before the latency and baud
    /// queues) to this MCAP file, topic /gps/bridged, at the sentences' own UTC times.
    #[arg(long)]
    mcap: Option<PathBuf>,
}

fn parse_path(s: &str) -> Result<crate::process::SuitePath, String> {
    let form = "expected NAME=IN,OUT, e.g. gnss2=udp://127.0.0.1:10112,udp://127.0.0.1:10113";
    let (name, links) = s.split_once('=').ok_or_else(|| format!("{s:?}: {form}"))?;
    let (from, to) = links
        .split_once(',')
        .ok_or_else(|| format!("{s:?}: {form}"))?;
    links::address::check_sensor_name(name)?;
    Ok(crate::process::SuitePath {
        name: name.to_string(),
        from: from.parse().map_err(|e| format!("{from}: {e}"))?,
        to: to.parse().map_err(|e| format!("{to}: {e}"))?,
    })
}

fn parse_window(s: &str) -> Result<[f64; 2], String> {
    let (a, b) = s.split_once(':').ok_or("expected START:END")?;
    Ok([
        a.parse().map_err(|_| "START is not a number")?,
        b.parse().map_err(|_| "END is not a number")?,
    ])
}

fn parse_jump(s: &str) -> Result<[f64; 3], String> {
    let (m, rest) = s.split_once('@').ok_or("expected METRES@START+DURATION")?;
    let (a, d) = rest
        .split_once('+')
        .ok_or("expected METRES@START+DURATION")?;
    let num = |x: &str| {
        x.parse::<f64>()
            .map_err(|_| format!("{x:?} is not a number"))
    };
    Ok([num(m)?, num(a)?, num(d)?])
}

/// Parses `args` (the program name first) as the `hil-bridge` program would, and does nothing else:
/// a supervisor that writes this program's command line as text (the `hil` launcher's plan)
/// checks it against the program's own parser, so the two cannot drift apart.
pub fn check_args<I, T>(args: I) -> Result<(), clap::Error>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    Cli::try_parse_from(args).map(|_| ())
}

/// Runs the `hil-bridge` program with `args` (the program name first), as its binary does and as
/// `hil hil-bridge …` does.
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
    let mut faults: FaultConfig = match &cli.faults {
        Some(p) => {
            let text =
                links::supervision::read_text_bounded(p, links::supervision::MAX_CONFIG_FILE_BYTES)
                    .with_context(|| format!("reading {}", p.display()))?;
            toml::from_str(&text)
                .with_context(|| format!("parsing the faults in {}", p.display()))?
        }
        None => FaultConfig::default(),
    };
    if let Some(v) = cli.dropout {
        faults.dropout_probability = v;
    }
    faults
        .dropout_windows
        .extend(cli.dropout_window.iter().copied());
    if let Some(v) = cli.latency_ms {
        faults.latency_ms = v;
    }
    if let Some(v) = cli.corrupt_rate {
        faults.corrupt_byte_rate = v;
    }
    if let Some([m, a, d]) = cli.jump {
        (faults.jump_m, faults.jump_at_s, faults.jump_for_s) = (m, a, d);
    }
    if let Some(v) = cli.jump_direction_deg {
        faults.jump_direction_deg = v;
    }
    if let Some([s, a, d]) = cli.time_shift {
        (
            faults.time_shift_s,
            faults.time_shift_at_s,
            faults.time_shift_for_s,
        ) = (s, a, d);
    }
    faults
        .heading_flip_windows
        .extend(cli.heading_flip.iter().copied());
    if let Some(v) = cli.duplicate {
        faults.duplicate_probability = v;
    }
    if let Some(v) = cli.reorder {
        faults.reorder_probability = v;
    }
    if cli.baud.is_some() {
        faults.baud = cli.baud;
    }
    if let Some(v) = cli.queue_bytes {
        faults.queue_bytes = v;
    }
    faults.sensor.extend(cli.sensor_fault.iter().cloned());
    let sensor_names = SensorNames {
        position: cli.position_sensor.clone(),
        heading: cli.heading_sensor.clone(),
        wind: cli.wind_sensor.clone(),
    };
    sensor_names
        .validate()
        .map_err(anyhow::Error::msg)
        .context("--position-sensor, --heading-sensor, --wind-sensor")?;
    for (i, p) in cli.paths.iter().enumerate() {
        anyhow::ensure!(
            !cli.paths[..i].iter().any(|q| q.name == p.name),
            "--path {}: given twice",
            p.name
        );
        anyhow::ensure!(
            p.name != sensor_names.position && p.name != sensor_names.heading,
            "--path {}: that is the --from path's sensor",
            p.name
        );
    }
    // A fault naming a sensor no path carries would strike nothing: a typo, refused.
    for (i, e) in faults.sensor.iter().enumerate() {
        let known = [
            &sensor_names.position,
            &sensor_names.heading,
            &sensor_names.wind,
        ]
        .into_iter()
        .any(|n| *n == e.sensor)
            || cli.paths.iter().any(|p| p.name == e.sensor);
        anyhow::ensure!(
            known,
            "faults.sensor[{i}] {}:{}: no path of this bridge carries a sensor {:?} (the --from \
             path's are {}, {} and {}; --path adds others)",
            e.sensor,
            e.kind,
            e.sensor,
            sensor_names.position,
            sensor_names.heading,
            sensor_names.wind
        );
    }
    anyhow::ensure!(
        cli.heading_noise_scale.is_finite() && cli.heading_noise_scale >= 0.0,
        "--heading-noise-scale must be ≥ 0"
    );
    let opts = Options {
        from: cli.from,
        to: cli.to,
        noise: (cli.noise != "none").then(|| PathBuf::from(&cli.noise)),
        heading_noise: cli.heading_noise,
        heading_scale: cli.heading_noise_scale,
        seed: cli.seed,
        faults,
        commands_from: cli.commands_from,
        commands_to: cli.commands_to,
        mcap: cli.mcap.clone(),
        sensor_names,
        suite: cli.paths.clone(),
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    let ready_file = cli.ready_file.clone();
    let summary = rt.block_on(run(
        opts,
        |pty| announce_ready(ready_file.as_deref(), pty),
        links::supervision::shutdown_signal(),
    ));
    // Not waited for: a replay's read of a FIFO whose writer stays open blocks a thread of
    // the runtime's blocking pool for ever, and a runtime dropped waits for those.
    rt.shutdown_background();
    let summary = summary?;
    // stdout first: a summary file that cannot be written must not lose the summary.
    if cli.json {
        links::supervision::print_out(&(serde_json::to_string(&summary)? + "\n"))
            .context("writing the summary to stdout")?;
    } else {
        links::supervision::say(&format!(
            "hil-bridge: {}",
            serde_json::to_string_pretty(&summary)?
        ));
    }
    if let Some(p) = &cli.summary_file {
        links::supervision::write_file_atomically(p, &serde_json::to_string(&summary)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}
