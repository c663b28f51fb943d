//! Wind feed-forward (`[wind_feedforward]`, off by default: the paper's law (19)–(22) has
//! none): the wind sensor's MWV relative wind → the wind's body load by (15) on the
//! controller's own coefficients → low-passed in {I} → the share of it the jets take up
//! before the integral has to learn it. Sans-IO: fed lines and the fixes' times.
//!
//! Where it acts: [`crate::control_step::ControlStep::run`] subtracts the estimate from the
//! law's demand q_c before the allocation, so the jets oppose the wind at once and the law's
//! integral learns only the rest (the current, and whatever the estimate gets wrong). It sits
//! outside the feedback loop (its input is the wind, not the pose), which is why
//! `hil analyze`'s linearisation, run with it zero, is unchanged by it.

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

use platform::Geometry;
use platform::wind::WindCoefficients;
use protocol::nmea::{Mwv, Sentence};

/// The wind sensor's name: its MWV is what the feed-forward reads.
pub const WIND_SENSOR: &str = "wind";

/// Fastest relative wind taken, m/s: 75 m/s is beyond any hurricane's sustained wind; a
/// faster reading is a broken sensor or a unit mistake, and (15) would ask the jets for
/// sixty times Table 2's wind load.
pub const MAX_WIND_MPS: f64 = 75.0;

/// `[wind_feedforward]`: whether the wind sensor's MWV is fed forward, how much of it, how
/// smoothed, and how long a silent sensor is trusted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindFeedforwardConfig {
    /// Feed the wind forward (`hil sim --wind-feedforward`). Off: the paper's law, which has
    /// no disturbance feed-forward (its integral learns the wind).
    pub enabled: bool,
    /// The share of the estimated wind load taken off the law's demand, 0..=1. 1: the whole
    /// estimate (the controller's coefficients are a model: a wrong one is then wholly wrong,
    /// and the integral corrects it); 0.5 halves what a wrong sensor can do.
    pub gain: f64,
    /// The low-pass's time constant, s. 10 s: above 1/ω_c of the paper's loop (crossover
    /// 3.05 ω_n = 0.12 rad/s at ω_n 0.04, 8.2 s). Gusts faster than the crossover the loop
    /// cannot follow, and need not: the platform's mass (Table 1's 425 t, more with its added
    /// mass) moves by F/(m ω²) under them, under a centimetre for a 1 kN gust at 0.5 rad/s;
    /// fed forward they would only work the jets (1 s lag,
    /// rate limits) on the anemometer's own noise (0.2 m/s and 2° each 1 Hz sample: about 5 %
    /// of the load, 1 % after 10 s of smoothing).
    pub time_constant_s: f64,
    /// No MWV for this long, s: the feed-forward fades to zero (the low-pass fed zero, so with
    /// its time constant), not held. 5 s: five of the sensor's 1 Hz sentences, so one or two
    /// lost to a checksum do not drop it, while a dead sensor is let go within a few of the
    /// loop's 8 s time constants. Not held, because a held load is right only while the wind
    /// does not change, and a dead sensor cannot say when it does; faded, the load passes to
    /// the integral at a pace the loop follows rather than as a step.
    pub stale_after_s: f64,
    /// The controller's own wind model (15): the deck girders' height of the member build-up
    /// (`platform::wind`), m; 2 m, the default the plant is built with. The other inputs are
    /// the controller's `[model]` (geometry, air density).
    pub deck_girder_height_m: f64,
}

impl Default for WindFeedforwardConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            gain: 1.0,
            time_constant_s: 10.0,
            stale_after_s: 5.0,
            deck_girder_height_m: 2.0,
        }
    }
}

