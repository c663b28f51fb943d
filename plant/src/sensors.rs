//! The sensor suite beside the paper's two receivers (`[gps]`: `gnss1` and `compass`): more
//! GNSS position receivers (`[[sensors.gnss]]`, each at its own lever arm, talker and rate),
//! a gyrocompass (`[sensors.gyro]`: HDT or THS with noise, a bias random walk and a settling
//! time) and a wind sensor (`[sensors.wind]`: MWV relative wind with noise), and the receiver
//! errors a trial gives one of them (`[[sensors.errors]]`: drift, freeze, jump). Absent, the
//! plant sends exactly what it sent before the suite.

use nalgebra::Vector2;
use rand::rngs::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::dynamics::State;
use crate::environment::Weather;
use crate::gps::GpsEmulator;

/// The name of the paper's position receiver (`[gps]`'s GGA and RMC).
pub const PRIMARY_GNSS: &str = "gnss1";
/// The name of the paper's dual-antenna heading receiver (`[gps]`'s HDT and THS).
pub const COMPASS: &str = "compass";
/// The gyrocompass's name.
pub const GYRO: &str = "gyro";
/// The wind sensor's name.
pub const WIND: &str = "wind";
/// Most further position receivers: DP class 3 carries three references; eight is room for
/// trials without letting a typo build a thousand paths.
pub const MAX_GNSS: usize = 8;

/// `[sensors]`: what the platform carries beyond `[gps]`'s two receivers. Each sensor sends
/// at a rate that divides `[gps] rate_hz` (it publishes at the primary's fix times: the
/// lockstep fix is the primary receiver's epoch).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorSuite {
    /// Further GNSS position receivers (`gnss2`, `gnss3`, …), each on its own stream.
    pub gnss: Vec<GnssReceiver>,
    /// A gyrocompass, when the platform carries one.
    pub gyro: Option<GyroSettings>,
    /// A wind sensor, when the platform carries one.
    pub wind: Option<WindSensorSettings>,
    /// Errors given to position receivers by name (`gnss1` too), for trials.
    pub errors: Vec<ReceiverError>,
}

/// `[[sensors.gnss]]`: one more position receiver (GGA and RMC as `[gps] sentences` lists
/// them, with `[gps]`'s quality, satellites and HDOP).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GnssReceiver {
    /// Its name (`gnss2`, `gnss3`, …): what the controller's `[[voting.references]]` and the
    /// faults call it.
    pub name: String,
    /// Its antenna in {B} relative to G, m.
    pub antenna_x_m: f64,
    /// y of its antenna in {B}, m.
    pub antenna_y_m: f64,
    /// Its talker (two capital letters); `[gps] talker` when absent.
    #[serde(default)]
    pub talker: Option<String>,
    /// Its fix rate, Hz; `[gps] rate_hz` when absent.
    #[serde(default)]
    pub rate_hz: Option<f64>,
}

/// `[sensors.gyro]`: a gyrocompass's true heading, ψ's compass heading plus a bias that walks
/// and white noise, after it has settled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GyroSettings {
    /// Rate, Hz (dividing `[gps] rate_hz`). 5 Hz: the paper's fix rate (a gyro's own 10–50 Hz
    /// is not steered faster than the fixes).
    pub rate_hz: f64,
    /// "HDT" (the default, `$HEHDT`) or "THS" (with mode A, V while settling).
    pub sentence: String,
    /// Talker (`HE`: a gyro's).
    pub talker: String,
    /// White noise on each heading, σ, degrees. 0.05°: a marine fibre-optic gyrocompass's
    /// short-term noise.
    pub noise_deg: f64,
    /// The bias at the start, degrees.
    pub bias_deg: f64,
    /// The bias's random walk, degrees per √hour. 0.1°/√h: its settle-point drift, so an
    /// hour's run ends within about ±0.3° (3σ) of its start.
    pub bias_walk_deg_per_sqrt_h: f64,
    /// After the start, the gyro sends no heading (HDT) or an invalid one (THS mode V) for
    /// this long, s. 0: the run starts with a settled gyro (a cold gyrocompass takes hours).
    pub settling_s: f64,
}

impl Default for GyroSettings {
    fn default() -> Self {
        Self {
            rate_hz: 5.0,
            sentence: "HDT".into(),
            talker: "HE".into(),
            noise_deg: 0.05,
            bias_deg: 0.0,
            bias_walk_deg_per_sqrt_h: 0.1,
            settling_s: 0.0,
        }
    }
}

