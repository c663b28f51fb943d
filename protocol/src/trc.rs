//! The TRC/TRD jets format's settings and conventions, shared by the controller (which writes
//! TRC and reads TRD) and the plant (which reads TRC and writes TRD): the `[trc]` table
//! (thruster numbers, talkers, watchdog), the one mapping between the paper's jet azimuth φ
//! and a TRC azimuth, and the one mapping between a shaft-speed demand and bollard thrust. The
//! sentences themselves are [`crate::nmea::thruster`]'s.
//!
//! **Azimuth.** IEC 61162-1 gives a thruster's azimuth as the direction of its thrust, degrees
//! clockwise from the bow, 0–359.9. The paper's φ of (7c) pushes the body (sin φ, −cos φ) in
//! {B} (x_b toward vertex A, the bow; y_b toward B, to port; z_b up), so φ = π/2 pushes ahead
//! and φ = 0 to starboard. Clockwise seen from above is toward −y_b, so a push along
//! (cos α, −sin α) has azimuth α: α = 90° − φ, φ = 90° − α (both wrapped).
//!
//! **Shaft speed.** A pump-jet's bollard thrust goes as the square of its shaft speed n
//! (`platform::PumpJet`): T = T_max (n / n_max)², n held within n_min..n_max (the paper's
//! 400–1600 rpm; a running diesel turns at least at idle, so a demand below idle is idle).

use serde::{Deserialize, Serialize};

use crate::nmea::thruster::RpmMode;

/// Why a frame key and the TRC path do not go together (the controller's config and the
/// plant's command line refuse the pair with it).
pub const NO_ROOM_FOR_A_MAC: &str = "a frame key (auth_key_file, --auth-key-file) cannot \
    authenticate the TRC path: IEC 61162-1's TRC has eight fixed fields and a one-byte XOR \
    checksum, no field a MAC could travel in, and a thruster drive would not check one. Keep \
    the line inside the platform and drop the key, or use jets_format = \"frame\" \
    (HMAC-SHA-256 tagged) to a gateway that speaks TRC to the drives";

/// A `[trc]` table no line could carry, as [`TrcConfig::validate`] finds it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrcConfigError {
    /// A thruster number outside 1–99, or two jets on one number.
    #[error("[trc] thrusters {0:?}: three different numbers within 1-99 (jets A, B, C)")]
    Thrusters([u8; 3]),
    /// A talker that is not two upper-case letters or digits.
    #[error("[trc] talker {0:?} is not two upper-case letters or digits")]
    Talker(String),
    /// An operating location other than B, P, S, C, E or W.
    #[error("[trc] location {0:?} is not one of B, P, S, C, E, W")]
    Location(char),
    /// `watchdog_s` not a positive number of seconds.
    #[error("[trc] watchdog_s must be positive and finite, got {0}")]
    Watchdog(f64),
    /// A feedback threshold not a positive number.
    #[error("[trc] {0} must be positive and finite, got {1}")]
    Feedback(&'static str, f64),
}

