//! `hil sim`: one run in one process, and the options it shares with `hil run` (scenario,
//! noise, controller, outputs).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use controller::ControllerConfig;
use controller::config::{AllocationKind, EstimatorKind, JetsFormat};
use hil_bridge::faults::FaultConfig;
use hil_bridge::sensor_faults::SensorFaultEntry;

use super::{NoiseChoice, OutputArgs, ScenarioArgs, VerdictArgs, check_output_file, outln};
use crate::harness::{
    InProcessRig, NoiseOptions, RigOutputs, controller_config_from, controller_config_from_file,
};
use crate::report::run_report;
use crate::scenario::RigScenario as Scenario;
use crate::summary::RunSummary;

/// The GPS path's noise and faults of one run (`hil sim`, `hil run`).
#[derive(Args, Debug, Clone)]
pub struct NoiseArgs {
    /// A stationary receiver's recording for the GPS noise, or "none". Default: the u-blox
    /// ZED-F9P recording in fixtures/gps-noise.
    #[arg(long)]
    pub noise: Option<NoiseChoice>,
    /// A recording with heading for the heading noise (default: see hil-bridge --help).
    #[arg(long)]
    pub heading_noise: Option<PathBuf>,
    /// Scale of the heading noise (1 = the recording's own).
    #[arg(long, default_value_t = 1.0)]
    pub heading_noise_scale: f64,
    /// Seed of the noise offset and faults (default: the scenario's seed).
    #[arg(long)]
    pub noise_seed: Option<u64>,
    /// Fault options for the bridge as a TOML file (see hil-bridge --help); default: the
    /// scenario's [faults] table, if any.
    #[arg(long)]
    pub faults: Option<PathBuf>,
    /// A fault of a named sensor on a timeline (as hil-bridge --sensor-fault):
    /// SENSOR:KIND@AT[+FOR][,KEY=VALUE…], e.g. gnss1:drift@300,rate=0.05,dir=0 or
    /// compass:freeze@300+60; kinds drift, freeze, offset, noise, loss, talker, quality.
    /// Repeatable; added to the scenario's (or --faults') [[faults.sensor]] entries.
    #[arg(long, value_parser = SensorFaultEntry::from_flag)]
    pub sensor_fault: Vec<SensorFaultEntry>,
}

impl NoiseArgs {
    /// The bridge's options under scenario `s` (its seed and `[faults]` where none is given).
    pub fn options(&self, s: &Scenario) -> Result<NoiseOptions> {
        anyhow::ensure!(
            self.heading_noise_scale.is_finite()
                && (0.0..=100.0).contains(&self.heading_noise_scale),
            "--heading-noise-scale must be within 0..=100, got {}",
            self.heading_noise_scale
        );
        let mut faults = match &self.faults {
            Some(p) => {
                let text = links::supervision::read_text_bounded(
                    p,
                    links::supervision::MAX_CONFIG_FILE_BYTES,
                )
                .with_context(|| format!("reading {}", p.display()))?;
                let f: FaultConfig =
                    toml::from_str(&text).with_context(|| format!("parsing {}", p.display()))?;
                f.validate()?;
                f
            }
            None => s.faults.clone(),
        };
        faults.sensor.extend(self.sensor_fault.iter().cloned());
        faults.validate()?;
        Ok(NoiseOptions {
            noise: NoiseChoice::recording(self.noise.as_ref()),
            heading_noise: self.heading_noise.clone(),
            heading_scale: self.heading_noise_scale,
            seed: self.noise_seed.unwrap_or(s.seed),
            faults,
        })
    }
}

