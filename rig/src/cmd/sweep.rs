//! `hil sweep`: §5.1's sets over a grid of ω_n, in process and in parallel.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use controller::config::{AllocationKind, EstimatorKind};

use super::progress::RunnerArgs;
use super::shards::{Runs, ShardArgs, Source};
use super::{NoiseChoice, OutputArgs, VerdictArgs, outln};
use crate::harness::{NoiseOptions, fixtures_dir};
use crate::report::sweep_report;
use crate::sweep::{findings, load_sets, parse_grid};

/// `hil sweep`'s options.
#[derive(Args, Debug)]
pub struct SweepArgs {
    /// Which of §5.1's sets (fixtures/scenarios/paper-sweep-setN.toml).
    #[arg(long, default_value = "1,2,3", value_delimiter = ',')]
    pub sets: Vec<u32>,
    /// ω_n values: START:END:STEP (inclusive) or a comma list.
    #[arg(long, default_value = "0.02:0.11:0.01")]
    pub omega_n: String,
    /// GPS noise recording for every run, or "none" (the default, as the paper's §5.1).
    #[arg(long, default_value = "none")]
    pub noise: NoiseChoice,
    /// The controller's estimator. Default none: exact fixes, differenced, as §5's
    /// noise-free simulations were run.
    #[arg(long, default_value = "none")]
    pub estimator: EstimatorKind,
    /// Keep the sets' current and wind but no waves: the control experiment that shows what
    /// the waves cost at each ω_n.
    #[arg(long)]
    pub no_waves: bool,
    /// Directory holding the set scenarios.
    #[arg(long)]
    pub scenarios: Option<PathBuf>,
    /// The controller's allocation: pinv (the default) or qp.
    #[arg(long, default_value = "pinv")]
    pub allocation: AllocationKind,
    /// Each (set, ω_n) over this many seeds (each another sea, and noise stretch): the rows
    /// gain `seeds` (every metric's mean, spread and 95 % interval) and the figures draw the
    /// means with their intervals.
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// `--report` and `--json`.
    #[command(flatten)]
    pub output: OutputArgs,
    /// `--accept` (judged on each row's run summary) and `--junit` (a suite per row). A set's
    /// own `[acceptance]` is not read: the sets are the paper's, their criteria the user's.
    #[command(flatten)]
    pub verdict: VerdictArgs,
    /// `--jobs` and `--progress`.
    #[command(flatten)]
    pub runner: RunnerArgs,
    /// `--shard` and `--part`.
    #[command(flatten)]
    pub shard: ShardArgs,
}

/// `hil sweep`.
pub fn run(a: &SweepArgs) -> Result<()> {
    run_from(a, &Source::of(&a.shard))
}

/// `hil sweep` with its runs from `source` (`hil merge` gives the parts).
pub fn run_from(a: &SweepArgs, source: &Source) -> Result<()> {
    if !source.is_shard() {
        a.verdict.check()?;
    }
    let criteria = a.verdict.criteria(&[])?;
    crate::acceptance::under(!criteria.is_empty(), || run_judged(a, &criteria, source))
}

fn run_judged(
    a: &SweepArgs,
    criteria: &[crate::acceptance::Criterion],
    source: &Source,
) -> Result<()> {
    let grid = parse_grid(&a.omega_n)?;
    if !source.is_shard() {
        a.output.check()?;
    }
    let dir = a
        .scenarios
        .clone()
        .unwrap_or_else(|| fixtures_dir().join("scenarios"));
    let mut sets = load_sets(&dir, &a.sets)?;
    if a.no_waves {
        for (_, s) in &mut sets {
            let mut e = s.environment();
            e.wave_components = 0;
            s.environment = Some(e);
        }
    }
    let noise = NoiseOptions {
        noise: NoiseChoice::recording(Some(&a.noise)),
        ..NoiseOptions::none()
    };
    let plan = crate::sweep::plan(&sets, &grid, &noise, (a.estimator, a.allocation), a.seeds)?;
    let mut files: Vec<_> = a
        .sets
        .iter()
        .map(|k| dir.join(format!("paper-sweep-set{k}.toml")))
        .collect();
    files.extend(noise.noise.clone());
    let exec = Runs {
        command: "sweep",
        unit: "runs",
        runner: &a.runner,
        source,
        files,
    };
    let Some((runs, wall_s)) = exec.execute(plan.runs.len(), |i| plan.run(i))? else {
        return Ok(());
    };
    let rows = plan.rows(&runs);
    let judged = rows
        .iter()
        .map(|r| {
            let name = format!("set {} ω_n {:.3}", r.set, r.omega_n());
            Ok((name, serde_json::to_value(&r.run)?, r.run.plant.wall_s))
        })
        .collect::<Result<Vec<_>>>()?;
    let suites = a.verdict.judge_many("hil sweep", criteria, judged)?;
    let text = findings(&rows);
    if let Some(dir) = &a.output.report {
        sweep_report(dir, &rows, &text)?;
    }
    if a.output.json {
        let mut v = serde_json::json!({ "rows": rows, "wall_s": wall_s });
        if let Some(suites) = &suites {
            v["acceptance"] = crate::acceptance::tally(suites);
        }
        outln(&v.to_string())?;
        return crate::acceptance::all_met(suites.as_deref());
    }
    outln(
        "set  ω_n    Ē (kJ)      ē (m)   PI      2nd-half max (m)  thrust σ (N)  azimuths (°/h)",
    )?;
    for r in &rows {
        outln(&format!(
            "{:>3}  {:.2}  {:>10.0}  {:>6.3}  {:.4}  {:>16.3}  {:>12.0}  {:>14.0}",
            r.set,
            r.omega_n(),
            r.energy_avg_kj(),
            r.pos_error_avg_m(),
            r.pi(),
            r.run.plant.metrics.max_pos_error_second_half_m,
            r.run.plant.metrics.jet_thrust_std_n,
            r.run.plant.metrics.azimuth_travel_deg_per_h
        ))?;
    }
    outln(&format!("{text}{} runs in {wall_s:.2} s", rows.len()))?;
    crate::acceptance::all_met(suites.as_deref())
}
