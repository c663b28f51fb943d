//! `hil sweep`: §5.1's three sets over a grid of ω_n, each run in-process through the rig,
//! spread over the cores, with the shape checks the paper's Figs. 12–13 suggest.

use std::path::Path;

use crate::scenario::RigScenario as Scenario;
use anyhow::{Context, Result, bail};
use controller::config::EstimatorKind;

use crate::harness::{NoiseOptions, controller_config_for, simulate};
use crate::report::SweepRow;

/// The most ω_n values a grid may have: 1 000 × 3 sets × 900 s is ~15 minutes in one process
/// on two cores (the paper's grid has 10); more is a typo such as `0.01:100:1e-9`.
pub const MAX_GRID_POINTS: usize = 1000;

/// "START:END:STEP" (inclusive) or a comma list.
pub fn parse_grid(s: &str) -> Result<Vec<f64>> {
    let parts: Vec<&str> = s.split(':').collect();
    let v = match parts.as_slice() {
        [a, b, c] => {
            let (a, b, c): (f64, f64, f64) = (a.parse()?, b.parse()?, c.parse()?);
            if !(c > 0.0 && b >= a && a.is_finite() && b.is_finite()) {
                bail!("ω_n grid {s:?}: need START ≤ END and STEP > 0");
            }
            let points = (b - a) / c + 1.0;
            if points > MAX_GRID_POINTS as f64 {
                bail!("ω_n grid {s:?} has {points:.0} points; at most {MAX_GRID_POINTS} are run");
            }
            let n = ((b - a) / c).round() as usize;
            (0..=n)
                .map(|i| ((a + i as f64 * c) * 1e9).round() / 1e9)
                .collect()
        }
        _ => s
            .split(',')
            .map(|x| {
                x.trim()
                    .parse::<f64>()
                    .with_context(|| format!("{x:?} is not a number"))
            })
            .collect::<Result<Vec<_>>>()?,
    };
    if v.len() > MAX_GRID_POINTS {
        bail!(
            "ω_n grid has {} values; at most {MAX_GRID_POINTS} are run",
            v.len()
        );
    }
    if v.is_empty() || v.iter().any(|w| !(w.is_finite() && *w > 0.0)) {
        bail!("ω_n grid {s:?}: every value must be positive");
    }
    Ok(v)
}

/// Runs every (set, ω_n) pair; `progress` is told each completion.
pub fn sweep(
    scenarios: &[(u32, Scenario)],
    grid: &[f64],
    noise: &NoiseOptions,
    estimator: EstimatorKind,
    progress: impl Fn() + Sync,
) -> Result<Vec<SweepRow>> {
    sweep_seeds(
        scenarios,
        grid,
        noise,
        (estimator, controller::config::AllocationKind::Pinv),
        1,
        crate::parallel::cores(),
        progress,
    )
}

/// A sweep's runs, in the order one machine runs them: each set, each ω_n, each seed (the
/// shards of `--shard` are cut from this order).
#[derive(Debug, Clone)]
pub struct Plan<'a> {
    /// (the set, its scenario, ω_n, seed) per run.
    pub runs: Vec<(u32, &'a Scenario, f64, u64)>,
    /// Seeds per (set, ω_n).
    pub seeds: u64,
    /// The controller's estimator and allocation on every run.
    pub controller: (EstimatorKind, controller::config::AllocationKind),
    /// The GPS noise (its seed moved on by each run's seed).
    pub noise: NoiseOptions,
}

/// The runs of [`sweep_seeds`].
pub fn plan<'a>(
    scenarios: &'a [(u32, Scenario)],
    grid: &[f64],
    noise: &NoiseOptions,
    controller: (EstimatorKind, controller::config::AllocationKind),
    seeds: u64,
) -> Result<Plan<'a>> {
    if seeds == 0 || seeds > crate::campaign::MAX_SEEDS {
        bail!("--seeds must be 1 to {}", crate::campaign::MAX_SEEDS);
    }
    let runs = scenarios
        .iter()
        .flat_map(|(k, s)| {
            grid.iter()
                .flat_map(move |&w| (0..seeds).map(move |seed| (*k, s, w, seed)))
        })
        .collect();
    Ok(Plan {
        runs,
        seeds,
        controller,
        noise: noise.clone(),
    })
}

