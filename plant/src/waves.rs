//! Long-crested irregular waves: the modified two-parameter Pierson–Moskowitz spectrum, its
//! discretisation into N components with seeded random phases, the elevation (14), and the
//! linear-theory (deep-water) horizontal particle velocity and acceleration used by (5a).

use nalgebra::Vector2;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

use platform::GRAVITY;

/// A sea state: significant wave height, mean zero-crossing period, and the direction the
/// waves travel toward (angle in {I} from east, counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SeaState {
    /// H_s, significant wave height, m.
    pub significant_height_m: f64,
    /// T_z, mean zero-crossing period, s (T_z = T_p / 1.408 for this spectrum).
    pub zero_crossing_period_s: f64,
    /// Direction the waves travel toward, rad in {I} from east, counter-clockwise.
    pub direction_rad: f64,
}

impl SeaState {
    /// The fully developed sea for a wind of `wind_speed_10m_mps` at 10 m, travelling with it.
    ///
    /// Pierson–Moskowitz (1964), as given by Fossen (1994, §3.2) and Perez & Blanke (2002):
    /// H_s = 0.21 U²/g and ω_p = 0.877 g/U with U the wind at 19.5 m, taken from the 10 m wind
    /// by the 1/7 power law (U₁₉.₅ = 1.10 U₁₀). For the PM shape T_z = T_p / 1.408. At the
    /// paper's 15 kn this gives H_s = 1.54 m and T_z = 4.4 s (sea state 3–4, "moderate", which
    /// is what the paper's 4 Beaufort means).
    pub fn fully_developed(wind_speed_10m_mps: f64, direction_rad: f64) -> Self {
        let u195 = wind_speed_10m_mps.max(0.0) * (19.5f64 / 10.0).powf(1.0 / 7.0);
        let hs = 0.21 * u195 * u195 / GRAVITY;
        let tz = if u195 > 0.0 {
            TAU / (0.877 * GRAVITY / u195) / 1.408
        } else {
            0.0
        };
        Self {
            significant_height_m: hs,
            zero_crossing_period_s: tz,
            direction_rad,
        }
    }

    /// Peak frequency of the modified PM spectrum, rad/s: ω_p = (4B/5)^¼.
    pub fn peak_frequency(&self) -> f64 {
        let b = 16.0 * PI.powi(3) / self.zero_crossing_period_s.powi(4);
        (0.8 * b).powf(0.25)
    }
}

/// Modified two-parameter Pierson–Moskowitz spectrum (ITTC), m² s:
/// S(ω) = A ω⁻⁵ exp(−B ω⁻⁴), A = 4π³H_s²/T_z⁴, B = 16π³/T_z⁴. Its zeroth moment is H_s²/16.
pub fn modified_pm_spectrum(omega: f64, sea: &SeaState) -> f64 {
    if omega <= 0.0 || sea.zero_crossing_period_s <= 0.0 {
        return 0.0;
    }
    let tz4 = sea.zero_crossing_period_s.powi(4);
    let a = 4.0 * PI.powi(3) * sea.significant_height_m.powi(2) / tz4;
    let b = 16.0 * PI.powi(3) / tz4;
    a / omega.powi(5) * (-b / omega.powi(4)).exp()
}

/// The wet column of a double cylinder, for depth-averaging the particle kinematics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WetColumn {
    /// R_uc, radius of the upper cylinder, m (Table 1: 2.2).
    pub upper_radius_m: f64,
    /// Wet length of the upper cylinder, H_uc − h of (4), m (1.5056 m for Table 1).
    pub upper_wet_length_m: f64,
    /// R_lc, radius of the lower cylinder, m (Table 1: 3.5).
    pub lower_radius_m: f64,
    /// H_lc, length of the lower cylinder (all of it wet), m (Table 1: 3).
    pub lower_length_m: f64,
}

impl WetColumn {
    /// Volume-weighted mean of e^{kz} over the column (z ≤ 0 below the still surface): the
    /// linear-theory attenuation of the horizontal kinematics, averaged the way the inertia
    /// terms of (5a) integrate them. The drag term uses the same average (documented
    /// simplification: its own weighting is by diameter, and it is quadratic).
    fn attenuation(&self, k: f64) -> f64 {
        let seg = |top: f64, bottom: f64| ((k * top).exp() - (k * bottom).exp()) / k;
        let (w, h) = (self.upper_wet_length_m, self.lower_length_m);
        let (ru2, rl2) = (self.upper_radius_m.powi(2), self.lower_radius_m.powi(2));
        (ru2 * seg(0.0, -w) + rl2 * seg(-w, -w - h)) / (ru2 * w + rl2 * h)
    }
}

