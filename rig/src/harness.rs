//! The whole loop in one process through the same sans-IO code as the processes: the plant's
//! sentence bytes go through the bridge's GPS path into the controller's loop, whose frame
//! bytes go back to the plant. No sockets, no wall clock: the controller's watchdog is fed
//! simulated time. In lockstep without faults this is byte for byte what `hil run` does.
//! [`InProcessRig`] is that loop as a value, stepped one fix at a time; [`simulate`] runs one
//! to its end.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use controller::{ControlLoop, ControllerConfig, Input};
use plant::truth::TruthRow;
use plant::{PlantRun, Summary};

use crate::scenario::RigScenario as Scenario;

use hil_bridge::faults::FaultConfig;
use hil_bridge::process::BridgeSummary;

use crate::summary::RunSummary;

/// Where the rig's default inputs live (see [`crate::fixtures`]).
pub fn fixtures_dir() -> PathBuf {
    crate::fixtures::root().to_path_buf()
}

/// The default recording: the u-blox ZED-F9P, closest to the paper's ±1 m receivers.
pub fn default_noise() -> PathBuf {
    fixtures_dir().join("gps-noise/gpsd_ublox-zed-f9p_hpg1.11.log")
}

/// The controller configuration a scenario implies: its target, site, lever arm and ω_n;
/// everything else (the controller's own nominal model) at its defaults.
pub fn controller_config_for(s: &Scenario) -> ControllerConfig {
    controller_config_from(ControllerConfig::default(), s)
}

/// The peak frequency of the scenario's sea, rad/s, as the plant makes it (the fully developed
/// sea of the initial wind, `plant::simulation`); `None` without waves or without wind.
pub fn sea_peak_frequency(s: &Scenario) -> Option<f64> {
    let env_cfg = s.plant.environment();
    if env_cfg.wave_components == 0 {
        return None;
    }
    let mut rng = plant::simulation::rng_for(
        s.plant.disturbance_seed(),
        plant::simulation::Stream::Environment,
    );
    let w0 = plant::environment::Environment::new(&env_cfg, &mut rng).weather(0.0);
    let sea = plant::waves::SeaState::fully_developed(w0.wind_speed_mps, w0.wind_direction_rad);
    Some(sea.peak_frequency()).filter(|w| w.is_finite() && *w > 0.0)
}

/// `base` with what the scenario decides: target, site, lever arm, ω_n, the fix rate and the
/// sea's peak frequency (the wave filter's ω₀; the other estimators do not read it).
pub fn controller_config_from(base: ControllerConfig, s: &Scenario) -> ControllerConfig {
    let mut c = ControllerConfig {
        omega_n: s.omega_n,
        target: s.target,
        site: s.site,
        ..base
    };
    c.antenna.x_m = s.gps.antenna_x_m;
    c.antenna.y_m = s.gps.antenna_y_m;
    // The suite's receivers are the controller's further references, at the lever arms the
    // plant puts them; its gyro is cross-checked. Without `[sensors]` nothing changes.
    if !s.plant.sensors.gnss.is_empty() || s.plant.sensors.gyro.is_some() {
        c.voting.references = s
            .plant
            .sensors
            .gnss
            .iter()
            .map(|g| controller::voting::ReferenceConfig {
                name: g.name.clone(),
                antenna_x_m: g.antenna_x_m,
                antenna_y_m: g.antenna_y_m,
            })
            .collect();
        c.voting.gyro = s.plant.sensors.gyro.is_some();
    }
    c.estimator.fix_rate_hz = s.gps.rate_hz;
    // The rig knows the sea it makes; a calm scenario keeps the configured ω₀ (a resonator
    // with nothing to absorb only costs the LF estimate a little phase near ω₀).
    if let Some(w0) = sea_peak_frequency(s) {
        c.estimator.wave_filter.peak_frequency_radps = w0;
    }
    // The plant's lost jet (`[failure]` or a `lost` jet failure), known to the controller
    // from the same moment on the receivers' clock (no fault detection is simulated). The
    // other failure modes it is not told of: finding them is what they are for.
    if let Some(f) = s.plant.lost_jet() {
        c.failed_jet = Some(controller::config::FailedJet {
            jet: f.jet,
            from_time_s: s.plant.gps.start_time_s + f.at_s,
        });
    }
    c
}