/// `[sensors.wind]`: an anemometer's MWV relative wind: the plant's wind less the platform's
/// velocity, seen from the bow, with noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindSensorSettings {
    /// Rate, Hz (dividing `[gps] rate_hz`). 1 Hz: a marine anemometer's usual output.
    pub rate_hz: f64,
    /// Talker (`WI`: weather instruments).
    pub talker: String,
    /// White noise on the speed, σ, m/s. 0.2 m/s: an ultrasonic anemometer's ±2 % at Table 2's
    /// 8 m/s plus the mast's own turbulence.
    pub speed_noise_mps: f64,
    /// White noise on the angle, σ, degrees (2°: the same sensor's ±2°).
    pub angle_noise_deg: f64,
}

impl Default for WindSensorSettings {
    fn default() -> Self {
        Self {
            rate_hz: 1.0,
            talker: "WI".into(),
            speed_noise_mps: 0.2,
            angle_noise_deg: 2.0,
        }
    }
}

/// What goes wrong with a receiver's solution (before the bridge adds its noise).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReceiverErrorKind {
    /// The antenna's position walks away at `rate_mps` toward `direction_deg`.
    Drift,
    /// The receiver's output repeats what it sent at `at_s`, its noise with it, the time going
    /// on (a stuck receiver repeats itself, noise and all). Applied where the noise is, after
    /// the receiver's GPS path (`rig::harness`): the plant's sentences are unchanged by it.
    Freeze,
    /// The position is offset by `offset_m` toward `direction_deg`.
    Jump,
}

/// `[[sensors.errors]]`: one receiver's error from `at_s` for `for_s` (or to the end).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReceiverError {
    /// The position receiver: `gnss1` or a `[[sensors.gnss]]` name.
    pub sensor: String,
    /// Drift, freeze or jump.
    pub kind: ReceiverErrorKind,
    /// When it starts, s of simulated time.
    pub at_s: f64,
    /// How long it lasts, s; to the end when absent.
    #[serde(default)]
    pub for_s: Option<f64>,
    /// A drift's speed, m/s.
    #[serde(default)]
    pub rate_mps: f64,
    /// A jump's size, m.
    #[serde(default)]
    pub offset_m: f64,
    /// Where a drift or jump goes, degrees in {I} (counter-clockwise from east, as ψ).
    #[serde(default)]
    pub direction_deg: f64,
}

impl ReceiverError {
    /// Whether the error acts at simulated time `t_s`.
    pub fn active(&self, t_s: f64) -> bool {
        t_s >= self.at_s && self.for_s.is_none_or(|d| t_s < self.at_s + d)
    }
}

/// What one sensor sent at a fix: its name and its sentences, CRLF-ended.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorOutput {
    /// The sensor's name (`gnss2`, `gyro`, `wind`).
    pub name: String,
    /// What kind of sensor it is.
    pub kind: SensorKind,
    /// Its sentences.
    pub bytes: Vec<u8>,
}

/// The kinds of sensor in the suite.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SensorKind {
    /// A position receiver (GGA, RMC).
    Gnss,
    /// A gyrocompass (HDT or THS).
    Gyro,
    /// A wind sensor (MWV).
    Wind,
}

impl SensorSuite {
    /// True when the scenario has no sensor beyond `[gps]`'s (and no error): the plant then
    /// runs exactly as before the suite.
    pub fn is_empty(&self) -> bool {
        self.gnss.is_empty() && self.gyro.is_none() && self.wind.is_none() && self.errors.is_empty()
    }

    /// The suite's sensors beyond `[gps]`'s, by name, in the order they send at a fix: the
    /// further GNSS receivers as listed, then `gyro`, then `wind` (each link of `hil run`'s
    /// suite follows this order).
    pub fn names(&self) -> Vec<String> {
        let mut v: Vec<String> = self.gnss.iter().map(|g| g.name.clone()).collect();
        if self.gyro.is_some() {
            v.push(GYRO.into());
        }
        if self.wind.is_some() {
            v.push(WIND.into());
        }
        v
    }