/// Horizontal water kinematics at one cylinder in {I}, m/s and m/s².
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WaterKinematics {
    /// Horizontal particle velocity averaged over the wet column, m/s.
    pub velocity: Vector2<f64>,
    /// Horizontal particle acceleration averaged over the wet column, m/s².
    pub acceleration: Vector2<f64>,
}

/// A realisation of the sea: N components at wavenumbers evenly spaced in k (so the spatial
/// phase of every component at one point follows from two complex exponentials by
/// recurrence), ω_n = √(g k_n), amplitudes ζ_n = √(2 S(ω_n) Δω_n), seeded phases.
#[derive(Debug, Clone)]
pub struct WaveField {
    direction: Vector2<f64>,
    k0: f64,
    dk: f64,
    omega: Vec<f64>,
    amplitude: Vec<f64>,
    phase: Vec<f64>,
    /// ω ζ A(k): velocity amplitude at the column.
    vel_amp: Vec<f64>,
    /// ω² ζ A(k): acceleration amplitude at the column.
    acc_amp: Vec<f64>,
}

/// Components are processed in independent blocks of this many (see `kinematics_with`).
const LANES: usize = 4;

impl WaveField {
    /// No waves.
    pub fn calm() -> Self {
        Self {
            direction: Vector2::new(1.0, 0.0),
            k0: 0.0,
            dk: 0.0,
            omega: vec![],
            amplitude: vec![],
            phase: vec![],
            vel_amp: vec![],
            acc_amp: vec![],
        }
    }

    /// Discretises `sea` into `components` over ω ∈ [0.5 ω_p, 3 ω_p] (99 % of the PM energy),
    /// drawing the phases from `rng`.
    pub fn new(sea: SeaState, components: usize, column: &WetColumn, rng: &mut impl Rng) -> Self {
        if components == 0 || sea.significant_height_m <= 0.0 || sea.zero_crossing_period_s <= 0.0 {
            return Self::calm();
        }
        let wp = sea.peak_frequency();
        let (k_lo, k_hi) = ((0.5 * wp).powi(2) / GRAVITY, (3.0 * wp).powi(2) / GRAVITY);
        let dk = (k_hi - k_lo) / components as f64;
        let k0 = k_lo + 0.5 * dk;
        let mut f = Self::calm();
        f.direction = Vector2::new(sea.direction_rad.cos(), sea.direction_rad.sin());
        f.k0 = k0;
        f.dk = dk;
        // Padded with zero-amplitude components to a multiple of LANES, so the kinematics
        // loop runs in whole blocks (no random draw for the padding: the phases of the real
        // components do not depend on it).
        let padded = components.div_ceil(LANES) * LANES;
        for n in 0..padded {
            let k = k0 + n as f64 * dk;
            let w = (GRAVITY * k).sqrt();
            let dw = GRAVITY * dk / (2.0 * w);
            let real = n < components;
            let amp = if real {
                (2.0 * modified_pm_spectrum(w, &sea) * dw).sqrt()
            } else {
                0.0
            };
            let att = column.attenuation(k);
            f.omega.push(w);
            f.amplitude.push(amp);
            f.phase
                .push(if real { rng.random::<f64>() * TAU } else { 0.0 });
            f.vel_amp.push(w * amp * att);
            f.acc_amp.push(w * w * amp * att);
        }
        f
    }

    /// The temporal phasors e^{i(ε_n − ω_n t)} at time t, into `out`.
    pub fn phasors_at(&self, t: f64, out: &mut WavePhasors) {
        out.re.clear();
        out.im.clear();
        for n in 0..self.omega.len() {
            let (s, c) = (self.phase[n] - self.omega[n] * t).sin_cos();
            out.re.push(c);
            out.im.push(s);
        }
    }

    /// The rotation e^{−i ω_n dt} that advances phasors by dt (see [`WavePhasors::advanced`]).
    pub fn rotation(&self, dt: f64) -> WavePhasors {
        let mut r = WavePhasors::default();
        for w in &self.omega {
            let (s, c) = (-w * dt).sin_cos();
            r.re.push(c);
            r.im.push(s);
        }
        r
    }