/// A controller configuration file under a scenario: the file wins where it sets `target`,
/// `site`, `antenna`, the wave filter's `peak_frequency_radps` or `omega_n` (unless `omega_n_given`: a command-line ω_n, already in the
/// scenario, wins over both); the scenario decides the rest of what
/// [`controller_config_from`] takes from it.
pub fn controller_config_from_file(
    path: &Path,
    s: &Scenario,
    omega_n_given: bool,
) -> Result<ControllerConfig> {
    let text =
        links::supervision::read_text_bounded(path, links::supervision::MAX_CONFIG_FILE_BYTES)
            .with_context(|| format!("reading {}", path.display()))?;
    let file = ControllerConfig::from_toml_str(&text, &path.display().to_string())?;
    let keys: toml::Table =
        toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let mut c = controller_config_from(file.clone(), s);
    if keys.contains_key("target") {
        c.target = file.target;
    }
    if keys.contains_key("site") {
        c.site = file.site;
    }
    if keys.contains_key("antenna") {
        c.antenna = file.antenna;
    }
    if keys.contains_key("omega_n") && !omega_n_given {
        c.omega_n = file.omega_n;
    }
    let file_w0 = keys
        .get("estimator")
        .and_then(|e| e.get("wave_filter"))
        .is_some_and(|w| w.get("peak_frequency_radps").is_some());
    if file_w0 {
        c.estimator.wave_filter.peak_frequency_radps =
            file.estimator.wave_filter.peak_frequency_radps;
    }
    Ok(c)
}

/// What the bridge's GPS path does to the fixes: noise recordings, their seed, the faults.
/// The same options drive the in-process GPS path and the `hil-bridge` process.
#[derive(Debug, Clone)]
pub struct NoiseOptions {
    /// A stationary receiver's recording for position noise; none: exact fixes.
    pub noise: Option<PathBuf>,
    /// A recording with heading for the heading noise (none: the bridge's fallback).
    pub heading_noise: Option<PathBuf>,
    /// Scale of the heading noise (1: the recording's own).
    pub heading_scale: f64,
    /// Seed of the recording's start offset and of the faults.
    pub seed: u64,
    /// What goes wrong on the path (dropouts, latency, corruption…).
    pub faults: FaultConfig,
}

impl NoiseOptions {
    /// Exact fixes, no faults (seed 1).
    pub fn none() -> Self {
        Self {
            noise: None,
            heading_noise: None,
            heading_scale: 1.0,
            seed: 1,
            faults: FaultConfig::default(),
        }
    }
}

/// A receiver's `freeze` errors (`[[sensors.errors]]`), applied to its output after its GPS
/// path: from `at_s` its position sentences are those it sent last before, noise and all,
/// with the time of the sentence they stand for (a stuck receiver repeats its last solution
/// with the time going on).
#[derive(Debug, Default)]
pub struct FrozenOutput {
    windows: Vec<plant::sensors::ReceiverError>,
    /// The last position sentences before the freeze, GGA and RMC.
    held: [Option<Vec<u8>>; 2],
}

impl FrozenOutput {
    /// The freezes of receiver `name` in `scenario` (none: nothing is done).
    pub fn of(scenario: &Scenario, name: &str) -> Self {
        Self {
            windows: scenario
                .plant
                .sensors
                .errors
                .iter()
                .filter(|e| e.sensor == name && e.kind == plant::sensors::ReceiverErrorKind::Freeze)
                .cloned()
                .collect(),
            held: [None, None],
        }
    }