impl WindFeedforwardConfig {
    /// The defaults (off), for `skip_serializing_if`.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Checks each value's range (whether enabled or not: a file's typo is found before it is
    /// switched on).
    pub fn validate(&self) -> Result<(), String> {
        if !(self.gain.is_finite() && (0.0..=1.0).contains(&self.gain)) {
            return Err(format!(
                "wind_feedforward.gain {} is not within 0..=1 (the share of the estimated wind \
                 load the jets take up)",
                self.gain
            ));
        }
        // From one fix (0.2 s: no smoothing) to ten minutes (longer than the wind's own
        // changes in Table 2's processes: the feed-forward would never follow the wind).
        if !(self.time_constant_s.is_finite() && (0.2..=600.0).contains(&self.time_constant_s)) {
            return Err(format!(
                "wind_feedforward.time_constant_s {} is not within 0.2..=600 s",
                self.time_constant_s
            ));
        }
        // At least two of a 1 Hz sensor's intervals (one missed sentence is not a loss), at
        // most a minute (beyond it the wind is not the one measured).
        if !(self.stale_after_s.is_finite() && (2.0..=60.0).contains(&self.stale_after_s)) {
            return Err(format!(
                "wind_feedforward.stale_after_s {} is not within 2..=60 s",
                self.stale_after_s
            ));
        }
        if !(self.deck_girder_height_m.is_finite()
            && (0.0..=20.0).contains(&self.deck_girder_height_m))
        {
            return Err(format!(
                "wind_feedforward.deck_girder_height_m {} is not within 0..=20 m",
                self.deck_girder_height_m
            ));
        }
        Ok(())
    }
}

/// Why an MWV was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MwvRefusal {
    /// Not a sentence, a bad checksum, or a malformed MWV.
    Malformed,
    /// A true (`T`) wind: the load (15) is of the wind relative to the platform, and a true
    /// wind would need the platform's velocity put back.
    NotRelative,
    /// Status V, or an empty angle or speed.
    Invalid,
    /// Faster than [`MAX_WIND_MPS`].
    OutOfRange,
}

/// The feed-forward's record, for the run's summary.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FeedforwardStats {
    /// MWV sentences taken.
    pub taken: u64,
    /// MWV sentences refused (any [`MwvRefusal`]).
    pub refused: u64,
    /// Fixes at which the last MWV was older than `stale_after_s` (or none had come).
    pub stale_fixes: u64,
    /// Fixes the feed-forward was computed at.
    pub fixes: u64,
    /// Σ of the horizontal force fed forward over those fixes, N (for the mean).
    pub force_sum_n: f64,
    /// The largest horizontal force fed forward, N.
    pub force_max_n: f64,
}

impl FeedforwardStats {
    /// The mean horizontal force fed forward per fix, N (0 before any fix).
    pub fn mean_force_n(&self) -> f64 {
        if self.fixes == 0 {
            0.0
        } else {
            self.force_sum_n / self.fixes as f64
        }
    }
}

/// The stage: the latest MWV's load, held until the next fix dates it, and the low-pass.
#[derive(Debug, Clone)]
pub struct WindFeedforward {
    coefficients: WindCoefficients,
    gain: f64,
    time_constant_s: f64,
    stale_after_s: f64,
    /// The body load of the latest MWV not yet taken at a fix.
    pending: Option<Vector3<f64>>,
    /// The latest sample's load in {I} (force x, y; moment) and its time on the fixes' clock.
    /// MWV carries no time: a sample is dated by the fix that follows it (the suite publishes
    /// at the primary's fixes, so at most one fix interval, 0.2 s, late against a 5 s timeout).
    held: Option<(Vector3<f64>, f64)>,
    /// The low-passed load in {I}.
    filtered: Vector3<f64>,
    last_fix_s: Option<f64>,
    stats: FeedforwardStats,
}

/// The wind's load (15) in {B} for an anemometer's relative wind: it comes from `angle_deg`
/// clockwise from the bow at `speed_mps` (MWV's `R`), on `coefficients`.
pub fn body_load(coefficients: &WindCoefficients, angle_deg: f64, speed_mps: f64) -> Vector3<f64> {
    // Coming from a clockwise of x_b: blowing toward (−cos a, +sin a) in {B} (y_b is to port,
    // counter-clockwise).
    let (s, c) = angle_deg.to_radians().sin_cos();
    coefficients.load(&(Vector2::new(-c, s) * speed_mps))
}

