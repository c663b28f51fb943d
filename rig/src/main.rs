//! `hil`: the whole rig with one command. Wiring only; the program is the library.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use controller::ControllerConfig;
use controller::config::EstimatorKind;
use hil_bridge::faults::FaultConfig;
use plant::truth::TruthRow;
use rig::harness::{
    NoiseOptions, controller_config_from, controller_config_from_file, default_noise, fixtures_dir,
    simulate_logged,
};
use rig::launcher::{RunOptions, Scratch, Transport, run_processes};
use rig::report::{run_report, sweep_report};
use rig::scenario::RigScenario as Scenario;
use rig::summary::RunSummary;
use rig::sweep::{findings, load_sets, parse_grid};

/// Hardware-in-the-loop rig for the DP controller of the triangular pump-jet platform.
///
/// With no arguments: `hil run` of the paper's HIL case (paper-fig16: disturbance set B,
/// 3600 s, start (5 m, 5 m, 10°)) with the ZED-F9P recording's real GPS noise, lockstep, UDP:
/// plant, hil-bridge and controller as three processes.
/// `println!` that returns an error when stdout is closed (`hil … | head`), not a panic.
macro_rules! outln {
    ($($t:tt)*) => {
        links::supervision::print_out(&format!("{}\n", format_args!($($t)*)))
            .context("writing to stdout")?
    };
}

/// `print!`, likewise.
macro_rules! out {
    ($($t:tt)*) => {
        links::supervision::print_out(&format!($($t)*)).context("writing to stdout")?
    };
}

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
    Rig(Box<RigCmd>),
    /// The plant process (`hil plant --help`): the same program as the `plant` binary, so one
    /// installed `hil` is the whole rig.
    Plant(Passthrough),
    /// The controller process, as the `controller` binary (`hil controller --help`).
    Controller(Passthrough),
    /// The bridge process, as the `hil-bridge` binary (`hil hil-bridge --help`).
    #[command(name = "hil-bridge")]
    HilBridge(Passthrough),
    /// One relay of `hil bench-ipc` (LISTEN_PORT TO_PORT REPLY_BYTES); started by it.
    #[command(name = "bench-ipc-node", hide = true)]
    BenchIpcNode {
        listen: u16,
        to: u16,
        reply_bytes: usize,
        /// Write each message to a new pty (its path first on stdout).
        #[arg(long)]
        pty_writer: bool,
        /// Read each message from this pty.
        #[arg(long)]
        pty_reader: Option<String>,
    },
}

#[derive(Subcommand, Debug)]
enum RigCmd {
    /// Plant, hil-bridge and controller as three OS processes with their links wired.
    Run(RunArgs),
    /// The same loop in one process through the same sans-IO code (no sockets, lockstep).
    Sim(CommonArgs),
    /// §5.1: the three sets over a grid of ω_n, in-process, in parallel (Figs. 12–13).
    Sweep(SweepArgs),
    /// The linearised, sampled closed loop per ω_n: poles, damping, margins (the controller's
    /// own model, estimator, law and allocation).
    Analyze(AnalyzeArgs),
    /// The IPC floor under `hil run`: three bare processes passing the rig's message sizes
    /// round a loopback UDP ring, placed as `hil run` places its children.
    #[command(name = "bench-ipc")]
    BenchIpc(BenchIpcArgs),
    /// The DP capability envelope (DNV-ST-0111 style): for each environment direction the
    /// largest wind (with its fully developed sea and a steady current, co-linear) held within
    /// 5 m and ±10°, intact and with each single jet lost, by bisection on in-process runs of
    /// the real controller, beside the quasi-static envelope of the allocation's limits.
    Capability(CapabilityArgs),
    /// One scenario over N seeds (each another sea and another stretch of the GPS recording),
    /// optionally over a grid of ω_n and estimators, in process and in parallel: each metric's
    /// mean, standard deviation and 95 % confidence interval.
    Campaign(CampaignArgs),
}