impl Plan<'_> {
    /// Run `i`'s whole summary.
    pub fn run(&self, i: usize) -> Result<crate::summary::RunSummary> {
        let (_, s, w, seed) = self.runs[i];
        let (estimator, allocation) = self.controller;
        let mut sc = crate::campaign::seeded(s, seed);
        sc.omega_n = w;
        let mut cc = controller_config_for(&sc);
        cc.estimator.kind = estimator;
        cc.allocation = allocation;
        let n = NoiseOptions {
            seed: self.noise.seed.wrapping_add(seed),
            ..self.noise.clone()
        };
        Ok(simulate(&sc, cc, &n, None, false)?.run_summary())
    }

    /// The rows from every run's summary, in run order: sorted by set, then ω_n.
    pub fn rows(&self, runs: &[crate::summary::RunSummary]) -> Vec<SweepRow> {
        let seeds = self.seeds as usize;
        let mut rows: Vec<SweepRow> = self
            .runs
            .chunks(seeds)
            .zip(runs.chunks(seeds))
            .map(|(j, r)| SweepRow {
                set: j[0].0,
                run: r[0].clone(),
                seeds: (seeds > 1).then(|| {
                    crate::campaign::CampaignStats::of(
                        j[0].2,
                        self.controller.0.name(),
                        r.iter().map(|x| x.plant.metrics).collect(),
                    )
                }),
            })
            .collect();
        rows.sort_by(|a, b| a.set.cmp(&b.set).then(a.omega_n().total_cmp(&b.omega_n())));
        rows
    }
}

/// [`sweep`] with each pair run over `seeds` seeds (see [`crate::campaign::seeded`]) on
/// `workers` threads: the row's run is seed 0's, and with more than one its `seeds` holds
/// every metric's mean, spread and 95 % interval.
pub fn sweep_seeds(
    scenarios: &[(u32, Scenario)],
    grid: &[f64],
    noise: &NoiseOptions,
    controller: (EstimatorKind, controller::config::AllocationKind),
    seeds: u64,
    workers: usize,
    progress: impl Fn() + Sync,
) -> Result<Vec<SweepRow>> {
    let p = plan(scenarios, grid, noise, controller, seeds)?;
    let runs: Vec<usize> = (0..p.runs.len()).collect();
    let summaries = crate::parallel::map(&runs, workers, |&i| p.run(i), progress)?;
    Ok(p.rows(&summaries))
}

/// The shape checks of the paper's §5.1, per set, as text for the report and the README.
pub fn findings(rows: &[SweepRow]) -> String {
    let mut out = String::new();
    let mut sets: Vec<u32> = rows.iter().map(|r| r.set).collect();
    sets.sort();
    sets.dedup();
    for s in sets {
        let r: Vec<&SweepRow> = rows.iter().filter(|r| r.set == s).collect();
        let at = |w: f64| r.iter().find(|x| (x.omega_n() - w).abs() < 1e-9);
        let rising = r
            .windows(2)
            .filter(|p| p[1].energy_avg_kj() >= p[0].energy_avg_kj())
            .count();
        let best = r.iter().min_by(|a, b| a.pi().total_cmp(&b.pi()));
        let best_e = r
            .iter()
            .min_by(|a, b| a.pos_error_avg_m().total_cmp(&b.pos_error_avg_m()));
        out.push_str(&format!(
            "- set {s}: Ē rises in {rising} of {} steps of ω_n",
            r.len().saturating_sub(1)
        ));
        if let (Some(a), Some(b)) = (at(0.04), at(0.11)) {
            out.push_str(&format!(
                "; Ē(0.04)/Ē(0.11) = {:.2}",
                a.energy_avg_kj() / b.energy_avg_kj()
            ));
        }
        if let (Some(a), Some(b)) = (at(0.02), at(0.04)) {
            out.push_str(&format!(
                "; ē(0.02) = {:.2} m vs ē(0.04) = {:.2} m",
                a.pos_error_avg_m(),
                b.pos_error_avg_m()
            ));
        }
        if let Some(b) = best_e {
            out.push_str(&format!("; ē smallest at ω_n = {:.2}", b.omega_n()));
        }
        if let Some(b) = best {
            out.push_str(&format!(
                "; PI (Ē in kJ) smallest at ω_n = {:.2} (PI = {:.4})",
                b.omega_n(),
                b.pi()
            ));
        }
        out.push('\n');
    }
    out
}

/// Loads `paper-sweep-set{k}.toml` for each requested set.
pub fn load_sets(dir: &Path, sets: &[u32]) -> Result<Vec<(u32, Scenario)>> {
    sets.iter()
        .map(|&k| {
            Ok((
                k,
                Scenario::load(&dir.join(format!("paper-sweep-set{k}.toml")))?,
            ))
        })
        .collect()
}