impl WindFeedforward {
    /// The stage `cfg` configures, on the controller's own `geometry` (its `[model]`).
    pub fn new(cfg: &WindFeedforwardConfig, geometry: &Geometry) -> Self {
        Self {
            coefficients: WindCoefficients::for_platform(geometry, cfg.deck_girder_height_m),
            gain: cfg.gain,
            time_constant_s: cfg.time_constant_s,
            stale_after_s: cfg.stale_after_s,
            pending: None,
            held: None,
            filtered: Vector3::zeros(),
            last_fix_s: None,
            stats: FeedforwardStats::default(),
        }
    }

    /// One line (without its line end) from the wind sensor: an MWV is taken or refused
    /// (counted); other sentences are passed over.
    pub fn on_line(&mut self, line: &[u8]) {
        let taken = match protocol::nmea::parse_sentence(line) {
            Ok(Sentence::Mwv { mwv, .. }) => self.on_mwv(&mwv),
            Ok(_) => return,
            Err(_) => Err(MwvRefusal::Malformed),
        };
        match taken {
            Ok(()) => self.stats.taken += 1,
            Err(_) => self.stats.refused += 1,
        }
    }

    /// One parsed MWV: its load is held for the next fix, or it is refused.
    pub fn on_mwv(&mut self, mwv: &Mwv) -> Result<(), MwvRefusal> {
        if !mwv.relative {
            return Err(MwvRefusal::NotRelative);
        }
        let (Some(angle), Some(speed), true) = (mwv.angle_deg, mwv.speed_mps, mwv.valid) else {
            return Err(MwvRefusal::Invalid);
        };
        // The parser gives finite values in range; a caller's own Mwv may not.
        if !(angle.is_finite() && speed.is_finite() && speed >= 0.0) {
            return Err(MwvRefusal::Invalid);
        }
        if speed > MAX_WIND_MPS {
            return Err(MwvRefusal::OutOfRange);
        }
        self.pending = Some(body_load(&self.coefficients, angle, speed));
        Ok(())
    }

    /// At a fix at `t_s` (the fixes' clock) with heading ψ `heading_rad`: the wind load the
    /// jets are to take up, in {B} (gain × the low-passed estimate; zero while nothing fresh
    /// has come, fading with the time constant once the sensor is silent).
    pub fn at_fix(&mut self, t_s: f64, heading_rad: f64) -> Vector3<f64> {
        if !(t_s.is_finite() && heading_rad.is_finite()) {
            return self.gain * self.to_body(heading_rad);
        }
        let (s, c) = heading_rad.sin_cos();
        if let Some(q) = self.pending.take() {
            // Into {I} (R(ψ)): the wind holds its direction while the platform turns under it.
            let f = Vector3::new(c * q.x - s * q.y, s * q.x + c * q.y, q.z);
            self.held = Some((f, t_s));
        }
        let fresh = self.held.and_then(|(f, at)| {
            let age = t_s - at;
            // A time base that stepped back (a resync) leaves the sample undated: stale.
            (0.0..=self.stale_after_s).contains(&age).then_some(f)
        });
        if fresh.is_none() {
            self.stats.stale_fixes += 1;
        }
        let dt = self
            .last_fix_s
            .map_or(0.0, |t0| (t_s - t0).clamp(0.0, 3600.0));
        self.last_fix_s = Some(t_s);
        let alpha = 1.0 - (-dt / self.time_constant_s).exp();
        self.filtered += alpha * (fresh.unwrap_or_else(Vector3::zeros) - self.filtered);
        let out = self.gain * self.to_body(heading_rad);
        let f = out.x.hypot(out.y);
        self.stats.fixes += 1;
        self.stats.force_sum_n += f;
        self.stats.force_max_n = self.stats.force_max_n.max(f);
        out
    }

    /// The low-passed load in {B} at `heading_rad` (Rᵀ(ψ)).
    fn to_body(&self, heading_rad: f64) -> Vector3<f64> {
        let (s, c) = if heading_rad.is_finite() {
            heading_rad.sin_cos()
        } else {
            (0.0, 1.0)
        };
        let f = self.filtered;
        Vector3::new(c * f.x + s * f.y, -s * f.x + c * f.y, f.z)
    }