    /// Checks names, lever arms, rates (each a whole divisor of `primary_rate_hz`) and errors;
    /// the error says which key is wrong.
    pub fn validate(&self, primary_rate_hz: f64) -> Result<(), String> {
        let divides = |what: &str, r: f64| {
            let k = primary_rate_hz / r;
            if r.is_finite() && r > 0.0 && (k - k.round()).abs() < 1e-9 && k >= 1.0 - 1e-9 {
                Ok(())
            } else {
                Err(format!(
                    "{what} = {r} Hz must divide [gps] rate_hz = {primary_rate_hz} Hz (the \
                     sensors publish at the primary receiver's fix times)"
                ))
            }
        };
        if self.gnss.len() > MAX_GNSS {
            return Err(format!(
                "sensors.gnss: {} receivers, at most {MAX_GNSS}",
                self.gnss.len()
            ));
        }
        let mut names = vec![PRIMARY_GNSS, COMPASS, GYRO, WIND];
        for g in &self.gnss {
            let n = g.name.as_str();
            if n.is_empty()
                || n.len() > 16
                || !n
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
            {
                return Err(format!(
                    "sensors.gnss name {n:?}: 1 to 16 letters, digits, '-' or '_'"
                ));
            }
            if names.contains(&n) {
                return Err(format!(
                    "sensors.gnss name {n:?} is taken (gnss1, compass, gyro, wind and each \
                     receiver's name are unique)"
                ));
            }
            names.push(n);
            if !(g.antenna_x_m.is_finite()
                && g.antenna_y_m.is_finite()
                && g.antenna_x_m.hypot(g.antenna_y_m) < 100.0)
            {
                return Err(format!(
                    "sensors.gnss {n}: the antenna ({}, {}) m must be finite and on the \
                     platform (within 100 m of G)",
                    g.antenna_x_m, g.antenna_y_m
                ));
            }
            if let Some(t) = &g.talker
                && (t.len() != 2 || !t.bytes().all(|b| b.is_ascii_uppercase()))
            {
                return Err(format!(
                    "sensors.gnss {n}: talker {t:?} must be two capital letters"
                ));
            }
            if let Some(r) = g.rate_hz {
                divides(&format!("sensors.gnss {n} rate_hz"), r)?;
            }
        }
        if let Some(g) = &self.gyro {
            divides("sensors.gyro.rate_hz", g.rate_hz)?;
            if !matches!(g.sentence.as_str(), "HDT" | "THS") {
                return Err(format!(
                    "sensors.gyro.sentence {:?}: HDT or THS",
                    g.sentence
                ));
            }
            check_talker("sensors.gyro.talker", &g.talker)?;
            for (k, v) in [
                ("noise_deg", g.noise_deg),
                ("bias_walk_deg_per_sqrt_h", g.bias_walk_deg_per_sqrt_h),
                ("settling_s", g.settling_s),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(format!("sensors.gyro.{k} = {v} must be 0 or more"));
                }
            }
            if !(g.bias_deg.is_finite() && g.bias_deg.abs() <= 180.0) {
                return Err(format!(
                    "sensors.gyro.bias_deg = {} must be within ±180°",
                    g.bias_deg
                ));
            }
        }
        if let Some(w) = &self.wind {
            divides("sensors.wind.rate_hz", w.rate_hz)?;
            check_talker("sensors.wind.talker", &w.talker)?;
            for (k, v) in [
                ("speed_noise_mps", w.speed_noise_mps),
                ("angle_noise_deg", w.angle_noise_deg),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(format!("sensors.wind.{k} = {v} must be 0 or more"));
                }
            }
        }
        for e in &self.errors {
            let s = e.sensor.as_str();
            if s != PRIMARY_GNSS && !self.gnss.iter().any(|g| g.name == s) {
                return Err(format!(
                    "sensors.errors: {s:?} is no position receiver (gnss1 or a \
                     [[sensors.gnss]] name)"
                ));
            }
            let finite = [e.at_s, e.rate_mps, e.offset_m, e.direction_deg];
            if finite.iter().any(|v| !v.is_finite())
                || e.at_s < 0.0
                || e.for_s.is_some_and(|d| !(d.is_finite() && d > 0.0))
            {
                return Err(format!(
                    "sensors.errors {s}: at_s ≥ 0, for_s > 0 and the rest finite"
                ));
            }
            // Each kind its own key, and only it: a drift without a rate (or a jump given a
            // rate) would do nothing, and the trial pass for the wrong reason.
            let (rate, offset) = (e.rate_mps != 0.0, e.offset_m != 0.0);
            let misfit = match e.kind {
                ReceiverErrorKind::Drift if !rate || offset => {
                    Some("a drift takes rate_mps (≠ 0), not offset_m")
                }
                ReceiverErrorKind::Jump if !offset || rate => {
                    Some("a jump takes offset_m (≠ 0), not rate_mps")
                }
                ReceiverErrorKind::Freeze if rate || offset => {
                    Some("a freeze takes neither rate_mps nor offset_m")
                }
                _ => None,
            };
            if let Some(why) = misfit {
                return Err(format!("sensors.errors {s} {:?}: {why}", e.kind));
            }
        }
        Ok(())
    }
}

