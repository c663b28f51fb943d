//! Sea current and wind: magnitude and direction by integrating Gaussian white noise (Table 2),
//! seeded, with the disturbance sets A and B of Fig. 11.
//!
//! Table 2's units are kept at this edge (knots, degrees, variances in kn² and deg²); the
//! outputs are SI. "Integrating white noise" is read as Simulink's Random Number block
//! (a new N(0, σ²) sample every 0.2 s) into a saturated integrator: over each 0.2 s interval
//! the quantity changes at the sampled rate, so it is piecewise linear in time. Speeds are held
//! within their limits (a saturated integrator: at a limit, a rate pushing outward is dropped);
//! directions wrap modulo 360° rather than saturate, since 0° and 360° are the same heading.
//! Directions are the direction of travel ("toward"), as angles in {I} from east,
//! counter-clockwise, like ψ.

use nalgebra::Vector2;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use platform::KNOT_MPS;

/// Table 2's sample time.
pub const SAMPLE_TIME_S: f64 = 0.2;

/// One integrated-white-noise channel, in its Table 2 units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseChannel {
    /// Value at t = 0, in the channel's unit (kn or deg); Table 2's "initial value".
    pub initial: f64,
    /// Lower limit, same unit (Table 2); the bottom of the wrap range for a direction.
    pub lower: f64,
    /// Upper limit, same unit (Table 2: 1 kn current, 15 kn wind, 360° for directions).
    pub upper: f64,
    /// Variance of the white noise (the rate), Table 2.
    pub variance: f64,
    /// Wrap modulo (upper − lower) instead of saturating.
    #[serde(default)]
    pub wraps: bool,
}

/// Current and wind processes of one disturbance set.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentConfig {
    /// Sea current speed, kn (Table 2: up to 1 kn, the NESTOR site's maximum).
    pub current_speed_kn: NoiseChannel,
    /// Direction the current flows toward, deg from east counter-clockwise (wraps at 360°).
    pub current_direction_deg: NoiseChannel,
    /// Wind speed, kn (Table 2: up to 15 kn, 4 Beaufort).
    pub wind_speed_kn: NoiseChannel,
    /// Direction the wind blows toward, deg from east counter-clockwise (wraps at 360°).
    pub wind_direction_deg: NoiseChannel,
    /// Waves: the fully developed sea of the initial wind, travelling with it; 0 = no waves.
    pub wave_components: usize,
}

impl EnvironmentConfig {
    /// Table 2 with the given initial directions (set A: 135°, set B: 230°).
    pub fn table2(direction_deg: f64) -> Self {
        let speed = |initial, upper, variance| NoiseChannel {
            initial,
            lower: 0.0,
            upper,
            variance,
            wraps: false,
        };
        let dir = NoiseChannel {
            initial: direction_deg,
            lower: 0.0,
            upper: 360.0,
            variance: 1.0,
            wraps: true,
        };
        Self {
            current_speed_kn: speed(1.0, 1.0, 0.001),
            current_direction_deg: dir,
            wind_speed_kn: speed(15.0, 15.0, 0.04),
            wind_direction_deg: dir,
            wave_components: 40,
        }
    }

    /// No wind, no current, no waves.
    pub fn calm() -> Self {
        let zero = NoiseChannel {
            initial: 0.0,
            lower: 0.0,
            upper: 0.0,
            variance: 0.0,
            wraps: false,
        };
        Self {
            current_speed_kn: zero,
            current_direction_deg: zero,
            wind_speed_kn: zero,
            wind_direction_deg: zero,
            wave_components: 0,
        }
    }

