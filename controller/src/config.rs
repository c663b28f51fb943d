//! The controller's configuration (TOML): its own nominal platform model, gains, filter, site,
//! target, antenna lever arm and timeouts. Separate from the plant's "true" platform, so a
//! model mismatch can be tested.

use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

use platform::{JetParams, PlatformParams};
pub use protocol::Site;

#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("cannot read controller config {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("controller config {path}: {source}")]
    Parse {
        path: String,
        source: toml::de::Error,
    },
    #[error("controller config: {0}")]
    Invalid(String),
}

/// The station to keep, in {I}.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Target {
    pub x_m: f64,
    pub y_m: f64,
    pub psi_deg: f64,
}

impl Default for Target {
    fn default() -> Self {
        Self {
            x_m: 0.0,
            y_m: 0.0,
            psi_deg: 0.0,
        }
    }
}

/// Position of the GPS antenna relative to the CM, in {B}.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LeverArm {
    pub x_m: f64,
    pub y_m: f64,
}

/// The Butterworth low-pass on x, y and unwrapped ψ (§6.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FilterConfig {
    /// 0 (no filter) to 8.
    pub order: usize,
    pub cutoff_hz: f64,
    /// The fix rate the filter is designed for (the receivers' 5 Hz).
    pub sample_rate_hz: f64,
}

impl Default for FilterConfig {
    /// Second order at 0.05 Hz: eight times the closed-loop bandwidth at ω_n = 0.04 rad/s
    /// (0.0064 Hz), so about 10° of phase lag there, while metre-level receiver noise at 5 Hz
    /// gives a differentiated-velocity noise of a few cm/s rather than decimetres.
    fn default() -> Self {
        Self {
            order: 2,
            cutoff_hz: 0.05,
            sample_rate_hz: 5.0,
        }
    }
}

/// Which sentence is the position fix (one command frame per such fix).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PositionSentence {
    #[serde(rename = "GGA")]
    Gga,
    #[serde(rename = "RMC")]
    Rmc,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// ω_n of (22), rad/s.
    pub omega_n: f64,
    /// No valid fix (or heading) for this long → safe state, s.
    pub fix_timeout_s: f64,
    /// A fix interval longer than this resets the differentiator, s.
    pub gap_s: f64,
    /// Longest sentence accepted, characters with CRLF (82 is NMEA 0183's limit; some
    /// high-precision receivers need up to ~94).
    pub max_sentence_chars: usize,
    pub position_sentence: PositionSentence,
    /// Add (19)'s −M Rᵀ Ṙ Rᵀ ẋ term as the paper writes it. Off by default: for the plant's
    /// rigid-body equations, which keep the transport term (3) leaves out, that term is already
    /// accounted for (see `platform::Geometry::transport_q`).
    pub paper_rdot_term: bool,
    /// Keep every jet at or above its idle thrust through the null space of J (see
    /// [`crate::allocation`]); off = plain minimum norm.
    pub idle_null_space: bool,
    pub site: Site,
    pub target: Target,
    pub antenna: LeverArm,
    pub filter: FilterConfig,
    /// The controller's own nominal platform model.
    pub model: PlatformParams,
    pub jets: JetParams,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            omega_n: 0.04,
            fix_timeout_s: 2.0,
            gap_s: 0.5,
            max_sentence_chars: 82,
            position_sentence: PositionSentence::Gga,
            paper_rdot_term: false,
            idle_null_space: true,
            site: Site::default(),
            target: Target::default(),
            antenna: LeverArm::default(),
            filter: FilterConfig::default(),
            model: PlatformParams::default(),
            jets: JetParams::default(),
        }
    }
}

impl ControllerConfig {
    pub fn from_toml_str(text: &str, path: &str) -> Result<Self, ConfigError> {
        let c: Self = toml::from_str(text).map_err(|source| ConfigError::Parse {
            path: path.into(),
            source,
        })?;
        c.validate()?;
        Ok(c)
    }

    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: shown.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &shown)
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::Invalid(format!(
                    "{name} must be positive, got {v}"
                )))
            }
        };
        pos("omega_n", self.omega_n)?;
        pos("fix_timeout_s", self.fix_timeout_s)?;
        pos("gap_s", self.gap_s)?;
        pos("filter.sample_rate_hz", self.filter.sample_rate_hz)?;
        if self.filter.order > 8 {
            return Err(ConfigError::Invalid(format!(
                "filter.order {} is above 8",
                self.filter.order
            )));
        }
        if self.filter.order > 0
            && !(self.filter.cutoff_hz > 0.0
                && self.filter.cutoff_hz < self.filter.sample_rate_hz / 2.0)
        {
            return Err(ConfigError::Invalid(format!(
                "filter.cutoff_hz {} must lie between 0 and half the sample rate",
                self.filter.cutoff_hz
            )));
        }
        if !(12..=protocol::nmea::MAX_LINE_BYTES).contains(&self.max_sentence_chars) {
            return Err(ConfigError::Invalid(format!(
                "max_sentence_chars {} is not within 12..=128",
                self.max_sentence_chars
            )));
        }
        platform::Geometry::new(&self.model)
            .map_err(|e| ConfigError::Invalid(format!("model: {e}")))?;
        Ok(())
    }
}
