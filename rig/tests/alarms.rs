//! The controller's alarms end to end (README "Alarms"): a GPS outage raises loss of
//! position within the fix timeout and clears when fixes return, a start off station raises
//! the position alarm and clears it once on station, the ALR sentences `hil sim --alerts`
//! writes parse with an independent NMEA parser (pynmea2), `hil run --alerts udp://…` sends
//! the same alarms and its summary lists them as `hil sim`'s does, and the trajectory is the
//! same with alarms sent as without (they observe, never act).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

const HIL: &str = env!("CARGO_BIN_EXE_hil");

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../fixtures/scenarios/{name}.toml"))
}

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("alarms-{}-{name}", std::process::id()))
}

/// `hil sim --json --alerts FILE` with `args`: the summary and the ALR lines.
fn sim_with_alerts(args: &[&str], name: &str) -> (serde_json::Value, Vec<String>) {
    let file = temp(name);
    let out = Command::new(HIL)
        .args(["sim", "--json", "--alerts"])
        .arg(&file)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines = std::fs::read_to_string(&file)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    let _ = std::fs::remove_file(&file);
    (serde_json::from_slice(&out.stdout).unwrap(), lines)
}

/// (number, active, time of change, text) of an ALR line, read by hand as the standard lays
/// it out (pynmea2 checks the same lines below).
fn fields(line: &str) -> (u16, bool, f64, String) {
    let body = line
        .strip_prefix("$DPALR,")
        .unwrap_or_else(|| panic!("{line}"));
    let body = &body[..body.rfind('*').unwrap()];
    let f: Vec<&str> = body.splitn(5, ',').collect();
    let t = f[0];
    let secs = t[0..2].parse::<f64>().unwrap() * 3600.0
        + t[2..4].parse::<f64>().unwrap() * 60.0
        + t[4..].parse::<f64>().unwrap();
    assert_eq!(f[3], "V", "nothing acknowledges on the rig: {line}");
    (f[1].parse().unwrap(), f[2] == "A", secs, f[4].to_string())
}

/// The summary's entry for alarm `id`.
fn raised(v: &serde_json::Value, id: u64) -> Option<serde_json::Value> {
    v["controller"]["alarms"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["id"] == id)
        .cloned()
}

/// The scenarios start at 12:00:00 UTC (their receivers' first fix).
const START_S: f64 = 43_200.0;

#[test]
fn a_gps_outage_raises_loss_of_position_within_the_fix_timeout_and_clears_when_fixes_return() {
    let path = scenario("faults-dropout");
    let (v, lines) = sim_with_alerts(&["--scenario", path.to_str().unwrap()], "dropout.nmea");
    // Alarms observe: the shipped scenario's trajectory is today's.
    assert!(
        v["trajectory_sha256"]
            .as_str()
            .unwrap()
            .starts_with("e2b6d85d4456"),
        "{}",
        v["trajectory_sha256"]
    );
    // The outage is 120–125 s; the fix timeout 2 s, judged at each 0.2 s fix time.
    for id in [201, 301] {
        let a = raised(&v, id).unwrap_or_else(|| panic!("{id} in {}", v["controller"]));
        let at = a["first_after_first_fix_s"].as_f64().unwrap();
        assert!((122.0..=122.41).contains(&at), "{id} raised at {at}");
        assert_eq!(a["times"], 1);
    }
    let of = |id: u16, active: bool| -> Vec<f64> {
        lines
            .iter()
            .map(|l| fields(l))
            .filter(|f| f.0 == id && f.1 == active)
            .map(|f| f.2 - START_S)
            .collect()
    };
    assert_eq!(of(201, true), vec![122.0]);
    let cleared = of(201, false);
    assert_eq!(cleared.len(), 1, "{lines:?}");
    assert!(
        (125.0..=125.41).contains(&cleared[0]),
        "cleared at the first fix after the outage: {cleared:?}"
    );
    let heading_back = of(301, false);
    assert!(heading_back.len() == 1 && (125.0..=125.61).contains(&heading_back[0]));
    // Nothing frozen, no thruster fault, no reference rejected in this run's faults (latency
    // and corrupted bytes are line noise, not a refused reference).
    for id in [302, 401, 402, 403, 404] {
        assert!(
            raised(&v, id).is_none(),
            "{id}: {}",
            v["controller"]["alarms"]
        );
    }
    // The count is the raises, not the repeats: one per distinct (alarm, time of change).
    let raises: BTreeSet<(u16, u64)> = lines
        .iter()
        .map(|l| fields(l))
        .filter(|f| f.1)
        .map(|f| (f.0, (f.2 * 100.0).round() as u64))
        .collect();
    assert_eq!(v["controller"]["alarms_raised"], raises.len() as u64);
    assert!(lines.len() > raises.len(), "active alarms are repeated");
}

