//! `hil capability`: the DP capability envelope by bisection on in-process runs.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use controller::config::AllocationKind;

use super::{NoiseChoice, OutputArgs, load_scenario, out, outln, with_progress};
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
}

/// `hil capability`.
pub fn run(a: &CapabilityArgs) -> Result<()> {
    a.output.check()?;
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
    let bisections = (360.0 / a.step_deg.max(1e-3)).round() as u64 * 4;
    let (rows, wall_s) = with_progress(bisections, "bisections", |tick| {
        crate::capability::capability(&base, &opts, tick)
    });
    let rows = rows?;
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