    /// `chunks` as the receiver sends them at simulated time `t_s`: each GGA and RMC line
    /// replaced by the one held while a freeze acts, and held while none does.
    pub fn apply(&mut self, t_s: f64, chunks: &mut [Vec<u8>]) {
        if self.windows.is_empty() {
            return;
        }
        let frozen = self.windows.iter().any(|e| e.active(t_s));
        for c in chunks.iter_mut() {
            let mut out = Vec::with_capacity(c.len());
            for line in c.split_inclusive(|&b| b == b'\n') {
                let text = line.strip_suffix(b"\r\n").unwrap_or(line);
                use protocol::nmea::Sentence;
                let (slot, time) = match protocol::nmea::parse_sentence(text) {
                    Ok(Sentence::Gga { gga, .. }) => (Some(0), gga.time),
                    Ok(Sentence::Rmc { rmc, .. }) => (Some(1), rmc.time),
                    _ => (None, None),
                };
                let repeated = match (slot, time, frozen) {
                    (Some(k), Some(t), true) => self.held[k].as_ref().and_then(|h| {
                        protocol::nmea::rewrite_fields(h, 1, &[&protocol::nmea::format_time(t)])
                    }),
                    (Some(k), _, false) => {
                        self.held[k] = Some(text.to_vec());
                        None
                    }
                    _ => None,
                };
                match repeated {
                    Some(r) => out.extend_from_slice(r.as_bytes()),
                    None => out.extend_from_slice(line),
                }
            }
            *c = out;
        }
    }
}

/// Each further receiver's GPS path (`[[sensors.gnss]]`), by name: the bridge's own
/// ([`hil_bridge::setup::suite_gnss_paths`], which the bridge process builds too), each from
/// its own offset into the recording from the primary's (`primary_offset_s`).
pub fn suite_paths(
    scenario: &Scenario,
    noise: &NoiseOptions,
    primary_offset_s: f64,
) -> Result<Vec<(String, hil_bridge::pipeline::GpsPath)>> {
    let names: Vec<String> = scenario
        .plant
        .sensors
        .gnss
        .iter()
        .map(|g| g.name.clone())
        .collect();
    let paths = hil_bridge::setup::suite_gnss_paths(
        noise.noise.as_deref(),
        noise.seed,
        &noise.faults,
        &names,
        primary_offset_s,
    )?;
    Ok(names.into_iter().zip(paths).collect())
}

/// The path of the suite's gyro and wind sensor ([`hil_bridge::setup::suite_sensor_path`]).
pub fn suite_sensor_path(noise: &NoiseOptions) -> Result<hil_bridge::pipeline::GpsPath> {
    hil_bridge::setup::suite_sensor_path(noise.seed, &noise.faults)
}

/// What a rig run gives back: the plant's summary, the rows at fix times (for plots), what
/// noise was used.
pub struct RigResult {
    /// The plant's summary.
    pub summary: Summary,
    /// The controller's ω_n, rad/s.
    pub omega_n: f64,
    /// The truth rows at fix times, if kept.
    pub rows: Vec<TruthRow>,
    /// The GPS path's noise and counters, as the bridge process would report them.
    pub bridge: BridgeSummary,
    /// The controller's estimator.
    pub estimator: &'static str,
    /// The controller's counters.
    pub controller: controller::Counters,
    /// Why the MCAP log could not be written whole (the first write that failed, a full disk;
    /// the run went on without it), if it could not.
    pub mcap_error: Option<anyhow::Error>,
    /// With a sensor suite: the voting's record (each reference, the disagreements).
    pub references: Option<controller::voting::ReferencesSummary>,
}

impl RigResult {
    /// The run's one summary.
    pub fn run_summary(&self) -> RunSummary {
        RunSummary {
            mode: "sim".into(),
            transport: "none".into(),
            omega_n: self.omega_n,
            plant: self.summary.clone(),
            estimator: self.estimator.into(),
            bridge: self.bridge.clone(),
            controller: self.controller,
            cpu: None,
            acceptance: None,
            controller_cmd: None,
            references: self.references.clone(),
        }
    }
}

/// Runs `scenario` in one process. `keep_rows`: keep the truth rows at fix times.
pub fn simulate(
    scenario: &Scenario,
    controller: ControllerConfig,
    noise: &NoiseOptions,
    truth_csv: Option<&Path>,
    keep_rows: bool,
) -> Result<RigResult> {
    simulate_logged(scenario, controller, noise, truth_csv, keep_rows, None)
}

/// [`simulate`], writing the run's MCAP log to `mcap` (the plant's and the controller's
/// parts, as `hil run` merges them from the processes).
pub fn simulate_logged(
    scenario: &Scenario,
    controller: ControllerConfig,
    noise: &NoiseOptions,
    truth_csv: Option<&Path>,
    keep_rows: bool,
    mcap: Option<&Path>,
) -> Result<RigResult> {
    let outputs = RigOutputs {
        truth_csv: truth_csv.map(Path::to_path_buf),
        keep_rows,
        mcap: mcap.map(Path::to_path_buf),
        alerts: None,
    };
    let mut r = InProcessRig::new(scenario, controller, noise, outputs)?.run_to_end()?;
    match r.mcap_error.take() {
        Some(e) => Err(e),
        None => Ok(r),
    }
}