#[test]
fn a_start_off_station_raises_the_position_alarm_and_being_on_station_clears_it() {
    let path = scenario("faults-dropout");
    let (v, lines) = sim_with_alerts(
        &["--scenario", path.to_str().unwrap(), "--duration", "100"],
        "station.nmea",
    );
    // Set A starts at (5 m, 5 m, 10°): beyond the 5 m alarm at the first fix.
    let first = fields(&lines[1]);
    assert_eq!(
        (first.0, first.1, first.2),
        (102, true, START_S),
        "{lines:?}"
    );
    let metres: f64 = first.3.split(": ").nth(1).unwrap()[..3].parse().unwrap();
    assert!(metres > 5.0, "{}", first.3);
    // Cleared once back inside 5 m by the 0.5 m margin, and not raised again by the noise.
    let changes: Vec<_> = lines
        .iter()
        .map(|l| fields(l))
        .filter(|f| f.0 == 102)
        .map(|f| (f.1, (f.2 * 100.0).round() as u64, f.3))
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let clear = changes.iter().find(|c| !c.0).expect("cleared");
    let metres: f64 = clear.2.split(": ").nth(1).unwrap()[..3].parse().unwrap();
    assert!(metres <= 4.5, "{}", clear.2);
    assert_eq!(raised(&v, 102).unwrap()["times"], 1, "{changes:?}");
}

#[test]
fn alr_sentences_parse_with_pynmea2_and_carry_the_alarm_numbers_and_states() {
    let path = scenario("faults-dropout");
    let (_, lines) = sim_with_alerts(&["--scenario", path.to_str().unwrap()], "py.nmea");
    let file = temp("py-input.nmea");
    // One line corrupted: pynmea2 must refuse it, or the check below could not fail.
    let mut bad = lines[0].clone();
    bad.replace_range(7..8, "9");
    std::fs::write(&file, format!("{}\n{bad}\n", lines.join("\n"))).unwrap();
    // scripts/setup makes target/python over Debian's python3 with its packages, pynmea2
    // among them. No pynmea2 release has an ALR class (1.19.0, the newest, has none): the
    // sentence is registered here as pynmea2 registers its own types (a TalkerSentence
    // subclass naming the five fields), and pynmea2 does the framing, the talker and the
    // checksum.
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/python/bin/python3");
    assert!(
        python.exists(),
        "no {}: run ./scripts/setup (it makes the virtual environment)",
        python.display()
    );
    let script = "import json, sys\nimport pynmea2\n\
class ALR(pynmea2.TalkerSentence):\n\
\x20   fields = (('Time of change', 'timestamp', pynmea2.timestamp), ('Alarm number', 'alarm_num'),\n\
\x20             ('Condition', 'condition'), ('Acknowledge state', 'ack_state'), ('Text', 'text'))\n\
out = []\n\
for line in open(sys.argv[1]):\n\
\x20   try:\n\
\x20       m = pynmea2.parse(line.strip(), check=True)\n\
\x20       out.append([m.talker, m.sentence_type, m.timestamp.isoformat() if m.timestamp else None, m.alarm_num, m.condition, m.ack_state, m.text])\n\
\x20   except pynmea2.ChecksumError:\n\
\x20       out.append('checksum')\n\
print(json.dumps(out))\n";
    let py = Command::new(&python)
        .args(["-c", script])
        .arg(&file)
        .output()
        .expect("python3");
    let _ = std::fs::remove_file(&file);
    assert!(
        py.status.success(),
        "pynmea2 in target/python: {}",
        String::from_utf8_lossy(&py.stderr)
    );
    let parsed: Vec<serde_json::Value> = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(parsed.len(), lines.len() + 1);
    assert_eq!(parsed.last().unwrap(), "checksum", "the corrupted line");
    let known: BTreeSet<&str> = [
        "101", "102", "111", "112", "201", "202", "203", "301", "302", "401", "402", "403", "404",
    ]
    .into();
    for (p, line) in parsed.iter().zip(&lines) {
        let (id, active, t, text) = fields(line);
        assert_eq!(p[0], "DP", "{line}");
        assert_eq!(p[1], "ALR");
        let hms = p[2].as_str().unwrap();
        let secs = hms[0..2].parse::<f64>().unwrap() * 3600.0
            + hms[3..5].parse::<f64>().unwrap() * 60.0
            + hms[6..].parse::<f64>().unwrap();
        assert!((secs - t).abs() < 0.006, "{hms} against {line}");
        assert!(known.contains(p[3].as_str().unwrap()), "{line}");
        assert_eq!(p[3].as_str().unwrap(), format!("{id:03}"));
        assert_eq!(p[4], if active { "A" } else { "V" });
        assert_eq!(p[5], "V");
        assert_eq!(p[6], text.as_str());
    }
}

