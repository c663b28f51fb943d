//! The paper's metrics (25)–(26) and the station-keeping figures, accumulated row by row in
//! O(1) memory.
//!
//! Units: Ē in kJ (the mean over the three jets of ∫|p_i| dt, p_i the engine's input power
//! T_eng ω), ē in m, PI = Ē/2·10⁵ + ē/8 with Ē in kJ (the only unit in which the paper's two
//! terms are of comparable size; DESIGN.md). Station keeping: within 5 m of the target and
//! ±10° of its heading; `settle_s` is the first time after which the platform stays inside.

use serde::Serialize;

use platform::wrap_pi;

use crate::truth::TruthRow;

/// Station keeping's position bound, m: within 5 m of the target (the paper's §5).
pub const STATION_RADIUS_M: f64 = 5.0;
/// Station keeping's heading bound, degrees: within ±10° of the target heading (the paper's §5).
pub const STATION_HEADING_DEG: f64 = 10.0;

/// `x` to three significant digits, as a plain number (no exponent): 193053.4 → "193000".
pub fn significant3(x: f64) -> String {
    if !x.is_finite() {
        return "—".into();
    }
    if x == 0.0 {
        return "0".into();
    }
    let digits = x.abs().log10().floor() as i32;
    let decimals = (2 - digits).max(0) as usize;
    let scale = 10f64.powi(digits - 2);
    let rounded = (x / scale).round() * scale;
    format!("{rounded:.decimals$}")
}

/// A reversal of an azimuth drive: the direction of turning changes after at least this much
/// turning the other way, degrees. 1°: the azimuth limit turns a jet 9.6° in one 0.2 s fix
/// interval, so a drive that reverses for a tenth of a fix's reach counts, and a jitter of a few
/// tenths of a degree does not.
pub const REVERSAL_HYSTERESIS_DEG: f64 = 1.0;

/// One azimuth drive's wear so far: its unwrapped travel and its reversals (a zigzag with
/// [`REVERSAL_HYSTERESIS_DEG`] of hysteresis).
#[derive(Debug, Clone, Copy, Default)]
struct AzimuthWear {
    /// The last azimuth seen, rad (None before the first row).
    last: Option<f64>,
    /// The azimuth unwrapped from the first row on, rad.
    unwrapped: f64,
    /// The extreme reached in the current direction (unwrapped), rad.
    extreme: f64,
    /// The current direction of turning: +1, −1, or 0 before the first turn past the
    /// hysteresis.
    direction: i8,
    /// ∫|φ̇| dt, rad.
    travel_rad: f64,
    /// Direction changes.
    reversals: u64,
}

impl AzimuthWear {
    fn record(&mut self, azimuth_rad: f64) {
        let Some(last) = self.last.replace(azimuth_rad) else {
            return;
        };
        let d = wrap_pi(azimuth_rad - last);
        self.travel_rad += d.abs();
        self.unwrapped += d;
        let h = REVERSAL_HYSTERESIS_DEG.to_radians();
        let u = self.unwrapped;
        match self.direction {
            0 if (u - self.extreme).abs() >= h => {
                self.direction = if u > self.extreme { 1 } else { -1 };
                self.extreme = u;
            }
            0 => {}
            1 if u > self.extreme => self.extreme = u,
            -1 if u < self.extreme => self.extreme = u,
            dir => {
                if (u - self.extreme).abs() >= h {
                    self.reversals += 1;
                    self.direction = -dir;
                    self.extreme = u;
                }
            }
        }
    }
}

/// The metrics of one run, accumulated from its truth rows: the position error's integral for
/// ē and the jets' energies for Ē (25), when the platform last left the station, and the
/// second half's maxima and thrust statistics.
#[derive(Debug, Clone)]
pub struct Metrics {
    target: (f64, f64, f64),
    step_s: f64,
    error_integral: f64,
    duration: f64,
    outside_until: Option<f64>,
    inside_since_last_exit: bool,
    max_pos_after: f64,
    max_heading_after_deg: f64,
    second_half_from_s: f64,
    max_pos_second_half: f64,
    max_heading_second_half_deg: f64,
    energy_kj: [f64; 3],
    /// Welford's running (count, mean, M2) of each jet's applied thrust in the second half.
    thrust_second_half: [(f64, f64, f64); 3],
    /// The largest distance from the target so far, m, and when, s.
    max_pos: (f64, f64),
    /// Each jet's azimuth drive.
    azimuth_wear: [AzimuthWear; 3],
}

