//! `hil run --controller-cmd`: a program of the user's in the controller's place, supervised as
//! hil's own children are. hil's own controller run through it gives the default run's
//! trajectory bit for bit (ready by file and ready by answering, over UDP and the pty); a
//! program that dies ends the run within a second naming it; one that leaves fixes unanswered
//! is held for and counted; one that cannot start, or a placeholder that does not exist, is
//! said before anything runs.
#![allow(clippy::disallowed_methods)] // the death test bounds how long the rig takes to notice

mod common;
use common::{HIL, hil};
use std::process::Command;
use std::time::{Duration, Instant};

/// hil's own controller, as a user would write it with the placeholders.
const OWN: &str = "{hil} controller --config {config} --position {position} --jets {jets}";

fn hash(v: &serde_json::Value) -> &str {
    v["trajectory_sha256"].as_str().unwrap()
}

fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rig-ext-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn hils_own_controller_through_the_option_gives_the_default_trajectory() {
    let default = hil(&["run", "--json", "--quiet"]);
    let by_file = hil(&[
        "run",
        "--json",
        "--quiet",
        "--controller-cmd",
        &format!("{OWN} --ready-file {{ready_file}}"),
        "--controller-ready",
        "file",
    ]);
    assert_eq!(hash(&by_file), hash(&default), "ready by file: {by_file}");
    assert_eq!(by_file["fixes_unanswered"], 0, "{by_file}");
    assert_eq!(by_file["commands_applied"], default["commands_applied"]);
    assert!(
        by_file["controller_cmd"]
            .as_str()
            .unwrap()
            .contains("{hil} controller"),
        "the summary names the program: {by_file}"
    );
    // Ready by answering: the plant sends the first fix again until the program answers it,
    // so whenever the program starts listening the run is the same.
    let by_answer = hil(&["run", "--json", "--quiet", "--controller-cmd", OWN]);
    assert_eq!(
        hash(&by_answer),
        hash(&default),
        "ready by answer: {by_answer}"
    );
    // The position from the bridge's pty, as from a serial port.
    let serial = hil(&[
        "run",
        "--json",
        "--quiet",
        "--transport",
        "serial",
        "--duration",
        "120",
        "--controller-cmd",
        OWN,
    ]);
    let serial_own = hil(&[
        "run",
        "--json",
        "--quiet",
        "--transport",
        "serial",
        "--duration",
        "120",
    ]);
    assert_eq!(hash(&serial), hash(&serial_own), "over the pty: {serial}");
}

