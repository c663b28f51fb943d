//! The measurement filter of §6.1: a Butterworth low-pass on x, y and the unwrapped heading,
//! then differentiation for velocity.
//!
//! Design: the analogue Butterworth prototype of order N, bilinear transform with the cutoff
//! pre-warped, realised as second-order sections (and one first-order section for odd N) in
//! transposed direct form II. The filter is designed for the nominal fix rate; the velocity is
//! the backward difference of the filtered value over the actual interval between fix times,
//! (y_k − y_{k−1}) / (t_k − t_{k−1}). A gap resets the difference (see [`Channel::reset`]).

use std::f64::consts::PI;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Section {
    b: [f64; 3],
    a: [f64; 2],
    s: [f64; 2],
}

impl Section {
    fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.s[0];
        self.s[0] = self.b[1] * x - self.a[0] * y + self.s[1];
        self.s[1] = self.b[2] * x - self.a[1] * y;
        y
    }

    /// The state of a section that has seen `v` forever (unit DC gain).
    fn settle(&mut self, v: f64) {
        self.s[1] = (self.b[2] - self.a[1]) * v;
        self.s[0] = (1.0 - self.b[0]) * v;
    }
}

/// A Butterworth low-pass of order 0 (pass-through) to 8.
#[derive(Debug, Clone, PartialEq)]
pub struct Butterworth {
    sections: Vec<Section>,
    order: usize,
    cutoff_hz: f64,
    /// The cutoff asked for, which a redesign for a slower rate may have had to lower.
    design_cutoff_hz: f64,
    sample_rate_hz: f64,
}

/// Highest cutoff a redesign for a measured rate uses, as a fraction of that rate: 0.4, 80 %
/// of the Nyquist frequency, where the prewarped design (tan(0.4π) = 3.1) is still well
/// conditioned. It only binds for a slow receiver under a high ω_n (a 0.5 Hz receiver at
/// ω_n 0.11: asked 0.43 Hz, given 0.2 Hz); the loop's crossover (0.054 Hz there) stays far
/// below it, so its lag at crossover is still a few degrees, where keeping the 5 Hz design
/// at 0.5 Hz would put its cutoff at a tenth of the asked one.
pub const MAX_CUTOFF_PER_SAMPLE_RATE: f64 = 0.4;

impl Butterworth {
    /// A Butterworth of `order` with its cutoff at `cutoff_hz`, for samples at `sample_rate_hz`
    /// (bilinear transform with the cutoff prewarped), as cascaded second-order sections.
    pub fn new(order: usize, cutoff_hz: f64, sample_rate_hz: f64) -> Self {
        let k = (PI * cutoff_hz / sample_rate_hz).tan();
        let mut sections = vec![];
        for i in 0..order / 2 {
            // Pole pair i of the prototype: Q = 1 / (2 sin((2i+1)π / 2N)).
            let q = 1.0 / (2.0 * ((2 * i + 1) as f64 * PI / (2 * order) as f64).sin());
            let norm = 1.0 + k / q + k * k;
            let b0 = k * k / norm;
            sections.push(Section {
                b: [b0, 2.0 * b0, b0],
                a: [2.0 * (k * k - 1.0) / norm, (1.0 - k / q + k * k) / norm],
                s: [0.0; 2],
            });
        }
        if order % 2 == 1 {
            let b0 = k / (1.0 + k);
            sections.push(Section {
                b: [b0, b0, 0.0],
                a: [(k - 1.0) / (k + 1.0), 0.0],
                s: [0.0; 2],
            });
        }
        Self {
            sections,
            order,
            cutoff_hz,
            design_cutoff_hz: cutoff_hz,
            sample_rate_hz,
        }
    }

    /// The cutoff this design has, Hz.
    pub fn cutoff_hz(&self) -> f64 {
        self.cutoff_hz
    }

