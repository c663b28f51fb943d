//! `hil merge PARTS…`: the parts a sharded `hil campaign|capability|sweep` wrote, checked
//! (every shard once, one command, the same inputs and the same `hil`) and put together by the
//! command's own output code, so that it prints and draws what the whole command run on one
//! machine does.

use std::path::PathBuf;

use anyhow::{Result, anyhow, bail};
use clap::{Args, Parser};

use super::shards::Source;
use super::{OutputArgs, RigCommand};

/// `hil merge`'s options.
#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The parts: every shard's once (e.g. DIR/parts/*.json).
    #[arg(required = true)]
    pub parts: Vec<PathBuf>,
    /// Write the command's report here too (as its own --report would).
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Print JSON (as the command's own --json would), whether or not the shards had it.
    #[arg(long)]
    pub json: bool,
}

/// A command line of one of hil's own commands, as a part records it.
#[derive(Parser, Debug)]
#[command(name = "hil")]
pub(crate) struct Replay {
    #[command(subcommand)]
    pub command: RigCommand,
}

impl Replay {
    /// `hil COMMAND ARGS…` parsed as hil parses it.
    pub fn parse(command: &str, args: &[String]) -> Result<Replay> {
        let argv = ["hil", command]
            .into_iter()
            .map(String::from)
            .chain(args.iter().cloned());
        Replay::try_parse_from(argv).map_err(|e| {
            anyhow!(
                "`hil {command} {}` does not parse: {}",
                args.join(" "),
                e.render()
            )
        })
    }
}

/// `hil merge`.
pub fn run(a: &MergeArgs) -> Result<()> {
    let parts = a
        .parts
        .iter()
        .map(|p| Ok((p.clone(), crate::shard::read_part(p)?)))
        .collect::<Result<Vec<_>>>()?;
    let Some((path, first)) = parts.first() else {
        bail!("no parts to merge");
    };
    let replay = Replay::parse(&first.command, &first.args)
        .map_err(|e| e.context(format!("{}: the command it is a part of", path.display())))?;
    let command = first.command.clone();
    let source = Source::Parts(parts);
    let over = |o: &mut OutputArgs| {
        o.json |= a.json;
        if a.report.is_some() {
            o.report.clone_from(&a.report);
        }
    };
    match replay.command {
        RigCommand::Campaign(mut c) => {
            over(&mut c.output);
            super::campaign::run_from(&c, &source)
        }
        RigCommand::Capability(mut c) => {
            over(&mut c.output);
            super::capability::run_from(&c, &source)
        }
        RigCommand::Sweep(mut c) => {
            over(&mut c.output);
            super::sweep::run_from(&c, &source)
        }
        _ => bail!("`hil {command}` is not run in shards: nothing to merge"),
    }
}