/// `[trc]`: the same table in the controller's config and the plant's scenario (`hil` gives
/// the controller the scenario's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrcConfig {
    /// The thruster numbers of jets A, B, C (TRC and TRD field 1). 1, 2, 3: the paper's
    /// order; the standard's "odd = bow, even = stern" means nothing on a triangle.
    pub thrusters: [u8; 3],
    /// The talker the controller writes TRC with. `RC`, IEC 61162-1's "propulsion machinery
    /// including remote control": what DP systems write their thruster demands with (NAVIS
    /// NavDP's `$RCTRC`); the standard lists no DP talker.
    pub talker: String,
    /// The talker the plant's drives answer TRD with: `RC` too (they are that machinery).
    pub response_talker: String,
    /// Talkers the plant takes TRC from; empty (the default) takes any, as GGA is taken from
    /// any receiver. Others are refused and counted (`refused_talker`).
    pub accepted_talkers: Vec<String>,
    /// The TRC operating location the controller writes: `B`, the bridge, where a DP console
    /// sits (the standard says it should not be empty).
    pub location: char,
    /// With no TRC demand for this long the plant's drives fall to idle, azimuths held, s. 3:
    /// above the controller's own `fix_timeout_s` (2 s) plus its 0.1 s tick, as the ADAM-4024
    /// modules' watchdog: a controller without fixes goes safe itself and keeps writing idle,
    /// so this fires only for a dead controller or a cut line.
    pub watchdog_s: f64,
    /// The controller's only (the plant ignores it): compare each TRD with the demand last
    /// written and alarm (a warning, counted as `jets_feedback_alarms`) when a jet stays off
    /// its demand. Off by default: the rig's drives always follow.
    pub feedback: bool,
    /// How far a reported azimuth may be from the demand, degrees: 15, a third of what the
    /// jets turn in a second (0.84 rad/s), so a jet still turning is not off for long.
    pub feedback_azimuth_deg: f64,
    /// How far a reported shaft speed may be from the demand, rpm: 200, a sixth of the range.
    /// With the diesel's 10 % torque margin near full speed a shaft takes many seconds to
    /// climb the last few hundred rpm (README "Standard jet interfaces: TRC/TRD": 100 rpm and
    /// 8 s raised 56 alarms on a healthy paper-fig16, 200 rpm and 15 s none).
    pub feedback_rpm: f64,
    /// How long a jet must stay off its demand to alarm, s: 15, well past the slowest turn the
    /// rate limit allows (180° at 0.84 rad/s is 3.7 s) and the shaft's climb to full speed.
    pub feedback_alarm_s: f64,
    /// With `feedback`: a jet whose feedback alarm was raised by its azimuth (stuck, slewing
    /// wrong) is deselected, taken out of the allocation for good as a lost jet is (the two
    /// others meet the demand; the jet is told idle, its azimuth held), as a DP system
    /// deselects a faulty thruster. A jet whose shaft alone is off (a runaway, a stuck thrust)
    /// still points where it is told, and is kept: deselecting a runaway on paper-fig16 took
    /// its worst error after the failure from 4.58 to 8.98 m. Off by default: an alarm only,
    /// the operator's to act on. On paper-fig16 with jet A's azimuth stuck at 600 s it turns a
    /// lost station (121.6 m) into a held one (README, "Proving trials").
    pub deselect_on_alarm: bool,
}

impl Default for TrcConfig {
    fn default() -> Self {
        Self {
            thrusters: [1, 2, 3],
            talker: "RC".into(),
            response_talker: "RC".into(),
            accepted_talkers: Vec::new(),
            location: 'B',
            watchdog_s: 3.0,
            feedback: false,
            feedback_azimuth_deg: 15.0,
            feedback_rpm: 200.0,
            feedback_alarm_s: 15.0,
            deselect_on_alarm: false,
        }
    }
}

impl TrcConfig {
    /// Checks the table: numbers, talkers, location and watchdog.
    pub fn validate(&self) -> Result<(), TrcConfigError> {
        let t = self.thrusters;
        if t.iter().any(|n| !(1..=99).contains(n)) || t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            return Err(TrcConfigError::Thrusters(t));
        }
        let talker_ok = |s: &str| {
            s.len() == 2
                && s.bytes()
                    .all(|b| b.is_ascii_uppercase() || b.is_ascii_digit())
        };
        for s in std::iter::once(&self.talker)
            .chain(std::iter::once(&self.response_talker))
            .chain(&self.accepted_talkers)
        {
            if !talker_ok(s) {
                return Err(TrcConfigError::Talker(s.clone()));
            }
        }
        if !"BPSCEW".contains(self.location) {
            return Err(TrcConfigError::Location(self.location));
        }
        if !(self.watchdog_s.is_finite() && self.watchdog_s > 0.0) {
            return Err(TrcConfigError::Watchdog(self.watchdog_s));
        }
        for (k, v) in [
            ("feedback_azimuth_deg", self.feedback_azimuth_deg),
            ("feedback_rpm", self.feedback_rpm),
            ("feedback_alarm_s", self.feedback_alarm_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(TrcConfigError::Feedback(k, v));
            }
        }
        Ok(())
    }

    /// The jet (0 = A, 1 = B, 2 = C) a thruster number stands for, if any.
    pub fn jet_of(&self, thruster: u8) -> Option<usize> {
        self.thrusters.iter().position(|&n| n == thruster)
    }

    /// Whether TRC from `talker` is taken.
    pub fn accepts_talker(&self, talker: &str) -> bool {
        self.accepted_talkers.is_empty() || self.accepted_talkers.iter().any(|t| t == talker)
    }
}

