//! Thruster failure modes on a timeline (`[[jet_failures]]` in a scenario, `hil sim|run
//! --jet-failure`): the modes, their one written form, their validation, and the timeline
//! that turns them into each jet's condition at a plant time and records when each began and
//! ended. Sans-IO and deterministic: no clock, no randomness.
//!
//! A condition changes only between RK4 steps (a failure takes hold at the first step whose
//! middle is past its `at_s`, as `[failure]` always has), so one scenario gives one
//! trajectory.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use platform::Jet;

/// How a jet fails (DP FMEA practice's thruster failure modes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JetFailureMode {
    /// No thrust and no power from then on, azimuth and shaft where they were (`[failure]`'s
    /// loss; the controller is told of it, as of `[failure]`).
    Lost,
    /// The azimuth frozen where it is (a seized slewing gear or a failed steering pump); the
    /// thrust still follows its demand.
    AzimuthStuck,
    /// The shaft speed, and so the thrust at a given inflow, held where it is (a governor or
    /// fuel rack seized); the azimuth still follows.
    ThrustStuck,
    /// The governor drives the shaft to full speed whatever the demand (a failed speed
    /// pick-up or governor: thrust runs away to full); the azimuth still follows.
    Runaway,
    /// The azimuth's slew-rate limit φ̇_max of (10) multiplied by `factor` (a weak steering
    /// pump).
    AzimuthSlow,
    /// The thrust chain's response slowed by `factor`: the engine's torque lag and the shaft's
    /// acceleration both run `factor` times as fast, so a step takes 1/`factor` times as long
    /// (a fouled jet, a derated engine).
    ThrustSlow,
    /// The achieved azimuth `offset_deg` off the demand (a mis-aligned azimuth encoder: the
    /// drive steers its encoder's reading onto the demand, so its feedback, the TRD and the
    /// Modbus registers, reads the demand while the jet points `offset_deg` beside it).
    AzimuthOffset,
}

impl JetFailureMode {
    /// Every mode, in the order the README lists them.
    pub const ALL: [JetFailureMode; 7] = [
        JetFailureMode::Lost,
        JetFailureMode::AzimuthStuck,
        JetFailureMode::ThrustStuck,
        JetFailureMode::Runaway,
        JetFailureMode::AzimuthSlow,
        JetFailureMode::ThrustSlow,
        JetFailureMode::AzimuthOffset,
    ];

    /// Its name as scenarios and command lines write it (`azimuth_stuck`, …).
    pub fn name(self) -> &'static str {
        match self {
            JetFailureMode::Lost => "lost",
            JetFailureMode::AzimuthStuck => "azimuth_stuck",
            JetFailureMode::ThrustStuck => "thrust_stuck",
            JetFailureMode::Runaway => "runaway",
            JetFailureMode::AzimuthSlow => "azimuth_slow",
            JetFailureMode::ThrustSlow => "thrust_slow",
            JetFailureMode::AzimuthOffset => "azimuth_offset",
        }
    }

    /// The key of the number the mode needs (`factor`, `offset_deg`), if it needs one.
    pub fn value_key(self) -> Option<&'static str> {
        match self {
            JetFailureMode::AzimuthSlow | JetFailureMode::ThrustSlow => Some("factor"),
            JetFailureMode::AzimuthOffset => Some("offset_deg"),
            _ => None,
        }
    }
}

impl fmt::Display for JetFailureMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for JetFailureMode {
    type Err = InvalidJetFailure;
    fn from_str(s: &str) -> Result<Self, InvalidJetFailure> {
        Self::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|m| m.name()).collect();
                InvalidJetFailure(format!("no jet failure mode {s:?}: {}", names.join(", ")))
            })
    }
}

/// A jet failure that cannot be run, in words naming the entry.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidJetFailure(pub String);

/// The most entries a timeline takes. A proving trial fails one thing at a time, so a
/// person's timeline holds a handful; 64 bounds what a run keeps per entry (its begin and
/// end) and the scan each RK4 step makes (64 × 72 000 steps in a 3600-s run is nothing).
pub const MAX_JET_FAILURES: usize = 64;