fn check_talker(what: &str, t: &str) -> Result<(), String> {
    if t.len() == 2 && t.bytes().all(|b| b.is_ascii_uppercase()) {
        Ok(())
    } else {
        Err(format!("{what} {t:?} must be two capital letters"))
    }
}

/// One receiver's error.
#[derive(Debug, Clone)]
struct ErrorState {
    error: ReceiverError,
}

impl ErrorState {
    /// The antenna's position in {I} with the error applied at `t_s`.
    fn apply(&mut self, t_s: f64, antenna: Vector2<f64>) -> Vector2<f64> {
        if !self.error.active(t_s) {
            return antenna;
        }
        let (s, c) = self.error.direction_deg.to_radians().sin_cos();
        let dir = Vector2::new(c, s);
        match self.error.kind {
            ReceiverErrorKind::Drift => {
                antenna + dir * (self.error.rate_mps * (t_s - self.error.at_s))
            }
            ReceiverErrorKind::Jump => antenna + dir * self.error.offset_m,
            // After the noise, in the rig (see the variant).
            ReceiverErrorKind::Freeze => antenna,
        }
    }
}

/// A position receiver of the suite as emulated.
struct Receiver {
    name: String,
    arm: Vector2<f64>,
    talker: String,
    every: u64,
}

/// The suite's emulation: at each of the primary's fixes, what each sensor due sends.
pub struct SuiteEmulator {
    receivers: Vec<Receiver>,
    errors: Vec<(String, ErrorState)>,
    gyro: Option<(GyroSettings, u64, f64, ChaCha8Rng)>,
    wind: Option<(WindSensorSettings, u64, ChaCha8Rng)>,
    primary_period_s: f64,
}

impl SuiteEmulator {
    /// The suite of `suite` (validated), under `[gps]`'s talker and rate and `seed`'s streams.
    pub fn new(suite: &SensorSuite, gps: &crate::gps::GpsSettings, seed: u64) -> Self {
        let every = |r: f64| (gps.rate_hz / r).round().max(1.0) as u64;
        Self {
            receivers: suite
                .gnss
                .iter()
                .map(|g| Receiver {
                    name: g.name.clone(),
                    arm: Vector2::new(g.antenna_x_m, g.antenna_y_m),
                    talker: g.talker.clone().unwrap_or_else(|| gps.talker.clone()),
                    every: every(g.rate_hz.unwrap_or(gps.rate_hz)),
                })
                .collect(),
            errors: suite
                .errors
                .iter()
                .map(|e| (e.sensor.clone(), ErrorState { error: e.clone() }))
                .collect(),
            gyro: suite.gyro.clone().map(|g| {
                let rng = record::seeds::rng_for(seed, record::seeds::Stream::Gyro);
                let (e, b) = (every(g.rate_hz), g.bias_deg);
                (g, e, b, rng)
            }),
            wind: suite.wind.clone().map(|w| {
                let rng = record::seeds::rng_for(seed, record::seeds::Stream::WindSensor);
                let e = every(w.rate_hz);
                (w, e, rng)
            }),
            primary_period_s: 1.0 / gps.rate_hz,
        }
    }

    /// True when `name`'s position has an error to apply (the primary's sentences are then
    /// written again from the errored position).
    pub fn has_error_for(&self, name: &str) -> bool {
        self.errors.iter().any(|(n, _)| n == name)
    }

    /// `name`'s antenna position in {I} at `t_s` with its errors applied.
    pub fn errored(&mut self, name: &str, t_s: f64, antenna: Vector2<f64>) -> Vector2<f64> {
        self.errors
            .iter_mut()
            .filter(|(n, _)| n == name)
            .fold(antenna, |a, (_, e)| e.apply(t_s, a))
    }

