//! `hil plan COMMAND ARGS… --shards N --engine slurm|kubernetes|parallel --dir DIR`: what a
//! cluster runs for a sharded `hil campaign|capability|sweep`, written into DIR: `submit` (a
//! Slurm array script, a Kubernetes Indexed Job's submission beside its `job.yaml`, or GNU
//! parallel over the cores or an `--sshloginfile`'s hosts) and `merge` (prints the merged
//! result once the shards are done). Each shard writes its part to PARTS/K.json.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail, ensure};
use clap::{Args, Parser, ValueEnum};

use super::RigCommand;
use super::merge::Replay;

/// The engines `hil plan` writes for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Engine {
    /// A Slurm job array (`sbatch DIR/submit`): task K runs shard K.
    Slurm,
    /// A Kubernetes Indexed Job (DIR/job.yaml; `sh DIR/submit` applies it).
    Kubernetes,
    /// GNU parallel, over this machine's cores or, with `--sshloginfile`, ssh hosts.
    Parallel,
}

/// `hil plan`'s own options (before or after the command's).
#[derive(Args, Debug, Clone, Default)]
pub struct PlanOptions {
    /// How many shards.
    #[arg(long)]
    pub shards: Option<usize>,
    /// slurm, kubernetes or parallel.
    #[arg(long, value_enum)]
    pub engine: Option<Engine>,
    /// Where submit and merge (and job.yaml) are written.
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Where the shards write their parts (default DIR/parts): a path every node sees, e.g. a
    /// shared volume; for Kubernetes the path in the container where --claim is mounted.
    #[arg(long)]
    pub parts: Option<PathBuf>,
    /// The hil the shards run (default: this hil's absolute path; for Kubernetes `hil` on the
    /// image's PATH). DIR/merge runs it too (for Kubernetes, this hil): parts merge only with
    /// the build that ran them.
    #[arg(long)]
    pub hil: Option<String>,
    /// Kubernetes: the container image with hil in it (this build).
    #[arg(long)]
    pub image: Option<String>,
    /// Kubernetes: the PersistentVolumeClaim mounted at --parts.
    #[arg(long)]
    pub claim: Option<String>,
    /// Slurm: an extra #SBATCH option, e.g. --sbatch=--partition=short (repeatable).
    #[arg(long, allow_hyphen_values = true)]
    pub sbatch: Vec<String>,
}

/// `hil plan`'s arguments.
#[derive(Args, Debug)]
pub struct PlanArgs {
    /// `hil plan`'s own options.
    #[command(flatten)]
    pub opts: PlanOptions,
    /// The command and its arguments: campaign|capability|sweep ARGS… (`hil plan`'s own
    /// options may follow them).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, required = true)]
    pub command: Vec<String>,
}

/// `hil plan`'s options alone, to read those that followed the command's.
#[derive(Parser, Debug)]
#[command(name = "hil plan")]
struct Own {
    #[command(flatten)]
    opts: PlanOptions,
}

/// `hil plan`'s option names, as they are taken out of the command's.
const OWN: [&str; 8] = [
    "--shards", "--engine", "--dir", "--parts", "--hil", "--image", "--claim", "--sbatch",
];

/// `words` without `hil plan`'s own options (returned apart).
fn split_own(words: &[String]) -> (Vec<String>, Vec<String>) {
    let (mut rest, mut own) = (vec![], vec![]);
    let mut it = words.iter();
    while let Some(w) = it.next() {
        if OWN.iter().any(|n| w.starts_with(&format!("{n}="))) {
            own.push(w.clone());
        } else if OWN.contains(&w.as_str()) {
            own.push(w.clone());
            own.extend(it.next().cloned());
        } else {
            rest.push(w.clone());
        }
    }
    (rest, own)
}

fn either<T>(name: &str, a: Option<T>, b: Option<T>) -> Result<Option<T>> {
    match (a, b) {
        (Some(_), Some(_)) => bail!("--{name} given twice"),
        (a, b) => Ok(a.or(b)),
    }
}

/// A word for sh, quoted when it needs to be.
fn q(word: &str) -> Result<String> {
    Ok(shlex::try_quote(word)
        .with_context(|| format!("{word:?} cannot be put on a shell's command line"))?
        .into_owned())
}

fn q_path(p: &Path) -> Result<String> {
    q(p.to_str()
        .with_context(|| format!("{} is not UTF-8", p.display()))?)
}

