//! What one lie, an outage or line noise does to a whole run, against the fault-free run of
//! the same scenario and seed (paper-fig16, 600 s, ZED-F9P noise, in one process): the run
//! completes, Ē stays within 5 % and the second half's largest position error within 0.5 m of
//! the baseline's, and the lie is refused by the check meant for it. The README's reliability
//! table is this test's output (`cargo test --release -p rig --test faults -- --nocapture`).

use std::process::Command;

const HIL: &str = env!("CARGO_BIN_EXE_hil");

fn sim(faults_toml: &str, duration: &str) -> serde_json::Value {
    let path = std::env::temp_dir().join(format!(
        "faults-{}-{:x}.toml",
        std::process::id(),
        faults_toml.len() * 31 + faults_toml.bytes().map(usize::from).sum::<usize>()
    ));
    std::fs::write(&path, faults_toml).unwrap();
    let out = Command::new(HIL)
        .args(["sim", "--json", "--duration", duration, "--faults"])
        .arg(&path)
        .output()
        .unwrap();
    let _ = std::fs::remove_file(&path);
    assert!(
        out.status.success(),
        "{faults_toml}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn f(v: &serde_json::Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"))
}

#[test]
fn one_lie_changes_nothing_that_matters_and_is_refused_by_its_check() {
    let base = sim("", "600");
    let (e0, m0) = (
        f(&base, "energy_avg_kj"),
        f(&base, "max_pos_error_second_half_m"),
    );
    println!("| fault | refused as | Ē (kJ) | ΔĒ | 2nd-half max error (m) | Δ |");
    println!("|---|---|---|---|---|---|");
    println!("| none (baseline) | | {e0:.0} | | {m0:.2} | |");
    for (name, toml, counter) in [
        (
            "one GGA an hour ahead",
            "time_shift_s = 3600.0\ntime_shift_at_s = 300.0\ntime_shift_for_s = 0.1\n",
            "future_fix",
        ),
        (
            "one GGA 1 km off",
            "jump_m = 1000.0\njump_at_s = 300.0\njump_for_s = 0.1\n",
            "implausible_position",
        ),
        (
            "one fix 6 000 km away (towards the pole)",
            "jump_m = 6.0e6\njump_direction_deg = 90.0\njump_at_s = 300.0\njump_for_s = 0.1\n",
            "outside_site",
        ),
        (
            "one 180° HDT flip",
            "heading_flip_windows = [[300.0, 300.1]]\n",
            "implausible_heading",
        ),
        (
            "five GGAs 1 km off, dated as the next second of fixes, once",
            "lie_burst_windows = [[300.0, 300.1]]\n",
            "implausible_position",
        ),
        (
            "five GGAs 1 km off after every fix, the whole run (a second writer's bursts)",
            "lie_burst_windows = [[0.0, 1.0e6]]\n",
            "interleaved_streams",
        ),
    ] {
        let v = sim(toml, "600");
        let (e, m) = (f(&v, "energy_avg_kj"), f(&v, "max_pos_error_second_half_m"));
        let refused = v["controller"][counter].as_u64().unwrap();
        println!(
            "| {name} | {counter} × {refused} | {e:.0} | {:+.2} % | {m:.2} | {:+.2} |",
            100.0 * (e / e0 - 1.0),
            m - m0
        );
        assert!(
            refused >= 1,
            "{name}: not refused as {counter}: {}",
            v["controller"]
        );
        assert_eq!(
            v["controller"]["resyncs"], 0,
            "{name}: one lie is never believed"
        );
        assert!((e / e0 - 1.0).abs() < 0.05, "{name}: Ē {e} vs {e0}");
        assert!((m - m0).abs() < 0.5, "{name}: max error {m} vs {m0}");
    }
}