    /// The spatial factors e^{i k_n d} at point `p` for the first block of LANES components,
    /// and the factor e^{i LANES Δk d} that moves a block to the next.
    ///
    /// They follow by recurrence from e^{i k_0 d} and e^{i Δk d}; walking the components as
    /// LANES interleaved chains keeps the chains independent (one chain of complex products
    /// is latency-bound) and lets the compiler use vector instructions.
    #[inline]
    fn spatial(&self, p: &Vector2<f64>) -> ([f64; LANES], [f64; LANES], (f64, f64)) {
        let d = p.dot(&self.direction);
        let (s0, c0) = (self.k0 * d).sin_cos();
        let (s1, c1) = (self.dk * d).sin_cos();
        let mul = |a: (f64, f64), b: (f64, f64)| (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
        let (mut lr, mut li) = ([0.0; LANES], [0.0; LANES]);
        let mut z = (c0, s0);
        for l in 0..LANES {
            (lr[l], li[l]) = z;
            z = mul(z, (c1, s1));
        }
        let step2 = mul((c1, s1), (c1, s1));
        (lr, li, mul(step2, step2))
    }

    /// Σ_n (a_n cos θ_n, b_n sin θ_n), θ_n = k_n d − ω_n t + ε_n at `p`, the temporal part
    /// from `phasors`.
    #[inline]
    fn sums(&self, phasors: &WavePhasors, p: &Vector2<f64>, a: &[f64], b: &[f64]) -> (f64, f64) {
        let (mut lr, mut li, (sr, si)) = self.spatial(p);
        let (mut sc, mut ss) = ([0.0; LANES], [0.0; LANES]);
        let blocks = phasors
            .re
            .chunks_exact(LANES)
            .zip(phasors.im.chunks_exact(LANES))
            .zip(a.chunks_exact(LANES))
            .zip(b.chunks_exact(LANES));
        for (((tr, ti), a4), b4) in blocks {
            for l in 0..LANES {
                let c = lr[l] * tr[l] - li[l] * ti[l];
                let s = lr[l] * ti[l] + li[l] * tr[l];
                sc[l] += a4[l] * c;
                ss[l] += b4[l] * s;
                let nr = lr[l] * sr - li[l] * si;
                li[l] = lr[l] * si + li[l] * sr;
                lr[l] = nr;
            }
        }
        (sc.iter().sum(), ss.iter().sum())
    }

    /// Surface elevation ζ at point `p` of {I}, (14), at the time of `phasors`.
    pub fn elevation_with(&self, phasors: &WavePhasors, p: &Vector2<f64>) -> f64 {
        self.sums(phasors, p, &self.amplitude, &self.amplitude).0
    }

    /// Column-averaged horizontal water velocity and acceleration at `p`, in {I}, at the time
    /// of `phasors`.
    pub fn kinematics_with(&self, phasors: &WavePhasors, p: &Vector2<f64>) -> WaterKinematics {
        let (u, a) = self.sums(phasors, p, &self.vel_amp, &self.acc_amp);
        WaterKinematics {
            velocity: self.direction * u,
            acceleration: self.direction * a,
        }
    }

    /// Elevation at time t (computes the phasors; for one-off use).
    pub fn elevation(&self, t: f64, p: &Vector2<f64>) -> f64 {
        let mut ph = WavePhasors::default();
        self.phasors_at(t, &mut ph);
        self.elevation_with(&ph, p)
    }

    /// Kinematics at time t (computes the phasors; for one-off use).
    pub fn kinematics(&self, t: f64, p: &Vector2<f64>) -> WaterKinematics {
        let mut ph = WavePhasors::default();
        self.phasors_at(t, &mut ph);
        self.kinematics_with(&ph, p)
    }
}

/// The time-dependent half of every component's phase, e^{i(ε_n − ω_n t)}, computed once per
/// instant and shared by the three cylinders (the integrator needs three instants a step).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WavePhasors {
    re: Vec<f64>,
    im: Vec<f64>,
}

