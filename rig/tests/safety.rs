//! `hil` when the rig goes wrong under it: a plant that stops reading its jets line stops the
//! run naming the line; outputs that fail mid-run (a file-size limit standing in for a full
//! disk) still leave the summary, with a non-zero exit; concurrent lockstep runs take
//! different CPUs; a frame key is refused on the ADAM-4024 path.

// reason: tests bound their own wall time.
#![allow(clippy::disallowed_methods)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::HIL;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rig-safety-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn calm_short() -> String {
    concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/scenarios/calm-short.toml"
    )
    .into()
}

/// The processes of the `hil` whose pid is `pid` (their command lines hold its scratch
/// folder, hil-PID-…): (pid, command line).
fn children_of(pid: u32) -> Vec<(u32, String)> {
    let out = Command::new("pgrep")
        .args(["-af", &format!("hil-{pid}-")])
        .output()
        .expect("pgrep");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| !l.contains("pgrep"))
        .filter_map(|l| {
            let (p, cmd) = l.split_once(' ')?;
            Some((p.parse().ok()?, cmd.to_string()))
        })
        .collect()
}

/// Waits for `child` up to `within`, killing it (and failing) past that.
fn wait_bounded(child: &mut std::process::Child, within: Duration) -> Duration {
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > within {
            let _ = child.kill();
            let _ = child.wait();
            panic!("hil did not end within {within:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    t0.elapsed()
}

#[test]
fn a_plant_that_stops_reading_its_jets_line_stops_the_run_naming_the_line() {
    // The ADAM-4024 line on its own pty, nine channels with checksums (135 B a write): the
    // controller's safe state writes 1.35 kB/s, so the pty's ~20 kB fill in about 15 s.
    let dir = scratch("stall");
    let s = dir.join("s.toml");
    let base = std::fs::read_to_string(calm_short()).unwrap();
    std::fs::write(
        &s,
        base.replace("duration_s = 60.0", "duration_s = 300.0")
            + "\n[adam4024]\nazimuth_signal = \"sin-cos\"\nchecksum = true\n",
    )
    .unwrap();
    let mut child = Command::new(HIL)
        .args(["run", "--scenario", s.to_str().unwrap(), "--noise", "none"])
        .args(["--jets-format", "adam4024", "--transport", "serial"])
        .args(["--clock", "realtime", "--json", "--quiet"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let t0 = Instant::now();
    let plant = loop {
        if let Some((p, _)) = children_of(pid)
            .into_iter()
            .find(|(_, c)| c.contains(" plant "))
            && children_of(pid).len() == 3
        {
            break p;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "no plant");
        std::thread::sleep(Duration::from_millis(50));
    };
    // A few fixes answered, then the plant hangs: it reads nothing more.
    std::thread::sleep(Duration::from_secs(2));
    Command::new("kill")
        .args(["-STOP", &plant.to_string()])
        .status()
        .unwrap();
    let took = wait_bounded(&mut child, Duration::from_secs(45));
    let out = child.wait_with_output().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let left = children_of(pid);
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("the jets link pty /dev/") && err.contains("did not drain"),
        "{err}"
    );
    // 2 s to the safe state, ~15 s to fill the pty, 0.25 s for the write's deadline.
    assert!(took < Duration::from_secs(30), "stopped after {took:?}");
    // The run as far as it went.
    let v: serde_json::Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("no summary ({e}): {err}"));
    assert!(v["fixes_sent"].as_u64().unwrap() >= 5, "{v}");
    assert_eq!(v["controller"]["jets_write_stalls"], 1, "{v}");
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// `hil ARGS` under a file-size limit of `kib` KiB (writes past it fail with EFBIG, SIGXFSZ
/// ignored as a shell's trap passes on), its children too.
fn hil_limited(kib: u32, args: &[&str]) -> Output {
    let quoted: Vec<String> = args.iter().map(|a| format!("'{a}'")).collect();
    let cmd = format!(
        "trap '' XFSZ; ulimit -f {kib}; exec {HIL} {}",
        quoted.join(" ")
    );
    Command::new("bash").args(["-c", &cmd]).output().unwrap()
}

/// The run's summary on stdout, a non-zero exit, and the error naming `what`.
fn summary_then_error(out: &Output, what: &str) -> serde_json::Value {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{what}: {err}");
    let last = err.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("error: ") && last.contains(what),
        "{what}: {err}"
    );
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{what}: no summary ({e}): {err}"))
}

#[test]
fn outputs_that_fill_their_disk_mid_run_leave_the_summary_and_fail_the_run() {
    let dir = scratch("full");
    let path = |n: &str| dir.join(n).to_str().unwrap().to_string();
    let calm = calm_short();
    // 64 KiB: the scenario, configurations, ready and summary files fit; a 60 s run's MCAP
    // (≈ 1 MB), truth CSV (≈ 0.6 MB) and plots do not.
    for (args, what) in [
        (vec!["sim", "--mcap", &path("a.mcap")], "--mcap"),
        (vec!["sim", "--report", &path("rep-sim")], "--report"),
        (vec!["run", "--mcap", &path("b.mcap")], "--mcap"),
        // hil run draws its report from the plant's truth record, which fails first.
        (vec!["run", "--report", &path("rep-run")], "the truth log"),
    ] {
        let mut a = args.clone();
        a.extend(["--scenario", &calm, "--json"]);
        let out = hil_limited(64, &a);
        let v = summary_then_error(&out, what);
        // The whole run, and the same trajectory as a run with no outputs.
        assert_eq!(v["sim_s"], 60.0, "{args:?}: {v}");
        assert_eq!(v["fixes_sent"], 300, "{args:?}: {v}");
        assert!(
            v["trajectory_sha256"]
                .as_str()
                .unwrap()
                .starts_with("9c76771f994f"),
            "{args:?}: {v}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// hil run's summary in lockstep with `tmp` as its temporary folder.
fn run_with_tmp(tmp: &Path) -> serde_json::Value {
    let out = Command::new(HIL)
        .args(["run", "--quiet", "--json", "--duration", "60"])
        .env("TMPDIR", tmp)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_lockstep_run_takes_a_cpu_no_other_run_holds_and_shares_when_all_are() {
    let cpus = rig::launcher::allowed_cpus();
    let tmp = scratch("cpus");
    let alone = run_with_tmp(&tmp);
    assert_eq!(
        alone["cpu"], cpus[0],
        "a run alone: the last CPU, as before"
    );
    // Another run holds the last CPU's first slot (as a concurrent `hil run` would).
    let held = rig::launcher::lease_cpu(&tmp, &cpus[..1]).unwrap();
    assert!(held.is_held());
    let beside = run_with_tmp(&tmp);
    if cpus.len() > 1 {
        assert_eq!(beside["cpu"], cpus[1], "{beside}");
    } else {
        assert_eq!(beside["cpu"], cpus[0], "one CPU: shared");
    }
    // Every slot of every CPU held: the last CPU, shared.
    let all: Vec<_> = std::iter::from_fn(|| rig::launcher::lease_cpu(&tmp, &cpus))
        .take_while(|l| l.is_held())
        .collect();
    assert_eq!(all.len(), 16 * cpus.len() - 1, "16 slots a CPU");
    let crowded = run_with_tmp(&tmp);
    assert_eq!(crowded["cpu"], cpus[0], "{crowded}");
    drop((held, all));
    // Placement changes the speed, never the result.
    for v in [&beside, &crowded] {
        assert_eq!(v["trajectory_sha256"], alone["trajectory_sha256"]);
    }
    let _ = std::fs::remove_dir_all(&tmp);
}

#[test]
fn a_frame_key_with_the_adam4024_path_is_refused_before_the_run() {
    let dir = scratch("adam-key");
    let key = dir.join("jets.key");
    std::fs::write(&key, b"a key of thirty-two bytes, 256 b").unwrap();
    for cmd in ["sim", "run"] {
        let t0 = Instant::now();
        let out = Command::new(HIL)
            .args([cmd, "--jets-format", "adam4024"])
            .args(["--auth-key-file", key.to_str().unwrap()])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{cmd}: {err}");
        assert!(err.contains("no room for a MAC"), "{cmd}: {err}");
        assert!(t0.elapsed() < Duration::from_secs(5), "{cmd}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