/// The end-of-run figures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct MetricSummary {
    /// Ē of (25): the mean over the three jets of ∫|p_i| dt, kJ.
    pub energy_avg_kj: f64,
    /// ē of (25): the time average of the distance from the target position, m.
    pub pos_error_avg_m: f64,
    /// PI of (26) = Ē/2·10⁵ + ē/8, with Ē in kJ and ē in m.
    pub pi: f64,
    /// None when the run ends outside the station.
    pub settle_s: Option<f64>,
    /// Largest distance from the target after `settle_s`, m; None when not settled.
    pub max_pos_error_after_settle_m: Option<f64>,
    /// Largest heading error after `settle_s`, degrees; None when not settled.
    pub max_heading_error_after_settle_deg: Option<f64>,
    /// Over the second half of the run: the steady state, which `…_after_settle` is not
    /// (it starts at the moment the platform crosses 5 m inward, so it is ≈ 5 m by design).
    pub max_pos_error_second_half_m: f64,
    /// Largest heading error over the second half of the run, degrees.
    pub max_heading_error_second_half_deg: f64,
    /// The mean over the three jets of the standard deviation of the thrust they developed
    /// in the second half, N: how busy the jets are holding station (noise and waves chased).
    pub jet_thrust_std_n: f64,
    /// The largest distance from the target over the whole run, m: a start's transient
    /// excursion (Fig. 14's), where the start's own distance is the floor.
    #[serde(default)]
    pub max_pos_error_m: f64,
    /// When that distance was reached, s.
    #[serde(default)]
    pub max_pos_error_at_s: f64,
    /// The azimuth drives' travel, degrees per hour of the run, the mean over the jets: how
    /// much the jets turn (wear, and the waves chased).
    #[serde(default)]
    pub azimuth_travel_deg_per_h: f64,
    /// The same per jet A, B, C.
    #[serde(default)]
    pub azimuth_travel_deg_per_h_per_jet: [f64; 3],
    /// Reversals of the azimuth drives' direction (past 1° of hysteresis) per hour, the mean
    /// over the jets.
    #[serde(default)]
    pub azimuth_reversals_per_h: f64,
}

impl Metrics {
    /// `duration_s` sets where the second half starts.
    pub fn new(
        target_x: f64,
        target_y: f64,
        target_psi_rad: f64,
        step_s: f64,
        duration_s: f64,
    ) -> Self {
        Self {
            target: (target_x, target_y, target_psi_rad),
            step_s,
            error_integral: 0.0,
            duration: 0.0,
            outside_until: None,
            inside_since_last_exit: false,
            max_pos_after: 0.0,
            max_heading_after_deg: 0.0,
            second_half_from_s: duration_s / 2.0,
            max_pos_second_half: 0.0,
            max_heading_second_half_deg: 0.0,
            energy_kj: [0.0; 3],
            thrust_second_half: [(0.0, 0.0, 0.0); 3],
            max_pos: (0.0, 0.0),
            azimuth_wear: [AzimuthWear::default(); 3],
        }
    }

    /// A row of the truth record, one per step (the row at the step's start).
    pub fn record(&mut self, row: &TruthRow) {
        let (tx, ty, tpsi) = self.target;
        let pos = (tx - row.x_m).hypot(ty - row.y_m);
        if pos > self.max_pos.0 {
            self.max_pos = (pos, row.t_s);
        }
        let head = wrap_pi(tpsi - row.psi_rad).to_degrees().abs();
        self.error_integral += pos * self.step_s;
        self.duration = row.t_s + self.step_s;
        if pos > STATION_RADIUS_M || head > STATION_HEADING_DEG {
            self.outside_until = Some(row.t_s + self.step_s);
            self.inside_since_last_exit = false;
            self.max_pos_after = 0.0;
            self.max_heading_after_deg = 0.0;
        } else {
            self.inside_since_last_exit = true;
            self.max_pos_after = self.max_pos_after.max(pos);
            self.max_heading_after_deg = self.max_heading_after_deg.max(head);
        }
        if row.t_s >= self.second_half_from_s {
            self.max_pos_second_half = self.max_pos_second_half.max(pos);
            self.max_heading_second_half_deg = self.max_heading_second_half_deg.max(head);
            for (acc, jet) in self.thrust_second_half.iter_mut().zip(&row.jets) {
                let (n, mean, m2) = acc;
                *n += 1.0;
                let d = jet.thrust_n - *mean;
                *mean += d / *n;
                *m2 += d * (jet.thrust_n - *mean);
            }
        }
        self.energy_kj = row.jets.map(|j| j.energy_kj);
        for (w, jet) in self.azimuth_wear.iter_mut().zip(&row.jets) {
            w.record(jet.azimuth_rad);
        }
    }

