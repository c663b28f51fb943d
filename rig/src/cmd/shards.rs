//! Where a multi-run command's runs are executed: all of them here over the cores, one shard's
//! (`--shard K/N --part FILE`: their results written to the part, nothing printed), or none
//! (`hil merge`: the results read from the parts). The command's output code is the same in
//! the first and the last case, which is why a merge prints what the whole command prints.

use std::ffi::OsString;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use serde::Serialize;
use serde::de::DeserializeOwned;

use super::progress::{RunnerArgs, with_progress};
use crate::shard::{PART_FORMAT, Part, RunResult, Shard};

/// `--shard` and `--part`.
#[derive(Args, Debug, Clone, Default)]
pub struct ShardArgs {
    /// Run only shard K of N (K counts from 1: 1/N … N/N; run i of the whole, in its order on
    /// one machine, is shard (i mod N) + 1's) and write the results to --part instead of
    /// printing; `hil merge` of all N parts prints the whole command's result.
    #[arg(long, requires = "part", value_parser = parse_shard)]
    pub shard: Option<Shard>,
    /// The shard's part file (JSON): its runs' results, the command, its arguments and the
    /// identity (hil's version and build, a SHA-256 of the inputs) the merge checks.
    #[arg(long, requires = "shard")]
    pub part: Option<PathBuf>,
}

fn parse_shard(s: &str) -> Result<Shard, String> {
    s.parse().map_err(|e: anyhow::Error| format!("{e:#}"))
}

/// Where the runs come from.
#[derive(Debug)]
pub enum Source {
    /// All run here.
    Here,
    /// One shard run here, its part written.
    Shard {
        /// Which.
        shard: Shard,
        /// Where its part goes.
        part: PathBuf,
    },
    /// Read from these parts (`hil merge`).
    Parts(Vec<(PathBuf, Part)>),
}

impl Source {
    /// The source `--shard`/`--part` ask for.
    pub fn of(a: &ShardArgs) -> Source {
        match (&a.shard, &a.part) {
            (Some(shard), Some(part)) => Source::Shard {
                shard: *shard,
                part: part.clone(),
            },
            _ => Source::Here,
        }
    }

    /// Whether this process only runs a shard (and writes no report, verdict or output).
    pub fn is_shard(&self) -> bool {
        matches!(self, Source::Shard { .. })
    }
}

/// One command's runs.
pub struct Runs<'a> {
    /// The `hil` command (`campaign`…).
    pub command: &'static str,
    /// What a run is called in the progress (`runs`, `bisections`).
    pub unit: &'static str,
    /// `--jobs`, `--progress`.
    pub runner: &'a RunnerArgs,
    /// Where the results come from.
    pub source: &'a Source,
    /// Every file the runs read: their contents are part of a part's identity.
    pub files: Vec<PathBuf>,
}

impl Runs<'_> {
    /// The results of runs 0 … `runs` − 1 (`f` runs one) in order with the wall time, s; or
    /// None when this process ran a shard (its part written).
    pub fn execute<R: Serialize + DeserializeOwned + Send>(
        &self,
        runs: usize,
        f: impl Fn(usize) -> Result<R> + Sync,
    ) -> Result<Option<(Vec<R>, f64)>> {
        let label = format!("hil {}", self.command);
        let workers = self.runner.workers();
        let over = |mine: &[usize], label: &str| {
            with_progress(
                self.runner.progress,
                label,
                mine.len() as u64,
                self.unit,
                |tick| crate::parallel::map(mine, workers, |&i| f(i), tick),
            )
        };
        match self.source {
            Source::Here => {
                let all: Vec<usize> = (0..runs).collect();
                let (r, done) = over(&all, &label);
                Ok(Some((r?, done.wall_s)))
            }
            Source::Shard { shard, part } => {
                // Before the runs, not after an hour of them.
                crate::cmd::check_output_file("--part", part)?;
                let args = own_args(self.command)?;
                let identity = crate::shard::identity(self.command, &args, &self.files)?;
                let mine = shard.runs(runs);
                let (r, done) = over(&mine, &format!("{label} shard {shard}"));
                let results = mine
                    .iter()
                    .zip(r?)
                    .map(|(&run, v)| {
                        Ok(RunResult {
                            run,
                            value: serde_json::to_value(v)?,
                        })
                    })
                    .collect::<Result<Vec<_>>>()?;
                let p = Part {
                    format: PART_FORMAT.into(),
                    command: self.command.into(),
                    args,
                    identity,
                    shard: shard.to_string(),
                    runs,
                    wall_s: done.wall_s,
                    workers: done.workers,
                    results,
                };
                crate::shard::write_part(part, &p)?;
                eprintln!(
                    "{label} shard {shard}: {} of {runs} {} written to {}",
                    mine.len(),
                    self.unit,
                    part.display()
                );
                Ok(None)
            }
            Source::Parts(parts) => {
                let args = parts
                    .first()
                    .map(|(_, p)| p.args.clone())
                    .unwrap_or_default();
                let expected = crate::shard::identity(self.command, &args, &self.files)?;
                let values = crate::shard::gather(parts, &expected)?;
                anyhow::ensure!(
                    values.len() == runs,
                    "the parts hold {} runs, `hil {}` here makes {runs} of them",
                    values.len(),
                    self.command
                );
                let r = values
                    .into_iter()
                    .enumerate()
                    .map(|(i, v)| {
                        serde_json::from_value(v).with_context(|| format!("run {i}'s result"))
                    })
                    .collect::<Result<Vec<R>>>()?;
                // The machine time the shards spent, which is what the whole would have
                // taken on one of their machines.
                Ok(Some((r, parts.iter().map(|(_, p)| p.wall_s).sum())))
            }
        }
    }
}

/// The options that say how a shard ran, not what it computes: left out of a part's
/// arguments (and so of its identity), and not replayed by the merge.
const HOW_IT_RAN: [&str; 4] = ["--shard", "--part", "--jobs", "--progress"];

/// This process's arguments after `hil … COMMAND`, without [`HOW_IT_RAN`] and the global
/// `--fixtures` (the fixtures' contents are in the identity through the files).
pub fn own_args(command: &str) -> Result<Vec<String>> {
    let argv: Vec<OsString> = std::env::args_os().skip(1).collect();
    strip_args(command, &argv)
}

fn strip_args(command: &str, argv: &[OsString]) -> Result<Vec<String>> {
    let mut out = vec![];
    let mut seen = false;
    let mut it = argv.iter();
    while let Some(a) = it.next() {
        let a = a
            .to_str()
            .with_context(|| format!("argument {a:?} is not UTF-8"))?;
        let valued = |name: &str| a == name || a.starts_with(&format!("{name}="));
        if valued("--fixtures") || (seen && HOW_IT_RAN.iter().any(|n| valued(n))) {
            if !a.contains('=') {
                it.next();
            }
            continue;
        }
        if !seen {
            seen = a == command;
            continue;
        }
        out.push(a.to_string());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_part_keeps_the_arguments_that_change_results() {
        let argv: Vec<OsString> = [
            "--fixtures",
            "/f",
            "campaign",
            "--seeds",
            "4",
            "--shard",
            "2/4",
            "--part=p.json",
            "--jobs",
            "1",
            "--json",
            "--progress",
            "lines",
        ]
        .map(OsString::from)
        .to_vec();
        assert_eq!(
            strip_args("campaign", &argv).unwrap(),
            vec!["--seeds", "4", "--json"]
        );
    }
}