/// One entry of the timeline: `{ jet = "B", mode = "azimuth_stuck", at_s = 600.0 }`, with
/// `factor` for the slow modes, `offset_deg` for `azimuth_offset`, and `for_s` to restore the
/// jet after that long. On a command line: `B:azimuth_stuck@600`,
/// `A:thrust_slow=0.2@600+120`, `C:azimuth_offset=5@0` (see [`JetFailure::from_str`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JetFailure {
    /// The jet that fails (A, B or C).
    pub jet: Jet,
    /// How it fails.
    pub mode: JetFailureMode,
    /// Simulated time it fails at, s (0: from the start).
    pub at_s: f64,
    /// How long it stays failed, s; absent: to the end. Not for `lost` (the controller is told
    /// of a loss for good).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub for_s: Option<f64>,
    /// `azimuth_slow`, `thrust_slow`: the rate (or response) multiplied by this, 0 < f ≤ 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub factor: Option<f64>,
    /// `azimuth_offset`: the achieved azimuth minus the demand, degrees, 0 < |d| ≤ 180.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_deg: Option<f64>,
}

impl JetFailure {
    /// A failure of `jet` in `mode` at `at_s` to the end, with no value (the modes that need
    /// none).
    pub fn new(jet: Jet, mode: JetFailureMode, at_s: f64) -> Self {
        Self {
            jet,
            mode,
            at_s,
            for_s: None,
            factor: None,
            offset_deg: None,
        }
    }

    /// The mode's number (`factor` or `offset_deg`), if it has one.
    pub fn value(&self) -> Option<f64> {
        match self.mode.value_key() {
            Some("factor") => self.factor,
            Some(_) => self.offset_deg,
            None => None,
        }
    }

    /// When it ends, s (None: at the run's end).
    pub fn until_s(&self) -> Option<f64> {
        self.for_s.map(|d| self.at_s + d)
    }

    /// Checks the entry can be run: a time of 0 or more, a positive `for_s` (none for
    /// `lost`), the value its mode needs and no other.
    pub fn validate(&self) -> Result<(), InvalidJetFailure> {
        let bad = |what: String| Err(InvalidJetFailure(format!("{self}: {what}")));
        if !(self.at_s.is_finite() && self.at_s >= 0.0) {
            return bad(format!("at_s must be 0 or more seconds, got {}", self.at_s));
        }
        if let Some(d) = self.for_s {
            if self.mode == JetFailureMode::Lost {
                return bad(
                    "a jet lost is lost for good (the controller is told of it): no for_s".into(),
                );
            }
            if !(d.is_finite() && d > 0.0) {
                return bad(format!("for_s must be more than 0 seconds, got {d}"));
            }
        }
        let want = self.mode.value_key();
        for (key, v) in [("factor", self.factor), ("offset_deg", self.offset_deg)] {
            if v.is_some() && want != Some(key) {
                return bad(format!("{} takes no {key}", self.mode));
            }
        }
        match (want, self.value()) {
            (Some(key), None) => bad(format!("{} needs {key}", self.mode)),
            (Some("factor"), Some(f)) if !(f.is_finite() && f > 0.0 && f <= 1.0) => {
                bad(format!("factor must be within 0 < f ≤ 1, got {f}"))
            }
            (Some("offset_deg"), Some(d)) if !(d.is_finite() && d != 0.0 && d.abs() <= 180.0) => {
                bad(format!("offset_deg must be within 0 < |d| ≤ 180, got {d}"))
            }
            _ => Ok(()),
        }
    }
}

/// The command-line form `JET:MODE[=VALUE]@AT_S[+FOR_S]`, the one [`JetFailure::from_str`]
/// reads (numbers as Rust prints them, so a failure reads back as itself).
impl fmt::Display for JetFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.jet.name(), self.mode)?;
        if let Some(v) = self.value() {
            write!(f, "={v}")?;
        }
        write!(f, "@{}", self.at_s)?;
        if let Some(d) = self.for_s {
            write!(f, "+{d}")?;
        }
        Ok(())
    }
}

impl FromStr for JetFailure {
    type Err = InvalidJetFailure;