    /// The figures so far (the end-of-run ones once the last row is recorded).
    pub fn summary(&self) -> MetricSummary {
        let energy_avg_kj = self.energy_kj.iter().sum::<f64>() / 3.0;
        let pos_error_avg_m = if self.duration > 0.0 {
            self.error_integral / self.duration
        } else {
            0.0
        };
        let settled = self.inside_since_last_exit;
        let per_hour = if self.duration > 0.0 {
            3600.0 / self.duration
        } else {
            0.0
        };
        let per_jet = self
            .azimuth_wear
            .map(|w| w.travel_rad.to_degrees() * per_hour);
        MetricSummary {
            energy_avg_kj,
            pos_error_avg_m,
            pi: energy_avg_kj / 2e5 + pos_error_avg_m / 8.0,
            settle_s: settled.then(|| self.outside_until.unwrap_or(0.0)),
            max_pos_error_after_settle_m: settled.then_some(self.max_pos_after),
            max_heading_error_after_settle_deg: settled.then_some(self.max_heading_after_deg),
            max_pos_error_second_half_m: self.max_pos_second_half,
            max_heading_error_second_half_deg: self.max_heading_second_half_deg,
            max_pos_error_m: self.max_pos.0,
            max_pos_error_at_s: self.max_pos.1,
            azimuth_travel_deg_per_h: per_jet.iter().sum::<f64>() / 3.0,
            azimuth_travel_deg_per_h_per_jet: per_jet,
            azimuth_reversals_per_h: self
                .azimuth_wear
                .iter()
                .map(|w| w.reversals as f64 * per_hour)
                .sum::<f64>()
                / 3.0,
            jet_thrust_std_n: self
                .thrust_second_half
                .iter()
                .map(|&(n, _, m2)| if n > 1.0 { (m2 / n).sqrt() } else { 0.0 })
                .sum::<f64>()
                / 3.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t: f64, x: f64, psi_deg: f64, e: f64) -> TruthRow {
        let mut r = TruthRow {
            t_s: t,
            x_m: x,
            psi_rad: psi_deg.to_radians(),
            ..Default::default()
        };
        for j in &mut r.jets {
            j.energy_kj = e;
        }
        r
    }

    #[test]
    fn settle_is_after_the_last_excursion_and_maxima_count_only_after_it() {
        let mut m = Metrics::new(0.0, 0.0, 0.0, 1.0, 5.0);
        for (t, x, psi) in [
            (0.0, 8.0, 0.0),
            (1.0, 4.0, 0.0),
            (2.0, 3.0, 12.0),
            (3.0, 2.0, 3.0),
            (4.0, 1.0, -4.0),
        ] {
            m.record(&row(t, x, psi, 10.0 * t));
        }
        let s = m.summary();
        assert_eq!(s.settle_s, Some(3.0));
        assert_eq!(s.max_pos_error_after_settle_m, Some(2.0));
        assert!((s.max_heading_error_after_settle_deg.unwrap() - 4.0).abs() < 1e-9);
        assert!((s.pos_error_avg_m - 18.0 / 5.0).abs() < 1e-12);
        assert!((s.energy_avg_kj - 40.0).abs() < 1e-12);
        assert!((s.pi - (40.0 / 2e5 + 3.6 / 8.0)).abs() < 1e-12);
    }

    #[test]
    fn thrust_spread_is_over_the_second_half_only() {
        let mut m = Metrics::new(0.0, 0.0, 0.0, 1.0, 4.0);
        for (t, f) in [(0.0, 9000.0), (1.0, -9000.0), (2.0, 1000.0), (3.0, 3000.0)] {
            let mut r = row(t, 0.0, 0.0, 0.0);
            for j in &mut r.jets {
                j.thrust_n = f;
            }
            m.record(&r);
        }
        // Second half: 1000 and 3000 on every jet, population σ = 1000.
        assert!((m.summary().jet_thrust_std_n - 1000.0).abs() < 1e-9);
    }

    #[test]
    fn ending_outside_means_not_settled() {
        let mut m = Metrics::new(0.0, 0.0, 0.0, 1.0, 5.0);
        m.record(&row(0.0, 1.0, 0.0, 0.0));
        m.record(&row(1.0, 9.0, 0.0, 0.0));
        assert_eq!(m.summary().settle_s, None);
    }

    #[test]
    fn azimuth_travel_is_unwrapped_and_reversals_need_the_hysteresis() {
        // 3600 rows of 1 s: jet A sweeps +10° a row through ±180° for 100 rows, back 100, …;
        // jet B jitters ±0.4° (below the hysteresis); jet C holds still.
        let mut m = Metrics::new(0.0, 0.0, 0.0, 1.0, 3600.0);
        let mut a = 170.0f64;
        for k in 0..3600 {
            let leg = (k / 100) % 2;
            if k > 0 {
                a += if leg == 0 { 10.0 } else { -10.0 };
            }
            let mut r = row(f64::from(k), 0.0, 0.0, 0.0);
            r.jets[0].azimuth_rad = wrap_pi(a.to_radians());
            r.jets[1].azimuth_rad = if k % 2 == 0 { 0.4f64 } else { -0.4 }.to_radians();
            m.record(&r);
        }
        let s = m.summary();
        let [ta, tb, tc] = s.azimuth_travel_deg_per_h_per_jet;
        assert!((ta - 35_990.0).abs() < 1e-6, "{ta}");
        assert!((tb - 0.8 * 3599.0).abs() < 1e-6, "{tb}");
        assert_eq!(tc, 0.0);
        assert!((s.azimuth_travel_deg_per_h - (ta + tb) / 3.0).abs() < 1e-9);
        // A: 35 turnarounds (every 100 rows after the first leg); B: none, under 1°.
        assert!(
            (s.azimuth_reversals_per_h - 35.0 / 3.0).abs() < 1e-9,
            "{}",
            s.azimuth_reversals_per_h
        );
    }
}
