//! The jets over Modbus (README "Standard jet interfaces: Modbus"): the controller a Modbus
//! client, the plant the jets' server, in one process, over Modbus TCP and over RTU on a pty
//! pair; the same trajectory from all three, station kept. And an independent client,
//! Debian's `mbpoll`, reading and writing a running plant's registers by the documented map.

#![allow(clippy::disallowed_methods)] // the mbpoll test bounds its wall time

mod common;
use common::hil;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn assert_keeps_station_through_modbus(v: &serde_json::Value) {
    let fixes = v["fixes_sent"].as_u64().unwrap();
    assert_eq!(v["commands_applied"], fixes, "a write for every fix: {v}");
    assert_eq!(v["fixes_unanswered"], 0);
    assert!(v["settle_s"].as_f64().is_some(), "never settled: {v}");
    assert!(v["max_pos_error_after_settle_m"].as_f64().unwrap() <= 5.0);
    assert!(v["max_heading_error_after_settle_deg"].as_f64().unwrap() <= 10.0);
    let m = &v["modbus"];
    assert_eq!(m["heartbeats"], fixes, "{m}");
    for k in [
        "illegal_function",
        "illegal_address",
        "illegal_value",
        "other_unit",
        "bad_crc",
        "bad_headers",
        "watchdog_trips",
    ] {
        assert_eq!(m[k], 0, "{k}: {m}");
    }
    let c = &v["controller"];
    assert_eq!(c["jets_refused"], 0, "{c}");
    assert_eq!(c["jets_timeouts"], 0, "{c}");
    // A write and a feedback read a fix; the last fix's may be in flight at the end.
    let acked = c["jets_acknowledged"].as_u64().unwrap();
    assert!(acked + 2 >= 2 * fixes && acked <= 2 * fixes, "{c}");
    assert!(
        c["jets_feedback_reads"].as_u64().unwrap() + 1 >= fixes,
        "{c}"
    );
}

#[test]
fn modbus_keeps_station_with_one_trajectory_in_process_over_tcp_and_over_rtu() {
    let sim = hil(&["sim", "--json", "--jets-format", "modbus"]);
    assert_keeps_station_through_modbus(&sim);
    // Demands in 10 N and 0.01°: another trajectory than the frames', the same station
    // keeping.
    let frame = hil(&["sim", "--json"]);
    assert_ne!(frame["trajectory_sha256"], sim["trajectory_sha256"]);
    let (em, ef) = (
        sim["energy_avg_kj"].as_f64().unwrap(),
        frame["energy_avg_kj"].as_f64().unwrap(),
    );
    assert!((em - ef).abs() < 0.01 * ef, "Ē {em} vs {ef} kJ");

    let short = ["--json", "--jets-format", "modbus", "--duration", "120"];
    let sim = hil(&[&["sim"][..], &short].concat());
    let sha = sim["trajectory_sha256"].as_str().unwrap().to_string();
    for transport in ["udp", "serial"] {
        let v = hil(&[&["run", "--quiet", "--transport", transport][..], &short].concat());
        assert_eq!(v["trajectory_sha256"], sha.as_str(), "{transport}: {v}");
        assert_keeps_station_through_modbus(&v);
    }
}

/// A child killed when dropped (the test fails or ends).
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `mbpoll` against loopback `port`, unit 1, once; its stdout and whether it succeeded.
fn mbpoll(port: u16, args: &[&str]) -> (String, bool) {
    let out = Command::new("mbpoll")
        .args([
            "-m",
            "tcp",
            "-p",
            &port.to_string(),
            "-a",
            "1",
            "-1",
            "-o",
            "2",
        ])
        .args(args)
        .output()
        .expect("running mbpoll");
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (text, out.status.success())
}

/// mbpoll's "[ref]: value" lines, by reference.
fn values(text: &str) -> Vec<(u16, u16)> {
    text.lines()
        .filter_map(|l| {
            let (r, v) = l.trim().strip_prefix('[')?.split_once("]:")?;
            Some((r.parse().ok()?, v.trim().parse().ok()?))
        })
        .collect()
}

