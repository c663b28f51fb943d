//! `hil campaign`: one scenario over N seeds (and, optionally, a grid of ω_n and estimators),
//! in process and over the cores, each metric reported with its mean, standard deviation and
//! 95 % confidence interval of the mean. Seed k of a campaign moves both the scenario's
//! `seed` (the GPS noise's start in the recording, the faults) and its disturbance seed (the
//! realisation of current, wind and waves) on by k, so run k is another sea and another stretch
//! of the recording; run 0 is the scenario itself.

use anyhow::{Result, bail};
use serde::Serialize;

use controller::config::EstimatorKind;
use plant::metrics::MetricSummary;

use crate::harness::{NoiseOptions, controller_config_for, simulate};
use crate::scenario::RigScenario as Scenario;

/// The most seeds a campaign runs: 10 000 × 3600 s is about an hour on two cores; more is a
/// typo.
pub const MAX_SEEDS: u64 = 10_000;

/// One metric over the runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    /// The mean over the runs.
    pub mean: f64,
    /// Sample standard deviation (n − 1); 0 for one run.
    pub std: f64,
    /// mean ∓ t₀.₉₇₅,ₙ₋₁ · std / √n (Student's t: the runs are few and their spread unknown);
    /// the mean itself for one run.
    pub ci95_low: f64,
    /// See `ci95_low`.
    pub ci95_high: f64,
}

/// Student's t₀.₉₇₅ for `df` degrees of freedom: the table to 30, then 1.96 + 2.5/df
/// (within 0.002 of the true quantile from 31 on).
pub fn t975(df: u64) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::NAN,
        1..=30 => T[(df - 1) as usize],
        _ => 1.96 + 2.5 / df as f64,
    }
}

impl Stat {
    /// The statistics of `values` (one per run; not empty).
    pub fn of(values: &[f64]) -> Self {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        if values.len() < 2 {
            return Self {
                mean,
                std: 0.0,
                ci95_low: mean,
                ci95_high: mean,
            };
        }
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
        let std = var.sqrt();
        let half = t975(values.len() as u64 - 1) * std / n.sqrt();
        Self {
            mean,
            std,
            ci95_low: mean - half,
            ci95_high: mean + half,
        }
    }
}

/// A campaign's (or one group's) figures.
#[derive(Debug, Clone, Serialize)]
pub struct CampaignStats {
    /// How many runs.
    pub runs: usize,
    /// The group's controller ω_n, rad/s.
    pub omega_n: f64,
    /// The group's estimator (`kalman`, `butterworth`, `none`).
    pub estimator: &'static str,
    /// ē, the mean position error, m (the paper's (33)).
    pub pos_error_avg_m: Stat,
    /// Ē, the mean jet energy, kJ.
    pub energy_avg_kj: Stat,
    /// The performance index PI, as the plant's metrics compute it.
    pub pi: Stat,
    /// The largest position error over the run's second half, m.
    pub max_pos_error_second_half_m: Stat,
    /// The largest heading error over the run's second half, °.
    pub max_heading_error_second_half_deg: Stat,
    /// The jets' thrust standard deviation, N (how busy the jets are).
    pub jet_thrust_std_n: Stat,
    /// The azimuth drives' travel, degrees per hour (the mean over the jets).
    pub azimuth_travel_deg_per_h: Stat,
    /// The azimuth drives' reversals per hour (the mean over the jets).
    pub azimuth_reversals_per_h: Stat,
    /// Runs that settled for good (within 5 m and ±10° to their end).
    pub settled: usize,
    /// The runs' own figures, in seed order (for the histograms; not in the JSON).
    #[serde(skip)]
    pub per_run: Vec<MetricSummary>,
}

impl CampaignStats {
    /// The figures of one group's runs (in seed order).
    pub fn of(omega_n: f64, estimator: &'static str, runs: Vec<MetricSummary>) -> Self {
        let stat =
            |f: &dyn Fn(&MetricSummary) -> f64| Stat::of(&runs.iter().map(f).collect::<Vec<f64>>());
        Self {
            runs: runs.len(),
            omega_n,
            estimator,
            pos_error_avg_m: stat(&|m| m.pos_error_avg_m),
            energy_avg_kj: stat(&|m| m.energy_avg_kj),
            pi: stat(&|m| m.pi),
            max_pos_error_second_half_m: stat(&|m| m.max_pos_error_second_half_m),
            max_heading_error_second_half_deg: stat(&|m| m.max_heading_error_second_half_deg),
            jet_thrust_std_n: stat(&|m| m.jet_thrust_std_n),
            azimuth_travel_deg_per_h: stat(&|m| m.azimuth_travel_deg_per_h),
            azimuth_reversals_per_h: stat(&|m| m.azimuth_reversals_per_h),
            settled: runs.iter().filter(|m| m.settle_s.is_some()).count(),
            per_run: runs,
        }
    }
}