    /// The same filter designed for samples at `sample_rate_hz`, if that rate changes its
    /// design (None for the pass-through, order 0, which has none): the cutoff asked for is
    /// kept where the new rate's Nyquist frequency allows, and lowered to
    /// [`MAX_CUTOFF_PER_SAMPLE_RATE`] of the rate where it does not (no low-pass exists with its
    /// cutoff at or above Nyquist); back at a faster rate, the asked cutoff returns.
    pub fn for_sample_rate(&self, sample_rate_hz: f64) -> Option<Self> {
        let designable = self.design_cutoff_hz > 0.0 && sample_rate_hz > 0.0;
        (self.order > 0 && designable && sample_rate_hz != self.sample_rate_hz).then(|| {
            let cutoff = self
                .design_cutoff_hz
                .min(MAX_CUTOFF_PER_SAMPLE_RATE * sample_rate_hz);
            Self {
                design_cutoff_hz: self.design_cutoff_hz,
                ..Self::new(self.order, cutoff, sample_rate_hz)
            }
        })
    }

    /// Filters one sample.
    pub fn step(&mut self, x: f64) -> f64 {
        self.sections.iter_mut().fold(x, |v, s| s.step(v))
    }

    /// Sets every section's state as if `v` had always been the input: no start transient.
    pub fn settle(&mut self, v: f64) {
        for s in &mut self.sections {
            s.settle(v);
        }
    }

    /// The sections' delay states, two per section (for the loop analysis).
    pub fn state(&self) -> Vec<f64> {
        self.sections.iter().flat_map(|s| s.s).collect()
    }

    /// Sets the delay states from [`Self::state`]'s layout.
    pub fn set_state(&mut self, v: &[f64]) {
        for (s, pair) in self.sections.iter_mut().zip(v.chunks(2)) {
            s.s = [pair[0], pair[1]];
        }
    }
}

/// One filtered, differentiated channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    filter: Butterworth,
    last: Option<(f64, f64)>,
    rate: f64,
}

impl Channel {
    /// A channel filtering with `filter`, then differencing the filtered values.
    pub fn new(filter: Butterworth) -> Self {
        Self {
            filter,
            last: None,
            rate: 0.0,
        }
    }

    /// Feeds a sample taken at time `t_s`; returns (filtered value, rate).
    pub fn update(&mut self, t_s: f64, x: f64) -> (f64, f64) {
        let y = match self.last {
            None => {
                self.filter.settle(x);
                x
            }
            Some(_) => self.filter.step(x),
        };
        if let Some((t0, y0)) = self.last {
            let dt = t_s - t0;
            if dt > 0.0 {
                self.rate = (y - y0) / dt;
            }
        }
        self.last = Some((t_s, y));
        (y, self.rate)
    }

    /// The channel's filter designed for samples at `sample_rate_hz` (see
    /// [`Butterworth::for_sample_rate`]); the history is forgotten as after a gap. Returns
    /// whether the design changed.
    pub fn follow_sample_rate(&mut self, sample_rate_hz: f64) -> bool {
        match self.filter.for_sample_rate(sample_rate_hz) {
            Some(f) => {
                self.filter = f;
                self.reset();
                true
            }
            None => false,
        }
    }

    /// After a gap: the filter restarts settled at the next sample, and the rate keeps its last
    /// estimate until a new difference exists (no jump of the derivative term to zero).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// The last rate estimate (the backward difference of the filtered values).
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// The filter's delay states, then the last filtered value (for the loop analysis).
    pub fn state(&self) -> Vec<f64> {
        let mut v = self.filter.state();
        v.push(self.last.map_or(0.0, |l| l.1));
        v
    }