    /// What it has taken, refused and fed forward so far.
    pub fn stats(&self) -> FeedforwardStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::nmea::write_mwv;

    fn stage(cfg: &WindFeedforwardConfig) -> WindFeedforward {
        WindFeedforward::new(cfg, &Geometry::paper())
    }

    fn line(s: &str) -> Vec<u8> {
        s.trim_end().as_bytes().to_vec()
    }

    /// Fixes every 0.2 s from `t0` for `n` fixes, an MWV before each `every`-th; the last
    /// output.
    fn run(
        ff: &mut WindFeedforward,
        t0: f64,
        n: u32,
        every: Option<u32>,
        mwv: &str,
    ) -> Vector3<f64> {
        let mut out = Vector3::zeros();
        for k in 0..n {
            if every.is_some_and(|e| k % e == 0) {
                ff.on_line(&line(mwv));
            }
            out = ff.at_fix(t0 + 0.2 * f64::from(k), 0.3);
        }
        out
    }

    #[test]
    fn the_load_for_a_known_relative_wind_is_the_plants_model_with_the_same_coefficients() {
        let geometry = Geometry::paper();
        let plant = WindCoefficients::for_platform(&geometry, 2.0);
        // Wind from 30° to starboard at 8 m/s: blowing toward −x_b, +y_b... as the plant's
        // anemometer reports it (plant::sensors::relative_wind) for this relative wind.
        let rel_b = Vector2::new(-(30f64.to_radians().cos()), 30f64.to_radians().sin()) * 8.0;
        let ours = body_load(&plant, 30.0, 8.0);
        let truth = plant.load(&rel_b);
        assert!(
            (ours - truth).norm() < 1e-9 * truth.norm(),
            "{ours} {truth}"
        );
        // From dead ahead the wind pushes aft: −x_b, no sway, no yaw.
        let ahead = body_load(&plant, 0.0, 8.0);
        assert!(ahead.x < -1000.0 && ahead.y.abs() < 1e-6 && ahead.z.abs() < 1e-3);
        // From the port beam (270°) it pushes to starboard, −y_b.
        assert!(body_load(&plant, 270.0, 8.0).y < -1000.0);
        // Held steady long enough, the stage gives gain × that load, in {B} at the heading it
        // is told (the {I} filtering turns it back).
        let cfg = WindFeedforwardConfig {
            enabled: true,
            gain: 0.5,
            ..Default::default()
        };
        let mut ff = stage(&cfg);
        let out = run(&mut ff, 100.0, 1500, Some(5), &write_mwv("WI", 30.0, 8.0));
        // write_mwv rounds the speed to 0.1 m/s: 8.0 exactly.
        assert!(
            (out - 0.5 * truth).norm() < 1e-6 * truth.norm(),
            "{out} {truth}"
        );
        assert_eq!(ff.stats().taken, 300);
        assert_eq!(ff.stats().stale_fixes, 0);
    }