/// Seed k's scenario (see the module's doc).
pub fn seeded(s: &Scenario, k: u64) -> Scenario {
    let mut s = s.clone();
    let d = s.plant.disturbance_seed.unwrap_or(s.plant.seed);
    s.plant.seed = s.plant.seed.wrapping_add(k);
    s.plant.disturbance_seed = Some(d.wrapping_add(k));
    s
}

/// A campaign's runs, in the order one machine runs them: group g's seed k is run
/// g · seeds + k (the shards of `--shard` are cut from this order).
#[derive(Debug, Clone)]
pub struct Plan {
    /// Each group's (ω_n, estimator).
    pub groups: Vec<(f64, EstimatorKind)>,
    /// Runs per group.
    pub seeds: u64,
    /// The allocation of every run (None: the controller's).
    pub allocation: Option<controller::config::AllocationKind>,
}

/// The runs of `seeds` seeds of `scenario` for each (ω_n, estimator) of the grid (the
/// scenario's ω_n and the controller's default estimator when a list is empty).
pub fn plan(
    scenario: &Scenario,
    seeds: u64,
    omegas: &[f64],
    estimators: &[EstimatorKind],
) -> Result<Plan> {
    if seeds == 0 || seeds > MAX_SEEDS {
        bail!("--seeds must be 1 to {MAX_SEEDS}, got {seeds}");
    }
    let omegas = if omegas.is_empty() {
        vec![scenario.omega_n]
    } else {
        omegas.to_vec()
    };
    let default_estimator = controller_config_for(scenario).estimator.kind;
    let estimators = if estimators.is_empty() {
        vec![default_estimator]
    } else {
        estimators.to_vec()
    };
    let groups = omegas
        .iter()
        .flat_map(|&w| estimators.iter().map(move |&e| (w, e)))
        .collect();
    Ok(Plan {
        groups,
        seeds,
        allocation: None,
    })
}

impl Plan {
    /// How many runs.
    pub fn runs(&self) -> usize {
        self.groups.len() * self.seeds as usize
    }

    /// Run `i` with `noise` (its seed replaced by the run's).
    pub fn run(
        &self,
        scenario: &Scenario,
        noise: &NoiseOptions,
        i: usize,
    ) -> Result<MetricSummary> {
        let (g, k) = (i / self.seeds as usize, i as u64 % self.seeds);
        let (w, e) = self.groups[g];
        let mut s = seeded(scenario, k);
        s.omega_n = w;
        let mut c = controller_config_for(&s);
        c.estimator.kind = e;
        if let Some(a) = self.allocation {
            c.allocation = a;
        }
        let n = NoiseOptions {
            seed: s.plant.seed,
            ..noise.clone()
        };
        Ok(simulate(&s, c, &n, None, false)?.summary.metrics)
    }

    /// The groups' figures from every run's metrics, in run order.
    pub fn stats(&self, metrics: &[MetricSummary]) -> Vec<CampaignStats> {
        let seeds = self.seeds as usize;
        self.groups
            .iter()
            .enumerate()
            .map(|(g, &(w, e))| {
                CampaignStats::of(w, e.name(), metrics[g * seeds..(g + 1) * seeds].to_vec())
            })
            .collect()
    }
}

/// Runs `seeds` seeds of `scenario` for each (ω_n, estimator) of the grid (see [`plan`]), with
/// `noise` (its seed replaced by each run's), on `workers` threads.
pub fn campaign(
    scenario: &Scenario,
    seeds: u64,
    omegas: &[f64],
    estimators: &[EstimatorKind],
    noise: &NoiseOptions,
    workers: usize,
    progress: impl Fn() + Sync,
) -> Result<Vec<CampaignStats>> {
    let p = plan(scenario, seeds, omegas, estimators)?;
    let runs: Vec<usize> = (0..p.runs()).collect();
    let metrics = crate::parallel::map(&runs, workers, |&i| p.run(scenario, noise, i), progress)?;
    Ok(p.stats(&metrics))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interval_is_students_and_shrinks_as_root_n() {
        // 2, 4, 4, 4, 5, 5, 7, 9: mean 5, sample std √(32/7).
        let s = Stat::of(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
        assert_eq!(s.mean, 5.0);
        assert!((s.std - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        let half = 2.365 * s.std / 8f64.sqrt();
        assert!(
            (s.ci95_high - 5.0 - half).abs() < 1e-12 && (5.0 - s.ci95_low - half).abs() < 1e-12
        );
        let one = Stat::of(&[3.0]);
        assert_eq!((one.std, one.ci95_low, one.ci95_high), (0.0, 3.0, 3.0));
        // The tail of the table meets the approximation.
        assert!((t975(30) - (1.96 + 2.5 / 30.0)).abs() < 0.01);
        assert!((t975(120) - 1.980).abs() < 0.002);
    }
}
