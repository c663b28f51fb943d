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
}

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
        Self { sections }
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
}
