//! A run's MCAP log read back: with the `mcap` crate's reader (topics, counts per fix and per
//! step, log times in simulated time, a truth message equal to the CSV truth log's row) and
//! with the Python `mcap` reader (what Foxglove's own tooling uses); the same file from one
//! process and from three.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::hil;

struct Read {
    counts: BTreeMap<String, u64>,
    times: Vec<u64>,
    truth: Vec<serde_json::Value>,
    schemas: BTreeMap<String, String>,
    /// The altitudes of the fixes published and received.
    altitudes: BTreeMap<String, Vec<f64>>,
}

fn read(path: &Path) -> Read {
    let bytes = std::fs::read(path).unwrap();
    let mut r = Read {
        counts: BTreeMap::new(),
        times: vec![],
        truth: vec![],
        schemas: BTreeMap::new(),
        altitudes: BTreeMap::new(),
    };
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        *r.counts.entry(topic.clone()).or_default() += 1;
        r.times.push(m.log_time);
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(m.channel.message_encoding, "json");
        r.schemas.insert(topic.clone(), schema.name.clone());
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        if topic.ends_with("/fix") && schema.name == "foxglove.LocationFix" {
            let a = v["altitude"].as_f64().unwrap();
            r.altitudes.entry(topic.clone()).or_default().push(a);
        }
        if topic == "/truth/state" {
            r.truth.push(v);
        }
    }
    r
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mcap-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_sim_log_has_every_topic_per_fix_and_step_and_the_truth_of_the_csv() {
    let dir = scratch("sim");
    let (file, csv) = (dir.join("run.mcap"), dir.join("truth.csv"));
    let alerts = dir.join("alerts.nmea");
    let v = hil(&[
        "sim",
        "--json",
        "--duration",
        "60",
        "--mcap",
        file.to_str().unwrap(),
        "--truth-log",
        csv.to_str().unwrap(),
        "--alerts",
        alerts.to_str().unwrap(),
    ]);
    let fixes = v["fixes_sent"].as_u64().unwrap();
    assert_eq!(fixes, 300);
    // Every ALR sent (paper-fig16 starts off station: its alarms, and their repeats).
    let sent = std::fs::read_to_string(&alerts).unwrap().lines().count() as u64;
    assert!(sent > 0);
    let r = read(&file);
    let steps = 1200;
    let want: BTreeMap<String, u64> = [
        ("/truth/state", steps),
        ("/truth/pose", steps),
        ("/gps/published", 3 * fixes),
        ("/gps/published/fix", fixes),
        ("/gps/received", 3 * fixes),
        ("/gps/received/fix", fixes),
        ("/controller/fix", fixes),
        ("/jets/command/sent", fixes),
        ("/jets/command/applied", fixes),
        ("/controller/alerts", sent),
    ]
    .into_iter()
    .map(|(k, n)| (k.to_string(), n))
    .collect();
    assert_eq!(r.counts, want);
    assert_eq!(r.schemas["/gps/published/fix"], "foxglove.LocationFix");
    // Each fix at the altitude its GGA gives: the scenario's antenna, 3 m above mean sea level.
    for topic in ["/gps/published/fix", "/gps/received/fix"] {
        let a = &r.altitudes[topic];
        assert_eq!(a.len() as u64, fixes, "{topic}");
        assert!(a.iter().all(|&a| a == 3.0), "{topic}: {:?}", &a[..3]);
    }
    assert_eq!(r.schemas["/truth/pose"], "foxglove.PoseInFrame");
    // Simulated time: 2026-06-01 12:00:00 UTC (the scenario's) to 59.95 s later, in order.
    assert!(r.times.windows(2).all(|w| w[0] <= w[1]));
    assert_eq!(r.times[0], 1_780_315_200_000_000_000);
    let span = (r.times[r.times.len() - 1] - r.times[0]) as f64 / 1e9;
    assert!((span - 59.95).abs() < 1e-6, "{span}");
    // The truth messages are the CSV's rows, to the bit.
    let text = std::fs::read_to_string(&csv).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    for k in [0usize, 7, 613, 1199] {
        let row: Vec<f64> = text
            .lines()
            .nth(k + 1)
            .unwrap()
            .split(',')
            .map(|x| x.parse().unwrap())
            .collect();
        let col = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
        let m = &r.truth[k];
        assert_eq!(m["t_s"].as_f64().unwrap(), col("t_s"));
        for (key, column) in [
            ("x_m", "x_m"),
            ("y_m", "y_m"),
            ("psi_rad", "psi_rad"),
            ("r_radps", "r_radps"),
        ] {
            assert_eq!(m[key].as_f64().unwrap(), col(column), "{key} at row {k}");
        }
        for (i, j) in ["A", "B", "C"].iter().enumerate() {
            let jet = &m["jets"][i];
            for f in ["thrust_n", "azimuth_rad", "shaft_speed_rpm", "power_kw"] {
                assert_eq!(
                    jet[f].as_f64().unwrap(),
                    col(&format!("{j}_{f}")),
                    "{j}_{f} at row {k}"
                );
            }
        }
        assert_eq!(
            m["disturbances"]["wave_elevation_m"].as_f64().unwrap(),
            col("wave_elevation_m")
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn processes_write_the_same_log_and_pythons_mcap_reader_opens_it() {
    let dir = scratch("run");
    let (sim, run) = (dir.join("sim.mcap"), dir.join("run.mcap"));
    hil(&[
        "sim",
        "--json",
        "--duration",
        "30",
        "--mcap",
        sim.to_str().unwrap(),
    ]);
    let v = hil(&[
        "run",
        "--quiet",
        "--json",
        "--duration",
        "30",
        "--mcap",
        run.to_str().unwrap(),
    ]);
    assert_eq!(
        std::fs::read(&sim).unwrap(),
        std::fs::read(&run).unwrap(),
        "one log, in one process or three"
    );
    let fixes = v["fixes_sent"].as_u64().unwrap();
    // scripts/setup installs the mcap package into target/python, a virtual environment (the
    // system Python of Debian 12 and 13 takes no pip installs).
    let python =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/python/bin/python3");
    assert!(
        python.exists(),
        "no {}: run ./scripts/setup (it makes the virtual environment with the mcap reader)",
        python.display()
    );
    let py = Command::new(&python)
        .args([
            "-c",
            "import json, sys\nfrom collections import Counter\nfrom mcap.reader import make_reader\n\
             c = Counter()\n\
             with open(sys.argv[1], 'rb') as f:\n\
             \x20   for schema, channel, message in make_reader(f).iter_messages():\n\
             \x20       json.loads(message.data)\n\
             \x20       c[channel.topic] += 1\n\
             print(json.dumps(c))",
            run.to_str().unwrap(),
        ])
        .output()
        .expect("python3");
    assert!(
        py.status.success(),
        "the Python mcap reader in target/python (./scripts/setup installs it): {}",
        String::from_utf8_lossy(&py.stderr)
    );
    let c: BTreeMap<String, u64> = serde_json::from_slice(&py.stdout).unwrap();
    assert!(c["/truth/state"] >= 4 * fixes, "{c:?}");
    assert!(
        c["/gps/published"] + c["/gps/received"] >= 2 * fixes,
        "{c:?}"
    );
    assert!(c["/controller/fix"] >= fixes, "{c:?}");
    assert!(
        c["/jets/command/sent"] >= fixes && c["/jets/command/applied"] >= fixes,
        "{c:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_adam4024_path_logs_its_lines_as_sent() {
    let dir = scratch("adam");
    let file = dir.join("adam.mcap");
    hil(&[
        "sim",
        "--json",
        "--duration",
        "10",
        "--jets-format",
        "adam4024",
        "--mcap",
        file.to_str().unwrap(),
    ]);
    let bytes = std::fs::read(&file).unwrap();
    let sent: Vec<serde_json::Value> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .filter_map(|m| {
            let m = m.unwrap();
            (m.channel.topic == "/jets/command/sent")
                .then(|| serde_json::from_slice(&m.data).unwrap())
        })
        .collect();
    assert_eq!(sent.len(), 50);
    // The first carries the set-up (watchdog, emergency values) before the six writes.
    let first = sent[0]["wire"].as_str().unwrap();
    assert!(
        first.starts_with("$01X00030\r$02X00030\r#01EC0"),
        "{first:?}"
    );
    let last = sent[49]["wire"].as_str().unwrap();
    assert_eq!(last.matches("#0").count(), 6, "{last:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
