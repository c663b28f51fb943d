//! The `hil` commands, one module each, and the argument groups they share: `main` parses
//! and dispatches, each command's `run` is the program.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};

use crate::harness::default_noise;
use crate::scenario::RigScenario as Scenario;

pub mod analyze;
pub mod bench_ipc;
pub mod campaign;
pub mod capability;
pub mod fmea;
pub mod merge;
pub mod plan;
pub mod progress;
pub mod run;
pub mod shards;
pub mod sim;
pub mod sweep;

/// `--json`'s help where it prints a run's summary.
const SUMMARY_JSON: &str = "Print the summary as one JSON object";
/// `--json`'s help where it prints a table's rows.
const ROWS_JSON: &str = "Print {\"rows\": [...]} as JSON";

/// The rig's own commands (beside the passthroughs to the three programs, which `main`
/// owns because they bypass the rig's logging and fixtures).
#[derive(Subcommand, Debug)]
pub enum RigCommand {
    /// Plant, hil-bridge and controller as three OS processes with their links wired.
    #[command(mut_arg("json", |a| a.help(SUMMARY_JSON)))]
    Run(run::RunArgs),
    /// The same loop in one process through the same sans-IO code (no sockets, lockstep).
    #[command(mut_arg("json", |a| a.help(SUMMARY_JSON)))]
    Sim(sim::SimArgs),
    /// §5.1: the three sets over a grid of ω_n, in-process, in parallel (Figs. 12–13).
    #[command(mut_arg("report", |a| a.help("Write Figs. 12–13 and summary.md here")))]
    #[command(mut_arg("json", |a| a.help(ROWS_JSON)))]
    Sweep(sweep::SweepArgs),
    /// The linearised, sampled closed loop per ω_n: poles, damping, margins (the controller's
    /// own model, estimator, law and allocation).
    #[command(mut_arg("report", |a| a.help(
        "Write poles.png (poles against ω_n), bode.png (the loop at --bode-omega-n) and \
         summary.md here"
    )))]
    #[command(mut_arg("json", |a| a.help(ROWS_JSON)))]
    Analyze(analyze::AnalyzeArgs),
    /// The IPC floor under `hil run`: three bare processes passing the rig's message sizes
    /// round a loopback UDP ring, placed as `hil run` places its children.
    #[command(name = "bench-ipc")]
    BenchIpc(bench_ipc::BenchIpcArgs),
    /// The DP capability envelope (DNV-ST-0111 style): for each environment direction the
    /// largest wind (with its fully developed sea and a steady current, co-linear) held within
    /// 5 m and ±10°, intact and with each single jet lost, by bisection on in-process runs of
    /// the real controller, beside the quasi-static envelope of the allocation's limits.
    #[command(mut_arg("report", |a| a.help(
        "Write capability.png (the polar plot) and summary.md here"
    )))]
    #[command(mut_arg("json", |a| a.help(ROWS_JSON)))]
    Capability(capability::CapabilityArgs),
    /// One scenario over N seeds (each another sea and another stretch of the GPS recording),
    /// optionally over a grid of ω_n and estimators, in process and in parallel: each metric's
    /// mean, standard deviation and 95 % confidence interval.
    #[command(mut_arg("report", |a| a.help("Write histograms.png and summary.md here")))]
    #[command(mut_arg("json", |a| a.help(
        "Print the figures as JSON: one group's object, or {\"groups\": [...]}"
    )))]
    Campaign(campaign::CampaignArgs),
    /// The shards' parts of a `hil campaign|capability|sweep --shard K/N` put together: prints
    /// (and with --report draws) what the whole command run on one machine prints.
    Merge(merge::MergeArgs),
    /// Writes what a cluster runs for a sharded `hil campaign|capability|sweep`: DIR/submit (a
    /// Slurm array script, a Kubernetes Indexed Job's submission, or GNU parallel over the
    /// cores or ssh hosts) and DIR/merge (prints the merged result once the shards are done).
    Plan(plan::PlanArgs),
    /// DP proving trials: the scenario run once per single failure (each GNSS receiver and the
    /// compass drifting, frozen, jumped, noisy, without a fix, lost; each jet lost, its azimuth
    /// stuck, its thrust stuck or running away, slowed, its azimuth off), in process and in
    /// parallel; per row the first alarm and its delay, whether the failed part was isolated,
    /// the worst position and heading error after the failure, and whether the station held.
    #[command(mut_arg("report", |a| a.help("Write fmea.md (the proving-trial table) here")))]
    #[command(mut_arg("json", |a| a.help(ROWS_JSON)))]
    Fmea(fmea::FmeaArgs),
}