/// What an in-process run keeps besides its summary.
#[derive(Debug, Clone, Default)]
pub struct RigOutputs {
    /// The plant's truth record (CSV), every step.
    pub truth_csv: Option<PathBuf>,
    /// Keep the truth rows at fix times in [`RigResult::rows`] (for a report's plots).
    pub keep_rows: bool,
    /// The run's MCAP log, the plant's and the controller's parts merged.
    pub mcap: Option<PathBuf>,
    /// The controller's ALR alarm sentences, one a line, as `--alerts` would send them.
    pub alerts: Option<PathBuf>,
}

/// The two halves of an in-process run's MCAP log, written as the run goes and merged at its
/// end (as `hil run` merges the processes' files).
struct Logs {
    plant: plant::run_log::PlantLog,
    controller: controller::run_log::ControllerLog,
    /// The merged file; the plant's part is written here first.
    path: PathBuf,
    /// The first write that failed: the run goes on (a log is not the run) and fails at its end.
    error: Option<record::mcap_log::McapLogError>,
}

impl Logs {
    fn note(&mut self, r: Result<(), record::mcap_log::McapLogError>) {
        if let Err(e) = r {
            self.error.get_or_insert(e);
        }
    }

    /// Closes both parts and merges them into the log's path; the controller's part is
    /// removed whatever happens (a failed log leaves only its first part, as far as it went).
    fn finish(self) -> Result<()> {
        let controller_part = self.path.with_extension("controller.mcap");
        let r = self.merge();
        let _ = std::fs::remove_file(&controller_part);
        r
    }

    fn merge(self) -> Result<()> {
        if let Some(e) = self.error {
            return Err(e).context("writing the MCAP log");
        }
        self.plant.finish()?;
        self.controller.finish()?;
        let p = &self.path;
        let parts = [p.clone(), p.with_extension("controller.mcap")];
        let merged = p.with_extension("merged.mcap");
        record::mcap_log::merge(&parts, &merged)?;
        std::fs::rename(&merged, p).with_context(|| format!("writing {}", p.display()))?;
        Ok(())
    }
}

/// The whole loop in one process, driven one fix at a time (as quinn's test `Pair` drives a
/// connection pair): the plant publishes a fix, its sentences go through the bridge's GPS
/// path into the controller, the controller's command bytes (and, with ADAM-4024 modules,
/// their replies) go straight back, and the plant integrates to the next fix. The links are
/// in memory and the clock is the plant's, so a run is the same whatever the machine does,
/// and a test can look at every part between two fixes.
pub struct InProcessRig {
    run: PlantRun,
    gps: hil_bridge::pipeline::GpsPath,
    /// Each further receiver's own GPS path (its own offset into the recording), by name.
    suite_paths: Vec<(String, hil_bridge::pipeline::GpsPath, FrozenOutput)>,
    /// The primary's freezes, after its path.
    primary_frozen: FrozenOutput,
    /// The gyro's and the wind sensor's path (sensor faults only).
    sensor_path: hil_bridge::pipeline::GpsPath,
    /// The suite's sensors in the scenario's order (the summary's, as the bridge's `--path`).
    suite_names: Vec<String>,
    /// The voting's events drained so far (kept for the summary, bounded as the voting's).
    voting_events: Vec<controller::voting::VotingEvent>,
    noise_summary: hil_bridge::process::NoiseSummary,
    core: ControlLoop,
    /// The jets line answers (ADAM-4024 writes and the modules' replies) rather than carrying
    /// one frame a datagram.
    answers: bool,
    /// The receivers' calendar for the logs: the plant's own GPS emulator's.
    clock: plant::gps::GpsEmulator,
    logs: Option<Logs>,
    /// `--alerts`' file, and the bytes for it.
    alerts: Option<(std::io::BufWriter<std::fs::File>, Vec<u8>)>,
    /// The first write to it that failed.
    alerts_error: Option<std::io::Error>,
    keep_rows: bool,
    rows: Vec<TruthRow>,
    /// The fix the controller answered at the last publish: its command is applied before the
    /// step that follows, which the plant's log records.
    answered: Option<u32>,
    /// The jets link cut over [from, until) of simulated time (`cut_jets_link`): nothing the
    /// controller writes reaches the jets, nothing they answer reaches it.
    jets_cut: Option<(f64, f64)>,
    /// The next step begins at a fix (one was just published).
    at_fix: bool,
    omega_n: f64,
    // Buffers reused from fix to fix.
    chunks: Vec<Vec<u8>>,
    commands: Vec<u8>,
    replies: Vec<u8>,
    events: Vec<controller::Event>,
    /// Wall time of the run so far, s (the summary reports it).
    wall_s: f64,
}

