//! Scenario files (`fixtures/scenarios/*.toml`): start and target pose, disturbance set, seed,
//! duration, the controller's ω_n, and optional overrides of the plant's parameters.

use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

use platform::{JetParams, PlatformParams};

use crate::environment::{EnvironmentConfig, SAMPLE_TIME_S};

#[derive(Debug, Error)]
pub enum ScenarioError {
    #[error("cannot read scenario {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("scenario {path} is not valid TOML for a scenario: {source}")]
    Parse {
        path: String,
        source: toml::de::Error,
    },
    #[error("scenario {path}: {what}")]
    Invalid { path: String, what: String },
}

/// Disturbance set of Fig. 11 and Table 2, or none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Disturbance {
    A,
    B,
    #[serde(rename = "calm")]
    Calm,
}

impl Disturbance {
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
    pub x_m: f64,
    pub y_m: f64,
    pub psi_deg: f64,
    #[serde(default)]
    pub u_mps: f64,
    #[serde(default)]
    pub v_mps: f64,
    #[serde(default)]
    pub r_radps: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetPose {
    pub x_m: f64,
    pub y_m: f64,
    pub psi_deg: f64,
}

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

/// The site the local frame is anchored at (for the GPS emulation): NESTOR, off Pylos.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Site {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub height_m: f64,
}

impl Default for Site {
    fn default() -> Self {
        Self {
            lat_deg: 36.62,
            lon_deg: 21.58,
            height_m: 0.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub disturbance: Disturbance,
    pub seed: u64,
    pub duration_s: f64,
    pub omega_n: f64,
    pub start: StartPose,
    pub target: TargetPose,
    #[serde(default)]
    pub plant: PlantSettings,
    /// The plant's "true" platform; the controller has its own.
    #[serde(default)]
    pub platform: PlatformParams,
    #[serde(default)]
    pub jets: JetParams,
    /// Replaces the disturbance set's current, wind and waves when given.
    #[serde(default)]
    pub environment: Option<EnvironmentConfig>,
    #[serde(default)]
    pub site: Site,
}

impl Scenario {
    pub fn from_toml_str(text: &str, path: &str) -> Result<Self, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|source| ScenarioError::Parse {
            path: path.into(),
            source,
        })?;
        s.validate(path)?;
        Ok(s)
    }

    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: shown.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &shown)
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

    fn validate(&self, path: &str) -> Result<(), ScenarioError> {
        let bad = |what: String| {
            Err(ScenarioError::Invalid {
                path: path.into(),
                what,
            })
        };
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return bad(format!(
                "duration_s must be positive, got {}",
                self.duration_s
            ));
        }
        if !(self.omega_n.is_finite() && self.omega_n > 0.0) {
            return bad(format!("omega_n must be positive, got {}", self.omega_n));
        }
        let h = self.plant.step_s;
        let m = SAMPLE_TIME_S / h;
        if !(h.is_finite() && h > 0.0 && h <= SAMPLE_TIME_S && (m - m.round()).abs() < 1e-9) {
            return bad(format!(
                "plant.step_s = {h} must divide the 0.2 s sample time"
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
