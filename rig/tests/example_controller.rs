//! The independent controller of `examples/python-dp/` (Python, standard library only, written
//! from the README alone: NMEA in, TRC out, its own estimator, law and allocation) run by
//! `hil run --controller-cmd`, in lockstep and in real time: the proof that the documented
//! interface is enough to keep paper-fig16's station with a controller that is not the rig's.

mod common;
use common::hil;

fn python() -> Option<&'static str> {
    // Debian's own: the command runs without a shell, so PATH's python3 could be another.
    ["/usr/bin/python3", "/usr/local/bin/python3"]
        .into_iter()
        .find(|p| std::path::Path::new(p).exists())
}

fn command(python: &str) -> String {
    format!(
        "{python} {}/../examples/python-dp/dp_controller.py --position {{position}} --jets {{jets}}",
        env!("CARGO_MANIFEST_DIR")
    )
}

fn assert_keeps_station(v: &serde_json::Value) {
    assert!(v["settle_s"].as_f64().is_some(), "never settled: {v}");
    let after = v["max_pos_error_after_settle_m"].as_f64().unwrap();
    let heading = v["max_heading_error_after_settle_deg"].as_f64().unwrap();
    assert!(
        after <= 5.0 && heading <= 10.0,
        "{after} m, {heading}°: {v}"
    );
    assert_eq!(v["fixes_unanswered"], 0, "{v}");
    assert!(
        v["controller_cmd"]
            .as_str()
            .unwrap()
            .contains("dp_controller.py")
    );
}

#[test]
fn the_python_controller_keeps_station_in_lockstep_over_udp_and_serial() {
    let Some(py) = python() else {
        eprintln!("no python3 at /usr/bin or /usr/local/bin: skipped");
        return;
    };
    let cmd = command(py);
    let udp = hil(&[
        "run",
        "--json",
        "--quiet",
        "--jets-format",
        "trc",
        "--controller-cmd",
        &cmd,
    ]);
    assert_keeps_station(&udp);
    eprintln!(
        "lockstep: settled at {} s, then within {:.2} m; second half within {:.2} m; Ē {:.0} kJ",
        udp["settle_s"],
        udp["max_pos_error_after_settle_m"],
        udp["max_pos_error_second_half_m"],
        udp["energy_avg_kj"].as_f64().unwrap()
    );
    // Deterministic: the same trajectory again, and from the bridge's pty.
    let again = hil(&[
        "run",
        "--json",
        "--quiet",
        "--jets-format",
        "trc",
        "--transport",
        "serial",
        "--controller-cmd",
        &cmd,
    ]);
    assert_eq!(again["trajectory_sha256"], udp["trajectory_sha256"]);
}

#[test]
fn the_python_controller_keeps_station_in_real_time() {
    let Some(py) = python() else {
        eprintln!("no python3 at /usr/bin or /usr/local/bin: skipped");
        return;
    };
    // 100 s of wall time: it settles in about 70 s, then holds for the rest (a real-time test
    // costs CI its duration).
    let v = hil(&[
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