    /// A constant current and wind (no noise) with no waves: for analytic tests.
    pub fn steady(current_kn: f64, current_deg: f64, wind_kn: f64, wind_deg: f64) -> Self {
        let fixed = |v: f64| NoiseChannel {
            initial: v,
            lower: v.min(0.0),
            upper: v.max(360.0),
            variance: 0.0,
            wraps: false,
        };
        Self {
            current_speed_kn: fixed(current_kn),
            current_direction_deg: fixed(current_deg),
            wind_speed_kn: fixed(wind_kn),
            wind_direction_deg: fixed(wind_deg),
            wave_components: 0,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Channel {
    cfg: NoiseChannel,
    value: f64,
    rate: f64,
}

impl Channel {
    fn new(cfg: NoiseChannel) -> Self {
        Self {
            cfg,
            value: cfg.initial,
            rate: 0.0,
        }
    }

    fn bound(&self, v: f64) -> f64 {
        let (lo, hi) = (self.cfg.lower, self.cfg.upper);
        if self.cfg.wraps && hi > lo {
            lo + (v - lo).rem_euclid(hi - lo)
        } else {
            v.clamp(lo, hi)
        }
    }

    /// Starts a new 0.2 s interval: integrate the previous one, draw the next rate.
    fn next_interval(&mut self, rng: &mut impl Rng) {
        self.value = self.at(SAMPLE_TIME_S);
        let sd = self.cfg.variance.max(0.0).sqrt();
        self.rate = if sd > 0.0 {
            Normal::new(0.0, sd).map(|n| n.sample(rng)).unwrap_or(0.0)
        } else {
            0.0
        };
        if !self.cfg.wraps {
            let at_upper = self.value >= self.cfg.upper && self.rate > 0.0;
            let at_lower = self.value <= self.cfg.lower && self.rate < 0.0;
            if at_upper || at_lower {
                self.rate = 0.0;
            }
        }
    }

    fn at(&self, dt: f64) -> f64 {
        self.bound(self.value + self.rate * dt)
    }
}

/// Current and wind at one instant, SI, in {I}.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Weather {
    /// Current speed, m/s (0 to the channel's upper limit, 0.514 m/s in Table 2).
    pub current_speed_mps: f64,
    /// Direction the current flows toward, rad from east counter-clockwise, in [0, 2π).
    pub current_direction_rad: f64,
    /// Wind speed, m/s (0 to 7.9 m/s in Table 2).
    pub wind_speed_mps: f64,
    /// Direction the wind blows toward, rad from east counter-clockwise, in [0, 2π).
    pub wind_direction_rad: f64,
}

impl Weather {
    /// Current velocity in {I}, m/s (the v_cur of (5b), before rotating into {B}).
    pub fn current_velocity(&self) -> Vector2<f64> {
        let (s, c) = self.current_direction_rad.sin_cos();
        Vector2::new(c, s) * self.current_speed_mps
    }
    /// True wind velocity in {I}, m/s (before subtracting the platform's velocity for (15)).
    pub fn wind_velocity(&self) -> Vector2<f64> {
        let (s, c) = self.wind_direction_rad.sin_cos();
        Vector2::new(c, s) * self.wind_speed_mps
    }
}

/// The four processes, advanced interval by interval.
#[derive(Debug, Clone)]
pub struct Environment {
    channels: [Channel; 4],
    interval_start_s: f64,
}

impl Environment {
    /// The four processes at their initial values, with the first interval's rates drawn from
    /// `rng` (the environment stream of the scenario's disturbance seed).
    pub fn new(cfg: &EnvironmentConfig, rng: &mut impl Rng) -> Self {
        let mut e = Self {
            channels: [
                Channel::new(cfg.current_speed_kn),
                Channel::new(cfg.current_direction_deg),
                Channel::new(cfg.wind_speed_kn),
                Channel::new(cfg.wind_direction_deg),
            ],
            interval_start_s: 0.0,
        };
        // Draw the first interval's rates; with no rate yet the values stay the initial ones.
        for c in &mut e.channels {
            c.next_interval(rng);
        }
        e
    }

    /// Start time of the interval in force.
    pub fn interval_start(&self) -> f64 {
        self.interval_start_s
    }

    /// Moves to the next 0.2 s interval.
    pub fn next_interval(&mut self, rng: &mut impl Rng) {
        for c in &mut self.channels {
            c.next_interval(rng);
        }
        self.interval_start_s += SAMPLE_TIME_S;
    }

    /// Weather at time t within the current interval (clamped to it).
    pub fn weather(&self, t: f64) -> Weather {
        let dt = (t - self.interval_start_s).clamp(0.0, SAMPLE_TIME_S);
        let [cs, cd, ws, wd] = self.channels.map(|c| c.at(dt));
        Weather {
            current_speed_mps: cs * KNOT_MPS,
            current_direction_rad: cd.to_radians(),
            wind_speed_mps: ws * KNOT_MPS,
            wind_direction_rad: wd.to_radians(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::ChaCha8Rng;

    #[test]
    fn set_a_stays_within_table2_limits_and_moves() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut env = Environment::new(&EnvironmentConfig::table2(135.0), &mut rng);
        let w0 = env.weather(0.0);
        assert!((w0.current_speed_mps - KNOT_MPS).abs() < 1e-12);
        assert!((w0.wind_direction_rad - 135f64.to_radians()).abs() < 1e-12);
        let mut moved = false;
        for _ in 0..4500 {
            env.next_interval(&mut rng);
            let w = env.weather(env.interval_start() + 0.1);
            assert!((0.0..=KNOT_MPS + 1e-12).contains(&w.current_speed_mps));
            assert!((0.0..=15.0 * KNOT_MPS + 1e-12).contains(&w.wind_speed_mps));
            assert!((0.0..std::f64::consts::TAU).contains(&w.wind_direction_rad));
            moved |= (w.wind_direction_rad - w0.wind_direction_rad).abs() > 1f64.to_radians();
        }
        assert!(
            moved,
            "900 s of Table 2 noise should move the wind direction by > 1°"
        );
    }

    #[test]
    fn increments_have_table2_variance() {
        // Rate variance 0.04 kn² ⇒ increments over 0.2 s have variance 0.04 × 0.2².
        let cfg = NoiseChannel {
            initial: 1e6,
            lower: 0.0,
            upper: 2e6,
            variance: 0.04,
            wraps: false,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut c = Channel::new(cfg);
        let mut inc = vec![];
        for _ in 0..20_000 {
            let before = c.value;
            c.next_interval(&mut rng);
            inc.push(c.value - before);
        }
        let var = inc.iter().map(|d| d * d).sum::<f64>() / inc.len() as f64;
        let expected = 0.04 * SAMPLE_TIME_S * SAMPLE_TIME_S;
        assert!(
            (var / expected - 1.0).abs() < 0.05,
            "var {var} vs {expected}"
        );
    }
}