impl RigCommand {
    /// Runs the command (the fixtures and logging already set up by `main`).
    pub fn run(self) -> Result<()> {
        match self {
            RigCommand::Run(a) => run::run(&a),
            RigCommand::Sim(a) => sim::run(&a),
            RigCommand::Sweep(a) => sweep::run(&a),
            RigCommand::Analyze(a) => analyze::run(&a),
            RigCommand::BenchIpc(a) => bench_ipc::run(&a),
            RigCommand::Capability(a) => capability::run(&a),
            RigCommand::Campaign(a) => campaign::run(&a),
            RigCommand::Merge(a) => merge::run(&a),
            RigCommand::Plan(a) => plan::run(&a),
            RigCommand::Fmea(a) => fmea::run(&a),
        }
    }
}

/// `--noise`'s value: a stationary receiver's recording, or "none" (exact fixes).
#[derive(Debug, Clone, PartialEq)]
pub enum NoiseChoice {
    /// No GPS noise.
    None,
    /// The recording at this path.
    Recording(PathBuf),
}

impl std::str::FromStr for NoiseChoice {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s {
            "none" => NoiseChoice::None,
            p => NoiseChoice::Recording(PathBuf::from(p)),
        })
    }
}

impl NoiseChoice {
    /// The recording to use; an absent `--noise` means the ZED-F9P's (the commands whose
    /// default is "none" give clap that default instead).
    pub fn recording(choice: Option<&NoiseChoice>) -> Option<PathBuf> {
        match choice {
            None => Some(default_noise()),
            Some(NoiseChoice::None) => None,
            Some(NoiseChoice::Recording(p)) => Some(p.clone()),
        }
    }
}

/// What a command writes besides stdout: `--report`'s folder and `--json` for stdout. The
/// `--report` help is each command's own (`mut_arg` on the command): what it draws differs.
#[derive(Args, Debug, Clone, Default)]
pub struct OutputArgs {
    /// Write plots and summary.md here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `--accept` and `--junit`: verdicts for CI (`hil sim`, `hil run`; and each run of `hil
/// campaign` and each row of `hil sweep`).
#[derive(Args, Debug, Clone, Default)]
pub struct VerdictArgs {
    /// Acceptance criteria over the summary's keys, comma-separated, e.g.
    /// `settle_s<=300,max_pos_error_second_half_m<=5,controller.resyncs==0` (<=, <, >=, >, ==;
    /// dots reach into `controller`, `bridge`…), added to the scenario's `[acceptance]`. With
    /// criteria the exit status is 0 when all are met, 1 when one is not, 2 when the rig itself
    /// failed; the summary's `acceptance` says what failed and by how much.
    #[arg(long, value_parser = parse_accept)]
    pub accept: Option<Criteria>,
    /// Write the verdict as JUnit XML here (one test case per criterion), for CI systems that
    /// show it (GitLab, Jenkins, GitHub Actions). Needs criteria.
    #[arg(long)]
    pub junit: Option<PathBuf>,
}

impl VerdictArgs {
    /// Judges many runs (a campaign's seeds, a sweep's rows): `runs` holds each one's name,
    /// summary (a run's metrics, or its whole summary) and wall time. Writes `--junit` with a
    /// suite per run; returns the verdicts (None without criteria).
    pub fn judge_many(
        &self,
        command: &str,
        criteria: &[crate::acceptance::Criterion],
        runs: Vec<(String, serde_json::Value, f64)>,
    ) -> Result<Option<Vec<crate::acceptance::Suite>>> {
        if criteria.is_empty() {
            return Ok(None);
        }
        let suites: Vec<crate::acceptance::Suite> = runs
            .into_iter()
            .map(|(name, summary, time_s)| crate::acceptance::Suite {
                name,
                verdict: crate::acceptance::judge(criteria, &summary),
                time_s,
            })
            .collect();
        if let Some(p) = &self.junit {
            let xml = crate::acceptance::junit_xml(command, &suites);
            std::fs::write(p, xml).with_context(|| format!("--junit {}", p.display()))?;
        }
        Ok(Some(suites))
    }

    /// Fails now if `--junit` cannot be written.
    pub fn check(&self) -> Result<()> {
        match &self.junit {
            Some(p) => check_output_file("--junit", p),
            None => Ok(()),
        }
    }

    /// The criteria of a run: `base` (a scenario's `[acceptance]`), then `--accept`'s.
    pub fn criteria(
        &self,
        base: &[crate::acceptance::Criterion],
    ) -> Result<Vec<crate::acceptance::Criterion>> {
        let mut c = base.to_vec();
        c.extend(self.accept.iter().flat_map(|a| a.0.iter().cloned()));
        anyhow::ensure!(
            self.junit.is_none() || !c.is_empty(),
            "--junit needs acceptance criteria: --accept KEY<=LIMIT,… or the scenario's [acceptance]"
        );
        Ok(c)
    }

