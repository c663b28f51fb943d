//! The rig as its user meets it: `hil run` spawning plant, hil-bridge and controller as three
//! processes over UDP and over the bridge's pty, `hil sim` in one process, the same trajectory
//! from all three, and failures that stop every child.
//!
//! Cargo gives a test no path to other packages' binaries, so the harness builds them once
//! (`cargo build --bins` in this profile) and fails with a clear message if that fails.

// reason: tests bound their own wall time.
#![allow(clippy::disallowed_methods)]

use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::OnceLock;

mod common;

fn bin_dir() -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        // target/<profile>/deps/e2e-… → target/<profile>
        let exe = std::env::current_exe().expect("test executable path");
        let dir = exe
            .parent()
            .and_then(|d| d.parent())
            .expect("target/<profile>")
            .to_path_buf();
        let release = dir.file_name().is_some_and(|n| n == "release");
        // `cargo test -p rig` builds rig's binary only, so the others are built here; a run of
        // the whole workspace's tests has just built them all (`./scripts/test` says so), and
        // a build here then only redoes them under other features (2 min in a fresh clone,
        // which every process test started meanwhile waits for on cargo's lock).
        if std::env::var_os("DP_HIL_WORKSPACE_BINS_BUILT").is_none() {
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let mut cmd = Command::new(cargo);
            cmd.args(["build", "--bins", "--workspace", "--quiet"])
                .current_dir(env!("CARGO_MANIFEST_DIR"));
            if release {
                cmd.arg("--release");
            }
            let status = cmd
                .status()
                .expect("running cargo build for the rig's binaries");
            assert!(
                status.success(),
                "building the binaries (plant, controller, hil-bridge, hil) failed"
            );
        }
        for b in ["hil", "plant", "controller", "hil-bridge"] {
            assert!(
                dir.join(b).exists(),
                "{} is missing after the build",
                dir.join(b).display()
            );
        }
        dir
    })
    .clone()
}

fn hil(args: &[&str]) -> Output {
    Command::new(bin_dir().join("hil"))
        .args(args)
        .output()
        .expect("running hil")
}

fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "hil failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)))
}

const SHORT: [&str; 3] = ["--duration", "120", "--json"];

#[test]
fn the_processes_start_and_report_whatever_rust_log_says() {
    // Readiness and summaries travel in files, not in log lines: with the logs off, both
    // transports still run, and the bridge's own summary still arrives.
    for transport in ["udp", "serial"] {
        let out = Command::new(bin_dir().join("hil"))
            .args([
                "run",
                "--transport",
                transport,
                "--duration",
                "20",
                "--json",
            ])
            .env("RUST_LOG", "off")
            .output()
            .expect("running hil");
        let v = json(&out);
        assert_eq!(v["fixes_sent"], 100, "{transport}");
        assert_eq!(v["transport"], transport);
        assert!(
            v["bridge"]["gps"]["lines_in"].as_u64().unwrap() >= 300,
            "{transport}: {v}"
        );
        // Nothing logged; the bridge's one line for a person naming its pty is not a log.
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.lines().all(|l| l.contains("] pty: /dev/")),
            "{transport}: nothing logged: {stderr}"
        );
    }
}

#[test]
fn sim_udp_and_serial_give_the_same_trajectory_with_recorded_noise() {
    let sim = json(&hil(&[&["sim"][..], &SHORT[..]].concat()));
    let udp = json(&hil(&[
        &["run", "--quiet", "--transport", "udp"][..],
        &SHORT[..],
    ]
    .concat()));
    let serial = json(&hil(&[
        &["run", "--quiet", "--transport", "serial"][..],
        &SHORT[..],
    ]
    .concat()));
    for (name, v) in [("sim", &sim), ("udp", &udp), ("serial", &serial)] {
        assert_eq!(v["scenario"], "paper-fig16", "{name}");
        assert_eq!(v["fixes_sent"], 600, "{name}");
        assert_eq!(v["commands_applied"], 600, "{name}");
        assert_eq!(v["commands_rejected"], 0, "{name}");
        for key in [
            "energy_avg_kj",
            "pos_error_avg_m",
            "pi",
            "settle_s",
            "wall_s",
            "omega_n",
            "seed",
        ] {
            assert!(v[key].is_number(), "{name}: {key} = {}", v[key]);
        }
    }
    assert_eq!(sim["mode"], "sim");
    assert_eq!(
        (udp["mode"].as_str(), udp["transport"].as_str()),
        (Some("processes"), Some("udp"))
    );
    assert_eq!(
        (serial["mode"].as_str(), serial["transport"].as_str()),
        (Some("processes"), Some("serial"))
    );
    assert_eq!(
        sim["trajectory_sha256"], udp["trajectory_sha256"],
        "sim and UDP processes differ"
    );
    assert_eq!(
        sim["trajectory_sha256"], serial["trajectory_sha256"],
        "sim and serial processes differ"
    );
}