/// A TRC azimuth (degrees clockwise from the bow, the direction of thrust, 0 ≤ α < 360) of the
/// paper's jet azimuth φ (rad, (7c)): α = 90° − φ.
pub fn trc_azimuth_deg(jet_azimuth_rad: f64) -> f64 {
    let a = (90.0 - jet_azimuth_rad.to_degrees()).rem_euclid(360.0);
    // rem_euclid of a value a hair below 0 gives 360.0 itself.
    if a >= 360.0 { 0.0 } else { a }
}

/// The paper's jet azimuth φ (rad, within ±π) of a TRC azimuth α (degrees clockwise from the
/// bow): φ = 90° − α.
pub fn jet_azimuth_rad(trc_azimuth_deg: f64) -> f64 {
    let phi = (90.0 - trc_azimuth_deg).to_radians();
    let w = (phi + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + std::f64::consts::TAU
    } else {
        w
    }
}

/// The jets' shaft speed ⇄ bollard thrust curve as the TRC path uses it (each end builds it
/// from its own jet parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShaftCurve {
    /// n_min, idle, rpm (400 in Table 1).
    pub min_rpm: f64,
    /// n_max, rpm (1600 in Table 1).
    pub max_rpm: f64,
    /// Bollard thrust at n_max, N (20 kN).
    pub max_thrust_n: f64,
}

impl ShaftCurve {
    /// T = T_max (n / n_max)², n held within n_min..n_max (a non-finite n is idle).
    pub fn thrust_for_rpm(&self, rpm: f64) -> f64 {
        let n = if rpm.is_finite() {
            rpm.clamp(self.min_rpm, self.max_rpm)
        } else {
            self.min_rpm
        };
        let x = n / self.max_rpm;
        self.max_thrust_n * x * x
    }

    /// The inverse: n = n_max √(T / T_max), held within n_min..n_max (a non-finite or
    /// negative thrust is idle).
    pub fn rpm_for_thrust(&self, thrust_n: f64) -> f64 {
        if !thrust_n.is_finite() || self.max_thrust_n <= 0.0 {
            return self.min_rpm;
        }
        (self.max_rpm * (thrust_n.max(0.0) / self.max_thrust_n).sqrt())
            .clamp(self.min_rpm, self.max_rpm)
    }

