//! The sensor suite's paths in one bridge (`--path NAME=IN,OUT`): each further GNSS
//! receiver's own GPS path, the gyro's and wind sensor's shared one, and the epoch rule: the
//! suite's datagrams are held until the primary receiver's datagram of their epoch comes, then
//! passed on before it, in the scenario's order, the untimed sentences dated by that fix (as
//! the in-process rig dates them). Sans-IO: the shell feeds datagrams and the primary's fix
//! times.
//!
//! One bridge carries every path, rather than one bridge a sensor, for determinism: the plant
//! writes an epoch's suite sentences before the primary's, and only a process that sees all of
//! them can pass each epoch on whole, suite then primary (the shell drains the suite's inputs
//! when the primary's datagram comes). Held until then, no suite datagram of an epoch goes on
//! before the last one's primary even when the controller answers an epoch from a further
//! reference (gnss1 silent: the changeover), so the controller meets the epochs in the
//! in-process rig's order. Separate bridges would race each other.

use std::path::Path;

use anyhow::Result;
use serde::Serialize;

use crate::faults::FaultConfig;
use crate::pipeline::{GpsPath, PathCounters};
use crate::sensor_faults::{DEFAULT_WIND_SENSOR, SensorFaultCounters};
use crate::setup::SUITE_GYRO;

/// Suite datagrams held for the primary's next fix, at most: 64, more than two epochs of the
/// largest suite (8 further receivers, a gyro and a wind sensor) at 5 Hz, which is what
/// [`HOLD_S`] lets wait. The shell releases them at every primary fix, or after [`HOLD_S`]
/// without one, so only a shell that stopped releasing could fill it; the oldest then go,
/// counted.
pub const MAX_HELD: usize = 64;

/// Longest a suite datagram waits for the primary's fix, s: 0.25, more than the 5 Hz
/// receivers' 0.2 s period (so a primary that sends at all always comes first, and lockstep
/// never releases by the clock), and little enough that the suite goes on reaching the
/// controller, a fix period late, while the primary is silent (the controller's changeover
/// then steers by a further reference; its safe state waits 2 s). Released so, the untimed
/// sentences are dated by the last fix's time plus the wall time since.
pub const HOLD_S: f64 = 0.25;

/// What one suite sensor's path did, in the bridge's summary.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct SuitePathSummary {
    /// The sensor.
    pub name: String,
    /// What its path did (the gyro's and the wind sensor's share theirs, and report it twice).
    pub gps: PathCounters,
    /// What its sensor faults did.
    pub sensor_faults: SensorFaultCounters,
}

/// Whether a sensor's sentences carry their own time (GGA, RMC) or are dated by the fix.
fn untimed(name: &str) -> bool {
    name == SUITE_GYRO || name == DEFAULT_WIND_SENSOR
}

/// The suite's paths, by the index of each sensor's `--path` (in the order given).
#[derive(Debug)]
pub struct SuitePaths {
    names: Vec<String>,
    /// Each timed sensor's own path; None for the untimed ones (they share `untimed`).
    paths: Vec<Option<GpsPath>>,
    untimed: GpsPath,
    /// Datagrams waiting for the primary's fix: (sensor index, bytes).
    held: std::collections::VecDeque<(usize, Vec<u8>)>,
    /// Held datagrams dropped for [`MAX_HELD`].
    pub held_dropped: u64,
    chunks: Vec<Vec<u8>>,
}

impl SuitePaths {
    /// The paths of the sensors `names` (`gnss2`, …, `gyro`, `wind`; the GNSS receivers in the
    /// scenario's order, which spreads their noise offsets as the in-process rig does), under
    /// the primary path's recording `noise`, its offset `primary_offset_s`, `seed` and
    /// `faults` (their `sensor` entries).
    pub fn new(
        names: &[String],
        noise: Option<&Path>,
        seed: u64,
        faults: &FaultConfig,
        primary_offset_s: f64,
    ) -> Result<Self> {
        let gnss: Vec<String> = names.iter().filter(|n| !untimed(n)).cloned().collect();
        let mut own = crate::setup::suite_gnss_paths(noise, seed, faults, &gnss, primary_offset_s)?
            .into_iter();
        let paths = names
            .iter()
            .map(|n| if untimed(n) { None } else { own.next() })
            .collect();
        Ok(Self {
            names: names.to_vec(),
            paths,
            untimed: crate::setup::suite_sensor_path(seed, faults)?,
            held: Default::default(),
            held_dropped: 0,
            chunks: Vec::new(),
        })
    }