#[test]
fn the_sensor_suite_as_processes_gives_hil_sims_trajectory_with_and_without_a_fault() {
    // Each further receiver, the gyro and the wind sensor on links of their own through the
    // one bridge: in lockstep the controller has an epoch's suite by its primary fix, so the
    // vote (and the trajectory) is the in-process rig's. Without the drain before each fix it
    // was a different hash from run to run.
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/scenarios/three-gnss.toml"
    );
    let fault = ["--sensor-fault", "gnss2:offset@30,m=20,dir=0"];
    let run = |mode: &[&str], extra: &[&str]| {
        json(&hil(
            &[mode, &["--scenario", scenario], &SHORT[..], extra].concat()
        ))
    };
    let sim = run(&["sim"], &[]);
    let udp = run(&["run", "--quiet"], &[]);
    let serial = run(&["run", "--quiet", "--transport", "serial"], &[]);
    let sim_fault = run(&["sim"], &fault);
    let udp_fault = run(&["run", "--quiet"], &fault);
    // gnss1 silent for 20 s: the controller answers those epochs from gnss2's samples (the
    // changeover), before their own datagrams are read; each epoch is still taken whole.
    let lost = ["--sensor-fault", "gnss1:loss@30+20"];
    let (sim_lost, udp_lost) = (run(&["sim"], &lost), run(&["run", "--quiet"], &lost));
    let hash = |v: &serde_json::Value| v["trajectory_sha256"].as_str().unwrap().to_string();
    assert_eq!(hash(&sim), hash(&udp), "sim and the UDP processes differ");
    assert_eq!(
        hash(&sim),
        hash(&serial),
        "sim and the serial processes differ"
    );
    assert_eq!(
        hash(&sim_fault),
        hash(&udp_fault),
        "with gnss2 offset, sim and the processes differ"
    );
    assert_ne!(hash(&sim), hash(&sim_fault), "the offset changes the vote");
    assert_eq!(
        hash(&sim_lost),
        hash(&udp_lost),
        "with gnss1 silent, sim and the processes differ"
    );
    assert_eq!(
        udp_lost["controller"]["substitute_fixes"], 100,
        "{udp_lost}"
    );
    // The compass silent for 20 s: the gyro steers (the heading changeover), judged by the
    // receivers' epochs, not the wall clock, so the processes decide as the one process does.
    let compass = ["--sensor-fault", "compass:loss@30+20"];
    let (sim_c, udp_c) = (run(&["sim"], &compass), run(&["run", "--quiet"], &compass));
    assert_eq!(
        hash(&sim_c),
        hash(&udp_c),
        "with the compass silent, sim and the processes differ"
    );
    assert_eq!(udp_c["controller"]["heading_changeovers"], 1, "{udp_c}");
    // The controller process writes its vote's record: the run's `references` is hil sim's.
    assert_eq!(
        udp_fault["references"]["references"], sim_fault["references"]["references"],
        "{udp_fault}"
    );
    assert_eq!(udp_fault["references"]["references"][1]["rejected"], true);
    assert_eq!(udp["mode"], "processes");
    // Every sensor's sentences went through its own path: a GGA and an RMC a fix for each
    // receiver, one HDT and one MWV a fix for the gyro and the wind sensor (settled at once).
    let suite = udp["bridge"]["suite"].as_array().unwrap();
    let names: Vec<_> = suite.iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["gnss2", "gnss3", "gyro", "wind"]);
    for p in &suite[..2] {
        assert_eq!(p["gps"]["lines_out"], 1200, "{p}");
    }
    // gnss2's offset from 30 s acted on its own path: its GGA and RMC of the 90 s after.
    assert_eq!(
        udp_fault["bridge"]["suite"][0]["sensor_faults"]["lines_shifted"],
        900
    );
    assert_eq!(
        udp_fault["bridge"]["suite"][1]["sensor_faults"]["lines_shifted"],
        0
    );
    // hil sim reports the suite's paths as the bridge process does.
    assert_eq!(sim["bridge"]["suite"], udp["bridge"]["suite"]);
    assert_eq!(sim_fault["bridge"]["suite"], udp_fault["bridge"]["suite"]);
}