impl WavePhasors {
    /// These phasors advanced by the rotation `by` (from [`WaveField::rotation`]), into `out`.
    pub fn advanced(&self, by: &WavePhasors, out: &mut WavePhasors) {
        // Sized first and zipped, not pushed: the loop then has no capacity checks and
        // vectorises.
        let n = self.re.len();
        out.re.resize(n, 0.0);
        out.im.resize(n, 0.0);
        let ins = self.re.iter().zip(&self.im).zip(by.re.iter().zip(&by.im));
        for ((((a, b), (c, d)), re), im) in ins.zip(&mut out.re).zip(&mut out.im) {
            *re = a * c - b * d;
            *im = a * d + b * c;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::ChaCha8Rng;

    fn column() -> WetColumn {
        WetColumn {
            upper_radius_m: 2.2,
            upper_wet_length_m: 1.5056,
            lower_radius_m: 3.5,
            lower_length_m: 3.0,
        }
    }

    #[test]
    fn analytic_pm_zeroth_moment_is_hs_squared_over_16() {
        let sea = SeaState::fully_developed(15.0 * platform::KNOT_MPS, 0.0);
        let (mut m0, dw) = (0.0, 1e-4);
        let mut w = dw / 2.0;
        while w < 20.0 {
            m0 += modified_pm_spectrum(w, &sea) * dw;
            w += dw;
        }
        assert!((m0 - sea.significant_height_m.powi(2) / 16.0).abs() < 1e-4 * m0);
        assert!(
            (sea.significant_height_m - 1.544).abs() < 0.001,
            "Hs {}",
            sea.significant_height_m
        );
    }

    #[test]
    fn simulated_record_has_the_spectrums_significant_height() {
        // A 3-hour elevation record at one point, sampled at 0.5 s: 4 σ_ζ against H_s, and the
        // mean zero-up-crossing period against T_z.
        let sea = SeaState::fully_developed(15.0 * platform::KNOT_MPS, 0.4);
        let field = WaveField::new(sea, 40, &column(), &mut ChaCha8Rng::seed_from_u64(7));
        let p = Vector2::new(3.0, -2.0);
        let n = 21_600;
        let z: Vec<f64> = (0..n)
            .map(|i| field.elevation(i as f64 * 0.5, &p))
            .collect();
        let mean = z.iter().sum::<f64>() / n as f64;
        let var = z.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
        let hs = 4.0 * var.sqrt();
        let rel = (hs - sea.significant_height_m).abs() / sea.significant_height_m;
        assert!(
            rel < 0.10,
            "Hs simulated {hs:.3} vs spectrum {:.3}",
            sea.significant_height_m
        );
        let up = z.windows(2).filter(|w| w[0] < mean && w[1] >= mean).count();
        let tz = n as f64 * 0.5 / up as f64;
        let rel_t = (tz - sea.zero_crossing_period_s).abs() / sea.zero_crossing_period_s;
        assert!(
            rel_t < 0.10,
            "Tz simulated {tz:.2} vs {:.2}",
            sea.zero_crossing_period_s
        );
    }

    #[test]
    fn recurrence_equals_direct_evaluation() {
        let sea = SeaState::fully_developed(7.0, 1.0);
        let field = WaveField::new(sea, 30, &column(), &mut ChaCha8Rng::seed_from_u64(1));
        let (t, p) = (123.4, Vector2::new(-40.0, 25.0));
        let d = p.dot(&field.direction);
        let direct: f64 = (0..30)
            .map(|n| {
                field.amplitude[n]
                    * ((field.k0 + n as f64 * field.dk) * d - field.omega[n] * t + field.phase[n])
                        .cos()
            })
            .sum();
        assert!((field.elevation(t, &p) - direct).abs() < 1e-12);
    }

    #[test]
    fn deep_water_velocity_and_acceleration_are_consistent() {
        // ∂u/∂t from the field equals the finite difference of its velocity.
        let sea = SeaState::fully_developed(7.0, 0.0);
        let field = WaveField::new(sea, 30, &column(), &mut ChaCha8Rng::seed_from_u64(2));
        let p = Vector2::new(1.0, 2.0);
        let (t, h) = (50.0, 1e-4);
        let fd = (field.kinematics(t + h, &p).velocity - field.kinematics(t - h, &p).velocity)
            / (2.0 * h);
        assert!((fd - field.kinematics(t, &p).acceleration).norm() < 1e-6);
    }

    #[test]
    fn advanced_phasors_equal_phasors_at_the_later_time() {
        let sea = SeaState::fully_developed(7.0, 0.0);
        let field = WaveField::new(sea, 30, &column(), &mut ChaCha8Rng::seed_from_u64(4));
        let (mut a, mut b, mut c) = (
            WavePhasors::default(),
            WavePhasors::default(),
            WavePhasors::default(),
        );
        field.phasors_at(1000.0, &mut a);
        a.advanced(&field.rotation(0.025), &mut b);
        field.phasors_at(1000.025, &mut c);
        for n in 0..30 {
            assert!((b.re[n] - c.re[n]).abs() < 1e-12 && (b.im[n] - c.im[n]).abs() < 1e-12);
        }
    }

    #[test]
    fn different_seeds_give_different_seas() {
        let sea = SeaState::fully_developed(7.0, 0.0);
        let a = WaveField::new(sea, 20, &column(), &mut ChaCha8Rng::seed_from_u64(1));
        let b = WaveField::new(sea, 20, &column(), &mut ChaCha8Rng::seed_from_u64(2));
        let p = Vector2::zeros();
        assert_ne!(a.elevation(10.0, &p), b.elevation(10.0, &p));
    }
}