    #[test]
    fn it_rises_with_its_time_constant_and_fades_to_zero_when_the_sensor_falls_silent() {
        let cfg = WindFeedforwardConfig {
            enabled: true,
            ..Default::default()
        };
        let mut ff = stage(&cfg);
        let mwv = write_mwv("WI", 90.0, 8.0);
        let full = ff.gain * body_load(&ff.coefficients, 90.0, 8.0);
        // One time constant (10 s, 50 fixes at 0.2 s) after the first sample: 1 − 1/e of it.
        let out = run(&mut ff, 0.0, 51, Some(5), &mwv);
        let share = out.norm() / full.norm();
        assert!((share - (1.0 - (-1.0f64).exp())).abs() < 0.01, "{share}");
        // Settled (the last sample at the last fix), then the sensor falls silent: held for
        // stale_after_s (5 s), then faded.
        run(&mut ff, 10.2, 496, Some(5), &mwv);
        let last = 10.2 + 0.2 * 495.0;
        let mut out = Vector3::zeros();
        for k in 1..=24 {
            out = ff.at_fix(last + 0.2 * f64::from(k), 0.3);
        }
        assert!(
            (out.norm() / full.norm() - 1.0).abs() < 1e-3,
            "held within 5 s"
        );
        assert_eq!(ff.stats().stale_fixes, 0);
        // 5.0 s exactly: on the boundary, either way.
        ff.at_fix(last + 5.0, 0.3);
        let stale_before = ff.stats().stale_fixes;
        for k in 26..=(25 + 5 * 50) {
            out = ff.at_fix(last + 0.2 * f64::from(k), 0.3);
        }
        // Five time constants of fading: under 1 % left, and every fix counted stale.
        assert!(
            out.norm() / full.norm() < 0.01,
            "{}",
            out.norm() / full.norm()
        );
        assert_eq!(ff.stats().stale_fixes - stale_before, 250);
        // A sentence again: it comes back.
        let back = run(&mut ff, last + 60.0, 100, Some(5), &mwv);
        assert!(back.norm() / full.norm() > 0.8);
    }

    #[test]
    fn garbage_invalid_true_and_impossible_mwv_are_refused_and_change_nothing() {
        let cfg = WindFeedforwardConfig {
            enabled: true,
            ..Default::default()
        };
        let mut ff = stage(&cfg);
        let bad = [
            protocol::nmea::sentence("WIMWV,30.0,R,NaN,M,A"),
            protocol::nmea::sentence("WIMWV,30.0,T,8.0,M,A"),
            protocol::nmea::sentence("WIMWV,30.0,R,8.0,M,V"),
            protocol::nmea::sentence("WIMWV,,R,8.0,M,A"),
            protocol::nmea::sentence("WIMWV,30.0,R,300.0,M,A"),
            protocol::nmea::sentence("WIMWV,400.0,R,8.0,M,A"),
            "$WIMWV,30.0,R,8.0,M,A*00".into(),
            "\u{0}\u{ff}garbage".into(),
        ];
        for k in 0..200u32 {
            ff.on_line(&line(&bad[k as usize % bad.len()]));
            let out = ff.at_fix(f64::from(k) * 0.2, 0.0);
            assert_eq!(out, Vector3::zeros());
        }
        assert_eq!((ff.stats().taken, ff.stats().refused), (0, 200));
        // Other sentences are not its business.
        ff.on_line(&line(&protocol::nmea::write_hdt("HE", 10.0)));
        assert_eq!(ff.stats().refused, 200);
        // A caller's own Mwv with non-finite values, and non-finite times.
        let nan = Mwv {
            angle_deg: Some(f64::NAN),
            relative: true,
            speed_mps: Some(f64::INFINITY),
            valid: true,
        };
        assert_eq!(ff.on_mwv(&nan), Err(MwvRefusal::Invalid));
        ff.on_line(&line(&write_mwv("WI", 30.0, 8.0)));
        let out = ff.at_fix(f64::NAN, f64::NAN);
        assert!(out.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn out_of_range_settings_are_refused_with_their_key() {
        for (cfg, key) in [
            (
                WindFeedforwardConfig {
                    gain: 1.5,
                    ..Default::default()
                },
                "gain",
            ),
            (
                WindFeedforwardConfig {
                    gain: f64::NAN,
                    ..Default::default()
                },
                "gain",
            ),
            (
                WindFeedforwardConfig {
                    time_constant_s: 0.0,
                    ..Default::default()
                },
                "time_constant_s",
            ),
            (
                WindFeedforwardConfig {
                    stale_after_s: 1.0,
                    ..Default::default()
                },
                "stale_after_s",
            ),
            (
                WindFeedforwardConfig {
                    deck_girder_height_m: -1.0,
                    ..Default::default()
                },
                "deck_girder_height_m",
            ),
        ] {
            let e = cfg.validate().unwrap_err();
            assert!(e.contains(key), "{e}");
        }
        assert!(WindFeedforwardConfig::default().validate().is_ok());
    }
}