    /// The shaft speed a TRC demand asks for, rpm (percent is of n_max), and whether it was
    /// outside n_min..n_max (then held to it: below idle, astern included, is idle).
    pub fn rpm_of_demand(&self, value: f64, mode: RpmMode) -> (f64, bool) {
        let n = match mode {
            RpmMode::Rpm => value,
            RpmMode::Percent => value / 100.0 * self.max_rpm,
        };
        // Half an rpm of slack: the controller writes whole rpm, idle as 400 exactly.
        let outside = !(self.min_rpm - 0.5..=self.max_rpm + 0.5).contains(&n);
        (n.clamp(self.min_rpm, self.max_rpm), outside)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    /// The push (sin φ, −cos φ) of (7c), as `platform::jet_force_body` gives it.
    fn push(phi: f64) -> (f64, f64) {
        (phi.sin(), -phi.cos())
    }

    #[test]
    fn azimuth_zero_pushes_ahead_and_ninety_to_starboard_both_ways() {
        for (alpha, phi, ahead, to_port) in [
            (0.0, FRAC_PI_2, 1.0, 0.0),
            (90.0, 0.0, 0.0, -1.0),
            (180.0, -FRAC_PI_2, -1.0, 0.0),
            (270.0, PI, 0.0, 1.0),
        ] {
            let p = jet_azimuth_rad(alpha);
            assert!((platform_wrap(p - phi)).abs() < 1e-12, "{alpha}° → {p}");
            let (x, y) = push(p);
            assert!(
                (x - ahead).abs() < 1e-12 && (y - to_port).abs() < 1e-12,
                "{alpha}°"
            );
            assert!((trc_azimuth_deg(phi) - alpha).abs() < 1e-9, "{phi} rad");
        }
        for i in 0..3600 {
            let alpha = f64::from(i) / 10.0;
            let back = trc_azimuth_deg(jet_azimuth_rad(alpha));
            assert!(
                (back - alpha).abs() < 1e-9 || (back - alpha).abs() > 359.9,
                "{alpha}"
            );
            assert!((0.0..360.0).contains(&back));
        }
        assert_eq!(trc_azimuth_deg(FRAC_PI_2 + 1e-17), 0.0);
    }

    fn platform_wrap(a: f64) -> f64 {
        (a + PI).rem_euclid(2.0 * PI) - PI
    }

    #[test]
    fn rpm_and_thrust_are_each_others_inverse_within_idle_and_full_speed() {
        let c = ShaftCurve {
            min_rpm: 400.0,
            max_rpm: 1600.0,
            max_thrust_n: 20_000.0,
        };
        for (rpm, thrust) in [
            (400.0, 1250.0),
            (800.0, 5000.0),
            (1131.4, 10_000.8),
            (1600.0, 20_000.0),
        ] {
            assert!((c.thrust_for_rpm(rpm) - thrust).abs() < 1.0, "{rpm}");
            assert!((c.rpm_for_thrust(c.thrust_for_rpm(rpm)) - rpm).abs() < 1e-9);
        }
        assert_eq!(c.thrust_for_rpm(100.0), 1250.0, "below idle is idle");
        assert_eq!(c.thrust_for_rpm(f64::NAN), 1250.0);
        assert_eq!(c.rpm_for_thrust(0.0), 400.0);
        assert_eq!(c.rpm_for_thrust(1e9), 1600.0);
        assert_eq!(c.rpm_of_demand(50.0, RpmMode::Percent), (800.0, false));
        assert_eq!(c.rpm_of_demand(-20.0, RpmMode::Percent), (400.0, true));
        assert_eq!(c.rpm_of_demand(2000.0, RpmMode::Rpm), (1600.0, true));
        assert_eq!(c.rpm_of_demand(400.0, RpmMode::Rpm), (400.0, false));
    }

    #[test]
    fn the_table_refuses_what_no_line_could_carry() {
        assert_eq!(TrcConfig::default().validate(), Ok(()));
        let bad = |f: fn(&mut TrcConfig)| {
            let mut c = TrcConfig::default();
            f(&mut c);
            c.validate().unwrap_err()
        };
        assert!(matches!(
            bad(|c| c.thrusters = [1, 1, 3]),
            TrcConfigError::Thrusters(_)
        ));
        assert!(matches!(
            bad(|c| c.thrusters = [0, 2, 3]),
            TrcConfigError::Thrusters(_)
        ));
        assert!(matches!(
            bad(|c| c.talker = "rc".into()),
            TrcConfigError::Talker(_)
        ));
        assert!(matches!(
            bad(|c| c.accepted_talkers = vec!["DPX".into()]),
            TrcConfigError::Talker(_)
        ));
        assert!(matches!(
            bad(|c| c.location = 'Q'),
            TrcConfigError::Location('Q')
        ));
        assert!(matches!(
            bad(|c| c.watchdog_s = 0.0),
            TrcConfigError::Watchdog(_)
        ));
        let c: TrcConfig = toml::from_str("thrusters = [11, 12, 13]\nwatchdog_s = 5.0").unwrap();
        assert_eq!((c.jet_of(12), c.jet_of(1)), (Some(1), None));
        assert!(toml::from_str::<TrcConfig>("thruster = [1, 2, 3]").is_err());
    }
}
