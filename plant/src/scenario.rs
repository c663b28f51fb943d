//! Scenario files (`fixtures/scenarios/*.toml`): start and target pose, disturbance set, seed,
//! duration, the controller's ω_n, and optional overrides of the plant's parameters.

use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

use platform::{JetParams, PlatformParams};
pub use protocol::Site;

use crate::environment::{EnvironmentConfig, SAMPLE_TIME_S};
pub use crate::gps::GpsSettings;
use crate::jet_failures::{JetFailure, JetFailureMode, MAX_JET_FAILURES};

/// Why a scenario file could not be taken. Each variant names the file.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read scenario {path}: {source}")]
    Io {
        /// The path as given.
        path: String,
        /// The read error.
        source: std::io::Error,
    },
    /// The text is not TOML, or not a scenario's keys and types.
    #[error("scenario {path} is not valid TOML for a scenario: {source}")]
    Parse {
        /// The path as given.
        path: String,
        /// The parser's error, with the line.
        source: toml::de::Error,
    },
    /// A key's value the plant cannot run with (a duration, step, rate, talker, date, site…).
    #[error("scenario {path}: {what}")]
    Invalid {
        /// The path as given.
        path: String,
        /// What is wrong, in words.
        what: String,
    },
}

/// Disturbance set of Fig. 11 and Table 2, or none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Disturbance {
    /// Set A: current and wind starting toward 135° (Table 2).
    A,
    /// Set B: current and wind starting toward 230° (Table 2).
    B,
    /// No current, wind or waves: for calm-water tests.
    #[serde(rename = "calm")]
    Calm,
}

impl Disturbance {
    /// Table 2's current and wind processes for this set (waves from the wind), or calm.
    pub fn environment(self) -> EnvironmentConfig {
        match self {
            Disturbance::A => EnvironmentConfig::table2(135.0),
            Disturbance::B => EnvironmentConfig::table2(230.0),
            Disturbance::Calm => EnvironmentConfig::calm(),
        }
    }
}

/// Start pose and body velocities (Table 1's initial conditions by default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartPose {
    /// x of the CM in {I}, m (Table 1: 5).
    pub x_m: f64,
    /// y of the CM in {I}, m (Table 1: 5).
    pub y_m: f64,
    /// ψ, degrees in the file (Table 1: 10°); radians inside the plant.
    pub psi_deg: f64,
    /// Surge velocity u, m/s (Table 1: 0.1; 0 when absent).
    #[serde(default)]
    pub u_mps: f64,
    /// Sway velocity v, m/s (Table 1: −0.1; 0 when absent).
    #[serde(default)]
    pub v_mps: f64,
    /// Yaw rate r, rad/s (Table 1: 0.01; 0 when absent).
    #[serde(default)]
    pub r_radps: f64,
    /// The jets' azimuths φ at the start, degrees, A, B, C (each idling at 400 rpm). The paper
    /// gives none; absent: all at 0, which pushes the three idle thrusts the same way (along
    /// −y_b, 3.75 kN) until the first commands have turned them. `[90, 210, -30]` points them out
    /// from the triangle's Fermat point, where the three idle thrusts cancel (the ADAM-4024
    /// modules' emergency values).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jet_azimuth_deg: Option<[f64; 3]>,
}

/// The station to keep (the metrics measure the error from it).
pub use platform::StationPose as TargetPose;

/// Numerical settings of the plant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantSettings {
    /// RK4 step, s; must divide Table 2's 0.2 s sample time.
    pub step_s: f64,
    /// Height of the deck girders for the wind model, m (see [`crate::wind`]).
    pub deck_girder_height_m: f64,
}

impl Default for PlantSettings {
    fn default() -> Self {
        Self {
            step_s: 0.05,
            deck_girder_height_m: 2.0,
        }
    }
}

