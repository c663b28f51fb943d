//! The whole loop in one process through the same sans-IO code as the processes: the plant's
//! sentence bytes go through the bridge's GPS path into the controller's loop, whose frame
//! bytes go back to the plant. No sockets, no wall clock: the controller's watchdog is fed
//! simulated time. In lockstep without faults this is byte for byte what `hil run` does.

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

/// `base` with what the scenario decides: target, site, lever arm, ω_n and the fix rate.
pub fn controller_config_from(base: ControllerConfig, s: &Scenario) -> ControllerConfig {
    let mut c = ControllerConfig {
        omega_n: s.omega_n,
        target: s.target,
        site: s.site,
        ..base
    };
    c.antenna.x_m = s.gps.antenna_x_m;
    c.antenna.y_m = s.gps.antenna_y_m;
    c.estimator.fix_rate_hz = s.gps.rate_hz;
    // The plant's lost jet, known to the controller from the same moment on the receivers'
    // clock (no fault detection is simulated).
    if let Some(f) = s.plant.failure {
        c.failed_jet = Some(controller::config::FailedJet {
            jet: f.jet,
            from_time_s: s.plant.gps.start_time_s + f.at_s,
        });
    }
    c
}

/// A controller configuration file under a scenario: the file wins where it sets `target`,
/// `site`, `antenna` or `omega_n` (unless `omega_n_given`: a command-line ω_n, already in the
/// scenario, wins over both); the scenario decides the rest of what
/// [`controller_config_from`] takes from it.
pub fn controller_config_from_file(
    path: &Path,
    s: &Scenario,
    omega_n_given: bool,
) -> Result<ControllerConfig> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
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
    Ok(c)
}

#[derive(Debug, Clone)]
pub struct NoiseOptions {
    pub noise: Option<PathBuf>,
    pub heading_noise: Option<PathBuf>,
    pub heading_scale: f64,
    pub seed: u64,
    pub faults: FaultConfig,
}

impl NoiseOptions {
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

/// What a rig run gives back: the plant's summary, the rows at fix times (for plots), what
/// noise was used.
pub struct RigResult {
    pub summary: Summary,
    pub omega_n: f64,
    pub rows: Vec<TruthRow>,
    /// The GPS path's noise and counters, as the bridge process would report them.
    pub bridge: BridgeSummary,
    pub estimator: &'static str,
    pub controller: controller::Counters,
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
    let sink = truth_csv
        .map(|p| plant::truth::csv_file(p).with_context(|| format!("creating {}", p.display())))
        .transpose()?;
    let mut run = PlantRun::new(&scenario.plant, sink)?;
    let (mut gps, noise_summary) = hil_bridge::setup::gps_path(
        noise.noise.as_deref(),
        noise.heading_noise.as_deref(),
        noise.heading_scale,
        noise.seed,
        &noise.faults,
    )?;
    let estimator = controller.estimator.kind.name();
    let key = match &controller.auth_key_file {
        Some(p) => Some(links::supervision::load_frame_key(p).map_err(anyhow::Error::msg)?),
        None => None,
    };
    let jets_format = controller.jets_format;
    let core = std::cell::RefCell::new(ControlLoop::new(controller)?);
    core.borrow_mut().set_frame_key(key.clone());
    run.set_frame_key(key);
    // The plant's intake reads what the controller writes.
    run.set_commands_format(jets_format)?;
    let wall = std::time::Instant::now();
    let mut chunks = Vec::new();
    let mut rows = Vec::new();
    // The logs' clock, the receivers' calendar: the plant's own GPS emulator's.
    let clock = plant::gps::GpsEmulator::new(&scenario.plant.gps, &scenario.plant.site);
    let logs = match mcap {
        Some(p) => Some(std::cell::RefCell::new((
            plant::run_log::PlantLog::create(p)?,
            controller::run_log::ControllerLog::create(&p.with_extension("controller.mcap"))?,
        ))),
        None => None,
    };
    let mut log_error: Option<record::mcap_log::McapLogError> = None;
    let failed = std::cell::RefCell::new(&mut log_error);
    let note = |r: Result<(), record::mcap_log::McapLogError>| {
        if let Err(e) = r {
            failed.borrow_mut().get_or_insert(e);
        }
    };
    let answered = std::cell::Cell::new(None::<u32>);
    run.run_lockstep_replying(
        |t, epoch, frames| {
            let mut core = core.borrow_mut();
            let mut logs = logs.as_ref().map(|l| l.borrow_mut());
            if let Some(l) = logs.as_mut() {
                note(l.0.on_publish(clock.utc_ns(t), epoch));
            }
            chunks.clear();
            gps.on_input(&plant::gps::GpsEmulator::combined(epoch), &mut chunks);
            for c in &chunks {
                core.on_bytes(Input::Position, c, t);
                if let Some(l) = logs.as_mut() {
                    note(l.1.on_received(&core, 0, c));
                }
            }
            core.on_tick(t);
            let from = frames.len();
            core.drain_output_into(frames);
            if let Some(l) = logs.as_mut() {
                note(l.1.after(&core, &frames[from..]));
            }
            if frames.len() > from {
                answered.set(Some(epoch.fix_time_ms));
            }
        },
        |t, replies| core.borrow_mut().on_jets_replies(replies, t),
        |row, at_fix| {
            if keep_rows && at_fix {
                rows.push(*row);
            }
            if let Some(l) = logs.as_ref() {
                // A command written at this fix is applied before its first step.
                let applied = if at_fix {
                    answered.take().map(Some)
                } else {
                    None
                };
                note(
                    l.borrow_mut()
                        .0
                        .on_step(clock.utc_ns(row.t_s), row, applied),
                );
            }
        },
    )?;
    if let Some(e) = log_error {
        return Err(e).context("writing the MCAP log");
    }
    if let (Some(l), Some(p)) = (logs, mcap) {
        let (plant_log, controller_log) = l.into_inner();
        plant_log.finish()?;
        controller_log.finish()?;
        let parts = [p.to_path_buf(), p.with_extension("controller.mcap")];
        let merged = p.with_extension("merged.mcap");
        record::mcap_log::merge(&parts, &merged)?;
        std::fs::rename(&merged, p).with_context(|| format!("writing {}", p.display()))?;
        let _ = std::fs::remove_file(&parts[1]);
    }
    let core = core.into_inner();
    let mut summary = run.finish("lockstep", wall.elapsed().as_secs_f64())?;
    summary.peak_rss_mb = links::supervision::peak_rss_mb();
    let bridge = BridgeSummary {
        noise: noise_summary,
        gps: gps.counters,
        injector: gps.injector.counters,
        ..Default::default()
    };
    Ok(RigResult {
        summary,
        omega_n: scenario.omega_n,
        rows,
        bridge,
        estimator,
        controller: core.counters,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