    /// Parses `JET:MODE[=VALUE]@AT_S[+FOR_S]` (`B:azimuth_stuck@600`, `A:azimuth_slow=0.2@600`,
    /// `C:azimuth_offset=-5@0+300`) and validates it: VALUE is the slow modes' `factor` or
    /// `azimuth_offset`'s `offset_deg`.
    fn from_str(s: &str) -> Result<Self, InvalidJetFailure> {
        let form = "JET:MODE[=VALUE]@AT_S[+FOR_S], e.g. B:azimuth_stuck@600";
        let bad = |what: &str| InvalidJetFailure(format!("jet failure {s:?}: {what} ({form})"));
        let (jet, rest) = s.split_once(':').ok_or_else(|| bad("no ':'"))?;
        let (mode, when) = rest.split_once('@').ok_or_else(|| bad("no '@'"))?;
        let jet: Jet = jet.trim().parse().map_err(|e: String| bad(&e))?;
        let (mode, value) = match mode.split_once('=') {
            Some((m, v)) => (m, Some(v)),
            None => (mode, None),
        };
        let mode: JetFailureMode = mode
            .trim()
            .parse()
            .map_err(|e: InvalidJetFailure| bad(&e.0))?;
        let number = |t: &str, what: &str| {
            t.trim()
                .parse::<f64>()
                .map_err(|_| bad(&format!("{what} {t:?} is not a number")))
        };
        let (at, for_s) = match when.split_once('+') {
            Some((a, d)) => (a, Some(number(d, "FOR_S")?)),
            None => (when, None),
        };
        let mut f = JetFailure {
            for_s,
            ..JetFailure::new(jet, mode, number(at, "AT_S")?)
        };
        if let Some(v) = value {
            let v = number(v, "VALUE")?;
            match mode.value_key() {
                Some("factor") => f.factor = Some(v),
                Some(_) => f.offset_deg = Some(v),
                None => return Err(bad(&format!("{mode} takes no value"))),
            }
        }
        f.validate()?;
        Ok(f)
    }
}

/// What one jet's actuators do differently now (beyond a loss, which the plant model keeps as
/// `failed_jet`). [`JetCondition::HEALTHY`] changes nothing, to the bit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JetCondition {
    /// The azimuth does not move.
    pub azimuth_held: bool,
    /// The engine torque and shaft speed do not move.
    pub shaft_held: bool,
    /// The governor asks for full shaft speed whatever the demand.
    pub runaway: bool,
    /// φ̇_max multiplied by this (1: healthy).
    pub azimuth_rate_factor: f64,
    /// The thrust chain's derivatives multiplied by this (1: healthy).
    pub thrust_response_factor: f64,
    /// The achieved azimuth minus the demand the drive is given, rad (0: healthy).
    pub azimuth_offset_rad: f64,
}

impl JetCondition {
    /// A jet that does what it is told.
    pub const HEALTHY: JetCondition = JetCondition {
        azimuth_held: false,
        shaft_held: false,
        runaway: false,
        azimuth_rate_factor: 1.0,
        thrust_response_factor: 1.0,
        azimuth_offset_rad: 0.0,
    };

    /// This condition with `f` (a mode other than `lost`) on top: flags held, factors
    /// multiplied, offsets added.
    fn with(mut self, f: &JetFailure) -> Self {
        match f.mode {
            JetFailureMode::Lost => {}
            JetFailureMode::AzimuthStuck => self.azimuth_held = true,
            JetFailureMode::ThrustStuck => self.shaft_held = true,
            JetFailureMode::Runaway => self.runaway = true,
            JetFailureMode::AzimuthSlow => self.azimuth_rate_factor *= f.factor.unwrap_or(1.0),
            JetFailureMode::ThrustSlow => self.thrust_response_factor *= f.factor.unwrap_or(1.0),
            JetFailureMode::AzimuthOffset => {
                self.azimuth_offset_rad += f.offset_deg.unwrap_or(0.0).to_radians()
            }
        }
        self
    }
}

impl Default for JetCondition {
    fn default() -> Self {
        Self::HEALTHY
    }
}

/// One failure that happened in a run, for its summary (`jet_failures`): which, and when it
/// began and ended on the plant's clock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JetFailureEvent {
    /// The failure in its command-line form (`A:azimuth_stuck@600`).
    pub failure: String,
    /// The jet.
    pub jet: Jet,
    /// The mode.
    pub mode: JetFailureMode,
    /// The mode's `factor` or `offset_deg`, if it has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<f64>,
    /// Plant time of the first step it held in, s.
    pub began_s: f64,
    /// Plant time of the first step it no longer held in, s; absent: it held to the end.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ended_s: Option<f64>,
    /// The largest distance from the target from its beginning to the run's end, m.
    pub max_pos_error_after_m: f64,
    /// The largest heading error from its beginning to the run's end, degrees.
    pub max_heading_error_after_deg: f64,
    /// Whether the platform stayed on station (within 5 m and 10°, the metrics' station) at
    /// every step from its beginning to the run's end.
    pub station_held_after: bool,
}