    /// Sets [`Self::state`]'s layout, as if the last sample came at `t_s`.
    pub fn set_state(&mut self, v: &[f64], t_s: f64) {
        let (filter, last) = v.split_at(v.len() - 1);
        self.filter.set_state(filter);
        self.last = Some((t_s, last[0]));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steady-state amplitude gain at f, by correlating the output with sin and cos over
    /// whole periods (a peak pick would miss the crest between 5 Hz samples).
    fn gain_at(order: usize, fc: f64, f: f64) -> f64 {
        let fs = 5.0;
        let mut b = Butterworth::new(order, fc, fs);
        let settle = (200.0 / fc * fs) as usize;
        let n = (100.0 / f * fs).round() as usize;
        let (mut s, mut c) = (0.0, 0.0);
        for i in 0..settle + n {
            let w = 2.0 * PI * f * i as f64 / fs;
            let y = b.step(w.sin());
            if i >= settle {
                s += y * w.sin();
                c += y * w.cos();
            }
        }
        2.0 * (s * s + c * c).sqrt() / n as f64
    }

    #[test]
    fn minus_3_db_at_the_cutoff_for_several_orders() {
        for order in [1, 2, 3, 4] {
            for fc in [0.05, 0.2, 1.0] {
                let g = gain_at(order, fc, fc);
                assert!(
                    (g - std::f64::consts::FRAC_1_SQRT_2).abs() < 0.01,
                    "order {order} fc {fc}: gain {g}"
                );
            }
        }
        // And it is a low-pass: unity well below, strong attenuation well above.
        assert!((gain_at(2, 0.1, 0.005) - 1.0).abs() < 0.01);
        assert!(gain_at(2, 0.1, 1.0) < 0.02);
    }

    #[test]
    fn settled_filter_holds_a_constant_and_tracks_a_ramp_rate() {
        let mut c = Channel::new(Butterworth::new(2, 0.05, 5.0));
        for i in 0..10 {
            let (y, r) = c.update(i as f64 * 0.2, 123.0);
            assert!((y - 123.0).abs() < 1e-9 && r.abs() < 1e-9);
        }
        let mut c = Channel::new(Butterworth::new(2, 0.05, 5.0));
        let mut r = 0.0;
        for i in 0..2000 {
            r = c.update(i as f64 * 0.2, 0.3 * i as f64 * 0.2).1;
        }
        assert!((r - 0.3).abs() < 1e-6, "ramp rate {r}");
    }

    #[test]
    fn a_filter_redesigned_for_a_slower_rate_keeps_its_cutoff() {
        let b = Butterworth::new(2, 0.05, 5.0);
        let slow = b
            .for_sample_rate(1.0)
            .expect("0.05 Hz lies below 1 Hz's Nyquist");
        assert_eq!(slow, Butterworth::new(2, 0.05, 1.0));
        // At 1 Hz, the 5 Hz design would cut off at 0.01 Hz; the redesign at 0.05 Hz.
        let gain = |mut f: Butterworth, fs: f64| {
            let (mut s, mut c) = (0.0, 0.0);
            let n = 4000;
            for i in 0..2 * n {
                let w = 2.0 * PI * 0.05 * i as f64 / fs;
                let y = f.step(w.sin());
                if i >= n {
                    s += y * w.sin();
                    c += y * w.cos();
                }
            }
            2.0 * (s * s + c * c).sqrt() / n as f64
        };
        assert!((gain(slow, 1.0) - std::f64::consts::FRAC_1_SQRT_2).abs() < 0.02);
        assert!(gain(b.clone(), 1.0) < 0.2);
        // No design for the pass-through, nor for the same rate.
        assert_eq!(Butterworth::new(0, 1.0, 5.0).for_sample_rate(1.0), None);
        assert_eq!(b.for_sample_rate(5.0), None);
    }

    #[test]
    fn a_rate_too_slow_for_the_cutoff_lowers_it_below_nyquist_and_a_faster_one_restores_it() {
        // 0.43 Hz asked (ω_n 0.11 at 8 ω_c), a 0.5 Hz receiver: Nyquist 0.25 Hz.
        let b = Butterworth::new(2, 0.43, 5.0);
        let slow = b
            .for_sample_rate(0.5)
            .expect("a design exists below Nyquist");
        assert!((slow.cutoff_hz() - MAX_CUTOFF_PER_SAMPLE_RATE * 0.5).abs() < 1e-12);
        assert!(
            slow.sections
                .iter()
                .all(|s| s.b.iter().chain(&s.a).all(|v| v.is_finite()))
        );
        let mut f = slow.clone();
        f.settle(2.0);
        assert!(
            (f.step(2.0) - 2.0).abs() < 1e-9,
            "unit DC gain at the lowered cutoff"
        );
        let back = slow.for_sample_rate(5.0).expect("5 Hz differs from 0.5 Hz");
        assert_eq!(back.cutoff_hz(), 0.43);
        assert_eq!(back, b);
    }
}
