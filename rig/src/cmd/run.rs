//! `hil run`: the three programs as processes, with what `hil run` adds to `hil sim`'s
//! options (how the processes are linked, paced and placed).

use anyhow::Result;
use clap::{Args, FromArgMatches};

use super::sim::{SimArgs, print_summary};
use crate::launcher::{CpuLease, RunOptions, Scratch, Transport, run_processes};
use crate::report::run_report;
use crate::summary::RunFailed;
use anyhow::Context;

/// What `hil run` adds to `hil sim`'s options: how the processes are linked and paced.
#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    /// Everything `hil sim` takes.
    #[command(flatten)]
    pub common: SimArgs,
    /// udp: every link on loopback UDP; serial: the controller reads the bridge's pty.
    #[arg(long, value_enum, default_value = "udp")]
    pub transport: Transport,
    /// lockstep (deterministic, fast) or realtime (paced by the wall clock).
    #[arg(long, default_value = "lockstep", value_parser = ["lockstep", "realtime"])]
    pub clock: String,
    /// Do not forward the children's logs.
    #[arg(long)]
    pub quiet: bool,
    /// Pin the three children to this CPU. Default: in lockstep, the last CPU hil may use (the
    /// loop is one chain; crossing cores costs more than the hops, README "Measured speeds");
    /// in real time, none (the OS places them).
    #[arg(long, conflicts_with = "no_pin")]
    pub cpu: Option<usize>,
    /// Leave the children's placement to the OS, in lockstep too.
    #[arg(long)]
    pub no_pin: bool,
    /// Run this program as the controller instead of hil's own (README, "Any controller under
    /// test"): its command line, split into words as a shell would (no shell is run), in which
    /// {position}, {heading}, {jets}, {feedback}, {jets_format}, {ready_file}, {config},
    /// {scenario} and {hil} are replaced by the links and files it is to use (also in its
    /// environment as DP_HIL_POSITION, DP_HIL_HEADING, DP_HIL_JETS, DP_HIL_FEEDBACK, …, with the
    /// station as DP_HIL_TARGET_*). It speaks --jets-format on the jets link. It is supervised
    /// as hil's own children are: its own process group, ended with hil, and its death ends
    /// the run naming it.
    #[arg(long, value_name = "COMMAND")]
    pub controller_cmd: Option<String>,
    /// How the program says it is ready: `answer` (it answers the first fix, sent again every
    /// 0.5 s until it does, 20 s at most) or `file` (it writes {ready_file}).
    #[arg(
        long,
        value_enum,
        default_value = "answer",
        requires = "controller_cmd"
    )]
    pub controller_ready: crate::launcher::ControllerReady,
    /// Lockstep, with --controller-cmd: wall-clock seconds the plant waits for the program's
    /// command answering a fix before it holds the last command and goes on (counted as
    /// fixes_unanswered). 1 s: a controller answers a fix in milliseconds here, and one that
    /// misses every fix still ends a 600-s run within an hour.
    #[arg(
        long,
        default_value_t = 1.0,
        value_name = "SECONDS",
        requires = "controller_cmd"
    )]
    pub answer_timeout: f64,
}

impl Default for RunArgs {
    /// `hil run` with no options (what a bare `hil` runs): clap's own defaults, so they are
    /// written once.
    fn default() -> Self {
        let cmd = <Self as Args>::augment_args(clap::Command::new("run"));
        let m = cmd.get_matches_from(["run"]);
        Self::from_arg_matches(&m).expect("the defaults parse")
    }
}

impl RunArgs {
    /// The CPU the children are pinned to, if any: `--cpu`, or in lockstep one no other `hil
    /// run` holds (see [`crate::launcher::lease_cpu`]), held while the value lives.
    pub fn cpu(&self) -> Option<CpuLease> {
        let realtime = self.clock == "realtime";
        match (self.cpu, self.no_pin, realtime) {
            (Some(c), _, _) => Some(CpuLease::shared(c)),
            (None, true, _) | (None, false, true) => None,
            (None, false, false) => crate::launcher::lockstep_cpu_lease(),
        }
    }
}