#[derive(Args, Debug)]
struct CampaignArgs {
    /// Scenario file; default fixtures/scenarios/paper-fig16.toml.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Runs per group: seeds 0 … N − 1 past the scenario's own.
    #[arg(long, default_value_t = 20)]
    seeds: u64,
    /// A grid of ω_n (START:END:STEP or a comma list); default the scenario's.
    #[arg(long)]
    omega_n: Option<String>,
    /// Estimators to compare, comma-separated (none, butterworth, kalman); default the
    /// controller's.
    #[arg(long, value_delimiter = ',')]
    estimators: Vec<EstimatorKind>,
    /// A stationary receiver's recording for the GPS noise, or "none"; default the ZED-F9P's,
    /// as `hil sim`.
    #[arg(long)]
    noise: Option<String>,
    /// Override the scenario's duration, s.
    #[arg(long)]
    duration: Option<f64>,
    /// Write histograms.png and summary.md here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Print the figures as JSON: one group's object, or {"groups": [...]}.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct CapabilityArgs {
    /// The platform, jets and controller's ω_n of this scenario (its environment is replaced);
    /// default fixtures/scenarios/paper-fig16.toml.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Each run, s; station is judged over its second half.
    #[arg(long, default_value_t = 900.0)]
    duration: f64,
    /// The steady current, kn (the paper's Table 2 value by default).
    #[arg(long, default_value_t = 1.0)]
    current_kn: f64,
    /// Directions every this many degrees (10: 36 of them).
    #[arg(long, default_value_t = 10.0)]
    step_deg: f64,
    /// The bisection's top and resolution, kn.
    #[arg(long, default_value_t = 80.0)]
    max_wind_kn: f64,
    #[arg(long, default_value_t = 0.5)]
    resolution_kn: f64,
    /// The controller's allocation: pinv (the default) or qp; the quasi-static envelope uses
    /// the same.
    #[arg(long, default_value = "pinv")]
    allocation: controller::config::AllocationKind,
    /// A stationary receiver's recording for GPS noise on every run, or "none" (the default:
    /// exact fixes, so the envelope is the platform's and the controller's, not the receiver's).
    #[arg(long, default_value = "none")]
    noise: String,
    /// Write capability.png (the polar plot) and summary.md here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Print {"rows": [...]} as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct BenchIpcArgs {
    /// Round trips (18 000: the fixes of paper-fig16's 3600 s).
    #[arg(long, default_value_t = 18_000)]
    round_trips: u64,
    /// Pin the three processes to this CPU (default: the one `hil run` would use).
    #[arg(long, conflicts_with = "no_pin")]
    cpu: Option<usize>,
    /// Leave placement to the OS.
    #[arg(long)]
    no_pin: bool,
    /// `udp`, or `serial`: the bridge → controller hop over a pty, as `hil run --transport
    /// serial` has it.
    #[arg(long, default_value = "udp", value_parser = ["udp", "serial"])]
    transport: String,
    /// One JSON object on stdout.
    #[arg(long)]
    json: bool,
}

/// Every argument goes to the program as is.
#[derive(Args, Debug)]
struct Passthrough {
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    args: Vec<std::ffi::OsString>,
}

impl Passthrough {
    fn with_name(self, name: &str) -> Vec<std::ffi::OsString> {
        std::iter::once(name.into()).chain(self.args).collect()
    }
}

#[derive(Args, Debug)]
struct AnalyzeArgs {
    /// ω_n values: START:END:STEP (inclusive) or a comma list.
    #[arg(long, default_value = "0.02:0.11:0.01")]
    omega_n: String,
    /// The estimator to analyse (default: the configuration's).
    #[arg(long)]
    estimator: Option<EstimatorKind>,
    /// A controller configuration (TOML); default: the controller's defaults.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Linearise about this mean body force and moment the jets hold, "FX,FY,NZ" in N, N, N m
    /// (default 0,0,0: calm water).
    #[arg(long, default_value = "0,0,0")]
    operating_force: String,
    /// Linearise the cylinders' quadratic drag about this relative current speed, m/s
    /// (default 0: no hydrodynamic damping, the least damped case).
    #[arg(long, default_value_t = 0.0)]
    current_mps: f64,
    /// Write poles.png (poles against ω_n), bode.png (the loop at --bode-omega-n) and
    /// summary.md here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// ω_n of the report's Bode plot (default 0.04).
    #[arg(long, default_value_t = 0.04)]
    bode_omega_n: f64,
    /// Print {"rows": [...]} as JSON.
    #[arg(long)]
    json: bool,
}

