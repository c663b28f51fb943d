//! Campaigns beyond one machine: `hil plan` for GNU parallel, Slurm and Kubernetes, each
//! shard run as the engine runs it (for Slurm and Kubernetes here, one after another, with
//! the index variable the engine sets), and `hil merge` printing what the whole command
//! prints; the merge's refusals; `--jobs` and `--progress lines`.
//!
//! What may differ between two runs of one command on one machine differs here too, and only
//! that: the wall times (`wall_s`, a merge's being the shards' sum) and a run's peak memory
//! (`peak_rss_mb`, the process's). Everything else is compared byte for byte.

mod common;
use common::HIL;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const CAMPAIGN: &[&str] = &["campaign", "--seeds", "20", "--json", "--duration", "60"];
const CAPABILITY: &[&str] = &[
    "capability",
    "--json",
    "--duration",
    "60",
    "--step-deg",
    "120",
    "--max-wind-kn",
    "40",
    "--resolution-kn",
    "5",
];
const SWEEP: &[&str] = &[
    "sweep",
    "--json",
    "--sets",
    "1,2",
    "--omega-n",
    "0.04,0.08",
    "--seeds",
    "2",
];

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hil-shards-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(c: &mut Command) -> Output {
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "{c:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn hil(args: &[&str]) -> Output {
    run(Command::new(HIL).args(args))
}

fn plan(dir: &Path, engine: &str, shards: &str, command: &[&str], extra: &[&str]) {
    let mut args = vec!["plan"];
    args.extend(command);
    args.extend([
        "--shards",
        shards,
        "--engine",
        engine,
        "--dir",
        dir.to_str().unwrap(),
    ]);
    args.extend(extra);
    hil(&args);
}

fn merge(dir: &Path) -> Vec<u8> {
    run(Command::new("sh").arg(dir.join("merge"))).stdout
}

/// `v` with the values of the keys that time or weigh a run nulled.
fn untimed(stdout: &[u8]) -> serde_json::Value {
    fn walk(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, x) in m.iter_mut() {
                    if k == "wall_s" || k == "peak_rss_mb" {
                        assert!(x.is_number() || x.is_null(), "{k}: {x}");
                        *x = serde_json::Value::Null;
                    } else {
                        walk(x);
                    }
                }
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(walk),
            _ => {}
        }
    }
    let mut v: serde_json::Value = serde_json::from_slice(stdout).unwrap();
    walk(&mut v);
    v
}

/// The merged output is the whole command's: byte for byte for the campaign (its JSON has no
/// timings), key for key but the timings for the others.
fn assert_same(command: &[&str], whole: &[u8], merged: &[u8]) {
    if command[0] == "campaign" {
        assert_eq!(
            String::from_utf8_lossy(merged),
            String::from_utf8_lossy(whole)
        );
    } else {
        assert_eq!(untimed(merged), untimed(whole), "{command:?}");
    }
}

