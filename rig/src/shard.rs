//! A multi-run command cut into shards for other machines, and put back together: which runs
//! a shard owns (`--shard K/N`), the part file each shard writes (its runs' results with the
//! identity of what produced them) and the checks `hil merge` makes before it trusts the parts
//! (every shard once, one command, one set of inputs, one `hil`).
//!
//! Shard K of N (K counts from 1, as Slurm's `--array=1-N` and GNU parallel's `{#}` do; the
//! Kubernetes manifest adds one to its 0-based index) owns the runs whose index i (in the
//! order the command runs them on one machine) has i mod N = K − 1: round robin, so each shard
//! gets a share of every group, set and direction, and the shards take about as long as each
//! other even when the runs' lengths vary along the grid.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail, ensure};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The most shards a command is cut into: past the runs of any real campaign on any real
/// cluster; more is a typo.
pub const MAX_SHARDS: usize = 10_000;

/// The part files' format; a part of another format is refused, not misread.
pub const PART_FORMAT: &str = "hil-part/1";

/// `--shard K/N`: shard K (1-based) of N.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Shard {
    /// 1 … `count`.
    pub index: usize,
    /// N.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        let Some((k, n)) = s.split_once('/') else {
            bail!("shard {s:?}: expected K/N, e.g. 2/4 (shard 2 of 4; K counts from 1)");
        };
        let k: usize = k
            .trim()
            .parse()
            .with_context(|| format!("shard {s:?}: K ({k:?}) is not a whole number"))?;
        let n: usize = n
            .trim()
            .parse()
            .with_context(|| format!("shard {s:?}: N ({n:?}) is not a whole number"))?;
        ensure!(
            (1..=MAX_SHARDS).contains(&n),
            "shard {s:?}: N must be 1 to {MAX_SHARDS}"
        );
        ensure!(
            (1..=n).contains(&k),
            "shard {s:?}: K must be 1 to {n} (K counts from 1: 1/{n} … {n}/{n})"
        );
        Ok(Shard { index: k, count: n })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// Whether run `i` (0-based, in the command's own order) is this shard's.
    pub fn owns(&self, i: usize) -> bool {
        i % self.count == self.index - 1
    }

    /// This shard's runs among `jobs`.
    pub fn runs(&self, jobs: usize) -> Vec<usize> {
        (0..jobs).filter(|&i| self.owns(i)).collect()
    }
}

/// What produced a part: parts merge only when all three agree, and with the `hil` that
/// merges them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Identity {
    /// `hil`'s version.
    pub hil_version: String,
    /// SHA-256 of the `hil` executable that ran the shard: two builds of one version may
    /// differ in their physics, and a run's figures are only comparable within one build.
    pub build_sha256: String,
    /// SHA-256 of the command, its arguments and the contents of every file its runs read
    /// (scenario TOMLs, the noise recording): see [`inputs_sha256`].
    pub inputs_sha256: String,
}

/// One shard's results.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Part {
    /// [`PART_FORMAT`].
    pub format: String,
    /// The `hil` command (`campaign`, `capability`, `sweep`).
    pub command: String,
    /// Its arguments, without those that only say how this shard ran (`--shard`, `--part`,
    /// `--jobs`, `--progress`): the merge runs the command's output code with them.
    pub args: Vec<String>,
    /// What produced it.
    pub identity: Identity,
    /// `K/N`.
    pub shard: String,
    /// The whole command's runs (all shards').
    pub runs: usize,
    /// The shard's wall time, s.
    pub wall_s: f64,
    /// The workers that ran its runs.
    pub workers: usize,
    /// Its runs' results, by run index.
    pub results: Vec<RunResult>,
}

/// One run's result in a part.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunResult {
    /// The run's index in the command's own order.
    pub run: usize,
    /// Its result, as the command's runs return it.
    pub value: serde_json::Value,
}