/// What the jets' conditions are at a step: per jet, and the jet lost (if one is).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JetConditions {
    /// Each jet's condition, A, B, C.
    pub jets: [JetCondition; 3],
    /// The jet lost, from its time on.
    pub lost: Option<usize>,
}

/// The failures of a run in time: fed each step's start time, it says each jet's condition and
/// remembers when each failure began and ended.
#[derive(Debug, Clone, Default)]
pub struct JetFailureTimeline {
    entries: Vec<JetFailure>,
    /// Per entry: when it began and when it ended, s.
    began_s: Vec<Option<f64>>,
    ended_s: Vec<Option<f64>>,
    /// Per entry: the largest position (m) and heading (°) errors since it began.
    worst_after: Vec<(f64, f64)>,
}

impl JetFailureTimeline {
    /// The timeline of `entries` (validated by the scenario; at most [`MAX_JET_FAILURES`] are
    /// kept).
    pub fn new(entries: &[JetFailure]) -> Self {
        let entries: Vec<JetFailure> = entries.iter().take(MAX_JET_FAILURES).copied().collect();
        let n = entries.len();
        Self {
            entries,
            began_s: vec![None; n],
            ended_s: vec![None; n],
            worst_after: vec![(0.0, 0.0); n],
        }
    }

    /// No failure at all: the plant need not ask.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The conditions for the RK4 step from `t_s` of length `step_s`: an entry holds from the
    /// first step whose middle is at or past its `at_s` to the first whose middle is at or past
    /// its end.
    pub fn at(&mut self, t_s: f64, step_s: f64) -> JetConditions {
        let mid = t_s + 0.5 * step_s;
        let mut c = JetConditions {
            jets: [JetCondition::HEALTHY; 3],
            lost: None,
        };
        for (i, f) in self.entries.iter().enumerate() {
            let started = mid >= f.at_s;
            let over = f.until_s().is_some_and(|end| mid >= end);
            if started && self.began_s[i].is_none() {
                self.began_s[i] = Some(t_s);
                tracing::info!("t = {t_s:.2} s: jet failure {f} begins");
            }
            if over && self.began_s[i].is_some() && self.ended_s[i].is_none() {
                self.ended_s[i] = Some(t_s);
                tracing::info!("t = {t_s:.2} s: jet failure {f} ends, the jet restored");
            }
            if started && !over {
                let j = f.jet.index();
                if f.mode == JetFailureMode::Lost {
                    c.lost = Some(j);
                } else {
                    c.jets[j] = c.jets[j].with(f);
                }
            }
        }
        c
    }

    /// The platform's distance from its target (m) and heading error (°) at a step: kept as
    /// the worst since each failure began.
    pub fn observe_station_error(&mut self, pos_error_m: f64, heading_error_deg: f64) {
        for (w, b) in self.worst_after.iter_mut().zip(&self.began_s) {
            if b.is_some() {
                w.0 = w.0.max(pos_error_m);
                w.1 = w.1.max(heading_error_deg);
            }
        }
    }