#[test]
fn mbpoll_reads_and_writes_a_running_plants_registers_by_the_documented_map() {
    if Command::new("mbpoll").arg("-h").output().is_err() {
        println!("skipped: mbpoll is not installed (scripts/setup installs it)");
        return;
    }
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let dir = std::env::temp_dir().join(format!("rig-modbus-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ready = dir.join("plant.ready");
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/scenarios/paper-fig16.toml"
    );
    let plant = Child(
        Command::new(common::HIL)
            .args(["plant", "--scenario", scenario, "--clock", "realtime"])
            .args(["--gps", "udp://127.0.0.1:9", "--commands-format", "modbus"])
            .arg("--commands")
            .arg(format!("tcp-server://127.0.0.1:{port}"))
            .args(["--duration", "15", "--command-timeout", "60", "--json"])
            .arg("--ready-file")
            .arg(&ready)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let start = Instant::now();
    while !ready.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the plant never got ready"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // The watchdog to 60 s (holding register 7, reference 8), then the demands and the
    // heartbeat in one write: jet A 5 kN at 90°, B and C nothing at 0°.
    assert!(mbpoll(port, &["-t", "4", "-r", "8", "127.0.0.1", "600"]).1);
    let (out, ok) = mbpoll(
        port,
        &[
            "-t",
            "4",
            "-r",
            "1",
            "127.0.0.1",
            "500",
            "9000",
            "0",
            "0",
            "0",
            "0",
            "1",
        ],
    );
    assert!(ok, "{out}");
    let (out, ok) = mbpoll(port, &["-t", "4", "-r", "1", "-c", "8", "127.0.0.1"]);
    assert!(ok, "{out}");
    let holding: Vec<u16> = values(&out).into_iter().map(|(_, v)| v).collect();
    assert_eq!(holding, [500, 9000, 0, 0, 0, 0, 1, 600], "{out}");
    // The input registers: rated thrust 2000 × 10 N, commanded, and jet A turning to 90°.
    let mut a_azimuth = 0;
    let start = Instant::now();
    while !(8_900..=9_100).contains(&a_azimuth) {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "jet A's azimuth never reached 90°: {a_azimuth}"
        );
        let (out, ok) = mbpoll(port, &["-t", "3", "-r", "1", "-c", "13", "127.0.0.1"]);
        assert!(ok, "{out}");
        let v: Vec<u16> = values(&out).into_iter().map(|(_, v)| v).collect();
        assert_eq!(v.len(), 13, "{out}");
        assert_eq!(v[12], 2000, "rated thrust: {out}");
        assert_eq!(v[9] & 2, 2, "status: commanded: {out}");
        assert_eq!(v[9] & 1, 0, "status: watchdog not tripped: {out}");
        a_azimuth = v[1];
        std::thread::sleep(Duration::from_millis(200));
    }
    // Jet A's shaft turns faster than the idle jets' for its 5 kN.
    let (out, _) = mbpoll(port, &["-t", "3", "-r", "1", "-c", "9", "127.0.0.1"]);
    let v: Vec<u16> = values(&out).into_iter().map(|(_, v)| v).collect();
    assert!(v[0] > v[3] && v[0] > v[6], "shaft speeds: {out}");
    // Out of range: 360.00° is refused with exception 0x03; beyond the map, 0x02.
    let (out, ok) = mbpoll(port, &["-t", "4", "-r", "2", "127.0.0.1", "36000"]);
    assert!(!ok && out.contains("Illegal data value"), "{out}");
    let (out, ok) = mbpoll(port, &["-t", "3", "-r", "14", "127.0.0.1"]);
    assert!(!ok && out.contains("Illegal data address"), "{out}");
    let (out, _) = mbpoll(port, &["-t", "4", "-r", "2", "-c", "1", "127.0.0.1"]);
    assert_eq!(values(&out), [(2, 9000)], "nothing written: {out}");
    // The plant's summary counts them.
    let mut plant = plant;
    let out = std::mem::replace(&mut plant.0, Command::new("true").spawn().unwrap())
        .wait_with_output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let m = &v["modbus"];
    assert_eq!(m["illegal_value"], 1, "{m}");
    assert_eq!(m["illegal_address"], 1, "{m}");
    assert_eq!(m["heartbeats"], 1, "{m}");
    assert_eq!(m["watchdog_trips"], 0, "{m}");
    let _ = std::fs::remove_dir_all(&dir);
}
