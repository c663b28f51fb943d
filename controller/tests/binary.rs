//! The `controller` binary as a process: --help, clear errors for bad addresses and files,
//! one frame per fix over UDP, and a clean exit on SIGTERM with its log flushed.

// Tests bound their own wall time (a deadline on a real process or socket).
#![allow(clippy::disallowed_methods)]

use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use controller::ControllerConfig;
use protocol::nmea::{GgaFields, TimeOfDay, write_gga, write_hdt};
use protocol::{FrameDecoder, LocalFrame};

const BIN: &str = env!("CARGO_BIN_EXE_controller");

#[test]
fn help_describes_the_links() {
    let out = Command::new(BIN).arg("--help").output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    for word in [
        "--position",
        "--heading",
        "--jets",
        "--config",
        "--omega-n",
        "--log",
        "serial:///dev/",
        "udp://GROUP:PORT?iface=IP",
        "tcp://HOST:PORT",
        "tcp-server://HOST:PORT",
        "gpsd://HOST",
        "file://PATH?rate=R",
    ] {
        assert!(text.contains(word), "--help lacks {word}:\n{text}");
    }
}

#[test]
fn bad_addresses_and_files_are_named_in_the_error() {
    let run = |args: &[&str]| {
        let out = Command::new(BIN).args(args).output().unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    let e = run(&[
        "--position",
        "ftp://1.2.3.4:5",
        "--jets",
        "udp://127.0.0.1:9",
    ]);
    assert!(e.contains("ftp://1.2.3.4:5") && e.contains("tcp://"), "{e}");
    let e = run(&[
        "--position",
        "serial:///dev/nope-nope",
        "--jets",
        "udp://127.0.0.1:9",
    ]);
    assert!(e.contains("/dev/nope-nope"), "{e}");
    let e = run(&[
        "--position",
        "udp://127.0.0.1:0",
        "--jets",
        "udp://127.0.0.1:9",
        "--config",
        "/no/such.toml",
    ]);
    assert!(e.contains("/no/such.toml"), "{e}");
    let e = run(&[
        "--position",
        "udp://127.0.0.1:0",
        "--jets",
        "udp://127.0.0.1:9",
        "--omega-n=-1",
    ]);
    assert!(e.contains("omega_n"), "{e}");
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn answers_each_fix_over_udp_and_exits_cleanly_on_sigterm() {
    let jets = UdpSocket::bind("127.0.0.1:0").unwrap();
    jets.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let pos_port = free_udp_port();
    let log = std::env::temp_dir().join(format!("controller-log-{}.csv", std::process::id()));
    let mut child = Command::new(BIN)
        .args(["--position", &format!("udp://127.0.0.1:{pos_port}")])
        .args(["--jets", &format!("udp://{}", jets.local_addr().unwrap())])
        .args(["--log", log.to_str().unwrap()])
        .arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let cfg = ControllerConfig::default();
    let local = LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, 0.0);
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut frames = 0;
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut k = 0;
    let mut buf = [0u8; 256];
    while frames < 25 && Instant::now() < deadline {
        let (lat, lon, _) = local.to_geodetic(2.0, 1.0, 0.0);
        let gga = GgaFields {
            time: TimeOfDay(1000.0 + 0.2 * k as f64),
            lat_deg: lat,
            lon_deg: lon,
            quality: 1,
            satellites: 8,
            hdop: 1.0,
            altitude_m: 0.0,
            geoid_separation_m: 0.0,
        };
        let epoch = write_hdt("GP", 90.0) + &write_gga("GP", &gga);
        tx.send_to(epoch.as_bytes(), ("127.0.0.1", pos_port))
            .unwrap();
        k += 1;
        // Until the controller is up, datagrams are lost; once up, each fix gets its frame.
        jets.set_read_timeout(Some(Duration::from_millis(if frames == 0 {
            100
        } else {
            5000
        })))
        .unwrap();
        if let Ok(n) = jets.recv(&mut buf) {
            let mut ok = 0;
            FrameDecoder::new().push(&buf[..n], |f| {
                // Idle frames of the start-up safe state (no fix yet for 2 s) are not answers.
                if f.expect("a valid frame").flags & protocol::frame::FLAG_SAFE_STATE == 0 {
                    ok += 1;
                }
            });
            frames += ok;
        }
    }
    assert!(frames >= 25, "only {frames} frames");
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(5) {
            let _ = child.kill();
            panic!("controller did not stop on SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "exit status {status}");
    // --json: the counters as one JSON object on stdout at exit.
    let mut out = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut out).unwrap();
    let counters: serde_json::Value =
        serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out:?}"));
    assert!(
        counters["fixes"].as_u64().unwrap() >= frames as u64,
        "{counters}"
    );
    assert_eq!(counters["bad_checksum"], 0);
    let text = std::fs::read_to_string(&log).unwrap();
    let _ = std::fs::remove_file(&log);
    assert!(text.starts_with("fix_time_s,"));
    assert!(
        text.lines().count() > frames,
        "log has {} lines for {frames} fixes",
        text.lines().count()
    );
}

/// Epochs of HDT + GGA from 1000 s of the day, 0.2 s apart, at (2, 1) m.
fn epochs(n: usize) -> String {
    let cfg = ControllerConfig::default();
    let local = LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, 0.0);
    let (lat, lon, _) = local.to_geodetic(2.0, 1.0, 0.0);
    (0..n)
        .map(|k| {
            let gga = GgaFields {
                time: TimeOfDay(1000.0 + 0.2 * k as f64),
                lat_deg: lat,
                lon_deg: lon,
                quality: 1,
                satellites: 8,
                hdop: 1.0,
                altitude_m: 3.0,
                geoid_separation_m: 26.7,
            };
            write_hdt("GP", 90.0) + &write_gga("GP", &gga)
        })
        .collect()
}

