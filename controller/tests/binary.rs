//! The `controller` binary as a process: --help, clear errors for bad addresses and files,
//! one frame per fix over UDP, and a clean exit on SIGTERM with its log flushed.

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
        "tcp://1.2.3.4:5",
        "--jets",
        "udp://127.0.0.1:9",
    ]);
    assert!(e.contains("tcp://1.2.3.4:5"), "{e}");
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