/// One run of the rig as read from `fixtures/scenarios/*.toml`: disturbance set and seeds,
/// duration, start and target pose, and the plant's, platform's, jets', site's and receivers'
/// settings. The plant, the bridge and the rig read the same file; the keys of [`RIG_KEYS`]
/// are theirs and are skipped here. One scenario and seed give one trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name of the scenario, shown in the summary.
    pub name: String,
    /// Free text saying what the scenario is for.
    #[serde(default)]
    pub description: String,
    /// The disturbance set of Fig. 11 (`A`, `B`, `calm`); see also `environment`.
    pub disturbance: Disturbance,
    /// Seeds the GPS noise offsets and faults, and the disturbances unless
    /// `disturbance_seed` is given.
    pub seed: u64,
    /// Seeds the realisation of current, wind and waves. Scenarios of one disturbance set
    /// share it (the paper's sets 1 and 2 run "under the same disturbance A").
    #[serde(default)]
    pub disturbance_seed: Option<u64>,
    /// Simulated length of the run, s; within (0, [`MAX_DURATION_S`]] (the paper: 900 s per
    /// ω_n run, 3600 s for Fig. 16).
    pub duration_s: f64,
    /// Start pose and body velocities.
    pub start: StartPose,
    /// The station to keep: the metrics' error (25) is measured from it.
    pub target: TargetPose,
    /// The plant's numerical settings (RK4 step, wind model's deck height).
    #[serde(default)]
    pub plant: PlantSettings,
    /// The plant's "true" platform; the controller has its own.
    #[serde(default)]
    pub platform: PlatformParams,
    /// The plant's "true" jets (Table 1's actuator data and the pump-jet curves).
    #[serde(default)]
    pub jets: JetParams,
    /// Replaces the disturbance set's current, wind and waves when given.
    #[serde(default)]
    pub environment: Option<EnvironmentConfig>,
    /// The site's latitude, longitude and geoid separation: where {I}'s origin is on the globe.
    #[serde(default)]
    pub site: Site,
    /// The emulated receivers: sentences, rate, talkers, antenna, UTC start.
    #[serde(default)]
    pub gps: GpsSettings,
    /// One jet lost during the run (none by default).
    #[serde(default)]
    pub failure: Option<Failure>,
    /// Thruster failure modes on a timeline (`[[jet_failures]]`: lost, azimuth stuck, thrust
    /// stuck, runaway, slow azimuth or thrust, azimuth offset; none by default). See
    /// [`crate::jet_failures`].
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub jet_failures: Vec<JetFailure>,
    /// The jets' ADAM-4024 modules as the plant emulates them (with `--commands-format
    /// adam4024`): the same table as the controller's `[adam4024]`.
    #[serde(default)]
    pub adam4024: protocol::adam4024::Adam4024Config,
    /// The jets' thruster drives on a TRC/TRD line (with `--commands-format trc`): the same
    /// table as the controller's `[trc]`.
    #[serde(default)]
    pub trc: protocol::trc::TrcConfig,
    /// The jets' Modbus server as the plant runs it (with `--commands-format modbus`): the
    /// same table as the controller's `[modbus]`.
    #[serde(default)]
    pub modbus: protocol::modbus::ModbusConfig,
}

/// `[failure]`: jet `jet` stops producing thrust at `at_s` (its azimuth and shaft freeze),
/// for the worst-single-failure analyses (`hil capability`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Failure {
    /// The jet lost (A, B or C).
    pub jet: platform::Jet,
    /// Simulated time of the loss, s (0: lost from the start).
    #[serde(default)]
    pub at_s: f64,
}

/// A failure with its jet as an index.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResolvedFailure {
    /// The lost jet's index (0 = A, 1 = B, 2 = C).
    pub jet: usize,
    /// Simulated time of the loss, s.
    pub at_s: f64,
}

impl Failure {
    /// The failure with its jet as an index into the plant's arrays.
    pub fn resolved(self) -> ResolvedFailure {
        ResolvedFailure {
            jet: self.jet.index(),
            at_s: self.at_s,
        }
    }
}

/// Keys of a scenario file that belong to the rig, not the plant (the controller's `omega_n`,
/// the bridge's `[faults]`): the plant reads the same files and passes over these, and only
/// these.
pub const RIG_KEYS: [&str; 3] = ["omega_n", "faults", "acceptance"];

/// The longest run accepted, s: 10⁶ s (11.6 days of platform time) takes about 80 s in one
/// process and a few minutes as processes on this kind of machine (3 600 s: 0.3 s), memory
/// flat; anything longer is a typo (`1e12` was once taken, and ran until stopped).
pub const MAX_DURATION_S: f64 = 1e6;

/// A duration outside (0, [`MAX_DURATION_S`]], named by the key or flag that gave it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{what} must be within 0 < d ≤ {MAX_DURATION_S:e} s, got {value}")]
pub struct DurationError {
    /// The key or flag (`duration_s`, `--duration`).
    pub what: String,
    /// What it held.
    pub value: f64,
}

/// Checks a duration against (0, [`MAX_DURATION_S`]]; the error names `what`.
pub fn check_duration(what: &str, d: f64) -> Result<(), DurationError> {
    if d.is_finite() && d > 0.0 && d <= MAX_DURATION_S {
        Ok(())
    } else {
        Err(DurationError {
            what: what.into(),
            value: d,
        })
    }
}