#[test]
fn an_outage_is_ridden_out_in_the_safe_state_and_line_noise_is_refused() {
    // 10 s without any GPS at 300 s: the safe state, then station kept again: within 5 m over
    // the second half of a 1200 s run (from 600 s, 290 s after the outage).
    let base = sim("", "1200");
    let v = sim("dropout_windows = [[300.0, 310.0]]\n", "1200");
    let c = &v["controller"];
    println!(
        "| 10 s outage | safe state × {} | {:.0} | {:+.2} % | {:.2} | {:+.2} |",
        c["safe_state_entries"],
        f(&v, "energy_avg_kj"),
        100.0 * (f(&v, "energy_avg_kj") / f(&base, "energy_avg_kj") - 1.0),
        f(&v, "max_pos_error_second_half_m"),
        f(&v, "max_pos_error_second_half_m") - f(&base, "max_pos_error_second_half_m"),
    );
    assert_eq!(c["safe_state_entries"], 1, "{c}");
    assert!(f(&v, "max_pos_error_second_half_m") < 5.0, "{v}");
    // 1 % of the bytes with a bit flipped: about half the sentences are hit; the checksum
    // refuses them, and no wrong fix is taken (the error stays that of the clean run).
    let v = sim("corrupt_byte_rate = 0.01\n", "600");
    let base = sim("", "600");
    let c = &v["controller"];
    let refused = c["bad_checksum"].as_u64().unwrap() + c["malformed"].as_u64().unwrap();
    println!(
        "| 1 % of bytes corrupted ({} fixes unanswered) | bad_checksum + malformed × {refused} | {:.0} | {:+.2} % | {:.2} | {:+.2} |",
        v["fixes_unanswered"],
        f(&v, "energy_avg_kj"),
        100.0 * (f(&v, "energy_avg_kj") / f(&base, "energy_avg_kj") - 1.0),
        f(&v, "max_pos_error_second_half_m"),
        f(&v, "max_pos_error_second_half_m") - f(&base, "max_pos_error_second_half_m"),
    );
    assert!(refused > 1000, "{c}");
    assert_eq!(
        (&c["implausible_position"], &c["resyncs"]),
        (&0.into(), &0.into()),
        "no corrupted fix got past the checksum to the gate: {c}"
    );
    // What it costs is the fixes lost (about half go unanswered, the last command held), not
    // a wrong one taken: within 1 m of the clean run.
    assert!(
        (f(&v, "max_pos_error_second_half_m") - f(&base, "max_pos_error_second_half_m")).abs()
            < 1.0
    );
}

#[test]
fn bursts_of_lies_through_the_three_processes_change_nothing() {
    // Five GGAs 1 km off after every fix, through the bridge of `hil run` (lockstep, over UDP
    // and over the pty): the trajectory is the clean run's, bit for bit; every lie refused.
    let run = |transport: &str, faults: Option<&str>| {
        let mut cmd = Command::new(HIL);
        cmd.args([
            "run",
            "--json",
            "--duration",
            "300",
            "--transport",
            transport,
        ]);
        let path = std::env::temp_dir().join(format!("bursts-{}.toml", std::process::id()));
        if let Some(f) = faults {
            std::fs::write(&path, f).unwrap();
            cmd.arg("--faults").arg(&path);
        }
        let out = cmd.output().unwrap();
        let _ = std::fs::remove_file(&path);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    for transport in ["udp", "serial"] {
        let clean = run(transport, None);
        let v = run(transport, Some("lie_burst_windows = [[0.0, 1.0e6]]\n"));
        let c = &v["controller"];
        assert_eq!(
            v["trajectory_sha256"], clean["trajectory_sha256"],
            "{transport}: {c}"
        );
        assert_eq!(c["resyncs"], 0, "{transport}: {c}");
        assert_eq!(c["fixes"], clean["controller"]["fixes"], "{transport}: {c}");
        assert!(
            c["implausible_position"].as_u64().unwrap() >= 5 * 1400,
            "{transport}: {c}"
        );
        assert_eq!(c["interleaved_streams"], 1, "{transport}: {c}");
    }
}
