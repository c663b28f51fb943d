//! `hil fmea`: the proving-trial table of single failures (see [`crate::fmea`]).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use super::progress::RunnerArgs;
use super::shards::{Runs, Source};
use super::{NoiseChoice, OutputArgs, load_scenario, outln};
use crate::fmea::{Timing, TrialRow, check_timing, markdown, plan, run_trial};
use crate::harness::{NoiseOptions, fixtures_dir};

/// `hil fmea`'s arguments.
#[derive(Args, Debug)]
pub struct FmeaArgs {
    /// Scenario file; default fixtures/scenarios/three-gnss.toml (three receivers that can
    /// vote, a gyro, the compass). With one receiver (paper-fig16) the receiver rows judge the
    /// intake's checks alone.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// When each failure starts, s of simulated time (after the approach has settled).
    #[arg(long = "failure-at", default_value_t = Timing::default().failure_at_s)]
    pub failure_at_s: f64,
    /// How long each run goes on after the failure, s.
    #[arg(long = "after", default_value_t = Timing::default().after_s)]
    pub after_s: f64,
    /// How long a lost link (and a receiver's no-fix) lasts, s.
    #[arg(long = "link-lost", default_value_t = Timing::default().link_lost_s)]
    pub link_lost_s: f64,
    /// Run every row with `[trc] deselect_on_alarm = true`: a jet whose azimuth does not
    /// follow its demand for `feedback_alarm_s` leaves the allocation, as a lost jet (the
    /// default, as the controller's: the alarm only).
    #[arg(long = "deselect-on-alarm")]
    pub deselect_on_alarm: bool,
    /// A stationary receiver's recording for the GPS noise, or "none"; default the ZED-F9P's.
    #[arg(long)]
    pub noise: Option<NoiseChoice>,
    /// `--report DIR` (fmea.md) and `--json` ({"rows": [...]}).
    #[command(flatten)]
    pub output: OutputArgs,
    /// `--jobs`, `--progress`.
    #[command(flatten)]
    pub runner: RunnerArgs,
}

/// Runs the table and prints it (markdown, or `{"rows": [...]}` with `--json`).
pub fn run(a: &FmeaArgs) -> Result<()> {
    a.output.check()?;
    let path = a
        .scenario
        .clone()
        .unwrap_or_else(|| fixtures_dir().join("scenarios/three-gnss.toml"));
    let s = load_scenario(Some(&path))?;
    let timing = Timing {
        deselect_on_alarm: a.deselect_on_alarm,
        failure_at_s: a.failure_at_s,
        after_s: a.after_s,
        link_lost_s: a.link_lost_s,
    };
    check_timing(&timing, s.plant.duration_s)?;
    let trials = plan(&s, timing)?;
    let noise = NoiseOptions {
        noise: NoiseChoice::recording(a.noise.as_ref()),
        seed: s.plant.seed,
        ..NoiseOptions::none()
    };
    let exec = Runs {
        command: "fmea",
        unit: "trials",
        runner: &a.runner,
        source: &Source::Here,
        files: vec![path.clone()],
    };
    let Some((rows, wall_s)) = exec.execute(trials.len(), |i| {
        run_trial(&s, &trials[i], timing, &noise)
            .with_context(|| format!("trial {} on {}", trials[i].failure, trials[i].target))
    })?
    else {
        return Ok(());
    };
    let table = markdown(&rows);
    if let Some(dir) = &a.output.report {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let md = format!(
            "# Proving trials: {} ({} rows, failures at {} s, {} s after)\n\n{table}",
            s.name,
            rows.len(),
            timing.failure_at_s,
            timing.after_s
        );
        std::fs::write(dir.join("fmea.md"), md).context("writing fmea.md")?;
    }
    if a.output.json {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            scenario: &'a str,
            timing: Timing,
            wall_s: f64,
            rows: &'a [TrialRow],
        }
        let out = Out {
            scenario: &s.name,
            timing,
            wall_s,
            rows: &rows,
        };
        outln(&serde_json::to_string(&out)?)?;
    } else {
        outln(&table)?;
        let held = rows.iter().filter(|r| r.station_held).count();
        let detected = rows.iter().filter(|r| r.detected).count();
        outln(&format!(
            "{} trials in {wall_s:.1} s: {detected} detected, station held in {held}",
            rows.len()
        ))?;
    }
    Ok(())
}