/// The controller's choices a run may override over the scenario's.
#[derive(Args, Debug, Clone, Default)]
pub struct ControllerArgs {
    /// Controller natural frequency ω_n, rad/s (default: the scenario's).
    #[arg(long)]
    pub omega_n: Option<f64>,
    /// The controller's estimator: kalman (the default), butterworth (§6.1), none (exact
    /// fixes, differenced) or wave-filter (the Kalman filter's LF states and a wave resonator
    /// at the scenario's spectral peak).
    #[arg(long)]
    pub estimator: Option<EstimatorKind>,
    /// A key file (≥ 16 bytes) the controller and the plant share: every command frame is
    /// tagged with HMAC-SHA-256 (frame version 2) and the plant applies only what it verifies.
    #[arg(long)]
    pub auth_key_file: Option<PathBuf>,
    /// The controller's allocation: `pinv` (the paper's (23), the default) or `qp` (thrust,
    /// idle and azimuth-rate limits; README "Allocation").
    #[arg(long)]
    pub allocation: Option<AllocationKind>,
    /// What the controller sends the jets: `frame` (the rig's jet-command frame, the default),
    /// `adam4024` (ASCII commands to the scenario's `[adam4024]` ADAM-4024 modules, which the
    /// plant emulates), `trc` (IEC 61162-1 TRC demands to the scenario's `[trc]` thruster
    /// drives, which the plant emulates, TRD back) or `modbus` (the demands and a heartbeat in
    /// Modbus registers of the plant's server: Modbus TCP); all three over `--transport serial`
    /// on a second pty pair (Modbus there is RTU).
    #[arg(long)]
    pub jets_format: Option<JetsFormat>,
    /// The controller's configuration (TOML, as `controller --config`). The scenario's target,
    /// site, antenna lever arm and ω_n apply where the file does not set them; --omega-n and
    /// --estimator win over both.
    #[arg(long)]
    pub controller_config: Option<PathBuf>,
    /// Feed the wind sensor's MWV forward past the law (`[wind_feedforward] enabled`; the
    /// scenario needs a `[sensors.wind]`): the jets oppose the estimated wind load at once and
    /// the integral learns only the rest. Off by default: the paper's law has none.
    #[arg(long)]
    pub wind_feedforward: bool,
    /// The share of the estimated wind load fed forward, 0..=1 (`[wind_feedforward] gain`;
    /// implies --wind-feedforward).
    #[arg(long, value_name = "GAIN")]
    pub wind_feedforward_gain: Option<f64>,
}

impl ControllerArgs {
    /// The controller configuration of a run: `--controller-config` (or the defaults) with the
    /// scenario's target, site, lever arm and ω_n where the file does not set them, then
    /// `--omega-n` (already in the scenario: see [`SimArgs::prepare`]) and the rest.
    pub fn config(&self, s: &Scenario) -> Result<ControllerConfig> {
        let mut c = match &self.controller_config {
            Some(path) => controller_config_from_file(path, s, self.omega_n.is_some())?,
            None => controller_config_from(ControllerConfig::default(), s),
        };
        if let Some(k) = self.estimator {
            c.estimator.kind = k;
        }
        if let Some(f) = self.jets_format {
            c.jets_format = f;
        }
        if let Some(k) = self.allocation {
            c.allocation = k;
        }
        if self.wind_feedforward || self.wind_feedforward_gain.is_some() {
            c.wind_feedforward.enabled = true;
        }
        if let Some(g) = self.wind_feedforward_gain {
            c.wind_feedforward.gain = g;
        }
        // The plant emulates the scenario's modules: the controller writes to the same table.
        c.adam4024 = s.plant.adam4024.clone();
        c.trc = s.plant.trc.clone();
        c.modbus = s.plant.modbus.clone();
        if let Some(p) = &self.auth_key_file {
            // Checked now, and absolute: the children run wherever hil does, but say it plainly.
            links::supervision::load_frame_key(p)?;
            c.auth_key_file = Some(std::path::absolute(p).unwrap_or_else(|_| p.clone()));
        }
        c.validate()?;
        Ok(c)
    }
}

/// A run's files beside the report: the truth record and the MCAP log.
#[derive(Args, Debug, Clone, Default)]
pub struct RunLogArgs {
    /// Keep the plant's truth record (CSV) here.
    #[arg(long)]
    pub truth_log: Option<PathBuf>,
    /// Write the run's MCAP log here (Foxglove opens it; README "MCAP logs"): every step's
    /// truth, the sentences as published and as received, each fix through the controller,
    /// every command as sent and as applied; log times in simulated time.
    #[arg(long)]
    pub mcap: Option<PathBuf>,
    /// Send the controller's alarms as IEC 61162-1 ALR sentences (README "Alarms"): `hil
    /// run` to this link address (udp://HOST:PORT for an alarm panel; the controller's
    /// `--alerts`), `hil sim` (one process, no sockets) to this file, one sentence a line.
    #[arg(long, value_name = "ADDR|FILE")]
    pub alerts: Option<String>,
}