#[test]
fn hil_run_sends_the_alarms_on_its_alerts_link_and_lists_them_as_hil_sim_does() {
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    socket
        .set_read_timeout(Some(std::time::Duration::from_millis(200)))
        .unwrap();
    let addr = format!("udp://{}", socket.local_addr().unwrap());
    let run = Command::new(HIL)
        .args(["run", "--json", "--duration", "10", "--alerts", &addr])
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let mut got = Vec::new();
    let mut buf = [0u8; 128];
    while let Ok(n) = socket.recv(&mut buf) {
        got.push(String::from_utf8_lossy(&buf[..n]).trim_end().to_string());
    }
    let (sim, lines) = sim_with_alerts(&["--duration", "10"], "run.nmea");
    let run: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(run["trajectory_sha256"], sim["trajectory_sha256"]);
    assert_eq!(
        run["controller"]["alarms"], sim["controller"]["alarms"],
        "the same alarms, first raised at the same receiver times"
    );
    assert!(
        !run["controller"]["alarms"].as_array().unwrap().is_empty(),
        "paper-fig16 starts 7 m off station"
    );
    // One datagram a sentence, the same sentences (in 10 s nothing repeats).
    assert_eq!(got, lines);
}

#[test]
fn a_lost_jet_raises_its_thruster_fault_at_the_failure_and_keeps_it() {
    let toml = std::fs::read_to_string(scenario("paper-fig16")).unwrap()
        + "\n[failure]\njet = \"B\"\nat_s = 60\n";
    let path = temp("lost-b.toml");
    std::fs::write(&path, toml).unwrap();
    let (v, lines) = sim_with_alerts(
        &["--scenario", path.to_str().unwrap(), "--duration", "100"],
        "lost-b.nmea",
    );
    let _ = std::fs::remove_file(&path);
    let b = raised(&v, 402).unwrap_or_else(|| panic!("{}", v["controller"]["alarms"]));
    assert_eq!(b["first_after_first_fix_s"], 60.0);
    assert_eq!(b["times"], 1);
    for id in [401, 403] {
        assert!(raised(&v, id).is_none(), "only jet B: {}", v["controller"]);
    }
    // Active to the end: raised, repeated at 90 s, never cleared.
    let b_lines: Vec<_> = lines
        .iter()
        .map(|l| fields(l))
        .filter(|f| f.0 == 402)
        .collect();
    assert_eq!(b_lines.len(), 2, "{b_lines:?}");
    assert!(b_lines.iter().all(|f| f.1 && f.2 == START_S + 60.0));
}

#[test]
fn a_gga_1_km_off_raises_reference_rejected_once_and_it_clears_10_s_later() {
    let faults = temp("jump.toml");
    std::fs::write(
        &faults,
        "jump_m = 1000.0\njump_at_s = 300.0\njump_for_s = 0.1\n",
    )
    .unwrap();
    let (v, lines) = sim_with_alerts(
        &["--duration", "400", "--faults", faults.to_str().unwrap()],
        "jump.nmea",
    );
    let _ = std::fs::remove_file(&faults);
    assert_eq!(v["controller"]["implausible_position"], 1);
    let r = raised(&v, 202).unwrap_or_else(|| panic!("{}", v["controller"]["alarms"]));
    assert_eq!(
        (r["first_after_first_fix_s"].as_f64(), r["times"].as_u64()),
        (Some(300.0), Some(1))
    );
    let changes: Vec<(bool, f64)> = lines
        .iter()
        .map(|l| fields(l))
        .filter(|f| f.0 == 202)
        .map(|f| (f.1, f.2 - START_S))
        .collect();
    assert_eq!(changes, vec![(true, 300.0), (false, 310.0)]);
}

#[test]
fn a_frozen_compass_raises_heading_frozen_5_s_in_and_clears_when_it_moves_again() {
    // The bridge's sensor fault (README "Sensor faults"): the compass's sentences hold their
    // values from 300 s for 60 s, their times advancing.
    let (v, lines) = sim_with_alerts(
        &[
            "--duration",
            "400",
            "--sensor-fault",
            "compass:freeze@300+60",
        ],
        "freeze.nmea",
    );
    let r = raised(&v, 302).unwrap_or_else(|| panic!("{}", v["controller"]["alarms"]));
    assert_eq!(
        (r["first_after_first_fix_s"].as_f64(), r["times"].as_u64()),
        (Some(305.0), Some(1))
    );
    let changes: BTreeSet<(bool, u64)> = lines
        .iter()
        .map(|l| fields(l))
        .filter(|f| f.0 == 302)
        .map(|f| (f.1, (f.2 - START_S).round() as u64))
        .collect();
    assert_eq!(changes, [(true, 305), (false, 360)].into());
    // The same run without the fault: never frozen (the recorded noise moves the heading).
    let (quiet, _) = sim_with_alerts(&["--duration", "400"], "no-freeze.nmea");
    assert!(
        raised(&quiet, 302).is_none(),
        "{}",
        quiet["controller"]["alarms"]
    );
}