#[test]
fn gnu_parallel_runs_the_shards_and_the_merge_prints_the_whole() {
    if Command::new("parallel").arg("--version").output().is_err() {
        println!("skipped: GNU parallel is not installed (./scripts/setup installs it)");
        return;
    }
    for (k, command) in [CAMPAIGN, CAPABILITY, SWEEP].into_iter().enumerate() {
        let whole = hil(command).stdout;
        let dir = scratch(&format!("parallel-{k}"));
        plan(&dir, "parallel", "4", command, &[]);
        let submit = run(Command::new("sh").arg(dir.join("submit")));
        assert!(
            String::from_utf8_lossy(&submit.stderr).contains("shard 4/4"),
            "{}",
            String::from_utf8_lossy(&submit.stderr)
        );
        assert_eq!(std::fs::read_dir(dir.join("parts")).unwrap().count(), 4);
        assert_same(command, &whole, &merge(&dir));
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn the_slurm_array_script_run_task_by_task_merges_to_the_whole() {
    for (k, command) in [CAMPAIGN, CAPABILITY, SWEEP].into_iter().enumerate() {
        let whole = hil(command).stdout;
        let dir = scratch(&format!("slurm-{k}"));
        plan(&dir, "slurm", "3", command, &["--sbatch=--cpus-per-task=2"]);
        let script = std::fs::read_to_string(dir.join("submit")).unwrap();
        for line in [
            "#SBATCH --array=1-3",
            "#SBATCH --cpus-per-task=2",
            "SLURM_ARRAY_TASK_ID",
        ] {
            assert!(script.contains(line), "{line} in {script}");
        }
        for task in 1..=3 {
            // As a Slurm node runs an array task: the script with its task's id set.
            run(Command::new("sh")
                .arg(dir.join("submit"))
                .env("SLURM_ARRAY_TASK_ID", task.to_string()));
        }
        assert_same(command, &whole, &merge(&dir));
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn the_kubernetes_indexed_job_run_pod_by_pod_merges_to_the_whole() {
    for (k, command) in [CAMPAIGN, CAPABILITY, SWEEP].into_iter().enumerate() {
        let whole = hil(command).stdout;
        let dir = scratch(&format!("kubernetes-{k}"));
        plan(
            &dir,
            "kubernetes",
            "2",
            command,
            // Here the pods' hil is this one, and the claim's mount this machine's folder.
            &["--image", "registry.example/hil:test", "--hil", HIL],
        );
        let yaml = dir.join("job.yaml");
        let read = Command::new("python3")
            .args([
                "-c",
                "import json, sys, yaml; print(json.dumps(yaml.safe_load(open(sys.argv[1]))))",
            ])
            .arg(&yaml)
            .output()
            .expect("python3 (./scripts/setup installs it and python3-yaml)");
        assert!(
            read.status.success(),
            "job.yaml is not YAML (or python3-yaml is missing: ./scripts/setup): {}",
            String::from_utf8_lossy(&read.stderr)
        );
        let job: serde_json::Value = serde_json::from_slice(&read.stdout).unwrap();
        assert_eq!(job["apiVersion"], "batch/v1");
        assert_eq!(job["kind"], "Job");
        assert_eq!(job["spec"]["completionMode"], "Indexed");
        assert_eq!(job["spec"]["completions"], 2);
        let pod = &job["spec"]["template"]["spec"];
        assert_eq!(pod["restartPolicy"], "Never");
        let container = &pod["containers"][0];
        assert_eq!(container["image"], "registry.example/hil:test");
        assert_eq!(
            container["volumeMounts"][0]["mountPath"],
            dir.join("parts").to_str().unwrap()
        );
        let argv: Vec<String> = container["command"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w.as_str().unwrap().to_string())
            .collect();
        for index in 0..2 {
            // As the Job controller starts pod `index`.
            run(Command::new(&argv[0])
                .args(&argv[1..])
                .env("JOB_COMPLETION_INDEX", index.to_string()));
        }
        assert_same(command, &whole, &merge(&dir));
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn the_human_text_and_the_report_merge_too() {
    let command = ["campaign", "--seeds", "6", "--duration", "60"];
    let whole = String::from_utf8(hil(&command).stdout).unwrap();
    let dir = scratch("human");
    let parts: Vec<String> = (1..=2)
        .map(|k| {
            let part = dir.join(format!("{k}.json")).to_str().unwrap().to_string();
            let mut args = command.to_vec();
            let shard = format!("{k}/2");
            args.extend(["--shard", &shard, "--part", &part, "--progress", "off"]);
            let out = hil(&args);
            assert!(out.stdout.is_empty(), "a shard prints no result");
            part
        })
        .collect();
    let report = dir.join("report");
    let mut args = vec!["merge", "--report", report.to_str().unwrap()];
    args.extend(parts.iter().map(String::as_str));
    let merged = String::from_utf8(hil(&args).stdout).unwrap();
    // All but the last line ("6 runs in 0.1 s") byte for byte.
    let body = |t: &str| t.trim_end().rsplit_once('\n').unwrap().0.to_string();
    assert_eq!(body(&merged), body(&whole));
    assert!(merged.trim_end().ends_with(" s") && merged.contains("\n6 runs in "));
    for f in ["histograms.png", "summary.md"] {
        assert!(report.join(f).is_file(), "{f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn merge_fails(parts: &[PathBuf]) -> String {
    let out = Command::new(HIL).arg("merge").args(parts).output().unwrap();
    assert!(!out.status.success(), "hil merge {parts:?} succeeded");
    assert!(out.stdout.is_empty());
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn missing_duplicated_and_foreign_parts_are_refused_by_name() {
    let dir = scratch("refusals");
    let scenario = dir.join("mine.toml");
    let fig16 = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/scenarios/paper-fig16.toml"
    );
    std::fs::copy(fig16, &scenario).unwrap();
    let part = |k: usize| dir.join(format!("{k}.json"));
    let shard = |k: usize, extra: &[&str]| {
        let (s, p) = (format!("{k}/3"), part(k));
        let mut args = vec!["campaign", "--seeds", "6", "--duration", "60", "--json"];
        args.extend(["--scenario", scenario.to_str().unwrap()]);
        args.extend([
            "--shard",
            &s,
            "--part",
            p.to_str().unwrap(),
            "--progress",
            "off",
        ]);
        args.extend(extra);
        hil(&args);
    };
    for k in 1..=3 {
        shard(k, &[]);
    }
    let all = [part(1), part(2), part(3)];
    // The three merge, whatever their order; the refusals below are of these.
    hil(&[
        "merge",
        all[2].to_str().unwrap(),
        all[0].to_str().unwrap(),
        all[1].to_str().unwrap(),
    ]);
    let e = merge_fails(&[part(1), part(3)]);
    assert!(e.contains("missing shard 2/3"), "{e}");
    let copy = dir.join("copy-of-1.json");
    std::fs::copy(part(1), &copy).unwrap();
    let e = merge_fails(&[part(1), part(2), part(3), copy.clone()]);
    assert!(
        e.contains("duplicated")
            && e.contains(&format!("{}, {}", part(1).display(), copy.display())),
        "{e}"
    );
    // A part of another campaign (other arguments).
    let other = dir.join("other.json");
    let mut args = vec!["campaign", "--seeds", "6", "--duration", "90", "--json"];
    args.extend(["--scenario", scenario.to_str().unwrap()]);
    args.extend([
        "--shard",
        "2/3",
        "--part",
        other.to_str().unwrap(),
        "--progress",
        "off",
    ]);
    hil(&args);
    let e = merge_fails(&[part(1), other.clone(), part(3)]);
    assert!(
        e.contains(&other.display().to_string()) && e.contains("do not merge"),
        "{e}"
    );
    // Another binary: the part says so.
    let mut v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(part(2)).unwrap()).unwrap();
    v["identity"]["build_sha256"] = "0".repeat(64).into();
    let foreign = dir.join("foreign-build.json");
    std::fs::write(&foreign, v.to_string()).unwrap();
    let e = merge_fails(&[part(1), foreign.clone(), part(3)]);
    assert!(
        e.contains(&format!("{} was written by another hil", foreign.display())),
        "{e}"
    );
    // The scenario changed since the shards ran: the parts are of another scenario.
    let text = std::fs::read_to_string(&scenario).unwrap();
    std::fs::write(&scenario, format!("{text}\n# edited\n")).unwrap();
    let e = merge_fails(&all);
    assert!(e.contains("was run from other inputs"), "{e}");
    // Not a part at all.
    std::fs::write(&copy, "{}").unwrap();
    let e = merge_fails(&[copy]);
    assert!(e.contains("not a part"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn shards_and_jobs_are_checked_and_jobs_1_is_one_worker_with_eta_lines() {
    for (bad, says) in [
        ("0/4", "K must be 1 to 4"),
        ("5/4", "K must be 1 to 4"),
        ("4", "expected K/N"),
        ("1/0", "N must be 1"),
    ] {
        let out = Command::new(HIL)
            .args([
                "campaign",
                "--seeds",
                "2",
                "--shard",
                bad,
                "--part",
                "/dev/null",
            ])
            .output()
            .unwrap();
        assert!(!out.status.success());
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(e.contains(says), "--shard {bad}: {e}");
    }
    let out = Command::new(HIL)
        .args(["campaign", "--seeds", "2", "--jobs", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    // stderr is a pipe here, not a terminal: lines, each with done/total, rate and ETA, and
    // at the end the workers that ran the runs.
    for (jobs, most) in [("1", 1), ("2", 2)] {
        let out = Command::new(HIL)
            .args([
                "campaign",
                "--seeds",
                "8",
                "--duration",
                "60",
                "--json",
                "--jobs",
                jobs,
            ])
            .args(["--progress", "lines"])
            .output()
            .unwrap();
        assert!(out.status.success());
        let e = String::from_utf8_lossy(&out.stderr);
        let eta: Vec<&str> = e.lines().filter(|l| l.contains("ETA")).collect();
        assert!(
            !eta.is_empty()
                && eta
                    .iter()
                    .all(|l| l.contains("/8 runs") && l.contains("runs/s")),
            "{e}"
        );
        let last = e.lines().last().unwrap();
        let workers: usize = last
            .rsplit_once(", ")
            .and_then(|(_, w)| w.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("{last}"));
        assert!(last.starts_with("hil campaign: 8/8 runs in "), "{last}");
        assert!((1..=most).contains(&workers), "--jobs {jobs}: {last}");
        if jobs == "1" {
            assert_eq!(workers, 1, "{last}");
        }
    }
}