/// What `hil run` adds to `hil sim`'s options: how the processes are linked and paced.
#[derive(Args, Debug, Clone)]
struct RunArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// udp: every link on loopback UDP; serial: the controller reads the bridge's pty.
    #[arg(long, value_enum, default_value = "udp")]
    transport: Transport,
    /// lockstep (deterministic, fast) or realtime (paced by the wall clock).
    #[arg(long, default_value = "lockstep", value_parser = ["lockstep", "realtime"])]
    clock: String,
    /// Do not forward the children's logs.
    #[arg(long)]
    quiet: bool,
    /// Pin the three children to this CPU. Default: in lockstep, the last CPU hil may use (the
    /// loop is one chain; crossing cores costs more than the hops, README "Measured speeds");
    /// in real time, none (the OS places them).
    #[arg(long, conflicts_with = "no_pin")]
    cpu: Option<usize>,
    /// Leave the children's placement to the OS, in lockstep too.
    #[arg(long)]
    no_pin: bool,
}

#[derive(Args, Debug, Clone, Default)]
struct CommonArgs {
    /// Scenario file; default fixtures/scenarios/paper-fig16.toml.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// A stationary receiver's recording for the GPS noise, or "none". Default: the u-blox
    /// ZED-F9P recording in fixtures/gps-noise.
    #[arg(long)]
    noise: Option<String>,
    /// A recording with heading for the heading noise (default: see hil-bridge --help).
    #[arg(long)]
    heading_noise: Option<PathBuf>,
    /// Scale of the heading noise (1 = the recording's own).
    #[arg(long, default_value_t = 1.0)]
    heading_noise_scale: f64,
    /// Seed of the noise offset and faults (default: the scenario's seed).
    #[arg(long)]
    noise_seed: Option<u64>,
    /// Fault options for the bridge as a TOML file (see hil-bridge --help); default: the
    /// scenario's [faults] table, if any.
    #[arg(long)]
    faults: Option<PathBuf>,
    /// Controller natural frequency ω_n, rad/s (default: the scenario's).
    #[arg(long)]
    omega_n: Option<f64>,
    /// The controller's estimator: kalman (the default), butterworth (§6.1) or none (exact
    /// fixes, differenced).
    #[arg(long)]
    estimator: Option<EstimatorKind>,
    /// A key file (≥ 16 bytes) the controller and the plant share: every command frame is
    /// tagged with HMAC-SHA-256 (frame version 2) and the plant applies only what it verifies.
    #[arg(long)]
    auth_key_file: Option<PathBuf>,
    /// The controller's allocation: `pinv` (the paper's (23), the default) or `qp` (thrust,
    /// idle and azimuth-rate limits; README "Allocation").
    #[arg(long)]
    allocation: Option<controller::config::AllocationKind>,
    /// What the controller sends the jets: `frame` (the rig's jet-command frame, the default)
    /// or `adam4024` (ASCII commands to the scenario's `[adam4024]` ADAM-4024 modules, which
    /// the plant emulates; over `--transport serial` on a second pty pair).
    #[arg(long)]
    jets_format: Option<controller::config::JetsFormat>,
    /// The controller's configuration (TOML, as `controller --config`). The scenario's target,
    /// site, antenna lever arm and ω_n apply where the file does not set them; --omega-n and
    /// --estimator win over both.
    #[arg(long)]
    controller_config: Option<PathBuf>,
    /// Override the scenario's duration, s.
    #[arg(long)]
    duration: Option<f64>,
    /// Write plots and summary.md here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Keep the plant's truth record (CSV) here.
    #[arg(long)]
    truth_log: Option<PathBuf>,
    /// Write the run's MCAP log here (Foxglove opens it; README "MCAP logs"): every step's
    /// truth, the sentences as published and as received, each fix through the controller,
    /// every command as sent and as applied; log times in simulated time.
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct SweepArgs {
    /// Which of §5.1's sets (fixtures/scenarios/paper-sweep-setN.toml).
    #[arg(long, default_value = "1,2,3", value_delimiter = ',')]
    sets: Vec<u32>,
    /// ω_n values: START:END:STEP (inclusive) or a comma list.
    #[arg(long, default_value = "0.02:0.11:0.01")]
    omega_n: String,
    /// GPS noise recording for every run, or "none" (the default, as the paper's §5.1).
    #[arg(long, default_value = "none")]
    noise: String,
    /// The controller's estimator. Default none: exact fixes, differenced, as §5's
    /// noise-free simulations were run.
    #[arg(long, default_value = "none")]
    estimator: EstimatorKind,
    /// Keep the sets' current and wind but no waves: the control experiment that shows what
    /// the waves cost at each ω_n.
    #[arg(long)]
    no_waves: bool,
    /// Directory holding the set scenarios.
    #[arg(long)]
    scenarios: Option<PathBuf>,
    /// The controller's allocation: pinv (the default) or qp.
    #[arg(long, default_value = "pinv")]
    allocation: controller::config::AllocationKind,
    /// Each (set, ω_n) over this many seeds (each another sea, and noise stretch): the rows
    /// gain `seeds` (every metric's mean, spread and 95 % interval) and the figures draw the
    /// means with their intervals.
    #[arg(long, default_value_t = 1)]
    seeds: u64,
    /// Write Figs. 12–13 and summary.md here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Print {"rows": [...]} as JSON.
    #[arg(long)]
    json: bool,
}

impl Default for RunArgs {
    fn default() -> Self {
        Self {
            common: CommonArgs {
                heading_noise_scale: 1.0,
                ..Default::default()
            },
            transport: Transport::Udp,
            clock: "lockstep".into(),
            quiet: false,
            cpu: None,
            no_pin: false,
        }
    }
}

/// Fails now, not after an hour's run, if `dir` cannot take the report's files.
fn check_report_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("--report {}: cannot create the folder", dir.display()))?;
    let probe = dir.join(".hil-write-test");
    std::fs::write(&probe, b"")
        .with_context(|| format!("--report {}: cannot write there", dir.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Likewise for a file the run will write (the truth log): its folder must take a file.
fn check_output_file(what: &str, path: &Path) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let probe = dir.join(format!(".hil-write-test-{}", std::process::id()));
    std::fs::write(&probe, b"").with_context(|| {
        format!(
            "{what} {}: cannot write in {}",
            path.display(),
            dir.display()
        )
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// `--scenario`, or the paper's HIL case (paper-fig16).
fn load_scenario(path: Option<&Path>) -> Result<Scenario> {
    match path {
        Some(p) => Scenario::load(p),
        None => Scenario::load(&fixtures_dir().join("scenarios/paper-fig16.toml")),
    }
}

fn prepare(a: &CommonArgs) -> Result<(Scenario, NoiseOptions)> {
    if let Some(dir) = &a.report {
        check_report_dir(dir)?;
    }
    if let Some(p) = &a.truth_log {
        check_output_file("--truth-log", p)?;
    }
    if let Some(p) = &a.mcap {
        check_output_file("--mcap", p)?;
    }
    let mut s = load_scenario(a.scenario.as_deref())?;
    if let Some(w) = a.omega_n {
        anyhow::ensure!(
            w.is_finite() && w > 0.0,
            "--omega-n must be positive, got {w}"
        );
        s.omega_n = w;
    }
    if let Some(d) = a.duration {
        plant::scenario::check_duration("--duration", d).map_err(anyhow::Error::msg)?;
        s.duration_s = d;
    }
    anyhow::ensure!(
        a.heading_noise_scale.is_finite() && (0.0..=100.0).contains(&a.heading_noise_scale),
        "--heading-noise-scale must be within 0..=100, got {}",
        a.heading_noise_scale
    );
    let noise = match a.noise.as_deref() {
        None => Some(default_noise()),
        Some("none") => None,
        Some(p) => Some(PathBuf::from(p)),
    };
    let faults = match &a.faults {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            let f: FaultConfig =
                toml::from_str(&text).with_context(|| format!("parsing {}", p.display()))?;
            f.validate().map_err(anyhow::Error::msg)?;
            f
        }
        None => s.faults.clone(),
    };
    let seed = a.noise_seed.unwrap_or(s.seed);
    Ok((
        s,
        NoiseOptions {
            noise,
            heading_noise: a.heading_noise.clone(),
            heading_scale: a.heading_noise_scale,
            seed,
            faults,
        },
    ))
}

/// The controller configuration of a run: `--controller-config` (or the defaults) with the
/// scenario's target, site, lever arm and ω_n where the file does not set them, then
/// `--omega-n` (already in the scenario) and `--estimator`.
fn controller_for(a: &CommonArgs, s: &Scenario) -> Result<ControllerConfig> {
    let mut c = match &a.controller_config {
        Some(path) => controller_config_from_file(path, s, a.omega_n.is_some())?,
        None => controller_config_from(ControllerConfig::default(), s),
    };
    if let Some(k) = a.estimator {
        c.estimator.kind = k;
    }
    if let Some(f) = a.jets_format {
        c.jets_format = f;
    }
    if let Some(k) = a.allocation {
        c.allocation = k;
    }
    // The plant emulates the scenario's modules: the controller writes to the same table.
    c.adam4024 = s.plant.adam4024.clone();
    if let Some(p) = &a.auth_key_file {
        // Checked now, and absolute: the children run wherever hil does, but say it plainly.
        links::supervision::load_frame_key(p).map_err(anyhow::Error::msg)?;
        c.auth_key_file = Some(std::path::absolute(p).unwrap_or_else(|_| p.clone()));
    }
    c.validate()?;
    Ok(c)
}

fn analyze_command(a: &AnalyzeArgs) -> Result<()> {
    use controller::loop_analysis::{LinearLoop, OperatingPoint, analyze};
    let grid = parse_grid(&a.omega_n)?;
    let mut cfg = match &a.config {
        Some(p) => ControllerConfig::load(p)?,
        None => ControllerConfig::default(),
    };
    if let Some(k) = a.estimator {
        cfg.estimator.kind = k;
    }
    let f: Vec<f64> = a
        .operating_force
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--operating-force {:?}", a.operating_force))?;
    anyhow::ensure!(
        f.len() == 3 && f.iter().all(|v| v.is_finite()),
        "--operating-force takes three finite numbers FX,FY,NZ"
    );
    anyhow::ensure!(
        a.current_mps.is_finite() && a.current_mps >= 0.0,
        "--current-mps must be 0 or more, got {}",
        a.current_mps
    );
    let op = OperatingPoint {
        force_body: nalgebra::Vector3::new(f[0], f[1], f[2]),
        current_mps: a.current_mps,
    };
    if let Some(dir) = &a.report {
        check_report_dir(dir)?;
    }
    let rows = analyze(&cfg, &grid, op)?;
    if let Some(dir) = &a.report {
        let mut c = cfg.clone();
        c.omega_n = a.bode_omega_n;
        let l = LinearLoop::new(&c, op)?;
        rig::report::analysis_report(dir, &rows, &l)?;
    }
    if a.json {
        outln!("{}", serde_json::json!({ "rows": rows }));
    } else {
        out!("{}", rig::report::analysis_table(&rows));
    }
    Ok(())
}

fn read_truth(path: &std::path::Path, every: usize) -> Result<Vec<TruthRow>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut rows = vec![];
    for (i, line) in text.lines().skip(1).enumerate() {
        if i % every != 0 {
            continue;
        }
        let v: Vec<f64> = line
            .split(',')
            .map(|x| x.parse().unwrap_or(f64::NAN))
            .collect();
        rows.push(TruthRow::from_values(&v).with_context(|| {
            format!("{}: line {} has {} columns", path.display(), i + 2, v.len())
        })?);
    }
    Ok(rows)
}

fn print_summary(v: &RunSummary, json: bool) -> Result<()> {
    if json {
        outln!("{}", serde_json::to_string(v)?);
    } else {
        outln!("{}", v.human());
    }
    Ok(())
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    // The three programs set up their own logging.
    let cmd = match cli.command {
        None => RigCmd::Run(RunArgs::default()),
        Some(Cmd::Rig(c)) => *c,
        Some(Cmd::Plant(p)) => return plant::cli::main_from(p.with_name("plant")),
        Some(Cmd::Controller(p)) => return controller::cli::main_from(p.with_name("controller")),
        Some(Cmd::HilBridge(p)) => return hil_bridge::cli::main_from(p.with_name("hil-bridge")),
        Some(Cmd::BenchIpcNode {
            listen,
            to,
            reply_bytes,
            pty_writer,
            pty_reader,
        }) => {
            let mode = match (pty_writer, pty_reader) {
                (true, _) => rig::bench_ipc::NodeMode::PtyWriter,
                (false, Some(p)) => rig::bench_ipc::NodeMode::PtyReader(p),
                (false, None) => rig::bench_ipc::NodeMode::Udp,
            };
            return rig::bench_ipc::relay(listen, to, reply_bytes, &mode);
        }
    };
    // The in-process controller's refusal warnings come at simulated time, thousands of
    // times faster than a person reads: its counters are in the summary's `controller`
    // instead (RUST_LOG=controller=warn brings them back).
    links::supervision::init_tracing("warn,controller::control_loop=error");
    rig::fixtures::init(cli.fixtures.as_deref())?;
    match cmd {
        RigCmd::Analyze(a) => analyze_command(&a)?,
        RigCmd::Campaign(a) => {
            if let Some(dir) = &a.report {
                check_report_dir(dir)?;
            }
            let mut s = load_scenario(a.scenario.as_deref())?;
            if let Some(d) = a.duration {
                plant::scenario::check_duration("--duration", d).map_err(anyhow::Error::msg)?;
                s.duration_s = d;
            }
            let omegas = match &a.omega_n {
                Some(g) => parse_grid(g)?,
                None => vec![],
            };
            let noise = NoiseOptions {
                noise: match a.noise.as_deref() {
                    None => Some(default_noise()),
                    Some("none") => None,
                    Some(p) => Some(PathBuf::from(p)),
                },
                faults: s.faults.clone(),
                ..NoiseOptions::none()
            };
            let groups = omegas.len().max(1) * a.estimators.len().max(1);
            let bar = indicatif::ProgressBar::new(groups as u64 * a.seeds);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:40} {pos}/{len} runs {elapsed_precise}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            let wall = std::time::Instant::now();
            let stats =
                rig::campaign::campaign(&s, a.seeds, &omegas, &a.estimators, &noise, || {
                    bar.inc(1)
                })?;
            bar.finish_and_clear();
            let wall_s = wall.elapsed().as_secs_f64();
            if let Some(dir) = &a.report {
                rig::report::campaign_report(dir, &s.name, &stats, wall_s)?;
            }
            if a.json {
                let v = match stats.as_slice() {
                    [one] => serde_json::to_value(one)?,
                    many => serde_json::json!({ "groups": many }),
                };
                outln!("{v}");
            } else {
                out!("{}", rig::report::campaign_table(&stats));
                outln!("{} runs in {wall_s:.1} s", groups as u64 * a.seeds);
            }
        }
        RigCmd::Capability(a) => {
            if let Some(dir) = &a.report {
                check_report_dir(dir)?;
            }
            let base = load_scenario(a.scenario.as_deref())?;
            let opts = rig::capability::CapabilityOptions {
                duration_s: a.duration,
                current_kn: a.current_kn,
                max_wind_kn: a.max_wind_kn,
                resolution_kn: a.resolution_kn,
                step_deg: a.step_deg,
                allocation: a.allocation,
                noise: NoiseOptions {
                    noise: (a.noise != "none").then(|| PathBuf::from(&a.noise)),
                    seed: base.seed,
                    ..NoiseOptions::none()
                },
            };
            let n = (360.0 / a.step_deg.max(1e-3)).round() as u64 * 4;
            let bar = indicatif::ProgressBar::new(n);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:40} {pos}/{len} bisections {elapsed_precise}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            let wall = std::time::Instant::now();
            let rows = rig::capability::capability(&base, &opts, || bar.inc(1))?;
            bar.finish_and_clear();
            let wall_s = wall.elapsed().as_secs_f64();
            if let Some(dir) = &a.report {
                rig::report::capability_report(dir, &rows, &opts, wall_s)?;
            }
            if a.json {
                outln!(
                    "{}",
                    serde_json::json!({ "rows": rows, "options": opts, "wall_s": wall_s })
                );
            } else {
                out!("{}", rig::report::capability_table(&rows));
                outln!("{} directions in {wall_s:.1} s", rows.len());
            }
        }
        RigCmd::BenchIpc(a) => {
            let cpu = match (a.cpu, a.no_pin) {
                (Some(c), _) => Some(c),
                (None, true) => None,
                (None, false) => rig::launcher::lockstep_cpu(),
            };
            let r = rig::bench_ipc::run(a.round_trips, cpu, a.transport == "serial")?;
            if a.json {
                outln!("{}", serde_json::to_string(&r)?);
            } else {
                outln!(
                    "{} round trips over {} in {:.3} s: {:.1} µs each ({})",
                    r.round_trips,
                    r.transport,
                    r.wall_s,
                    r.us_per_round_trip,
                    cpu.map_or("placed by the OS".to_string(), |c| format!(
                        "pinned to CPU {c}"
                    ))
                );
            }
        }
        RigCmd::Sim(a) => {
            let (s, noise) = prepare(&a)?;
            let cc = controller_for(&a, &s)?;
            let r = simulate_logged(
                &s,
                cc,
                &noise,
                a.truth_log.as_deref(),
                a.report.is_some(),
                a.mcap.as_deref(),
            )?;
            let v = r.run_summary();
            if let Some(dir) = &a.report {
                run_report(dir, &v, &r.rows, (s.target.x_m, s.target.y_m))?;
            }
            print_summary(&v, a.json)?;
        }
        RigCmd::Run(run) => {
            let a = &run.common;
            let (s, noise) = prepare(a)?;
            let scratch = Scratch::new()?;
            let truth = match (&a.truth_log, &a.report) {
                (Some(p), _) => Some(p.clone()),
                (None, Some(_)) => Some(scratch.0.join("truth.csv")),
                (None, None) => None,
            };
            let realtime = run.clock == "realtime";
            let cpu = match (run.cpu, run.no_pin, realtime) {
                (Some(c), _, _) => Some(c),
                (None, true, _) | (None, false, true) => None,
                (None, false, false) => rig::launcher::lockstep_cpu(),
            };
            let opts = RunOptions {
                cpu,
                transport: run.transport,
                realtime: run.clock == "realtime",
                noise,
                truth_log: truth.clone(),
                controller_log: None,
                mcap: a.mcap.clone(),
                quiet: run.quiet,
            };
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()?;
            let cc = controller_for(a, &s)?;
            let v = rt.block_on(run_processes(
                &s,
                &cc,
                &opts,
                links::supervision::shutdown_signal(),
            ))?;
            if let (Some(dir), Some(t)) = (&a.report, &truth) {
                let every = s.steps_per_fix() as usize;
                run_report(
                    dir,
                    &v,
                    &read_truth(t, every)?,
                    (s.target.x_m, s.target.y_m),
                )?;
            }
            print_summary(&v, a.json)?;
            if v.plant.interrupted {
                // As a shell expects of a program stopped by Ctrl-C; the summary says so too.
                // (exit skips destructors: the scratch folder goes first.)
                drop(scratch);
                std::process::exit(130);
            }
        }
        RigCmd::Sweep(a) => {
            let grid = parse_grid(&a.omega_n)?;
            if let Some(dir) = &a.report {
                check_report_dir(dir)?;
            }
            let dir = a
                .scenarios
                .clone()
                .unwrap_or_else(|| fixtures_dir().join("scenarios"));
            let mut sets = load_sets(&dir, &a.sets)?;
            if a.no_waves {
                for (_, s) in &mut sets {
                    let mut e = s.environment();
                    e.wave_components = 0;
                    s.environment = Some(e);
                }
            }
            let noise = NoiseOptions {
                noise: (a.noise != "none").then(|| PathBuf::from(&a.noise)),
                ..NoiseOptions::none()
            };
            let bar = indicatif::ProgressBar::new((sets.len() * grid.len()) as u64 * a.seeds);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:40} {pos}/{len} runs {elapsed_precise}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            let wall = std::time::Instant::now();
            let rows = rig::sweep::sweep_seeds(
                &sets,
                &grid,
                &noise,
                (a.estimator, a.allocation),
                a.seeds,
                || bar.inc(1),
            )?;
            bar.finish_and_clear();
            let text = findings(&rows);
            if let Some(dir) = &a.report {
                sweep_report(dir, &rows, &text)?;
            }
            if a.json {
                outln!(
                    "{}",
                    serde_json::json!({ "rows": rows, "wall_s": wall.elapsed().as_secs_f64() })
                );
            } else {
                outln!("set  ω_n    Ē (kJ)      ē (m)   PI      2nd-half max (m)  thrust σ (N)");
                for r in &rows {
                    outln!(
                        "{:>3}  {:.2}  {:>10.0}  {:>6.3}  {:.4}  {:>16.3}  {:>12.0}",
                        r.set,
                        r.omega_n(),
                        r.energy_avg_kj(),
                        r.pos_error_avg_m(),
                        r.pi(),
                        r.run.plant.metrics.max_pos_error_second_half_m,
                        r.run.plant.metrics.jet_thrust_std_n
                    );
                }
                outln!(
                    "{text}{} runs in {:.2} s",
                    rows.len(),
                    wall.elapsed().as_secs_f64()
                );
            }
        }
    }
    Ok(())
}