/// `hil sim`'s options, which `hil run` shares.
#[derive(Args, Debug, Clone)]
pub struct SimArgs {
    /// The scenario and its duration.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// The GPS path's noise and faults.
    #[command(flatten)]
    pub noise: NoiseArgs,
    /// The controller's overrides.
    #[command(flatten)]
    pub controller: ControllerArgs,
    /// `--report` and `--json`.
    #[command(flatten)]
    pub output: OutputArgs,
    /// `--truth-log` and `--mcap`.
    #[command(flatten)]
    pub logs: RunLogArgs,
    /// `--accept` and `--junit`.
    #[command(flatten)]
    pub verdict: VerdictArgs,
}

impl SimArgs {
    /// Checks the outputs can be written, then the scenario with the overrides and the
    /// bridge's options, before anything runs.
    pub fn prepare(&self) -> Result<(Scenario, NoiseOptions)> {
        self.output.check()?;
        self.verdict.check()?;
        if let Some(p) = &self.logs.truth_log {
            check_output_file("--truth-log", p)?;
        }
        if let Some(p) = &self.logs.mcap {
            check_output_file("--mcap", p)?;
        }
        let mut s = self.scenario.load()?;
        if let Some(w) = self.controller.omega_n {
            anyhow::ensure!(
                w.is_finite() && w > 0.0,
                "--omega-n must be positive, got {w}"
            );
            s.omega_n = w;
        }
        let noise = self.noise.options(&s)?;
        Ok((s, noise))
    }
}

/// Prints a run's summary, as JSON or for a person.
pub fn print_summary(v: &RunSummary, json: bool) -> Result<()> {
    if json {
        outln(&serde_json::to_string(v)?)
    } else {
        outln(&v.human())
    }
}

/// `hil sim`.
pub fn run(a: &SimArgs) -> Result<()> {
    let (s, noise) = a.prepare()?;
    let criteria = a.verdict.criteria(&s.acceptance)?;
    crate::acceptance::under(!criteria.is_empty(), || {
        run_judged(a, &s, &noise, &criteria)
    })
}

fn run_judged(
    a: &SimArgs,
    s: &Scenario,
    noise: &NoiseOptions,
    criteria: &[crate::acceptance::Criterion],
) -> Result<()> {
    let s = s.clone();
    let cc = a.controller.config(&s)?;
    let outputs = RigOutputs {
        truth_csv: a.logs.truth_log.clone(),
        keep_rows: a.output.report.is_some(),
        mcap: a.logs.mcap.clone(),
        alerts: a.logs.alerts.as_ref().map(PathBuf::from),
    };
    if let Some(p) = &outputs.alerts {
        check_output_file("--alerts", p)?;
    }
    let mut r = InProcessRig::new(&s, cc, noise, outputs)?.run_to_end()?;
    let mut v = r.run_summary();
    let verdict = a.verdict.judge(&mut v, criteria)?;
    // The summary first: an output that cannot be written must not lose it. Then each
    // output's failure, the first one the error.
    print_summary(&v, a.output.json)?;
    let report = match &a.output.report {
        Some(dir) => {
            run_report(dir, &v, &r.rows, (s.target.x_m, s.target.y_m)).with_context(|| {
                format!(
                    "--report {}: not written whole (the run's summary is above)",
                    dir.display()
                )
            })
        }
        None => Ok(()),
    };
    if let (Some(e), Some(p)) = (r.mcap_error.take(), &a.logs.mcap) {
        if let Err(report) = report {
            tracing::error!("{report:#}");
        }
        return Err(e.context(format!(
            "--mcap {}: not written whole (the run's summary is above)",
            p.display()
        )));
    }
    report?;
    if let Some(e) = &v.plant.log_error {
        anyhow::bail!("--truth-log: {e} (the run's summary is above)");
    }
    crate::acceptance::met(verdict.as_ref())
}