/// SHA-256 of the running executable (once per process: it is tens of MB).
pub fn build_sha256() -> Result<String> {
    static BUILD: std::sync::OnceLock<Result<String, String>> = std::sync::OnceLock::new();
    BUILD
        .get_or_init(|| {
            let exe =
                std::env::current_exe().map_err(|e| format!("finding hil's executable: {e}"))?;
            // Streamed, not read whole: the shard's runs report their peak memory, which
            // a copy of the executable would inflate.
            let mut h = Sha256::new();
            std::fs::File::open(&exe)
                .and_then(|mut f| std::io::copy(&mut f, &mut h))
                .map_err(|e| format!("reading hil's executable {}: {e}", exe.display()))?;
            Ok(hex(&h.finalize()))
        })
        .clone()
        .map_err(anyhow::Error::msg)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 over `command`, `args` and the contents of `files` (each by its file name, not its
/// path: a shared volume mounted elsewhere on another node holds the same inputs), each item
/// length-prefixed so no two lists hash alike.
pub fn inputs_sha256(command: &str, args: &[String], files: &[PathBuf]) -> Result<String> {
    let mut h = Sha256::new();
    let mut item = |b: &[u8]| {
        h.update((b.len() as u64).to_le_bytes());
        h.update(b);
    };
    item(PART_FORMAT.as_bytes());
    item(command.as_bytes());
    item(&(args.len() as u64).to_le_bytes());
    for a in args {
        item(a.as_bytes());
    }
    for f in files {
        let name = f.file_name().map(|n| n.to_string_lossy().into_owned());
        item(name.unwrap_or_default().as_bytes());
        item(&std::fs::read(f).with_context(|| format!("reading {}", f.display()))?);
    }
    Ok(hex(&h.finalize()))
}

/// The identity of this `hil` running `command` with `args` over `files`.
pub fn identity(command: &str, args: &[String], files: &[PathBuf]) -> Result<Identity> {
    Ok(Identity {
        hil_version: env!("CARGO_PKG_VERSION").to_string(),
        build_sha256: build_sha256()?,
        inputs_sha256: inputs_sha256(command, args, files)?,
    })
}

/// Writes `part` to `path` (whole or not at all: a shard killed while writing leaves no part
/// that looks complete).
pub fn write_part(path: &Path, part: &Part) -> Result<()> {
    if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d).with_context(|| format!("--part: creating {}", d.display()))?;
    }
    let tmp = path.with_extension("json.partial");
    std::fs::write(&tmp, serde_json::to_vec(part)?)
        .with_context(|| format!("--part {}: cannot write", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("--part {}: cannot write", path.display()))
}

/// Reads a part file.
pub fn read_part(path: &Path) -> Result<Part> {
    let bytes = std::fs::read(path).with_context(|| format!("reading part {}", path.display()))?;
    let v: serde_json::Value = serde_json::from_slice(&bytes)
        .with_context(|| format!("{}: not a part (not JSON)", path.display()))?;
    ensure!(
        v["format"] == PART_FORMAT,
        "{}: not a part of this hil's format ({PART_FORMAT}; it says {})",
        path.display(),
        v["format"]
    );
    serde_json::from_value(v).with_context(|| format!("{}: a malformed part", path.display()))
}

/// The parts' results in run order, once they are seen to be every shard of one command
/// exactly once, all from the same inputs and the same `hil` as `expected` (this `hil`'s
/// identity for the parts' command, arguments and files as they are now). Errors name the
/// parts at fault.
pub fn gather(parts: &[(PathBuf, Part)], expected: &Identity) -> Result<Vec<serde_json::Value>> {
    let Some((first_path, first)) = parts.first() else {
        bail!("no parts to merge");
    };
    let name = |p: &Path| p.display().to_string();
    for (p, part) in parts {
        ensure!(
            part.command == first.command && part.args == first.args,
            "{} is a part of `hil {} {}`, {} of `hil {} {}`: they do not merge",
            name(p),
            part.command,
            part.args.join(" "),
            name(first_path),
            first.command,
            first.args.join(" ")
        );
        if part.identity.build_sha256 != expected.build_sha256
            || part.identity.hil_version != expected.hil_version
        {
            bail!(
                "{} was written by another hil (version {}, build {}) than this one (version {}, \
                 build {}): merge with the hil that ran the shards, and run every shard with it",
                name(p),
                part.identity.hil_version,
                short(&part.identity.build_sha256),
                expected.hil_version,
                short(&expected.build_sha256)
            );
        }
        if part.identity.inputs_sha256 != expected.inputs_sha256 {
            bail!(
                "{} was run from other inputs (a scenario, recording or argument that differs: \
                 inputs {}) than the files here give (inputs {}): it is not a part of this `hil {}`",
                name(p),
                short(&part.identity.inputs_sha256),
                short(&expected.inputs_sha256),
                part.command
            );
        }
    }
    // Every shard once.
    let mut by_shard: BTreeMap<usize, Vec<&Path>> = BTreeMap::new();
    let mut count = None;
    for (p, part) in parts {
        let s: Shard = part
            .shard
            .parse()
            .with_context(|| format!("{}: its shard", name(p)))?;
        match count {
            None => count = Some((s.count, p)),
            Some((n, q)) => ensure!(
                n == s.count,
                "{} is shard {s} but {} is one of {n} shards: they come from different plans",
                name(p),
                name(q)
            ),
        }
        ensure!(
            part.runs == first.runs,
            "{} counts {} runs in all, {} counts {}",
            name(p),
            part.runs,
            name(first_path),
            first.runs
        );
        by_shard.entry(s.index).or_default().push(p);
    }
    let n = count.map_or(0, |(n, _)| n);
    let twice: Vec<String> = by_shard
        .iter()
        .filter(|(_, ps)| ps.len() > 1)
        .map(|(k, ps)| {
            let ps: Vec<String> = ps.iter().map(|p| name(p)).collect();
            format!("shard {k}/{n} ({})", ps.join(", "))
        })
        .collect();
    ensure!(twice.is_empty(), "duplicated: {}", twice.join("; "));
    let missing: Vec<String> = (1..=n)
        .filter(|k| !by_shard.contains_key(k))
        .map(|k| format!("{k}/{n}"))
        .collect();
    ensure!(
        missing.is_empty(),
        "missing shard{} {} of `hil {}` ({} of {n} parts given)",
        if missing.len() == 1 { "" } else { "s" },
        missing.join(", "),
        first.command,
        parts.len()
    );
    // Each part holds exactly its shard's runs.
    let mut results: Vec<Option<serde_json::Value>> = vec![None; first.runs];
    for (p, part) in parts {
        let s: Shard = part.shard.parse()?;
        let mine: Vec<usize> = part.results.iter().map(|r| r.run).collect();
        ensure!(
            mine == s.runs(first.runs),
            "{}: shard {s}'s runs are not all there (a shard that stopped part-way?)",
            name(p)
        );
        for r in &part.results {
            results[r.run] = Some(r.value.clone());
        }
    }
    Ok(results.into_iter().flatten().collect())
}

fn short(h: &str) -> &str {
    &h[..h.len().min(12)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn k_of_n_is_checked_and_the_shards_partition_the_runs() {
        for bad in ["0/4", "5/4", "2", "a/4", "1/0", "-1/4", "1/100000"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
        let s: Shard = "2/4".parse().unwrap();
        assert_eq!((s.index, s.count, s.to_string()), (2, 4, "2/4".into()));
        assert_eq!(s.runs(10), vec![1, 5, 9]);
        let mut all: Vec<usize> = (1..=4)
            .flat_map(|k| Shard { index: k, count: 4 }.runs(10))
            .collect();
        all.sort();
        assert_eq!(all, (0..10).collect::<Vec<_>>());
    }

    fn part(shard: &str, runs: usize, inputs: &str) -> Part {
        let s: Shard = shard.parse().unwrap();
        Part {
            format: PART_FORMAT.into(),
            command: "campaign".into(),
            args: vec!["--seeds".into(), "5".into()],
            identity: Identity {
                hil_version: "1".into(),
                build_sha256: "b".into(),
                inputs_sha256: inputs.into(),
            },
            shard: shard.into(),
            runs,
            wall_s: 1.0,
            workers: 1,
            results: s
                .runs(runs)
                .into_iter()
                .map(|i| RunResult {
                    run: i,
                    value: serde_json::json!(i * 10),
                })
                .collect(),
        }
    }

    #[test]
    fn the_parts_merge_only_whole_and_alike() {
        let id = Identity {
            hil_version: "1".into(),
            build_sha256: "b".into(),
            inputs_sha256: "i".into(),
        };
        let p = |s: &str, f: &str| (PathBuf::from(f), part(s, 5, "i"));
        let ok = gather(&[p("2/2", "b.json"), p("1/2", "a.json")], &id).unwrap();
        assert_eq!(
            ok,
            (0..5)
                .map(|i| serde_json::json!(i * 10))
                .collect::<Vec<_>>()
        );
        let e = gather(&[p("1/3", "a.json"), p("3/3", "c.json")], &id).unwrap_err();
        assert!(e.to_string().contains("missing shard 2/3"), "{e}");
        let e = gather(
            &[p("1/2", "a.json"), p("1/2", "x.json"), p("2/2", "b")],
            &id,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("shard 1/2 (a.json, x.json)"), "{e}");
        let mut other = p("2/2", "other.json");
        other.1.identity.inputs_sha256 = "j".into();
        let e = gather(&[p("1/2", "a.json"), other.clone()], &id).unwrap_err();
        assert!(
            e.to_string()
                .contains("other.json was run from other inputs"),
            "{e}"
        );
        other.1.identity = id.clone();
        other.1.identity.build_sha256 = "c".into();
        let e = gather(&[p("1/2", "a.json"), other], &id).unwrap_err();
        assert!(
            e.to_string()
                .contains("other.json was written by another hil"),
            "{e}"
        );
        let mut short = p("2/2", "b.json");
        short.1.results.pop();
        assert!(gather(&[p("1/2", "a.json"), short], &id).is_err());
    }
}