    /// Judges one run's summary `v` by `criteria` (none: nothing to judge) as
    /// [`Self::judge_many`] does; the verdict goes into the summary too.
    pub fn judge(
        &self,
        v: &mut crate::summary::RunSummary,
        criteria: &[crate::acceptance::Criterion],
    ) -> Result<Option<crate::acceptance::Verdict>> {
        let run = (
            v.plant.scenario.clone(),
            serde_json::to_value(&*v)?,
            v.plant.wall_s,
        );
        let suites = self.judge_many(&format!("hil {}", v.mode), criteria, vec![run])?;
        v.acceptance = suites.and_then(|mut s| s.pop()).map(|s| s.verdict);
        Ok(v.acceptance.clone())
    }
}

/// `--accept`'s list, one value to clap.
#[derive(Debug, Clone, PartialEq)]
pub struct Criteria(pub Vec<crate::acceptance::Criterion>);

fn parse_accept(text: &str) -> Result<Criteria, String> {
    crate::acceptance::parse_criteria(text)
        .map(Criteria)
        .map_err(|e| e.to_string())
}

impl OutputArgs {
    /// Fails now, not after an hour's run, if `--report` cannot take the report's files.
    pub fn check(&self) -> Result<()> {
        match &self.report {
            Some(dir) => check_report_dir(dir),
            None => Ok(()),
        }
    }
}

/// Fails now, not after an hour's run, if `dir` cannot take the report's files.
pub fn check_report_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("--report {}: cannot create the folder", dir.display()))?;
    let probe = dir.join(".hil-write-test");
    std::fs::write(&probe, b"")
        .with_context(|| format!("--report {}: cannot write there", dir.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Likewise for a file the run will write (the truth log, the MCAP): see
/// [`links::supervision::check_output_path`] (a device such as `/dev/full` is tried too).
pub fn check_output_file(what: &str, path: &Path) -> Result<()> {
    links::supervision::check_output_path(path)
        .with_context(|| format!("{what} {}: cannot be written", path.display()))
}

/// `--scenario`, or the paper's HIL case (paper-fig16).
pub fn load_scenario(path: Option<&Path>) -> Result<Scenario> {
    match path {
        Some(p) => Scenario::load(p),
        None => Scenario::load(&default_scenario_path()),
    }
}

/// The paper's HIL case, the scenario when none is given.
pub fn default_scenario_path() -> PathBuf {
    crate::harness::fixtures_dir().join("scenarios/paper-fig16.toml")
}

/// The scenario a one-scenario command runs, and how long.
#[derive(Args, Debug, Clone)]
pub struct ScenarioArgs {
    /// Scenario file; default fixtures/scenarios/paper-fig16.toml.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Override the scenario's duration, s.
    #[arg(long)]
    pub duration: Option<f64>,
    /// A jet failure added to the scenario's `[[jet_failures]]` (repeatable):
    /// JET:MODE[=VALUE]@AT_S[+FOR_S], MODE one of lost, azimuth_stuck, thrust_stuck, runaway,
    /// azimuth_slow=FACTOR, thrust_slow=FACTOR (0 < FACTOR ≤ 1), azimuth_offset=DEGREES; e.g.
    /// `B:azimuth_stuck@600`, `A:thrust_slow=0.2@600+120` (restored after 120 s).
    #[arg(long = "jet-failure", value_name = "JET:MODE@AT_S")]
    pub jet_failures: Vec<plant::jet_failures::JetFailure>,
}

impl ScenarioArgs {
    /// The scenario file read: `--scenario`, or the fixtures' paper-fig16.
    pub fn path(&self) -> PathBuf {
        self.scenario.clone().unwrap_or_else(default_scenario_path)
    }

    /// The scenario, with `--duration` over its own (checked as the plant checks it).
    pub fn load(&self) -> Result<Scenario> {
        let mut s = load_scenario(self.scenario.as_deref())?;
        if let Some(d) = self.duration {
            plant::scenario::check_duration("--duration", d)?;
            s.duration_s = d;
        }
        s.plant.add_jet_failures(
            &self.jet_failures,
            &format!("{} with --jet-failure", self.path().display()),
        )?;
        Ok(s)
    }
}

/// A line on stdout that is an error when stdout is closed (`hil … | head`), not a panic.
pub fn outln(text: &str) -> Result<()> {
    out(&format!("{text}\n"))
}

/// [`outln`] without the newline.
pub fn out(text: &str) -> Result<()> {
    links::supervision::print_out(text).context("writing to stdout")
}