/// The shortest integration step a scenario may ask for, s (see `Scenario::validate`).
pub const MIN_STEP_S: f64 = 1e-4;

impl Scenario {
    /// Parses a scenario from TOML text (passing over [`RIG_KEYS`]) and validates it; `path`
    /// only names the source in errors.
    pub fn from_toml_str(text: &str, path: &str) -> Result<Self, ScenarioError> {
        let parse = |source| ScenarioError::Parse {
            path: path.into(),
            source,
        };
        let mut table: toml::Table = toml::from_str(text).map_err(parse)?;
        for k in RIG_KEYS {
            table.remove(k);
        }
        let s = Scenario::deserialize(table).map_err(parse)?;
        s.validate(path)?;
        Ok(s)
    }

    /// Reads and parses the scenario file at `path`.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let shown = path.display().to_string();
        let text =
            links::supervision::read_text_bounded(path, links::supervision::MAX_CONFIG_FILE_BYTES)
                .map_err(|source| ScenarioError::Io {
                    path: shown.clone(),
                    source,
                })?;
        Self::from_toml_str(&text, &shown)
    }

    /// The seed of the current, wind and wave realisation.
    pub fn disturbance_seed(&self) -> u64 {
        self.disturbance_seed.unwrap_or(self.seed)
    }

    /// The environment this scenario runs in.
    pub fn environment(&self) -> EnvironmentConfig {
        self.environment
            .unwrap_or_else(|| self.disturbance.environment())
    }

    /// Number of RK4 steps per 0.2 s environment sample.
    pub fn steps_per_sample(&self) -> u64 {
        (SAMPLE_TIME_S / self.plant.step_s).round() as u64
    }

    /// Plant steps per GPS fix, as the real number validation checks is whole.
    fn fix_period_in_steps(&self) -> f64 {
        1.0 / (self.gps.rate_hz * self.plant.step_s)
    }

    /// Plant steps per GPS fix (a whole number for a valid scenario).
    pub fn steps_per_fix(&self) -> u64 {
        self.fix_period_in_steps().round().max(1.0) as u64
    }

    /// The jet lost in the run, if one is (`[failure]`, or a `lost` entry of
    /// `[[jet_failures]]`): what the rig tells the controller, as the plant loses it.
    pub fn lost_jet(&self) -> Option<Failure> {
        self.failure.or_else(|| {
            self.jet_failures
                .iter()
                .find(|f| f.mode == JetFailureMode::Lost)
                .map(|f| Failure {
                    jet: f.jet,
                    at_s: f.at_s,
                })
        })
    }

    /// Every failure of the run on one timeline: `[failure]` as a `lost` entry, then
    /// `[[jet_failures]]` in their order.
    pub fn jet_failure_timeline(&self) -> Vec<JetFailure> {
        let lost = self
            .failure
            .map(|f| JetFailure::new(f.jet, JetFailureMode::Lost, f.at_s));
        lost.into_iter()
            .chain(self.jet_failures.iter().copied())
            .collect()
    }

    /// Adds failures to the timeline (`--jet-failure`), checked as the file's are; `what`
    /// names where they came from in the error.
    pub fn add_jet_failures(
        &mut self,
        more: &[JetFailure],
        what: &str,
    ) -> Result<(), ScenarioError> {
        self.jet_failures.extend_from_slice(more);
        self.validate_jet_failures(what)
    }

    fn validate_jet_failures(&self, path: &str) -> Result<(), ScenarioError> {
        let bad = |what: String| {
            Err(ScenarioError::Invalid {
                path: path.into(),
                what,
            })
        };
        if let Some(f) = self.failure
            && !(f.at_s.is_finite() && f.at_s >= 0.0)
        {
            return bad(format!(
                "failure.at_s must be 0 or more seconds, got {}",
                f.at_s
            ));
        }
        if self.jet_failures.len() > MAX_JET_FAILURES {
            return bad(format!(
                "jet_failures: {} entries, at most {MAX_JET_FAILURES}",
                self.jet_failures.len()
            ));
        }
        for (i, f) in self.jet_failures.iter().enumerate() {
            if let Err(e) = f.validate() {
                return bad(format!("jet_failures[{i}] {e}"));
            }
        }
        // The controller's allocation re-derives itself for one jet lost, and is told of it;
        // two lost leave one jet, which cannot hold three degrees of freedom.
        let lost = self
            .jet_failure_timeline()
            .iter()
            .filter(|f| f.mode == JetFailureMode::Lost)
            .count();
        if lost > 1 {
            return bad(format!(
                "{lost} jets lost ([failure] and jet_failures' \"lost\" entries): at most one"
            ));
        }
        Ok(())
    }

    fn validate(&self, path: &str) -> Result<(), ScenarioError> {
        let bad = |what: String| {
            Err(ScenarioError::Invalid {
                path: path.into(),
                what,
            })
        };
        self.validate_jet_failures(path)?;
        if let Err(e) = check_duration("duration_s", self.duration_s) {
            return bad(e.to_string());
        }
        if let Err(e) = self.jets.validate() {
            return bad(e);
        }
        let h = self.plant.step_s;
        let m = SAMPLE_TIME_S / h;
        // At least 0.1 ms: the fastest dynamics, the jets' 0.25 s time constant, take 2 500 RK4
        // steps there; a step of 1e-300 s divides 0.2 s too, and never ends a run.
        if !(h.is_finite()
            && (MIN_STEP_S..=SAMPLE_TIME_S).contains(&h)
            && (m - m.round()).abs() < 1e-9)
        {
            return bad(format!(
                "plant.step_s = {h} must divide the 0.2 s sample time and be at least {MIN_STEP_S} s"
            ));
        }
        let finite = [
            self.start.x_m,
            self.start.y_m,
            self.start.psi_deg,
            self.start.u_mps,
            self.start.v_mps,
            self.start.r_radps,
            self.target.x_m,
            self.target.y_m,
            self.target.psi_deg,
        ];
        if finite.iter().any(|v| !v.is_finite()) {
            return bad("start and target must be finite".into());
        }
        if let Some(a) = self.start.jet_azimuth_deg
            && a.iter().any(|v| !v.is_finite() || v.abs() > 360.0)
        {
            return bad(format!(
                "start.jet_azimuth_deg = {a:?}: three finite angles within ±360°"
            ));
        }
        let g = &self.gps;
        if !(g.rate_hz.is_finite() && g.rate_hz > 0.0 && g.rate_hz <= 50.0) {
            return bad(format!("gps.rate_hz = {} must be within 0..50", g.rate_hz));
        }
        let steps_per_fix = self.fix_period_in_steps();
        if (steps_per_fix - steps_per_fix.round()).abs() > 1e-9 || steps_per_fix < 0.5 {
            return bad(format!(
                "gps.rate_hz = {} needs a fix period that is a whole number of plant steps",
                g.rate_hz
            ));
        }
        if let Some(s) = g
            .sentences
            .iter()
            .find(|s| !matches!(s.as_str(), "HDT" | "THS" | "GGA" | "RMC"))
        {
            return bad(format!(
                "gps.sentences: unknown sentence {s:?} (HDT, THS, GGA, RMC)"
            ));
        }
        for t in [&g.talker, &g.heading_talker] {
            if t.len() != 2 || !t.bytes().all(|b| b.is_ascii_uppercase()) {
                return bad(format!("gps talker {t:?} must be two capital letters"));
            }
        }
        if crate::gps::parse_date(&g.start_date).is_none() {
            return bad(format!(
                "gps.start_date {:?} is not YYYY-MM-DD",
                g.start_date
            ));
        }
        if !(0.0..86_400.0).contains(&g.start_time_s) {
            return bad(format!(
                "gps.start_time_s {} is not a time of day",
                g.start_time_s
            ));
        }
        if !(g.antenna_height_m.is_finite()
            && self.site.geoid_separation_m.is_finite()
            && g.antenna_height_m.abs() < 10_000.0
            && self.site.geoid_separation_m.abs() < 200.0)
        {
            return bad(format!(
                "gps.antenna_height_m {} and site.geoid_separation_m {} must be finite (|N| < 200 m)",
                g.antenna_height_m, self.site.geoid_separation_m
            ));
        }
        if self.site.capture != protocol::geodesy::SiteCapture::None {
            return bad(String::from(
                "site.capture is the controller's (its site taken from the first fix); a \
                 scenario's site is where its sea is: give lat_deg and lon_deg",
            ));
        }
        if !(-90.0..=90.0).contains(&self.site.lat_deg)
            || !(-180.0..=180.0).contains(&self.site.lon_deg)
        {
            return bad(format!(
                "site ({}, {}) is not a latitude/longitude",
                self.site.lat_deg, self.site.lon_deg
            ));
        }
        Ok(())
    }
}