/// Refuses a sensor fault naming a sensor the scenario does not have (a typo, a wrong case):
/// it would strike nothing and the trial would pass for the wrong reason. The sensors are
/// `gnss1` and `compass` (the paper's receivers) and the suite's (`[sensors]`: its receivers,
/// `gyro`, `wind`).
pub fn check_sensor_fault_names(scenario: &Scenario, faults: &FaultConfig) -> Result<()> {
    let mut known = vec![
        hil_bridge::sensor_faults::DEFAULT_POSITION_SENSOR.to_string(),
        hil_bridge::sensor_faults::DEFAULT_HEADING_SENSOR.to_string(),
    ];
    known.extend(scenario.plant.sensors.names());
    for (i, e) in faults.sensor.iter().enumerate() {
        anyhow::ensure!(
            known.contains(&e.sensor),
            "faults.sensor[{i}] {}:{}: scenario {} has no sensor {:?}; its sensors are {}",
            e.sensor,
            e.kind,
            scenario.plant.name,
            e.sensor,
            known.join(", ")
        );
    }
    Ok(())
}

impl InProcessRig {
    /// Sets the rig up at the scenario's start: nothing is published yet.
    pub fn new(
        scenario: &Scenario,
        controller: ControllerConfig,
        noise: &NoiseOptions,
        outputs: RigOutputs,
    ) -> Result<Self> {
        let sink = outputs
            .truth_csv
            .as_deref()
            .map(|p| plant::truth::csv_file(p).with_context(|| format!("creating {}", p.display())))
            .transpose()?;
        check_sensor_fault_names(scenario, &noise.faults)?;
        let mut run = PlantRun::new(&scenario.plant, sink)?;
        let (gps, noise_summary) = hil_bridge::setup::gps_path(
            noise.noise.as_deref(),
            noise.heading_noise.as_deref(),
            noise.heading_scale,
            noise.seed,
            &noise.faults,
        )?;
        let suite_paths = suite_paths(scenario, noise, noise_summary.position_offset_s)?
            .into_iter()
            .map(|(n, p)| {
                let f = FrozenOutput::of(scenario, &n);
                (n, p, f)
            })
            .collect();
        let key = match &controller.auth_key_file {
            Some(p) => Some(links::supervision::load_frame_key(p)?),
            None => None,
        };
        let jets_format = controller.jets_format;
        let mut core = ControlLoop::new(controller)?;
        core.set_frame_key(key.clone());
        run.set_frame_key(key);
        // The plant's intake reads what the controller writes.
        run.set_commands_format(jets_format)?;
        let clock = plant::gps::GpsEmulator::new(&scenario.plant.gps, &scenario.plant.site);
        let logs = match outputs.mcap {
            Some(p) => Some(Logs {
                plant: plant::run_log::PlantLog::create(&p)?,
                controller: controller::run_log::ControllerLog::create(
                    &p.with_extension("controller.mcap"),
                    // The plant's clock: a log's times before any date are the scenario's.
                    {
                        let (date, time) = clock.utc(0.0);
                        controller::run_log::LogStart {
                            date,
                            time_of_day_s: time.0,
                        }
                    },
                    jets_format,
                )?,
                path: p,
                error: None,
            }),
            None => None,
        };
        if logs.is_some() {
            core.keep_events();
        }
        let alerts = match &outputs.alerts {
            Some(p) => {
                core.keep_alerts();
                let f = std::fs::File::create(p)
                    .with_context(|| format!("creating --alerts {}", p.display()))?;
                Some((std::io::BufWriter::new(f), Vec::new()))
            }
            None => None,
        };
        Ok(Self {
            run,
            gps,
            suite_paths,
            primary_frozen: FrozenOutput::of(scenario, plant::sensors::PRIMARY_GNSS),
            sensor_path: suite_sensor_path(noise)?,
            suite_names: scenario.plant.sensors.names(),
            voting_events: Vec::new(),
            noise_summary,
            core,
            answers: jets_format.answers(),
            clock,
            logs,
            alerts,
            alerts_error: None,
            keep_rows: outputs.keep_rows,
            rows: Vec::new(),
            answered: None,
            jets_cut: None,
            at_fix: false,
            omega_n: scenario.omega_n,
            chunks: Vec::new(),
            commands: Vec::new(),
            replies: Vec::new(),
            events: Vec::new(),
            wall_s: 0.0,
        })
    }

