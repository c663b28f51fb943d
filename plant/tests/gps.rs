//! The emulated receivers: their sentences parsed back by `protocol/` give the truth to the
//! printed precision; `gpsd` (a client no one here wrote), reading them through a pty or from a
//! `tcp-server://` link, reports the same latitude, longitude, time, heading, fix status and
//! altitude; pynmea2 reads the same fix claim in GGA and RMC.

// Tests bound their own wall time (a deadline on a real process or socket).
#![allow(clippy::disallowed_methods)]

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use plant::gps::GpsEmulator;
use plant::{PlantRun, Scenario};
use protocol::LocalFrame;
use protocol::nmea::{LineFramer, Sentence, parse_sentence};

const FIG14: &str = include_str!("../../fixtures/scenarios/paper-fig14.toml");

fn scenario_with_lever_arm() -> Scenario {
    let mut s = Scenario::from_toml_str(FIG14, "fig14").unwrap();
    s.gps.antenna_x_m = 12.0;
    s.gps.antenna_y_m = -4.0;
    s
}

#[test]
fn sentences_round_trip_to_the_truth() {
    let s = scenario_with_lever_arm();
    let mut run = PlantRun::new(&s, None).unwrap();
    let local = LocalFrame::new(s.site.lat_deg, s.site.lon_deg, 0.0);
    let mut seen = 0;
    for k in 0..300 {
        let e = run.next_fix().unwrap().expect("a fix within the scenario");
        let st = *run.plant().state();
        let (sn, cs) = st.pose.z.sin_cos();
        let antenna = (
            st.pose.x + cs * 12.0 + sn * 4.0,
            st.pose.y + sn * 12.0 - cs * 4.0,
        );
        let mut f = LineFramer::new();
        f.push(&GpsEmulator::combined(&e), |line| {
            assert!(line.len() + 2 <= 82, "{} chars", line.len() + 2);
            match parse_sentence(line).unwrap() {
                Sentence::Gga { gga, .. } => {
                    let [x, y, _] = local.to_local(gga.lat_deg.unwrap(), gga.lon_deg.unwrap(), 0.0);
                    assert!(
                        (x - antenna.0).abs() < 0.005 && (y - antenna.1).abs() < 0.005,
                        "GGA {x},{y} vs {antenna:?}"
                    );
                    let t = gga.time.unwrap().0;
                    assert!((t - (43_200.0 + 0.2 * k as f64)).abs() < 0.006, "time {t}");
                    seen += 1;
                }
                Sentence::Rmc { rmc, .. } => {
                    assert!(rmc.valid);
                    assert_eq!(rmc.date.unwrap().year, 2026);
                    // The antenna moves with the CM plus r × lever arm.
                    let vb = nalgebra::Vector3::new(
                        st.nu.x + st.nu.z * 4.0,
                        st.nu.y + st.nu.z * 12.0,
                        0.0,
                    );
                    let v = platform::rotation(st.pose.z) * vb;
                    assert!(
                        (rmc.sog_kn.unwrap() * platform::KNOT_MPS - v.xy().norm()).abs() < 0.001
                    );
                }
                Sentence::Hdt { heading, .. } => {
                    let psi = 90.0 - heading.heading_deg.unwrap();
                    assert!(
                        platform::wrap_pi((psi - st.pose.z.to_degrees()).to_radians()).abs() < 1e-5
                    );
                }
                other => panic!("unexpected {other:?}"),
            }
        });
        run.on_command_bytes(&[]);
    }
    assert_eq!(seen, 300);
}

/// Kills and reaps a child when dropped, so a failing test leaves no process behind.
struct Reap(Child, Option<std::path::PathBuf>);
impl Drop for Reap {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
        if let Some(p) = &self.1 {
            let _ = std::fs::remove_file(p);
        }
    }
}

fn need(tool: &str) {
    let ok = Command::new("sh")
        .args(["-c", &format!("command -v {tool}")])
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        ok,
        "{tool} is not installed: run ./scripts/setup (it installs Debian's gpsd and gpsd-clients)"
    );
}

/// Where the test writes the plant's bytes for gpsd: a pty gpsd opens as its device, or the
/// rig's own `tcp-server://` link gpsd connects to as `tcp://` (how gpsd reads a receiver on
/// a network).
enum Feed {
    Pty(tokio_serial::SerialStream),
    Link(links::Link),
}

impl Feed {
    async fn send(&mut self, bytes: &[u8]) {
        use tokio::io::AsyncWriteExt;
        match self {
            Feed::Pty(m) => {
                m.write_all(bytes).await.unwrap();
                m.flush().await.unwrap();
            }
            Feed::Link(l) => l.send(bytes).await.unwrap(),
        }
    }
}

