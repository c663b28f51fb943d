//! `hil capability`: the DP capability envelope by bisection on in-process runs.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use controller::config::AllocationKind;

use super::progress::RunnerArgs;
use super::shards::{Runs, ShardArgs, Source};
use super::{NoiseChoice, OutputArgs, load_scenario, out, outln};
use crate::capability::CapabilityOptions;
use crate::harness::NoiseOptions;

/// `hil capability`'s options.
#[derive(Args, Debug)]
pub struct CapabilityArgs {
    /// The platform, jets and controller's ω_n of this scenario (its environment is replaced);
    /// default fixtures/scenarios/paper-fig16.toml.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Each run, s; station is judged over its second half.
    #[arg(long, default_value_t = 900.0)]
    pub duration: f64,
    /// The steady current, kn (the paper's Table 2 value by default).
    #[arg(long, default_value_t = 1.0)]
    pub current_kn: f64,
    /// Directions every this many degrees (10: 36 of them).
    #[arg(long, default_value_t = 10.0)]
    pub step_deg: f64,
    /// The bisection's top, kn.
    #[arg(long, default_value_t = 80.0)]
    pub max_wind_kn: f64,
    /// The bisection's resolution, kn.
    #[arg(long, default_value_t = 0.5)]
    pub resolution_kn: f64,
    /// The controller's allocation: pinv (the default) or qp; the quasi-static envelope uses
    /// the same.
    #[arg(long, default_value = "pinv")]
    pub allocation: AllocationKind,
    /// A stationary receiver's recording for GPS noise on every run, or "none" (the default:
    /// exact fixes, so the envelope is the platform's and the controller's, not the receiver's).
    #[arg(long, default_value = "none")]
    pub noise: NoiseChoice,
    /// `--report` and `--json`.
    #[command(flatten)]
    pub output: OutputArgs,
    /// `--jobs` and `--progress`.
    #[command(flatten)]
    pub runner: RunnerArgs,
    /// `--shard` and `--part` (a shard is a set of whole bisections: each is sequential).
    #[command(flatten)]
    pub shard: ShardArgs,
}

/// `hil capability`.
pub fn run(a: &CapabilityArgs) -> Result<()> {
    run_from(a, &Source::of(&a.shard))
}

/// `hil capability` with its bisections from `source` (`hil merge` gives the parts).
pub fn run_from(a: &CapabilityArgs, source: &Source) -> Result<()> {
    if !source.is_shard() {
        a.output.check()?;
    }
    let base = load_scenario(a.scenario.as_deref())?;
    let opts = CapabilityOptions {
        duration_s: a.duration,
        current_kn: a.current_kn,
        max_wind_kn: a.max_wind_kn,
        resolution_kn: a.resolution_kn,
        step_deg: a.step_deg,
        allocation: a.allocation,
        noise: NoiseOptions {
            noise: NoiseChoice::recording(Some(&a.noise)),
            seed: base.seed,
            ..NoiseOptions::none()
        },
    };
    // Each direction: intact and each of the three jets lost.
    let plan = crate::capability::plan(&base, &opts)?;
    let scenario = a
        .scenario
        .clone()
        .unwrap_or_else(super::default_scenario_path);
    let exec = Runs {
        command: "capability",
        unit: "bisections",
        runner: &a.runner,
        source,
        files: [Some(scenario), opts.noise.noise.clone()]
            .into_iter()
            .flatten()
            .collect(),
    };
    let Some((limits, wall_s)) = exec.execute(plan.runs.len(), |i| plan.run(i))? else {
        return Ok(());
    };
    let rows = plan.rows(&limits)?;
    if let Some(dir) = &a.output.report {
        crate::report::capability_report(dir, &rows, &opts, wall_s)?;
    }
    if a.output.json {
        return outln(
            &serde_json::json!({ "rows": rows, "options": opts, "wall_s": wall_s }).to_string(),
        );
    }
    out(&crate::report::capability_table(&rows))?;
    outln(&format!("{} directions in {wall_s:.1} s", rows.len()))
}