    /// The plant's side: its state, time and counters.
    pub fn plant(&self) -> &PlantRun {
        &self.run
    }

    /// The controller's loop as it stands.
    pub fn controller(&self) -> &ControlLoop {
        &self.core
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.run.time()
    }

    /// Cuts the jets link from `from_s` until `until_s` of simulated time (a proving trial's
    /// link lost): the commands of those fixes are lost on the way, the jets' replies too;
    /// the jets' own watchdog is what acts.
    pub fn cut_jets_link(&mut self, from_s: f64, until_s: f64) {
        self.jets_cut = Some((from_s, until_s));
    }

    /// True once the scenario's duration is run.
    pub fn done(&self) -> bool {
        self.run.done()
    }

    /// One fix: publishes it, passes it through the bridge to the controller, applies what
    /// the controller answers, and integrates up to the next fix (or the end). Returns false
    /// once the run is at its end (nothing was done).
    // reason: the wall time of the run is reported in its summary; nothing is controlled by it.
    #[allow(clippy::disallowed_methods)]
    pub fn step(&mut self) -> Result<bool> {
        let wall = std::time::Instant::now();
        let mut published = false;
        loop {
            match self.run.next() {
                plant::run::Next::Done => break,
                plant::run::Next::Publish if published => break,
                plant::run::Next::Publish => {
                    self.publish();
                    published = true;
                }
                plant::run::Next::AwaitCommand { .. } => self.run.give_up(),
                plant::run::Next::Step => self.integrate()?,
            }
        }
        self.wall_s += wall.elapsed().as_secs_f64();
        Ok(published)
    }

    /// Steps to the end and gives the run's result.
    pub fn run_to_end(mut self) -> Result<RigResult> {
        while self.step()? {}
        self.finish()
    }

    /// Each suite sensor's path, as the bridge process reports them (its `--path` order, the
    /// scenario's): the receivers' own, the gyro's and the wind sensor's one shared path.
    fn suite_summary(&self) -> Vec<hil_bridge::suite::SuitePathSummary> {
        self.suite_names
            .iter()
            .map(|name| {
                let path = self
                    .suite_paths
                    .iter()
                    .find(|(n, _, _)| n == name)
                    .map_or(&self.sensor_path, |(_, p, _)| p);
                hil_bridge::suite::SuitePathSummary {
                    name: name.clone(),
                    gps: path.counters,
                    sensor_faults: path.sensors.counters,
                }
            })
            .collect()
    }

