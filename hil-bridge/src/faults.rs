//! Faults on the GPS path (and, optionally, the command path), decided by a seeded RNG so a
//! run is reproducible: dropouts (a probability per epoch, or scheduled windows), corrupted
//! bytes at a rate, duplicated and reordered datagrams. Latency and the baud-rate limit are
//! applied by the shell (`links::SerialLine` holds the sans-IO part of the latter); faults of
//! named sensors on a timeline are [`crate::sensor_faults`]'s, listed here as `sensor`.

use serde::{Deserialize, Serialize};

/// The fault options, as CLI flags or a scenario's `[faults]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultConfig {
    /// Probability that a position epoch (and the heading sentences after it) is dropped.
    pub dropout_probability: f64,
    /// Scheduled dropouts, [start, end) in seconds of GPS time from the first fix.
    pub dropout_windows: Vec<[f64; 2]>,
    /// Added latency on every forwarded chunk, ms.
    pub latency_ms: f64,
    /// Probability that a forwarded byte has one bit flipped.
    pub corrupt_byte_rate: f64,
    /// A position jump of `jump_m` metres toward `jump_direction_deg` (in {I}, from east,
    /// counter-clockwise) from `jump_at_s` for `jump_for_s` seconds of GPS time.
    pub jump_m: f64,
    /// GPS time the jump starts, s from the first fix.
    pub jump_at_s: f64,
    /// How long it lasts, s (0: no jump).
    pub jump_for_s: f64,
    /// Direction of the jump, degrees from east, counter-clockwise (in {I}).
    pub jump_direction_deg: f64,
    /// Lies, for testing what the controller believes: headings turned by 180° (the
    /// dual-antenna ambiguity) within these [start, end) windows of GPS time.
    pub heading_flip_windows: Vec<[f64; 2]>,
    /// GGA and RMC times moved by `time_shift_s` (a receiver's clock gone wrong, or a
    /// spoofer's future-dated sentence) from `time_shift_at_s` for `time_shift_for_s`.
    pub time_shift_s: f64,
    /// GPS time the shift starts, s from the first fix.
    pub time_shift_at_s: f64,
    /// How long it lasts, s (0: no shift).
    pub time_shift_for_s: f64,
    /// Lies, for testing re-acceptance (a second writer's attack): after every GGA within
    /// these [start, end) windows of GPS time, `lie_burst_count` GGAs `lie_burst_m` off toward
    /// `lie_burst_direction_deg`, dated `lie_burst_time_step_s` apart after it (as if they were
    /// the receiver's next fixes), written at once.
    pub lie_burst_windows: Vec<[f64; 2]>,
    /// Lies in each burst.
    pub lie_burst_count: u32,
    /// How far off the lies put the antenna, m.
    pub lie_burst_m: f64,
    /// Toward where, degrees from east, counter-clockwise (in {I}).
    pub lie_burst_direction_deg: f64,
    /// How much later than the real fix each lie is dated than the one before, s.
    pub lie_burst_time_step_s: f64,
    /// Probability that a datagram is sent twice.
    pub duplicate_probability: f64,
    /// Probability that a datagram is held back and sent after the next one.
    pub reorder_probability: f64,
    /// Serial line rate limit (8N1: 10 bits a byte); none = unlimited.
    pub baud: Option<u32>,
    /// Bytes the baud-limited queue may hold before it drops whole chunks.
    pub queue_bytes: usize,
    /// Faults of named sensors on a timeline (`[[faults.sensor]]`): see
    /// [`crate::sensor_faults`]; a path acts on its own sensors' entries.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub sensor: Vec<crate::sensor_faults::SensorFaultEntry>,
}

impl Default for FaultConfig {
    fn default() -> Self {
        Self {
            dropout_probability: 0.0,
            dropout_windows: vec![],
            latency_ms: 0.0,
            corrupt_byte_rate: 0.0,
            jump_m: 0.0,
            jump_at_s: 0.0,
            jump_for_s: 0.0,
            jump_direction_deg: 0.0,
            heading_flip_windows: vec![],
            time_shift_s: 0.0,
            time_shift_at_s: 0.0,
            time_shift_for_s: 0.0,
            // The probe's attack: five GGAs 1 km off, dated as the next second of fixes.
            lie_burst_windows: vec![],
            lie_burst_count: 5,
            lie_burst_m: 1000.0,
            lie_burst_direction_deg: 0.0,
            lie_burst_time_step_s: 0.2,
            duplicate_probability: 0.0,
            reorder_probability: 0.0,
            baud: None,
            queue_bytes: 2048,
            sensor: vec![],
        }
    }
}