#[tokio::test(flavor = "current_thread")]
async fn gpsd_reads_the_plants_sentences_through_a_pty() {
    let (master, slave) = tokio_serial::SerialStream::pair().expect("pty pair");
    let path = tokio_serial::SerialPort::name(&slave).expect("pty name");
    gpsd_reports_match_the_published_epochs(&path, Feed::Pty(master)).await;
}

#[tokio::test(flavor = "current_thread")]
async fn gpsd_reads_the_plants_sentences_from_a_tcp_server_link() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let addr = format!("tcp-server://127.0.0.1:{port}").parse().unwrap();
    let link = links::Link::open(&addr, links::link::Role::Send)
        .await
        .unwrap();
    gpsd_reports_match_the_published_epochs(&format!("tcp://127.0.0.1:{port}"), Feed::Link(link))
        .await;
}

async fn gpsd_reports_match_the_published_epochs(device: &str, mut feed: Feed) {
    need("gpsd");
    need("gpspipe");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let pid_file = std::env::temp_dir().join(format!("gpsd-test-{port}.pid"));
    let gpsd = Reap(
        Command::new("gpsd")
            .args([
                "-N",
                "-n",
                "-b",
                "-S",
                &port.to_string(),
                "-P",
                pid_file.to_str().unwrap(),
                device,
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("gpsd starts"),
        Some(pid_file),
    );
    let s = scenario_with_lever_arm();
    let mut run = PlantRun::new(&s, None).unwrap();
    let mut published = vec![];
    // gpspipe reports what gpsd decodes; start it, then feed the pty at 10× real time.
    let mut pipe = None;
    for _ in 0..50 {
        tokio::time::sleep(Duration::from_millis(100)).await;
        let c = Command::new("gpspipe")
            .args(["-w", "-n", "60", &format!("127.0.0.1:{port}")])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        tokio::time::sleep(Duration::from_millis(200)).await;
        let mut c = Reap(c, None);
        if c.0.try_wait().unwrap().is_none() {
            pipe = Some(c);
            break;
        }
    }
    let mut pipe = pipe.expect("gpspipe connects to gpsd");
    let reader = BufReader::new(pipe.0.stdout.take().unwrap());
    let lines = std::thread::spawn(move || {
        reader
            .lines()
            .map_while(Result::ok)
            .collect::<Vec<String>>()
    });
    let t0 = Instant::now();
    while !lines.is_finished() && t0.elapsed() < Duration::from_secs(30) {
        let e = run.next_fix().unwrap().expect("a fix within the scenario");
        feed.send(&GpsEmulator::combined(&e)).await;
        published.push(e);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    drop(pipe);
    drop(gpsd);
    let lines = lines.join().unwrap();
    let (mut tpv, mut att, mut with_altitude) = (0, 0, 0);
    for l in &lines {
        let v: serde_json::Value = match serde_json::from_str(l) {
            Ok(v) => v,
            Err(_) => continue,
        };
        match v["class"].as_str() {
            // gpsd reports a few TPVs without time while it learns the date from RMC.
            Some("TPV") if v["lat"].is_f64() && v["time"].is_string() => {
                let time = v["time"].as_str().unwrap_or_default();
                // "2026-06-01T12:00:03.200Z" → the epoch published at that time.
                let hms = &time[11..time.len() - 1];
                let secs: f64 = hms[0..2].parse::<f64>().unwrap() * 3600.0
                    + hms[3..5].parse::<f64>().unwrap() * 60.0
                    + hms[6..].parse::<f64>().unwrap();
                assert!(time.starts_with("2026-06-01T"), "{time}");
                let e = published
                    .iter()
                    .find(|e| (e.fix_time_ms as f64 / 1000.0 - secs).abs() < 0.001)
                    .unwrap_or_else(|| panic!("no epoch at {time}"));
                let (lat, lon) = (v["lat"].as_f64().unwrap(), v["lon"].as_f64().unwrap());
                assert!(
                    (lat - e.lat_deg).abs() < 1e-6 && (lon - e.lon_deg).abs() < 1e-6,
                    "gpsd {lat},{lon} vs {},{}",
                    e.lat_deg,
                    e.lon_deg
                );
                // The GGA (quality 1) and the RMC (mode A) claim the same fix, so gpsd reports a
                // plain GPS fix, not DGPS; and the altitude and geoid are the published ones.
                assert!(
                    v["status"].is_null() || v["status"] == 1,
                    "gpsd status {} for a GPS fix: {l}",
                    v["status"]
                );
                if v["altMSL"].is_f64() {
                    assert!((v["altMSL"].as_f64().unwrap() - 3.0).abs() < 0.01, "{l}");
                    assert!((v["geoidSep"].as_f64().unwrap() - 26.7).abs() < 0.01, "{l}");
                    assert!((v["altHAE"].as_f64().unwrap() - 29.7).abs() < 0.01, "{l}");
                    with_altitude += 1;
                }
                tpv += 1;
            }
            Some("ATT") if v["heading"].is_f64() => {
                let h = v["heading"].as_f64().unwrap();
                assert!(
                    published.iter().any(|e| (e.heading_deg - h).abs() < 1e-3),
                    "gpsd heading {h} matches no published heading"
                );
                att += 1;
            }
            _ => {}
        }
    }
    assert!(
        tpv >= 10,
        "gpsd reported {tpv} positions; output:\n{}",
        lines.join("\n")
    );
    assert!(with_altitude >= 5, "gpsd reported no altitude");
    assert!(
        att >= 5,
        "gpsd reported {att} headings; output:\n{}",
        lines.join("\n")
    );
}

/// pynmea2 (Debian's python3-nmea2, installed by ./scripts/setup) parses every sentence the plant
/// writes, checksum checked, and reads the same claim in GGA and RMC for each setting (1.15 names
/// no RMC mode field, so it is read by position).
#[test]
fn pynmea2_reads_the_same_fix_claim_in_gga_and_rmc() {
    use plant::gps::FixQuality;
    use std::io::Write;
    const PY: &str = r#"
import sys, json, pynmea2
for line in sys.stdin:
    m = pynmea2.parse(line.strip(), check=True)
    if m.sentence_type == "GGA":
        print(json.dumps({"t": "GGA", "q": int(m.gps_qual), "alt": float(m.altitude),
                          "sep": float(m.geo_sep), "lat": m.latitude, "lon": m.longitude}))
    elif m.sentence_type == "RMC":
        print(json.dumps({"t": "RMC", "mode": m.data[11], "status": m.status,
                          "lat": m.latitude, "lon": m.longitude}))
    else:
        print(json.dumps({"t": m.sentence_type}))
"#;
    let python = "/usr/bin/python3";
    let has_pynmea2 = Command::new(python)
        .args(["-c", "import pynmea2"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        has_pynmea2,
        "pynmea2 is not installed: run ./scripts/setup (it installs Debian's python3-nmea2)"
    );
    for (claim, quality, mode) in [
        (FixQuality::Gps, 1, "A"),
        (FixQuality::Dgps, 2, "D"),
        (FixQuality::RtkFixed, 4, "R"),
        (FixQuality::RtkFloat, 5, "F"),
    ] {
        let mut s = scenario_with_lever_arm();
        s.gps.fix_quality = claim;
        let mut run = PlantRun::new(&s, None).unwrap();
        let mut text = Vec::new();
        let mut published = vec![];
        for _ in 0..50 {
            let e = run.next_fix().unwrap().unwrap();
            text.extend_from_slice(&GpsEmulator::combined(&e));
            published.push((e.lat_deg, e.lon_deg));
            run.on_command_bytes(&[]);
        }
        let mut child = Command::new(python)
            .args(["-c", PY])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        child.stdin.take().unwrap().write_all(&text).unwrap();
        let out = child.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "pynmea2 refused the plant's output: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let rows: Vec<serde_json::Value> = String::from_utf8(out.stdout)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(rows.len(), 150, "{claim:?}: 50 epochs of HDT, GGA, RMC");
        let (mut gga, mut rmc) = (0, 0);
        for r in &rows {
            let near = |r: &serde_json::Value| {
                let (lat, lon) = (r["lat"].as_f64().unwrap(), r["lon"].as_f64().unwrap());
                published
                    .iter()
                    .any(|p| (p.0 - lat).abs() < 1e-7 && (p.1 - lon).abs() < 1e-7)
            };
            match r["t"].as_str().unwrap() {
                "GGA" => {
                    assert_eq!(r["q"], quality, "{claim:?}: {r}");
                    assert!((r["alt"].as_f64().unwrap() - 3.0).abs() < 1e-9, "{r}");
                    assert!((r["sep"].as_f64().unwrap() - 26.7).abs() < 1e-9, "{r}");
                    assert!(near(r), "{r}");
                    gga += 1;
                }
                "RMC" => {
                    assert_eq!(
                        (r["mode"].as_str(), r["status"].as_str()),
                        (Some(mode), Some("A")),
                        "{claim:?}: {r}"
                    );
                    assert!(near(r), "{r}");
                    rmc += 1;
                }
                t => assert_eq!(t, "HDT"),
            }
        }
        assert_eq!((gga, rmc), (50, 50));
    }
}