    /// The fix now: sentences through the bridge into the controller, its bytes back.
    fn publish(&mut self) {
        let t = self.run.time();
        let epoch = self.run.publish();
        self.at_fix = true;
        if let Some(l) = self.logs.as_mut() {
            let r = l.plant.on_publish(self.clock.utc_ns(t), &epoch);
            l.note(r);
        }
        // The suite's sensors first: the voting has their samples when the primary's fix comes.
        for out in &epoch.suite {
            match self.suite_paths.iter_mut().find(|(n, _, _)| *n == out.name) {
                Some((_, path, frozen)) => {
                    self.chunks.clear();
                    path.on_input(&out.bytes, &mut self.chunks);
                    frozen.apply(t, &mut self.chunks);
                    for c in &self.chunks {
                        self.core.on_sensor_bytes(&out.name, c, t);
                    }
                }
                // The gyro and the wind sensor model their own errors in the plant.
                None => {
                    self.chunks.clear();
                    // Untimed sentences: the fix's time dates their faults.
                    self.sensor_path
                        .on_input_at(&out.bytes, t, &mut self.chunks);
                    for c in &self.chunks {
                        self.core.on_sensor_bytes(&out.name, c, t);
                    }
                }
            }
        }
        self.chunks.clear();
        self.gps
            .on_input(&plant::gps::GpsEmulator::combined(&epoch), &mut self.chunks);
        self.primary_frozen.apply(t, &mut self.chunks);
        for c in &self.chunks {
            self.core.on_bytes(Input::Position, c, t);
        }
        self.core.on_tick(t);
        self.commands.clear();
        self.core.drain_output_into(&mut self.commands);
        if let Some(l) = self.logs.as_mut() {
            self.core.drain_events_into(&mut self.events);
            for e in self.events.drain(..) {
                let r = l.controller.on_event(e);
                l.note(r);
            }
        }
        if self.voting_events.len() < controller::voting::MAX_VOTING_EVENTS {
            self.core.drain_voting_events_into(&mut self.voting_events);
            self.voting_events
                .truncate(controller::voting::MAX_VOTING_EVENTS);
        }
        if let Some((w, bytes)) = self.alerts.as_mut() {
            use std::io::Write as _;
            self.core.drain_alerts_into(bytes);
            if let Err(e) = w.write_all(bytes) {
                self.alerts_error.get_or_insert(e);
            }
            bytes.clear();
        }
        if !self.commands.is_empty() {
            self.answered = Some(epoch.fix_time_ms);
        }
        if self
            .jets_cut
            .is_some_and(|(from, until)| (from..until).contains(&t))
        {
            self.commands.clear();
        }
        if self.answers {
            self.run.on_command_bytes(&self.commands);
            self.run.take_replies(&mut self.replies);
            if !self.replies.is_empty() {
                self.core.on_jets_replies(&self.replies, t);
                self.replies.clear();
            }
        } else {
            // Frames arrive one datagram at a time, as over UDP.
            for frame in self.commands.split_inclusive(|&b| b == 0) {
                self.run.on_command_bytes(frame);
            }
        }
    }

    /// One integration step of the plant.
    fn integrate(&mut self) -> Result<()> {
        let at_fix = std::mem::take(&mut self.at_fix);
        let row = self.run.step()?;
        if self.keep_rows && at_fix {
            self.rows.push(row);
        }
        if let Some(l) = self.logs.as_mut() {
            // A command written at this fix is applied before its first step.
            let applied = if at_fix {
                self.answered.take().map(Some)
            } else {
                None
            };
            let r = l.plant.on_step(self.clock.utc_ns(row.t_s), &row, applied);
            l.note(r);
        }
        Ok(())
    }