impl RunArgs {
    /// `--controller-cmd` as the launcher takes it, checked (its words, its placeholders, a
    /// positive finite answer timeout).
    pub fn external(&self) -> Result<Option<crate::launcher::ExternalController>> {
        let Some(text) = &self.controller_cmd else {
            return Ok(None);
        };
        if !(self.answer_timeout.is_finite() && self.answer_timeout > 0.0) {
            anyhow::bail!(
                "--answer-timeout {}: give a positive number of seconds",
                self.answer_timeout
            );
        }
        Ok(Some(crate::launcher::ExternalController {
            text: text.clone(),
            words: crate::launcher::controller_words(text)?,
            ready: self.controller_ready,
            answer_timeout_s: self.answer_timeout,
        }))
    }
}

/// Reads a truth record (CSV) back, every `every`-th row (the report draws fixes, not steps).
fn read_truth(path: &std::path::Path, every: usize) -> Result<Vec<plant::truth::TruthRow>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut rows = vec![];
    for (i, line) in text.lines().skip(1).enumerate() {
        if i % every != 0 {
            continue;
        }
        let v: Vec<f64> = line
            .split(',')
            .map(|x| x.parse().unwrap_or(f64::NAN))
            .collect();
        rows.push(plant::truth::TruthRow::from_values(&v).with_context(|| {
            format!("{}: line {} has {} columns", path.display(), i + 2, v.len())
        })?);
    }
    Ok(rows)
}

/// `hil run`.
pub fn run(run: &RunArgs) -> Result<()> {
    let a = &run.common;
    let (s, noise) = a.prepare()?;
    let criteria = a.verdict.criteria(&s.acceptance)?;
    crate::acceptance::under(!criteria.is_empty(), || {
        run_judged(run, s, noise, &criteria)
    })
}

fn run_judged(
    run: &RunArgs,
    s: crate::scenario::RigScenario,
    noise: crate::harness::NoiseOptions,
    criteria: &[crate::acceptance::Criterion],
) -> Result<()> {
    let a = &run.common;
    let scratch = Scratch::new()?;
    // The report draws from the truth record: a scratch one when none is kept.
    let truth = match (&a.logs.truth_log, &a.output.report) {
        (Some(p), _) => Some(p.clone()),
        (None, Some(_)) => Some(scratch.0.join("truth.csv")),
        (None, None) => None,
    };
    let lease = run.cpu();
    let opts = RunOptions {
        cpu: lease.as_ref().map(|l| l.cpu),
        transport: run.transport,
        realtime: run.clock == "realtime",
        noise,
        truth_log: truth.clone(),
        controller_log: None,
        mcap: a.logs.mcap.clone(),
        alerts: a
            .logs
            .alerts
            .as_deref()
            .map(str::parse::<links::LinkAddress>)
            .transpose()
            .map_err(|e| anyhow::anyhow!("--alerts: {e}"))?,
        quiet: run.quiet,
        external: run.external()?,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let cc = a.controller.config(&s)?;
    let mut v = match rt.block_on(run_processes(
        &s,
        &cc,
        &opts,
        links::supervision::shutdown_signal(),
    )) {
        Ok(v) => {
            drop(lease);
            v
        }
        Err(e) => {
            // The run as far as it went, then why it failed.
            if let Some(failed) = e.downcast_ref::<RunFailed>() {
                print_summary(&failed.summary, a.output.json)?;
            }
            return Err(e);
        }
    };
    let verdict = a.verdict.judge(&mut v, criteria)?;
    // The summary before the report: a report that cannot be written must not lose it.
    print_summary(&v, a.output.json)?;
    if let (Some(dir), Some(t)) = (&a.output.report, &truth) {
        let every = s.steps_per_fix() as usize;
        run_report(
            dir,
            &v,
            &read_truth(t, every)?,
            (s.target.x_m, s.target.y_m),
        )
        .with_context(|| {
            format!(
                "--report {}: not written whole (the run's summary is above)",
                dir.display()
            )
        })?;
    }
    if v.plant.interrupted {
        // As a shell expects of a program stopped by Ctrl-C; the summary says so too.
        // (exit skips destructors: the scratch folder goes first.)
        drop(scratch);
        std::process::exit(130);
    }
    crate::acceptance::met(verdict.as_ref())
}