#[test]
fn the_program_gets_its_links_and_the_station_in_its_environment() {
    let dir = scratch("env");
    let env_file = dir.join("env.txt");
    // A wrapper that records what it was given, then is hil's controller.
    let script = dir.join("wrapper.sh");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\nenv | grep '^DP_HIL_' > {}\necho \"$@\" >> {}\nexec \"$DP_HIL_EXE\" \
             controller --config \"$DP_HIL_CONFIG\" --position \"$DP_HIL_POSITION\" --jets \
             \"$DP_HIL_JETS\"\n",
            env_file.display(),
            env_file.display()
        ),
    )
    .unwrap();
    let cmd = format!("sh {} {{position}} {{jets_format}}", script.display());
    let v = hil(&[
        "run",
        "--json",
        "--quiet",
        "--duration",
        "10",
        "--controller-cmd",
        &cmd,
    ]);
    assert_eq!(v["fixes_unanswered"], 0, "{v}");
    let text = std::fs::read_to_string(&env_file).unwrap();
    let var = |k: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(&format!("{k}=")))
            .unwrap_or_else(|| panic!("no {k} in {text}"))
            .to_string()
    };
    assert!(var("DP_HIL_POSITION").starts_with("udp://127.0.0.1:"));
    assert!(var("DP_HIL_POSITION").contains("?from="), "{text}");
    assert_eq!(var("DP_HIL_HEADING"), var("DP_HIL_POSITION"));
    assert!(var("DP_HIL_JETS").contains("?bind="), "{text}");
    assert_eq!(var("DP_HIL_FEEDBACK"), "none", "frames are not answered");
    assert_eq!(var("DP_HIL_JETS_FORMAT"), "frame");
    assert_eq!(var("DP_HIL_CLOCK"), "lockstep");
    assert_eq!(var("DP_HIL_FIX_RATE_HZ"), "5");
    assert_eq!(
        (var("DP_HIL_ANTENNA_X_M"), var("DP_HIL_ANTENNA_Y_M")),
        ("0".into(), "0".into())
    );
    // paper-fig16's station: the site itself, heading ψ 0 (east): 90° on a compass.
    assert_eq!(var("DP_HIL_TARGET_HEADING_DEG"), "90");
    let lat: f64 = var("DP_HIL_TARGET_LAT_DEG").parse().unwrap();
    let site: f64 = var("DP_HIL_SITE_LAT_DEG").parse().unwrap();
    assert!((lat - site).abs() < 1e-6, "{text}");
    // The placeholders in the words are the same values.
    let args = text.lines().last().unwrap();
    assert_eq!(args, format!("{} frame", var("DP_HIL_POSITION")));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_program_that_dies_ends_the_run_within_a_second_naming_it() {
    let dir = scratch("death");
    let pid_file = dir.join("pid");
    let script = dir.join("dies.sh");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\necho $$ > {}\nexec \"$DP_HIL_EXE\" controller --config \"$DP_HIL_CONFIG\" \
             --position \"$DP_HIL_POSITION\" --jets \"$DP_HIL_JETS\"\n",
            pid_file.display()
        ),
    )
    .unwrap();
    let mut run = Command::new(HIL)
        .args(["run", "--quiet", "--clock", "realtime", "--duration", "60"])
        .arg("--controller-cmd")
        .arg(format!("sh {}", script.display()))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let pid = loop {
        if let Some(p) = std::fs::read_to_string(&pid_file)
            .ok()
            .and_then(|t| t.trim().parse::<i32>().ok())
        {
            break p;
        }
        assert!(started.elapsed() < Duration::from_secs(20), "never started");
        std::thread::sleep(Duration::from_millis(20));
    };
    // Keeping station for a while first.
    std::thread::sleep(Duration::from_secs(2));
    assert!(run.try_wait().unwrap().is_none(), "the run ended by itself");
    Command::new("kill")
        .args(["-KILL", &pid.to_string()])
        .status()
        .unwrap();
    let killed = Instant::now();
    let out = loop {
        if run.try_wait().unwrap().is_some() {
            break run.wait_with_output().unwrap();
        }
        if killed.elapsed() > Duration::from_secs(10) {
            run.kill().ok();
            panic!("the run went on after its controller died");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let took = killed.elapsed();
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!(
        "the run ended {:.0} ms after the kill",
        took.as_secs_f64() * 1e3
    );
    assert!(took < Duration::from_secs(1), "{took:?}: {err}");
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("controller (sh) exited early") && err.contains("SIGKILL"),
        "{err}"
    );
    // The run's summary as far as it went.
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("INTERRUPTED"), "{stdout}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn fixes_a_program_leaves_unanswered_are_held_for_and_counted() {
    let dir = scratch("silent");
    // Ready, listening to nothing, answering nothing.
    let cmd = "sh -c 'echo {} > \"$DP_HIL_READY_FILE\"; exec sleep 60'";
    let out = Command::new(HIL)
        .args(["run", "--json", "--quiet", "--duration", "2"])
        .args(["--controller-cmd", cmd, "--controller-ready", "file"])
        .args(["--answer-timeout", "0.05"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["fixes_sent"], 10, "{v}");
    assert_eq!(v["fixes_unanswered"], 10, "{v}");
    assert_eq!(v["commands_applied"], 0, "{v}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn what_cannot_run_is_said_before_the_run() {
    let run = |cmd: &str, extra: &[&str]| {
        let out = Command::new(HIL)
            .args(["run", "--quiet", "--duration", "2", "--controller-cmd", cmd])
            .args(extra)
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = run("/nonexistent/dp-controller {position}", &[]);
    assert!(
        e.contains("controller (dp-controller)") && e.contains("No such file"),
        "{e}"
    );
    let e = run("my-dp --gps {gps}", &[]);
    assert!(e.contains("\"{gps}\" is no placeholder"), "{e}");
    assert!(e.contains("{position}"), "the placeholders are listed: {e}");
    let e = run("my-dp 'unclosed", &[]);
    assert!(e.contains("unclosed quote"), "{e}");
    let e = run("my-dp", &["--answer-timeout", "0"]);
    assert!(e.contains("--answer-timeout"), "{e}");
}

#[test]
fn the_standard_jet_interfaces_reach_a_program_as_they_reach_hils_own() {
    for format in ["trc", "modbus"] {
        let own = hil(&[
            "run",
            "--json",
            "--quiet",
            "--duration",
            "120",
            "--jets-format",
            format,
        ]);
        let through = hil(&[
            "run",
            "--json",
            "--quiet",
            "--duration",
            "120",
            "--jets-format",
            format,
            "--controller-cmd",
            OWN,
        ]);
        assert_eq!(hash(&through), hash(&own), "{format}: {through}");
        assert_eq!(through["fixes_unanswered"], 0, "{format}: {through}");
    }
}