    /// Ends the run where it is: closes the logs and gives the summaries (an MCAP log that
    /// could not be written is [`RigResult::mcap_error`], the summaries whole all the same).
    pub fn finish(mut self) -> Result<RigResult> {
        if let Some((mut w, _)) = self.alerts.take() {
            use std::io::Write as _;
            if let Err(e) = w.flush() {
                self.alerts_error.get_or_insert(e);
            }
        }
        if let Some(e) = self.alerts_error.take() {
            return Err(anyhow::Error::from(e).context("writing --alerts"));
        }
        let suite = self.suite_summary();
        let mcap_error = self.logs.and_then(|l| l.finish().err());
        let estimator = self.core.config().estimator.kind.name();
        let mut summary = self.run.finish("lockstep", self.wall_s)?;
        summary.peak_rss_mb = links::supervision::peak_rss_mb();
        let bridge = BridgeSummary {
            noise: self.noise_summary,
            gps: self.gps.counters,
            injector: self.gps.injector.counters,
            sensor_faults: self.gps.sensors.counters,
            suite,
            ..Default::default()
        };
        let references = self.core.voting().map(|v| {
            let mut r = v.summary();
            let mut events = self.voting_events;
            events.append(&mut r.events);
            events.truncate(controller::voting::MAX_VOTING_EVENTS);
            r.events = events;
            r
        });
        Ok(RigResult {
            references,
            summary,
            omega_n: self.omega_n,
            rows: self.rows,
            bridge,
            estimator,
            controller: self.core.counters,
            mcap_error,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_is_one_fix_and_stepping_by_hand_is_the_run() {
        let s = Scenario::load(&fixtures_dir().join("scenarios/calm-short.toml")).unwrap();
        let rig = || {
            InProcessRig::new(
                &s,
                controller_config_for(&s),
                &NoiseOptions::none(),
                RigOutputs::default(),
            )
            .unwrap()
        };
        let whole = rig().run_to_end().unwrap();
        let mut r = rig();
        let period_s = 1.0 / s.gps.rate_hz;
        let mut fixes = 0;
        while !r.done() {
            let before = r.time();
            assert!(r.step().unwrap());
            fixes += 1;
            assert!(
                (r.time() - before - period_s).abs() < 1e-9 || r.done(),
                "a step runs one fix period: {before} → {}",
                r.time()
            );
        }
        assert!(!r.step().unwrap(), "nothing is left after the end");
        let by_hand = r.finish().unwrap();
        assert_eq!(
            by_hand.summary.trajectory_sha256,
            whole.summary.trajectory_sha256
        );
        assert_eq!(fixes, by_hand.summary.fixes_sent);
        assert_eq!(by_hand.summary.fixes_sent, whole.summary.fixes_sent);
    }

    #[test]
    fn a_controller_file_keeps_what_it_sets_and_the_scenario_gives_the_rest() {
        let s = Scenario::load(&fixtures_dir().join("scenarios/paper-fig16.toml")).unwrap();
        let dir = std::env::temp_dir().join(format!("cc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("c.toml");
        std::fs::write(&f, "omega_n = 0.07\n[target]\nx_m = 3.0\ny_m = -2.0\npsi_deg = 45.0\n[estimator]\nkind = \"none\"\n").unwrap();
        let c = controller_config_from_file(&f, &s, false).unwrap();
        assert_eq!(
            (c.target.x_m, c.target.y_m, c.target.psi_deg),
            (3.0, -2.0, 45.0)
        );
        assert_eq!(c.omega_n, 0.07);
        assert_eq!(c.estimator.kind, controller::config::EstimatorKind::None);
        assert_eq!(
            c.site,
            controller_config_for(&s).site,
            "the scenario's site"
        );
        // A command-line ω_n (already in the scenario) wins over the file's.
        let mut s2 = s.clone();
        s2.omega_n = 0.05;
        assert_eq!(
            controller_config_from_file(&f, &s2, true).unwrap().omega_n,
            0.05
        );
        // A file that sets no target keeps the scenario's.
        std::fs::write(&f, "[estimator]\nkind = \"butterworth\"\n").unwrap();
        let c = controller_config_from_file(&f, &s, false).unwrap();
        assert_eq!(c.target, controller_config_for(&s).target);
        assert_eq!(c.omega_n, s.omega_n);
        let e = controller_config_from_file(&dir.join("missing.toml"), &s, false).unwrap_err();
        assert!(format!("{e:#}").contains("missing.toml"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_wave_filter_is_tuned_to_the_scenarios_sea() {
        // Set B's initial 15 kn wind: the fully developed sea's peak, which is also the
        // controller's default ω₀ (the paper's sea); a calm scenario has none and keeps it.
        let s = Scenario::load(&fixtures_dir().join("scenarios/paper-fig16.toml")).unwrap();
        let w0 = sea_peak_frequency(&s).unwrap();
        assert!((w0 - 1.0133).abs() < 1e-3, "{w0}");
        let default_w0 = ControllerConfig::default()
            .estimator
            .wave_filter
            .peak_frequency_radps;
        assert!((w0 - default_w0).abs() < 1e-3);
        assert_eq!(
            controller_config_for(&s)
                .estimator
                .wave_filter
                .peak_frequency_radps,
            w0
        );
        let calm = Scenario::load(&fixtures_dir().join("scenarios/calm-short.toml")).unwrap();
        assert_eq!(sea_peak_frequency(&calm), None);
        // A configuration file's own ω₀ wins over the scenario's.
        let dir = std::env::temp_dir().join(format!("wf-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("c.toml");
        std::fs::write(&f, "[estimator.wave_filter]\npeak_frequency_radps = 0.8\n").unwrap();
        let c = controller_config_from_file(&f, &s, false).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(c.estimator.wave_filter.peak_frequency_radps, 0.8);
    }
}