    /// Appends to `out` what each sensor due at the `fix_index`-th fix (from 0, at `t_s`)
    /// sends for state `s` in `weather`.
    pub fn publish(
        &mut self,
        gps: &GpsEmulator,
        fix_index: u64,
        t_s: f64,
        s: &State,
        weather: &Weather,
        out: &mut Vec<SensorOutput>,
    ) {
        let mut errors = std::mem::take(&mut self.errors);
        for r in &self.receivers {
            if !fix_index.is_multiple_of(r.every) {
                continue;
            }
            let (antenna, v_i) = GpsEmulator::antenna_motion(s, r.arm);
            let antenna = errors
                .iter_mut()
                .filter(|(n, _)| *n == r.name)
                .fold(antenna, |a, (_, e)| e.apply(t_s, a));
            out.push(SensorOutput {
                name: r.name.clone(),
                kind: SensorKind::Gnss,
                bytes: gps
                    .position_sentences(&r.talker, t_s, antenna, v_i)
                    .into_bytes(),
            });
        }
        self.errors = std::mem::take(&mut errors);
        let heading_deg = (90.0 - s.pose.z.to_degrees()).rem_euclid(360.0);
        if let Some((g, every, bias, rng)) = self.gyro.as_mut()
            && fix_index.is_multiple_of(*every)
        {
            let dt_h = *every as f64 * self.primary_period_s / 3600.0;
            let n: f64 = StandardNormal.sample(rng);
            *bias += g.bias_walk_deg_per_sqrt_h * dt_h.sqrt() * n;
            let w: f64 = StandardNormal.sample(rng);
            let h = heading_deg + *bias + g.noise_deg * w;
            let settled = t_s >= g.settling_s;
            let line = match (g.sentence.as_str(), settled) {
                ("THS", true) => protocol::nmea::write_ths(&g.talker, h, 'A'),
                ("THS", false) => protocol::nmea::write_ths(&g.talker, h, 'V'),
                (_, true) => protocol::nmea::write_hdt(&g.talker, h),
                (_, false) => String::new(),
            };
            if !line.is_empty() {
                out.push(SensorOutput {
                    name: GYRO.into(),
                    kind: SensorKind::Gyro,
                    bytes: line.into_bytes(),
                });
            }
        }
        if let Some((w, every, rng)) = self.wind.as_mut()
            && fix_index.is_multiple_of(*every)
        {
            let (angle_deg, speed_mps) = relative_wind(s, weather);
            let a: f64 = StandardNormal.sample(rng);
            let v: f64 = StandardNormal.sample(rng);
            out.push(SensorOutput {
                name: WIND.into(),
                kind: SensorKind::Wind,
                bytes: protocol::nmea::write_mwv(
                    &w.talker,
                    angle_deg + w.angle_noise_deg * a,
                    speed_mps + w.speed_noise_mps * v,
                )
                .into_bytes(),
            });
        }
    }
}