/// A fault configuration refused by [`FaultConfig::validate`]; each names the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultConfigError {
    /// A probability outside 0…1 (or not a number).
    #[error("{name} must be a probability in 0..1, got {value}")]
    NotAProbability {
        /// The key.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A magnitude negative, not finite, or beyond its bound.
    #[error("{name} must be within 0..={max}, got {value}")]
    OutOfRange {
        /// The key.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The largest accepted.
        max: f64,
    },
    /// A window list with a pair not `[start, end]`, end after start, both finite.
    #[error("{name} must be [start, end] pairs with end > start")]
    Windows {
        /// The key.
        name: &'static str,
    },
    /// A time shift beyond a day either way.
    #[error("time_shift_s must be within ±86400, got {0}")]
    TimeShift(f64),
    /// A line of zero baud, or a queue of zero bytes.
    #[error("baud and queue_bytes must be positive")]
    ZeroLine,
    /// A `[[faults.sensor]]` entry refused (it names the entry).
    #[error(transparent)]
    Sensor(#[from] crate::sensor_faults::SensorFaultError),
}

impl FaultConfig {
    /// Refuses values no fault can have: a probability outside 0…1, a latency, jump or
    /// window that is negative, not a number or beyond its bound, a zero baud or queue.
    pub fn validate(&self) -> Result<(), FaultConfigError> {
        for (name, p) in [
            ("dropout_probability", self.dropout_probability),
            ("corrupt_byte_rate", self.corrupt_byte_rate),
            ("duplicate_probability", self.duplicate_probability),
            ("reorder_probability", self.reorder_probability),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(FaultConfigError::NotAProbability { name, value: p });
            }
        }
        // Upper bounds: 10 s of latency is 5 × the controller's fix_timeout_s (everything
        // later is lost anyway); 20 000 km is half the Earth round, a fix anywhere; 10⁶ s is
        // the longest run, and a time shift of a day is a date's worth.
        for (name, v, max) in [
            ("latency_ms", self.latency_ms, 10_000.0),
            ("jump_m", self.jump_m, 2e7),
            ("jump_for_s", self.jump_for_s, 1e6),
            ("time_shift_for_s", self.time_shift_for_s, 1e6),
            ("lie_burst_m", self.lie_burst_m, 2e7),
            // A burst of 100 GGAs is 8 kB, a datagram's worth; a step of an hour is a clock's lie.
            ("lie_burst_count", f64::from(self.lie_burst_count), 100.0),
            ("lie_burst_time_step_s", self.lie_burst_time_step_s, 3600.0),
            ("jump_direction_deg", self.jump_direction_deg.abs(), 1e6),
            (
                "lie_burst_direction_deg",
                self.lie_burst_direction_deg.abs(),
                1e6,
            ),
            ("jump_at_s", self.jump_at_s.abs(), 1e6),
            ("time_shift_at_s", self.time_shift_at_s.abs(), 1e6),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(FaultConfigError::OutOfRange {
                    name,
                    value: v,
                    max,
                });
            }
        }
        for (name, windows) in [
            ("dropout_windows", &self.dropout_windows),
            ("heading_flip_windows", &self.heading_flip_windows),
            ("lie_burst_windows", &self.lie_burst_windows),
        ] {
            if windows
                .iter()
                .any(|w| !(w[0].is_finite() && w[1] > w[0] && w[1].is_finite()))
            {
                return Err(FaultConfigError::Windows { name });
            }
        }
        if !(self.time_shift_s.is_finite() && self.time_shift_s.abs() <= 86_400.0) {
            return Err(FaultConfigError::TimeShift(self.time_shift_s));
        }
        if self.baud == Some(0) || self.queue_bytes == 0 {
            return Err(FaultConfigError::ZeroLine);
        }
        crate::sensor_faults::check_all(&self.sensor)?;
        Ok(())
    }

    /// True when some fault can lose a fix (lockstep then cannot wait for every answer).
    pub fn may_lose_fixes(&self) -> bool {
        self.dropout_probability > 0.0
            || !self.dropout_windows.is_empty()
            || self.corrupt_byte_rate > 0.0
            || self.baud.is_some()
            || self.reorder_probability > 0.0
            // Lies the controller refuses leave their fixes unanswered.
            || (self.jump_m > 0.0 && self.jump_for_s > 0.0)
            || !self.heading_flip_windows.is_empty()
            || (self.time_shift_s != 0.0 && self.time_shift_for_s > 0.0)
            // A lost or refused sensor leaves its fixes unanswered.
            || !self.sensor.is_empty()
    }

    /// True when GPS time `t` (s from the first fix) is within a scheduled dropout window.
    pub fn in_window(&self, t: f64) -> bool {
        self.dropout_windows.iter().any(|w| t >= w[0] && t < w[1])
    }
}