/// Counts the answering (not safe-state) frames that arrive on `jets` until `want` have or
/// `within` has passed.
fn count_frames(jets: &UdpSocket, want: usize, within: Duration) -> usize {
    jets.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let (mut n, t0, mut buf) = (0, Instant::now(), [0u8; 256]);
    while n < want && t0.elapsed() < within {
        if let Ok(len) = jets.recv(&mut buf) {
            FrameDecoder::new().push(&buf[..len], |f| {
                if f.expect("a valid frame").flags & protocol::frame::FLAG_SAFE_STATE == 0 {
                    n += 1;
                }
            });
        }
    }
    n
}

fn stop(mut child: std::process::Child) -> (std::process::ExitStatus, String, String) {
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > Duration::from_secs(5) {
            let _ = child.kill();
            panic!("controller did not stop on SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    (
        out.status,
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_python_nmea_server_feeds_the_controller_over_tcp() {
    // A few lines of Python: an NMEA 0183 TCP server (as a multiplexer or OpenCPN's output
    // is), writing 40 epochs to its first client, hanging up, and 40 more to the next.
    const SERVER: &str = r#"
import socket, sys
data = open(sys.argv[1], "rb").read().split(b"\n")
half = b"\n".join(data[:80]) + b"\n"; rest = b"\n".join(data[80:])
s = socket.socket(); s.bind(("127.0.0.1", 0)); s.listen()
print(s.getsockname()[1], flush=True)
for chunk in (half, rest):
    c, _ = s.accept(); c.sendall(chunk); c.close()
"#;
    let dir = std::env::temp_dir().join(format!("controller-tcp-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("epochs.nmea");
    std::fs::write(&file, epochs(80).replace("\r\n", "\n")).unwrap();
    let mut py = Command::new("python3")
        .args(["-c", SERVER])
        .arg(&file)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(py.stdout.take().unwrap()),
        &mut line,
    )
    .unwrap();
    let port: u16 = line.trim().parse().expect("the server's port");
    let jets = UdpSocket::bind("127.0.0.1:0").unwrap();
    let child = Command::new(BIN)
        .args(["--position", &format!("tcp://127.0.0.1:{port}")])
        .args(["--jets", &format!("udp://{}", jets.local_addr().unwrap())])
        .arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let frames = count_frames(&jets, 80, Duration::from_secs(20));
    let (status, out, err) = stop(child);
    let _ = py.kill();
    let _ = py.wait();
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(
        frames, 80,
        "one frame per fix across the reconnection; stderr:\n{err}"
    );
    assert!(status.success(), "{status}: {err}");
    assert!(err.contains("reconnecting"), "{err}");
    let counters: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(counters["fixes"], 80, "{counters}");
}

#[test]
fn a_log_replayed_at_once_ends_the_run_with_its_summary_and_one_warning_per_refusal_kind() {
    let dir = std::env::temp_dir().join(format!("controller-file-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("log.nmea");
    // 50 good epochs, then 30 lines with a wrong checksum and 20 quality-8 (simulator) GGAs.
    let mut log = String::from("# recorded by a test\n") + &epochs(50);
    let with_sum = |body: String, wrong: u8| {
        let x = body.bytes().fold(0u8, |a, b| a ^ b) ^ wrong;
        format!("${body}*{x:02X}\r\n")
    };
    for k in 0..30 {
        log.push_str(&with_sum(format!("GPHDT,{k}.0,T"), 1));
    }
    for k in 0..20 {
        let body = format!(
            "GPGGA,0018{:05.2},3637.2000,N,02134.8000,E,8,10,0.9,3.0,M,26.7,M,,",
            20.0 + k as f64
        );
        log.push_str(&with_sum(body, 0));
    }
    std::fs::write(&file, log).unwrap();
    let jets = UdpSocket::bind("127.0.0.1:0").unwrap();
    let out = Command::new(BIN)
        .args(["--position", &format!("file://{}?rate=0", file.display())])
        .args(["--jets", &format!("udp://{}", jets.local_addr().unwrap())])
        .arg("--json")
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}: {err}", out.status);
    let counters: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert_eq!(
        (
            &counters["fixes"],
            &counters["bad_checksum"],
            &counters["refused_quality"]
        ),
        (&50.into(), &30.into(), &20.into()),
        "{counters}"
    );
    assert_eq!(count_frames(&jets, 50, Duration::from_secs(2)), 50);
    // Logged as warnings, the first of each kind with its sentence; the rest only counted,
    // in one line per kind every 10 s of the log's clock (the replay's: the 30 bad HDTs and
    // 20 quality-8 GGAs span 20 s of it).
    for kind in ["bad_checksum", "refused_quality"] {
        let lines: Vec<&str> = err
            .lines()
            .filter(|l| l.contains(&format!("refused ({kind})")))
            .collect();
        assert!(lines[0].contains("further ones are counted"), "{err}");
        assert!(
            lines.len() <= 3 && lines[1..].iter().all(|l| l.contains(" more in the last ")),
            "{err}"
        );
    }
    assert!(
        err.contains("$GPHDT,0.0,T*") && err.contains("quality 8"),
        "{err}"
    );
}
