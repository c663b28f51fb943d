//! `hil campaign`: one scenario over N seeds, optionally over ω_n and estimators.

use anyhow::Result;
use clap::Args;
use controller::config::EstimatorKind;

use super::progress::RunnerArgs;
use super::shards::{Runs, ShardArgs, Source};
use super::{NoiseChoice, OutputArgs, ScenarioArgs, VerdictArgs, out, outln};
use crate::harness::NoiseOptions;
use crate::sweep::parse_grid;

/// `hil campaign`'s options.
#[derive(Args, Debug)]
pub struct CampaignArgs {
    /// The scenario and its duration.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Runs per group: seeds 0 … N − 1 past the scenario's own.
    #[arg(long, default_value_t = 20)]
    pub seeds: u64,
    /// A grid of ω_n (START:END:STEP or a comma list); default the scenario's.
    #[arg(long)]
    pub omega_n: Option<String>,
    /// Estimators to compare, comma-separated (none, butterworth, kalman,
    /// wave-filter); default the
    /// controller's.
    #[arg(long, value_delimiter = ',')]
    pub estimators: Vec<EstimatorKind>,
    /// The allocation every run uses, `pinv` or `qp` (as `hil sim --allocation`); default the
    /// controller's.
    #[arg(long)]
    pub allocation: Option<controller::config::AllocationKind>,
    /// A stationary receiver's recording for the GPS noise, or "none"; default the ZED-F9P's,
    /// as `hil sim`.
    #[arg(long)]
    pub noise: Option<NoiseChoice>,
    /// `--report` and `--json`.
    #[command(flatten)]
    pub output: OutputArgs,
    /// `--accept` (judged on each run's metrics: settle_s, max_pos_error_second_half_m, …)
    /// and `--junit` (a suite per run).
    #[command(flatten)]
    pub verdict: VerdictArgs,
    /// `--jobs` and `--progress`.
    #[command(flatten)]
    pub runner: RunnerArgs,
    /// `--shard` and `--part`.
    #[command(flatten)]
    pub shard: ShardArgs,
}

/// `hil campaign`.
pub fn run(a: &CampaignArgs) -> Result<()> {
    run_from(a, &Source::of(&a.shard))
}

/// `hil campaign` with its runs from `source` (`hil merge` gives the parts).
pub fn run_from(a: &CampaignArgs, source: &Source) -> Result<()> {
    if !source.is_shard() {
        a.output.check()?;
        a.verdict.check()?;
    }
    let s = a.scenario.load()?;
    let criteria = a.verdict.criteria(&s.acceptance)?;
    crate::acceptance::under(!criteria.is_empty(), || run_judged(a, s, &criteria, source))
}

fn run_judged(
    a: &CampaignArgs,
    s: crate::scenario::RigScenario,
    criteria: &[crate::acceptance::Criterion],
    source: &Source,
) -> Result<()> {
    let omegas = match &a.omega_n {
        Some(g) => parse_grid(g)?,
        None => vec![],
    };
    let noise = NoiseOptions {
        noise: NoiseChoice::recording(a.noise.as_ref()),
        faults: s.faults.clone(),
        ..NoiseOptions::none()
    };
    let mut plan = crate::campaign::plan(&s, a.seeds, &omegas, &a.estimators)?;
    plan.allocation = a.allocation;
    let runs = plan.runs();
    let files = [Some(a.scenario.path()), noise.noise.clone()];
    let exec = Runs {
        command: "campaign",
        unit: "runs",
        runner: &a.runner,
        source,
        files: files.into_iter().flatten().collect(),
    };
    let Some((metrics, wall_s)) = exec.execute(runs, |i| plan.run(&s, &noise, i))? else {
        return Ok(());
    };
    let stats = plan.stats(&metrics);
    // Each run by the seed it ran with (crate::campaign::seeded), in its group.
    let mut judged = vec![];
    for g in &stats {
        for (k, m) in g.per_run.iter().enumerate() {
            let seed = s.plant.seed.wrapping_add(k as u64);
            let name = format!(
                "{} seed {seed} (ω_n {}, {})",
                s.name, g.omega_n, g.estimator
            );
            judged.push((name, serde_json::to_value(m)?, 0.0));
        }
    }
    let suites = a.verdict.judge_many("hil campaign", criteria, judged)?;
    if let Some(dir) = &a.output.report {
        crate::report::campaign_report(dir, &s.name, &stats, wall_s)?;
    }
    if a.output.json {
        let mut v = match stats.as_slice() {
            [one] => serde_json::to_value(one)?,
            many => serde_json::json!({ "groups": many }),
        };
        if let Some(suites) = &suites {
            v["acceptance"] = crate::acceptance::tally(suites);
        }
        outln(&v.to_string())?;
    } else {
        out(&crate::report::campaign_table(&stats))?;
        outln(&format!("{runs} runs in {wall_s:.1} s"))?;
    }
    crate::acceptance::all_met(suites.as_deref())
}