/// The relative wind an anemometer at G measures: the angle it comes from, degrees clockwise
/// from the bow (x_b), and its speed, m/s: the true wind less the platform's velocity.
pub fn relative_wind(s: &State, weather: &Weather) -> (f64, f64) {
    let (sn, cs) = s.pose.z.sin_cos();
    let (ws, wc) = weather.wind_direction_rad.sin_cos();
    let wind_i = Vector2::new(wc, ws) * weather.wind_speed_mps;
    // The platform's velocity in {I}: R ν.
    let v_i = Vector2::new(cs * s.nu.x - sn * s.nu.y, sn * s.nu.x + cs * s.nu.y);
    let rel_i = wind_i - v_i;
    // Into {B}: Rᵀ; the wind comes from −rel; clockwise from the bow is toward −y_b.
    let rel_b = Vector2::new(cs * rel_i.x + sn * rel_i.y, -sn * rel_i.x + cs * rel_i.y);
    let from = -rel_b;
    let angle = (-from.y).atan2(from.x).to_degrees().rem_euclid(360.0);
    (angle, rel_b.norm())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn still(psi_rad: f64) -> State {
        let mut a = [0.0; crate::dynamics::STATE_LEN];
        a[2] = psi_rad;
        State::from_array(&a)
    }

    #[test]
    fn relative_wind_comes_from_where_it_blows_from_seen_from_the_bow() {
        // Wind blowing toward the west (from the east) on a platform heading east (ψ = 0):
        // it comes from dead ahead.
        let w = Weather {
            current_speed_mps: 0.0,
            current_direction_rad: 0.0,
            wind_speed_mps: 8.0,
            wind_direction_rad: std::f64::consts::PI,
        };
        let (a, v) = relative_wind(&still(0.0), &w);
        assert!(a.abs() < 1e-9 || (a - 360.0).abs() < 1e-9, "{a}");
        assert!((v - 8.0).abs() < 1e-12);
        // Heading north (ψ = 90°): wind from the east is on the starboard beam, 90°.
        let (a, _) = relative_wind(&still(std::f64::consts::FRAC_PI_2), &w);
        assert!((a - 90.0).abs() < 1e-9, "{a}");
    }

    #[test]
    fn errors_drift_freeze_and_jump_the_position_in_their_window() {
        let mk = |kind, for_s| ErrorState {
            error: ReceiverError {
                sensor: "gnss2".into(),
                kind,
                at_s: 10.0,
                for_s,
                rate_mps: 0.05,
                offset_m: 10.0,
                direction_deg: 90.0,
            },
        };
        let p = Vector2::new(1.0, 2.0);
        let mut d = mk(ReceiverErrorKind::Drift, None);
        assert_eq!(d.apply(5.0, p), p);
        assert!((d.apply(30.0, p) - Vector2::new(1.0, 3.0)).norm() < 1e-12);
        let mut j = mk(ReceiverErrorKind::Jump, Some(5.0));
        assert!((j.apply(12.0, p) - Vector2::new(1.0, 12.0)).norm() < 1e-12);
        assert_eq!(j.apply(15.0, p), p, "over after for_s");
        let mut f = mk(ReceiverErrorKind::Freeze, None);
        let q = Vector2::new(9.0, 9.0);
        assert_eq!(
            f.apply(11.0, q),
            q,
            "a freeze is the rig's, after the noise"
        );
    }

    #[test]
    fn the_suite_is_checked_key_by_key() {
        let ok = SensorSuite {
            gnss: vec![GnssReceiver {
                name: "gnss2".into(),
                antenna_x_m: 5.0,
                antenna_y_m: 0.0,
                talker: None,
                rate_hz: None,
            }],
            ..Default::default()
        };
        assert!(ok.validate(5.0).is_ok());
        let mut bad = ok.clone();
        bad.gnss[0].name = "gyro".into();
        assert!(bad.validate(5.0).unwrap_err().contains("taken"));
        let mut bad = ok.clone();
        bad.gnss[0].rate_hz = Some(2.0);
        assert!(bad.validate(5.0).unwrap_err().contains("divide"));
        let mut bad = ok.clone();
        bad.gnss[0].antenna_x_m = f64::NAN;
        assert!(bad.validate(5.0).is_err());
        let mut bad = ok.clone();
        bad.errors.push(ReceiverError {
            sensor: "gnss9".into(),
            kind: ReceiverErrorKind::Jump,
            at_s: 0.0,
            for_s: None,
            rate_mps: 0.0,
            offset_m: 10.0,
            direction_deg: 0.0,
        });
        assert!(bad.validate(5.0).unwrap_err().contains("gnss9"));
        // A drift without its rate, or with a jump's offset, would do nothing it says.
        for (kind, rate, offset, says) in [
            (ReceiverErrorKind::Drift, 0.0, 0.0, "takes rate_mps"),
            (ReceiverErrorKind::Drift, 0.05, 10.0, "not offset_m"),
            (ReceiverErrorKind::Jump, 0.0, 0.0, "takes offset_m"),
            (ReceiverErrorKind::Freeze, 0.05, 0.0, "neither"),
        ] {
            let mut bad = ok.clone();
            bad.errors.push(ReceiverError {
                sensor: "gnss2".into(),
                kind,
                at_s: 0.0,
                for_s: None,
                rate_mps: rate,
                offset_m: offset,
                direction_deg: 0.0,
            });
            assert!(bad.validate(5.0).unwrap_err().contains(says), "{kind:?}");
        }
        let mut bad = ok;
        bad.gyro = Some(GyroSettings {
            noise_deg: -1.0,
            ..Default::default()
        });
        assert!(bad.validate(5.0).unwrap_err().contains("noise_deg"));
    }
}