fn leftovers(pid: u32) -> String {
    // Every child's command line holds the launcher's scratch directory, hil-<pid>-….
    let out = Command::new("pgrep")
        .args(["-af", &format!("hil-{pid}-")])
        .output()
        .expect("pgrep");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| !l.contains("pgrep"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Runs `hil` with `args`; returns its output and whatever processes of that run are still
/// there 300 ms after it exited.
fn hil_then_leftovers(args: &[&str]) -> (Output, String) {
    let child = Command::new(bin_dir().join("hil"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let out = child.wait_with_output().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    (out, leftovers(pid))
}

#[test]
fn a_failing_child_stops_the_others_and_its_error_is_reported() {
    let (out, left) = hil_then_leftovers(&[
        "run",
        "--quiet",
        "--duration",
        "10",
        "--noise",
        "/no/such/recording.log",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("hil-bridge") && err.contains("/no/such/recording.log"),
        "{err}"
    );
    assert_eq!(left, "", "processes left behind");
}

#[test]
fn a_finished_run_leaves_no_process_behind() {
    let (out, left) = hil_then_leftovers(&[
        "run",
        "--quiet",
        "--json",
        "--duration",
        "20",
        "--transport",
        "serial",
    ]);
    json(&out);
    assert_eq!(left, "", "processes left behind");
}

#[test]
fn sim_refuses_the_flags_of_processes_and_prints_rounded_lines() {
    for flag in [
        &["--transport", "serial"][..],
        &["--clock", "realtime"],
        &["--quiet"],
    ] {
        let out = hil(&[&["sim"][..], flag].concat());
        assert!(!out.status.success(), "hil sim {flag:?} was accepted");
        assert!(String::from_utf8_lossy(&out.stderr).contains(flag[0]));
    }
    let out = hil(&["sim", "--duration", "5", "--noise", "none"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for bad in ["Some(", "None", "null"] {
        assert!(!text.contains(bad), "{bad} in {text}");
    }
    assert!(
        text.contains("never settled") && text.contains("estimator kalman"),
        "{text}"
    );
}

#[test]
fn reports_are_written_as_pictures_and_a_summary() {
    let dir = std::env::temp_dir().join(format!("hil-report-{}", std::process::id()));
    let out = hil(&[
        "sim",
        "--duration",
        "300",
        "--report",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "path.png",
        "pose_velocities.png",
        "jets.png",
        "disturbances.png",
        "summary.md",
    ] {
        let p = dir.join(f);
        let len = std::fs::metadata(&p)
            .unwrap_or_else(|_| panic!("{} missing", p.display()))
            .len();
        assert!(
            len > if f.ends_with(".png") { 10_000 } else { 300 },
            "{} is only {len} bytes",
            p.display()
        );
        if f.ends_with(".png") {
            assert_eq!(&std::fs::read(&p).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
        }
    }
    let md = std::fs::read_to_string(dir.join("summary.md")).unwrap();
    assert!(md.contains("paper-fig16") && md.contains("trajectory SHA-256"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sweep_prints_the_rows_as_json() {
    let out = hil(&["sweep", "--sets", "1", "--omega-n", "0.04,0.11", "--json"]);
    let v = json(&out);
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for r in rows {
        // The whole run summary rides along with the set and the estimator.
        for k in [
            "set",
            "omega_n",
            "energy_avg_kj",
            "pos_error_avg_m",
            "pi",
            "settle_s",
            "max_pos_error_second_half_m",
            "jet_thrust_std_n",
            "azimuth_travel_deg_per_h",
            "azimuth_reversals_per_h",
            "max_pos_error_m",
            "fixes_sent",
        ] {
            assert!(r[k].is_number(), "{k} in {r}");
        }
        // The jets turn (waves chased), and the mean is the per-jet figures' mean.
        let per_jet: Vec<f64> = r["azimuth_travel_deg_per_h_per_jet"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let mean = r["azimuth_travel_deg_per_h"].as_f64().unwrap();
        assert!(mean > 0.0 && (per_jet.iter().sum::<f64>() / 3.0 - mean).abs() < 1e-6 * mean);
        assert!(r["trajectory_sha256"].is_string());
        // §5.1 runs without measurement noise the way §5 was run: exact fixes.
        assert_eq!(r["estimator"], "none");
        assert!(r["jet_thrust_std_n"].as_f64().unwrap() > 0.0);
    }
    assert!(rows[0]["energy_avg_kj"].as_f64() < rows[1]["energy_avg_kj"].as_f64());
    let out = hil(&[
        "sweep",
        "--sets",
        "1",
        "--omega-n",
        "0.04",
        "--estimator",
        "kalman",
        "--json",
    ]);
    assert_eq!(json(&out)["rows"][0]["estimator"], "kalman");
}

#[test]
fn analyze_prints_the_loop_per_omega_n_and_draws_its_report() {
    let dir = std::env::temp_dir().join(format!("hil-analyze-{}", std::process::id()));
    let out = hil(&[
        "analyze",
        "--omega-n",
        "0.02:0.11:0.01",
        "--json",
        "--report",
        dir.to_str().unwrap(),
    ]);
    let v = json(&out);
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 10);
    for r in rows {
        for k in ["omega_n", "damping", "phase_margin_deg", "crossover_radps"] {
            assert!(r[k].is_number(), "{k} in {r}");
        }
        assert_eq!(r["estimator"], "kalman", "the controller's default");
        assert_eq!(r["stable"], true, "{r}");
        assert!(r["poles"].as_array().unwrap().len() > 10);
        assert!(r.get("gain_margin_db").is_some());
    }
    for f in ["poles.png", "bode.png", "summary.md"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
    // The paper's §6.1 filter as it was (2nd order at 0.05 Hz): unstable from ω_n = 0.07.
    let cfg = std::env::temp_dir().join(format!("hil-old-filter-{}.toml", std::process::id()));
    std::fs::write(
        &cfg,
        "[estimator]\nkind = \"butterworth\"\n[estimator.butterworth]\ncutoff_hz = 0.05\n",
    )
    .unwrap();
    let out = hil(&[
        "analyze",
        "--omega-n",
        "0.04,0.09",
        "--config",
        cfg.to_str().unwrap(),
        "--json",
    ]);
    let _ = std::fs::remove_file(&cfg);
    let v = json(&out);
    assert_eq!(v["rows"][0]["stable"], true);
    assert_eq!(v["rows"][1]["stable"], false, "{}", v["rows"][1]);
    let out = hil(&["analyze", "--estimator", "luenberger"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("luenberger"));
}

#[test]
fn a_faulty_gps_path_is_survived_in_one_process_and_as_processes() {
    let scenario = format!(
        "{}/../fixtures/scenarios/faults-dropout.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    for mode in ["sim", "run"] {
        let quiet: &[&str] = if mode == "run" { &["--quiet"] } else { &[] };
        let v = json(&hil(&[
            &[mode, "--scenario", &scenario, "--noise", "none", "--json"][..],
            quiet,
        ]
        .concat()));
        let unanswered = v["fixes_unanswered"].as_u64().unwrap();
        // 25 fixes lost in the outage, a few more to flipped bits.
        assert!(
            (25..60).contains(&unanswered),
            "{mode}: {unanswered} unanswered"
        );
        assert_eq!(v["fixes_sent"], 1500, "{mode}");
        assert!(
            v["settle_s"].as_f64().is_some_and(|s| s < 150.0),
            "{mode}: settle {}",
            v["settle_s"]
        );
        assert!(
            v["max_pos_error_second_half_m"].as_f64().unwrap() < 5.0,
            "{mode}"
        );
    }
}

/// Starts `hil run` in real time for a minute and waits until its three children are up.
fn start_realtime_run() -> std::process::Child {
    let child = Command::new(bin_dir().join("hil"))
        .args(["run", "--quiet", "--json", "--clock", "realtime"])
        .args(["--duration", "60"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while leftovers(child.id()).lines().count() < 3 {
        assert!(
            t0.elapsed() < std::time::Duration::from_secs(20),
            "the children did not start"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // A few fixes in.
    std::thread::sleep(std::time::Duration::from_secs(2));
    child
}

fn signal(pid: u32, sig: &str) {
    Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap();
}

fn scratch_of(pid: u32) -> Vec<PathBuf> {
    std::fs::read_dir(std::env::temp_dir())
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(&format!("hil-{pid}-")))
        })
        .collect()
}

#[test]
fn ctrl_c_stops_every_child_prints_an_interrupted_summary_and_exits_130() {
    let child = start_realtime_run();
    let pid = child.id();
    // What a terminal's Ctrl-C sends to the foreground process (hil's children are in their
    // own process group, so it reaches hil alone, which stops them in order).
    signal(pid, "-INT");
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["interrupted"], true, "{v}");
    assert!(v["sim_s"].as_f64().unwrap() < 60.0 && v["fixes_sent"].as_u64().unwrap() > 5);
    std::thread::sleep(std::time::Duration::from_millis(300));
    assert_eq!(leftovers(pid), "", "processes left behind");
    assert!(scratch_of(pid).is_empty(), "{:?}", scratch_of(pid));
}

#[test]
fn kill_9_of_hil_leaves_no_child_alive_3_s_later() {
    let child = start_realtime_run();
    let pid = child.id();
    signal(pid, "-KILL");
    let _ = child.wait_with_output();
    std::thread::sleep(std::time::Duration::from_secs(3));
    assert_eq!(leftovers(pid), "", "children outlived hil");
    // The next run clears the dead run's scratch folders.
    let _ = hil(&["run", "--quiet", "--duration", "1"]);
    assert!(scratch_of(pid).is_empty(), "{:?}", scratch_of(pid));
}

#[test]
fn a_controller_killed_in_real_time_stops_the_run_within_a_second_naming_it() {
    let child = start_realtime_run();
    let pid = child.id();
    let line = leftovers(pid)
        .lines()
        .find(|l| l.contains(" controller "))
        .expect("the controller's process")
        .to_string();
    let controller: u32 = line.split_whitespace().next().unwrap().parse().unwrap();
    let t0 = std::time::Instant::now();
    signal(controller, "-KILL");
    let out = child.wait_with_output().unwrap();
    let took = t0.elapsed();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("controller exited early"), "{err}");
    assert!(took < std::time::Duration::from_secs(2), "{took:?}");
    std::thread::sleep(std::time::Duration::from_millis(300));
    assert_eq!(leftovers(pid), "");
}

#[test]
fn an_unwritable_report_folder_is_refused_before_the_run() {
    let t0 = std::time::Instant::now();
    let out = hil(&["run", "--report", "/proc/no-such-folder"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--report /proc/no-such-folder"), "{err}");
    assert!(t0.elapsed() < std::time::Duration::from_secs(5));
}

#[test]
fn cpu_pins_every_child_and_placement_does_not_change_the_trajectory() {
    let child = Command::new(bin_dir().join("hil"))
        .args([
            "run",
            "--quiet",
            "--clock",
            "realtime",
            "--duration",
            "30",
            "--cpu",
            "0",
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id();
    let t0 = std::time::Instant::now();
    while leftovers(pid).lines().count() < 3 {
        assert!(t0.elapsed() < std::time::Duration::from_secs(20));
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    for line in leftovers(pid).lines() {
        let p = line.split_whitespace().next().unwrap();
        let status = std::fs::read_to_string(format!("/proc/{p}/status")).unwrap_or_default();
        let cpus = status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .map(str::trim)
            .unwrap_or_default()
            .to_string();
        assert_eq!(cpus, "0", "{line}");
    }
    signal(pid, "-INT");
    let _ = child.wait_with_output();
    // Lockstep: pinned (the default) or not, one trajectory.
    let pinned = json(&hil(&["run", "--quiet", "--json", "--duration", "60"]));
    let free = json(&hil(&[
        "run",
        "--quiet",
        "--json",
        "--duration",
        "60",
        "--no-pin",
    ]));
    assert_eq!(pinned["trajectory_sha256"], free["trajectory_sha256"]);
    // Each process says how much memory it took at most.
    for mb in [
        &pinned["peak_rss_mb"],
        &pinned["controller"]["peak_rss_mb"],
        &pinned["bridge"]["peak_rss_mb"],
    ] {
        assert!(mb.as_f64().is_some_and(|m| m > 1.0), "{pinned}");
    }
}

#[test]
fn bench_ipc_runs_its_ring_and_leaves_nothing_behind() {
    for extra in [&[][..], &["--no-pin"][..], &["--transport", "serial"][..]] {
        let mut args = vec!["bench-ipc", "--json", "--round-trips", "500"];
        args.extend_from_slice(extra);
        let v = json(&hil(&args));
        assert_eq!(v["round_trips"], 500, "{v}");
        assert!(v["us_per_round_trip"].as_f64().unwrap() > 0.0);
        let transport = if extra.contains(&"serial") {
            "serial"
        } else {
            "udp"
        };
        assert_eq!(v["transport"], transport, "{v}");
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    let nodes = Command::new("pgrep")
        .args(["-af", "hil bench-ipc-node"])
        .output()
        .unwrap();
    let left: Vec<String> = String::from_utf8_lossy(&nodes.stdout)
        .lines()
        .filter(|l| !l.contains("pgrep"))
        .map(String::from)
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn a_real_time_report_draws_the_jitter_and_latency_histograms() {
    let dir = std::env::temp_dir().join(format!("rt-report-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let v = json(&hil(&[
        "run",
        "--quiet",
        "--json",
        "--clock",
        "realtime",
        "--duration",
        "3",
        "--report",
        dir.to_str().unwrap(),
    ]));
    let h = &v["timing"];
    let fixes: u64 = h["publish_jitter"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_u64().unwrap())
        .sum();
    assert_eq!(fixes, v["fixes_sent"].as_u64().unwrap(), "{h}");
    assert!(v["command_latency_p99_ms"].as_f64().is_some());
    let png = std::fs::metadata(dir.join("timing.png")).unwrap();
    assert!(png.len() > 5_000);
    let md = std::fs::read_to_string(dir.join("summary.md")).unwrap();
    assert!(md.contains("timing.png"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The independent Python controller of `examples/python-dp/` keeps station in real time
/// through `hil run --controller-cmd` (its lockstep runs: `example_controller.rs`). Its 100 s
/// of wall time are mostly waiting: `.config/nextest.toml` starts it first, beside the others.
/// Named to sort first for `cargo test` too, which starts a binary's tests in name order.
#[test]
fn a_0_python_controller_keeps_station_in_real_time() {
    use common::python_dp::{assert_keeps_station, command, python};
    let Some(py) = python() else {
        eprintln!("no python3 at /usr/bin or /usr/local/bin: skipped");
        return;
    };
    // 100 s: it settles in about 70 s, then holds for the rest.
    let v = common::hil(&[
        "run",
        "--json",
        "--quiet",
        "--jets-format",
        "trc",
        "--clock",
        "realtime",
        "--duration",
        "100",
        "--controller-cmd",
        &command(py),
    ]);
    assert_keeps_station(&v);
}