    /// The failures that have begun so far, in the timeline's order.
    pub fn events(&self) -> Vec<JetFailureEvent> {
        self.entries
            .iter()
            .zip(self.began_s.iter().zip(&self.ended_s))
            .zip(&self.worst_after)
            .filter_map(|((f, (b, e)), &(pos, head))| {
                b.map(|began_s| JetFailureEvent {
                    failure: f.to_string(),
                    jet: f.jet,
                    mode: f.mode,
                    value: f.value(),
                    began_s,
                    ended_s: *e,
                    max_pos_error_after_m: pos,
                    max_heading_error_after_deg: head,
                    station_held_after: pos <= crate::metrics::STATION_RADIUS_M
                        && head <= crate::metrics::STATION_HEADING_DEG,
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_line_form_reads_back_as_itself_and_names_what_is_wrong() {
        for s in [
            "B:azimuth_stuck@600",
            "A:thrust_slow=0.2@600+120",
            "C:azimuth_offset=-5@0",
            "A:lost@600",
            "B:runaway@12.5+30",
            "C:azimuth_slow=1@0",
            "A:thrust_stuck@1",
        ] {
            let f: JetFailure = s.parse().unwrap();
            assert_eq!(f.to_string(), s);
        }
        let f: JetFailure = "b:azimuth_slow=0.25@600".parse().unwrap();
        assert_eq!(
            (f.jet, f.mode, f.factor, f.at_s),
            (Jet::B, JetFailureMode::AzimuthSlow, Some(0.25), 600.0)
        );
        for (s, says) in [
            ("D:lost@1", "no jet \"D\""),
            ("A:jammed@1", "no jet failure mode \"jammed\""),
            ("A:lost", "no '@'"),
            ("lost@1", "no ':'"),
            ("A:lost@-1", "at_s must be 0 or more"),
            ("A:lost@NaN", "at_s must be 0 or more"),
            ("A:lost@x", "AT_S \"x\" is not a number"),
            ("A:lost@1+5", "lost for good"),
            ("A:runaway@1+0", "for_s must be more than 0"),
            ("A:runaway@1+inf", "for_s must be more than 0"),
            ("A:azimuth_slow@1", "azimuth_slow needs factor"),
            ("A:thrust_slow=0@1", "0 < f ≤ 1, got 0"),
            ("A:thrust_slow=1.5@1", "0 < f ≤ 1, got 1.5"),
            ("A:thrust_slow=NaN@1", "0 < f ≤ 1, got NaN"),
            ("A:azimuth_offset=0@1", "0 < |d| ≤ 180"),
            ("A:azimuth_offset=200@1", "0 < |d| ≤ 180"),
            ("A:runaway=1@1", "runaway takes no value"),
        ] {
            let e = s.parse::<JetFailure>().unwrap_err().to_string();
            assert!(e.contains(says), "{s}: {e}");
        }
        // A TOML entry with the wrong value key names the entry.
        let f = JetFailure {
            offset_deg: Some(3.0),
            ..JetFailure::new(Jet::C, JetFailureMode::AzimuthSlow, 5.0)
        };
        let e = f.validate().unwrap_err().to_string();
        assert!(
            e.starts_with("C:azimuth_slow@5: azimuth_slow takes no offset_deg"),
            "{e}"
        );
    }

    #[test]
    fn the_timeline_holds_each_failure_from_its_step_to_its_end_and_records_both() {
        let h = 0.05;
        let mut t = JetFailureTimeline::new(&[
            JetFailure {
                for_s: Some(1.0),
                ..JetFailure::new(Jet::B, JetFailureMode::AzimuthStuck, 2.0)
            },
            JetFailure {
                factor: Some(0.5),
                ..JetFailure::new(Jet::B, JetFailureMode::ThrustSlow, 2.5)
            },
            JetFailure::new(Jet::A, JetFailureMode::Lost, 10.0),
        ]);
        let at = |t: &mut JetFailureTimeline, k: u32| t.at(f64::from(k) * h, h);
        assert_eq!(at(&mut t, 39).jets, [JetCondition::HEALTHY; 3]);
        // The step from 1.95 s has its middle before 2 s; the one from 2 s is the first failed.
        let c = at(&mut t, 40);
        assert!(c.jets[1].azimuth_held && c.jets[1].thrust_response_factor == 1.0);
        let c = at(&mut t, 50);
        assert!(c.jets[1].azimuth_held && c.jets[1].thrust_response_factor == 0.5);
        let c = at(&mut t, 60);
        assert!(!c.jets[1].azimuth_held && c.jets[1].thrust_response_factor == 0.5);
        assert_eq!(c.lost, None);
        assert_eq!(at(&mut t, 200).lost, Some(0));
        t.observe_station_error(6.0, 2.0);
        let e = t.events();
        assert_eq!(e.len(), 3);
        assert_eq!(
            (e[0].max_pos_error_after_m, e[0].max_heading_error_after_deg),
            (6.0, 2.0)
        );
        assert!(!e[0].station_held_after, "6 m is off the 5-m station");
        assert_eq!((e[0].began_s, e[0].ended_s), (2.0, Some(3.0)));
        assert_eq!(e[0].failure, "B:azimuth_stuck@2+1");
        assert_eq!((e[1].value, e[1].ended_s), (Some(0.5), None));
        assert_eq!(e[2].began_s, 10.0);
        // One that has not begun is not in the record.
        let mut late =
            JetFailureTimeline::new(&[JetFailure::new(Jet::C, JetFailureMode::Runaway, 99.0)]);
        late.at(0.0, h);
        assert!(late.events().is_empty());
    }
}
