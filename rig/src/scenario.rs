//! A scenario as the rig reads it: the plant's part ([`plant::Scenario`]: platform, sea,
//! start, target, GPS), the controller's ω_n, and the bridge's faults, typed. One file holds
//! all three; the plant reads the same file and passes over the rig's keys.

use std::ops::{Deref, DerefMut};
use std::path::Path;

use anyhow::{Context, Result, bail};
use hil_bridge::faults::FaultConfig;

/// A scenario's `[acceptance]` table.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct AcceptanceTable {
    /// `KEY<=LIMIT` (or `<`, `>=`, `>`, `==`) over the run's summary keys.
    criteria: Vec<String>,
}

/// A scenario file as the rig reads it: the plant's scenario with what the rig adds (the
/// controller's ω_n, the bridge's faults), so one file describes a whole run.
#[derive(Debug, Clone)]
pub struct RigScenario {
    /// The plant's part, as the plant binary reads the same file.
    pub plant: plant::Scenario,
    /// The controller's ω_n of (22), rad/s.
    pub omega_n: f64,
    /// What the bridge does to the GPS path (`[faults]`; none by default).
    pub faults: FaultConfig,
    /// What a run of it must meet (`[acceptance] criteria = ["settle_s<=300", …]`; none by
    /// default): see [`crate::acceptance`].
    pub acceptance: Vec<crate::acceptance::Criterion>,
}

impl RigScenario {
    /// Parses a scenario's text; `path` names it in errors.
    pub fn from_toml_str(text: &str, path: &str) -> Result<Self> {
        let plant = plant::Scenario::from_toml_str(text, path)?;
        let table: toml::Table =
            toml::from_str(text).with_context(|| format!("scenario {path}"))?;
        let omega_n = match table.get("omega_n") {
            Some(v) => v
                .as_float()
                .or_else(|| v.as_integer().map(|i| i as f64))
                .with_context(|| format!("scenario {path}: omega_n must be a number"))?,
            None => bail!("scenario {path}: omega_n (the controller's ω_n, rad/s) is missing"),
        };
        if !(omega_n.is_finite() && omega_n > 0.0) {
            bail!("scenario {path}: omega_n must be positive, got {omega_n}");
        }
        let faults = match table.get("faults") {
            Some(t) => {
                let f: FaultConfig = t
                    .clone()
                    .try_into()
                    .with_context(|| format!("the [faults] of {path}"))?;
                f.validate()
                    .with_context(|| format!("the [faults] of {path}"))?;
                f
            }
            None => FaultConfig::default(),
        };
        let acceptance = match table.get("acceptance") {
            Some(t) => {
                let a: AcceptanceTable = t
                    .clone()
                    .try_into()
                    .with_context(|| format!("the [acceptance] of {path}"))?;
                a.criteria
                    .iter()
                    .map(|c| crate::acceptance::parse_criterion(c))
                    .collect::<Result<Vec<_>, _>>()
                    .with_context(|| format!("the [acceptance] of {path}"))?
            }
            None => vec![],
        };
        Ok(Self {
            plant,
            omega_n,
            faults,
            acceptance,
        })
    }

    /// Reads and parses the scenario file at `path`.
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            links::supervision::read_text_bounded(path, links::supervision::MAX_CONFIG_FILE_BYTES)
                .with_context(|| format!("cannot read scenario {}", path.display()))?;
        Self::from_toml_str(&text, &path.display().to_string())
    }
}

impl Deref for RigScenario {
    type Target = plant::Scenario;
    fn deref(&self) -> &plant::Scenario {
        &self.plant
    }
}

impl DerefMut for RigScenario {
    fn deref_mut(&mut self) -> &mut plant::Scenario {
        &mut self.plant
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rig_keys_are_typed_and_checked() {
        let base =
            std::fs::read_to_string(crate::fixtures::root().join("scenarios/faults-dropout.toml"))
                .unwrap();
        let s = RigScenario::from_toml_str(&base, "f").unwrap();
        assert_eq!(s.omega_n, 0.04);
        assert_eq!(s.faults.dropout_windows, vec![[120.0, 125.0]]);
        assert_eq!(s.plant.name, "faults-dropout");
        let no_omega = base.replace("omega_n = 0.04", "");
        let e = RigScenario::from_toml_str(&no_omega, "f").unwrap_err();
        assert!(e.to_string().contains("omega_n"), "{e}");
        let bad = base.replace("latency_ms = 2.0", "latency_ms = -2.0");
        let e = format!("{:#}", RigScenario::from_toml_str(&bad, "f").unwrap_err());
        assert!(e.contains("faults"), "{e}");
        let typo = base.replace("latency_ms", "latency_msec");
        assert!(RigScenario::from_toml_str(&typo, "f").is_err());
        // The plant reads the same file, passing over exactly the rig's keys.
        assert!(plant::Scenario::from_toml_str(&base, "f").is_ok());
        let stray = format!("omega = 1.0\n{base}");
        assert!(plant::Scenario::from_toml_str(&stray, "f").is_err());
    }
}