/// `hil plan`.
pub fn run(a: &PlanArgs) -> Result<()> {
    let (command_words, own) = split_own(&a.command);
    let after = Own::try_parse_from(std::iter::once("hil plan".to_string()).chain(own))
        .map_err(|e| anyhow::anyhow!("{}", e.render()))?
        .opts;
    let before = a.opts.clone();
    let shards =
        either("shards", before.shards, after.shards)?.context("--shards N: how many shards")?;
    let engine = either("engine", before.engine, after.engine)?
        .context("--engine slurm|kubernetes|parallel")?;
    let dir = either("dir", before.dir, after.dir)?.context("--dir DIR: where to write")?;
    let parts = either("parts", before.parts, after.parts)?;
    let hil = either("hil", before.hil, after.hil)?;
    let image = either("image", before.image, after.image)?;
    let claim = either("claim", before.claim, after.claim)?;
    let sbatch: Vec<String> = before.sbatch.into_iter().chain(after.sbatch).collect();
    ensure!(
        (1..=crate::shard::MAX_SHARDS).contains(&shards),
        "--shards must be 1 to {}",
        crate::shard::MAX_SHARDS
    );
    let Some((command, args)) = command_words.split_first() else {
        bail!("which command: hil plan campaign|capability|sweep ARGS…");
    };
    // The command line as hil will parse it on the nodes: wrong options fail here, not there.
    let replay = Replay::parse(command, args)?;
    let shard_args = match &replay.command {
        RigCommand::Campaign(c) => &c.shard,
        RigCommand::Capability(c) => &c.shard,
        RigCommand::Sweep(c) => &c.shard,
        _ => bail!("`hil {command}` does not run in shards (campaign, capability, sweep do)"),
    };
    ensure!(
        shard_args.shard.is_none() && shard_args.part.is_none(),
        "the plan gives each shard its --shard and --part: leave them out"
    );
    std::fs::create_dir_all(&dir).with_context(|| format!("--dir {}", dir.display()))?;
    let dir = std::path::absolute(&dir)?;
    let parts = std::path::absolute(parts.unwrap_or_else(|| dir.join("parts")))?;
    let here = std::env::current_exe()
        .context("finding hil's executable")?
        .to_string_lossy()
        .into_owned();
    let shard_hil = hil.clone().unwrap_or_else(|| match engine {
        Engine::Kubernetes => "hil".into(),
        _ => here.clone(),
    });
    let merge_hil = if engine == Engine::Kubernetes {
        here.clone()
    } else {
        shard_hil.clone()
    };
    let described = format!("hil {}", command_words.join(" "));
    // The shard's command for sh, with K set beforehand.
    let words = std::iter::once(shard_hil.as_str())
        .chain(command_words.iter().map(String::as_str))
        .map(q)
        .collect::<Result<Vec<_>>>()?
        .join(" ");
    let pq = q_path(&parts)?;
    let shard_line = format!(
        "mkdir -p {pq}\nexec {words} --shard \"$K/{shards}\" --part {pq}/\"$K\".json --progress lines"
    );
    let write = |name: &str, text: String| -> Result<()> {
        let p = dir.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
        set_executable(&p)
    };
    match engine {
        Engine::Parallel => {
            write(
                "shard",
                format!(
                    "#!/bin/sh\n# Shard K (sh shard K, K = 1 … {shards}) of `{described}`: writes \
                     its part to {}/K.json.\nset -eu\nK=\"$1\"\n{shard_line}\n",
                    parts.display()
                ),
            )?;
            write(
                "submit",
                format!(
                    "#!/bin/sh\n# GNU parallel runs the {shards} shards of `{described}` over \
                     this machine's cores,\n# or over ssh hosts: sh submit --sshloginfile \
                     FILE (every host needs hil,\n# this folder and {} at the same paths: a \
                     shared filesystem). Then sh merge.\n# Other arguments go to parallel too \
                     (--jobs N: shards at a time; each shard uses its host's cores).\nset -eu\n\
                     exec parallel --halt now,fail=1 --line-buffer --quote \"$@\" sh {} \
                     ::: $(seq 1 {shards})\n",
                    parts.display(),
                    q_path(&dir.join("shard"))?
                ),
            )?;
        }
        Engine::Slurm => {
            let logs = dir.join("logs");
            let extra: String = sbatch.iter().map(|o| format!("#SBATCH {o}\n")).collect();
            write(
                "submit",
                format!(
                    "#!/bin/sh\n#SBATCH --job-name=hil-{command}\n#SBATCH --array=1-{shards}\n\
                     #SBATCH --output={}/shard-%a.log\n{extra}\
                     # A Slurm job array: task K (SLURM_ARRAY_TASK_ID, 1 … {shards}) runs shard \
                     K of\n# `{described}` and writes {}/K.json; each shard uses the cores \
                     Slurm gives it\n# (--sbatch=--cpus-per-task=N). Submit with sbatch submit \
                     (or sh submit, which calls\n# sbatch); once the array is done, sh merge.\n\
                     set -eu\nif [ -z \"${{SLURM_ARRAY_TASK_ID:-}}\" ]; then\n  mkdir -p {}\n  \
                     exec sbatch \"$@\" \"$0\"\nfi\nK=\"$SLURM_ARRAY_TASK_ID\"\n{shard_line}\n",
                    logs.display(),
                    parts.display(),
                    q_path(&logs)?
                ),
            )?;
        }
        Engine::Kubernetes => {
            let image = image.context("--image: the container image with hil in it")?;
            let claim = claim.unwrap_or_else(|| "hil-parts".into());
            let json = |s: &str| serde_json::to_string(s).unwrap_or_default();
            let script = format!("K=$((JOB_COMPLETION_INDEX + 1))\n{shard_line}\n");
            let name = format!("hil-{command}");
            write(
                "job.yaml",
                format!(
                    "# A Kubernetes Indexed Job: pod JOB_COMPLETION_INDEX (0 … {last}) runs shard \
                     JOB_COMPLETION_INDEX + 1 of\n# `{described}` and writes its part to the \
                     claim {claim} mounted at {parts}.\n\
                     apiVersion: batch/v1\nkind: Job\nmetadata:\n  name: {name}\nspec:\n  \
                     completions: {shards}\n  parallelism: {shards}\n  completionMode: Indexed\n  \
                     backoffLimit: {shards}\n  template:\n    spec:\n      restartPolicy: Never\n      \
                     containers:\n        - name: hil\n          image: {image}\n          \
                     command: [\"sh\", \"-c\", {script}]\n          volumeMounts:\n            \
                     - name: parts\n              mountPath: {mount}\n      volumes:\n        \
                     - name: parts\n          persistentVolumeClaim:\n            claimName: {claimq}\n",
                    last = shards - 1,
                    parts = parts.display(),
                    image = json(&image),
                    script = json(&script),
                    mount = json(&parts.to_string_lossy()),
                    claimq = json(&claim),
                ),
            )?;
            write(
                "submit",
                format!(
                    "#!/bin/sh\n# Starts the Indexed Job of the {shards} shards of \
                     `{described}` and waits for it;\n# then sh merge, where the claim {claim} \
                     is mounted at {} (or the parts copied there).\nset -eu\n\
                     kubectl apply -f {}\nexec kubectl wait --for=condition=complete \
                     --timeout=24h job/{name} \"$@\"\n",
                    parts.display(),
                    q_path(&dir.join("job.yaml"))?
                ),
            )?;
        }
    }
    write(
        "merge",
        format!(
            "#!/bin/sh\n# Prints the result of `{described}` from its {shards} shards' parts \
             (refusing\n# missing, duplicated or mismatched ones). Other arguments go to hil \
             merge (--report DIR, --json).\nset -eu\nexec {} merge \"$@\" {pq}/*.json\n",
            q(&merge_hil)?
        ),
    )?;
    eprintln!(
        "hil plan: {shards} shards of `{described}` for {engine:?}: {} (then {})",
        dir.join("submit").display(),
        dir.join("merge").display()
    );
    Ok(())
}

fn set_executable(p: &Path) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o755))
        .with_context(|| format!("making {} executable", p.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plans_own_options_are_told_from_the_commands() {
        let w: Vec<String> = [
            "campaign",
            "--seeds",
            "20",
            "--shards",
            "4",
            "--json",
            "--engine=slurm",
            "--dir",
            "D",
        ]
        .map(String::from)
        .to_vec();
        let (rest, own) = split_own(&w);
        assert_eq!(rest, vec!["campaign", "--seeds", "20", "--json"]);
        assert_eq!(own, vec!["--shards", "4", "--engine=slurm", "--dir", "D"]);
    }
}