    /// How many sensors.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// True without sensors.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// True while datagrams wait for a fix.
    pub fn has_held(&self) -> bool {
        !self.held.is_empty()
    }

    /// A datagram from sensor `index`, held for [`Self::release`].
    pub fn hold(&mut self, index: usize, bytes: &[u8]) {
        if index >= self.names.len() {
            return;
        }
        if self.held.len() == MAX_HELD {
            self.held.pop_front();
            self.held_dropped += 1;
        }
        self.held.push_back((index, bytes.to_vec()));
    }

    /// The held datagrams through their paths, in the sensors' order (each sensor's in the
    /// order they came), the untimed ones dated `t_s` (s from the first fix: the primary's
    /// fix of their epoch); their chunks appended to `out` as (sensor index, chunk).
    pub fn release(&mut self, t_s: f64, out: &mut Vec<(usize, Vec<u8>)>) {
        self.held.make_contiguous().sort_by_key(|(i, _)| *i);
        while let Some((i, bytes)) = self.held.pop_front() {
            self.chunks.clear();
            match self.paths.get_mut(i) {
                Some(Some(path)) => path.on_input(&bytes, &mut self.chunks),
                _ => self.untimed.on_input_at(&bytes, t_s, &mut self.chunks),
            }
            out.extend(self.chunks.drain(..).map(|c| (i, c)));
        }
    }

    /// What each path did, for the summary.
    pub fn summary(&self) -> Vec<SuitePathSummary> {
        self.names
            .iter()
            .zip(&self.paths)
            .map(|(name, p)| {
                let p = p.as_ref().unwrap_or(&self.untimed);
                SuitePathSummary {
                    name: name.clone(),
                    gps: p.counters,
                    sensor_faults: p.sensors.counters,
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn faults(flags: &[&str]) -> FaultConfig {
        FaultConfig {
            sensor: flags
                .iter()
                .map(|f| crate::sensor_faults::SensorFaultEntry::from_flag(f).unwrap())
                .collect(),
            ..Default::default()
        }
    }

    #[test]
    fn an_epoch_waits_for_its_primary_fix_and_goes_on_in_the_sensors_order() {
        let names = ["gnss2".to_string(), "gyro".to_string()];
        let mut s = SuitePaths::new(&names, None, 1, &faults(&["gyro:loss@10"]), 0.0).unwrap();
        let gga =
            protocol::nmea::write_gga("GP", &protocol::nmea::GgaFields::fix(43200.0, 59.0, 10.0));
        let hdt = protocol::nmea::write_hdt("HE", 12.5);
        // The gyro's came first: it still goes on after the receiver's, as the plant sends.
        s.hold(1, hdt.as_bytes());
        s.hold(0, gga.as_bytes());
        assert!(s.has_held(), "nothing goes on before the primary's fix");
        let mut out = Vec::new();
        s.release(9.8, &mut out);
        let order: Vec<usize> = out.iter().map(|(i, _)| *i).collect();
        assert_eq!(order, [0, 1]);
        assert_eq!(out[1].1, hdt.clone().into_bytes(), "before its loss");
        out.clear();
        s.hold(1, hdt.as_bytes());
        s.release(10.0, &mut out);
        assert!(out.is_empty(), "dated by the fix: lost from 10 s");
        assert!(!s.has_held());
        for _ in 0..MAX_HELD + 3 {
            s.hold(1, hdt.as_bytes());
        }
        assert_eq!(s.held_dropped, 3, "held within its bound");
        assert_eq!(s.summary()[1].name, "gyro");
    }
}
