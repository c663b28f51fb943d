//! The `hil-bridge` binary: --pty prints a pseudo-terminal that tokio-serial opens on the far
//! side as a serial port; garbage on the input never stops it; SIGTERM ends it cleanly with
//! its summary.

// Tests bound their own wall time (a deadline on a real process or socket).
#![allow(clippy::disallowed_methods)]

use std::io::BufReader;
use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::Duration;

use plant::gps::GpsEmulator;
use plant::{PlantRun, Scenario};
use protocol::nmea::{LineFramer, Sentence, parse_sentence};
use tokio::io::AsyncReadExt;
use tokio_serial::SerialPortBuilderExt;

const BIN: &str = env!("CARGO_BIN_EXE_hil-bridge");

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Starts the bridge on two fresh ports (`args(a, b)` says how it uses them) and waits for its
/// ready file. A port picked free can be taken by a parallel test before the bridge binds it:
/// then the bridge exits at once, and this picks new ports and starts it again.
fn start_ready(args: impl Fn(u16, u16) -> Vec<String>) -> (std::process::Child, u16, u16) {
    for attempt in 0..5 {
        let (a, b) = (free_port(), free_port());
        let ready = std::env::temp_dir().join(format!(
            "bridge-test-{}-{a}-{b}-{attempt}.ready",
            std::process::id()
        ));
        let mut child = Command::new(BIN)
            .args(args(a, b))
            .arg("--ready-file")
            .arg(&ready)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        while std::time::Instant::now() < deadline {
            if ready.exists() {
                let _ = std::fs::remove_file(&ready);
                return (child, a, b);
            }
            if child.try_wait().unwrap().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = child.kill();
        let _ = child.wait();
    }
    panic!("the bridge did not start in 5 attempts");
}

#[tokio::test(flavor = "current_thread")]
async fn pty_carries_noisy_sentences_to_a_tokio_serial_reader_and_garbage_is_harmless() {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let ready = std::env::temp_dir().join(format!("bridge-{}.ready", std::process::id()));
    let _ = std::fs::remove_file(&ready);
    let mut child = Command::new(BIN)
        .args([
            "--from",
            &format!("udp://127.0.0.1:{port}"),
            "--pty",
            "--json",
            "--seed",
            "4",
        ])
        .arg("--ready-file")
        .arg(&ready)
        .args([
            "--noise",
            root.join("fixtures/gps-noise/gpsd_ublox-zed-f9p_hpg1.11.log")
                .to_str()
                .unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    // The pty is announced in the ready file (and on stderr for a person); stdout carries
    // only the summary.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    let info: serde_json::Value = loop {
        if let Ok(t) = std::fs::read_to_string(&ready) {
            break serde_json::from_str(&t).unwrap();
        }
        assert!(std::time::Instant::now() < deadline, "no ready file");
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    let _ = std::fs::remove_file(&ready);
    assert_eq!(info["ready"], true);
    let path = info["pty"]
        .as_str()
        .expect("the pty in the ready file")
        .to_string();
    let mut serial = tokio_serial::new(&path, 115_200)
        .open_native_async()
        .expect("tokio-serial opens the bridge's pty");

    let s = Scenario::load(&root.join("fixtures/scenarios/paper-fig14.toml")).unwrap();
    let mut run = PlantRun::new(&s, None).unwrap();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    for k in 0..50 {
        if k % 10 == 5 {
            tx.send_to(
                b"\x00\xff$GPGGA,garbage*ZZ\r\n\x1b[31m$$$$\n",
                ("127.0.0.1", port),
            )
            .unwrap();
        }
        let e = run.next_fix().unwrap().expect("a fix within the scenario");
        tx.send_to(&GpsEmulator::combined(&e), ("127.0.0.1", port))
            .unwrap();
        run.on_command_bytes(&[]);
        while let Ok(Ok(n)) =
            tokio::time::timeout(Duration::from_millis(50), serial.read(&mut buf)).await
        {
            got.extend_from_slice(&buf[..n]);
        }
    }
    let (mut gga, mut hdt, mut bad) = (0, 0, 0);
    LineFramer::new().push(&got, |l| match parse_sentence(l) {
        Ok(Sentence::Gga { .. }) => gga += 1,
        Ok(Sentence::Hdt { .. }) => hdt += 1,
        Ok(_) => {}
        Err(_) => bad += 1,
    });
    assert!(
        gga >= 48 && hdt >= 48,
        "{gga} GGA, {hdt} HDT through the pty"
    );
    assert!(
        bad >= 1,
        "the garbage line is forwarded as it came (the controller refuses it)"
    );

    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "{status}");
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stdout, &mut rest).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(rest.trim()).unwrap_or_else(|e| panic!("{e}: {rest:?}"));
    assert!(summary["gps"]["lines_in"].as_u64().unwrap() >= 150);
    assert!(
        summary["noise"]["position_source"]
            .as_str()
            .unwrap()
            .contains("zed-f9p")
    );
    assert!(
        summary["noise"]["heading_source"]
            .as_str()
            .unwrap()
            .contains("trimble")
    );
}

#[test]
fn bad_options_are_refused_with_the_reason() {
    let out = Command::new(BIN)
        .args([
            "--from",
            "udp://127.0.0.1:0",
            "--pty",
            "--noise",
            "/no/such.log",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/no/such.log"));
    let out = Command::new(BIN)
        .args(["--from", "udp://127.0.0.1:0", "--pty", "--dropout", "1.5"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("dropout_probability"));
    let out = Command::new(BIN)
        .args(["--from", "udp://127.0.0.1:0"])
        .output()
        .unwrap();
    assert!(!out.status.success(), "neither --to nor --pty");
}

#[test]
fn latency_delays_every_datagram() {
    use std::time::Instant;
    let out = UdpSocket::bind("127.0.0.1:0").unwrap();
    out.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let to = format!("udp://{}", out.local_addr().unwrap());
    let (mut child, port, _) = start_ready(|a, _| {
        [
            "--from",
            &format!("udp://127.0.0.1:{a}"),
            "--to",
            &to,
            "--latency-ms",
            "300",
        ]
        .map(String::from)
        .to_vec()
    });
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let sentence = protocol::nmea::write_hdt("GP", 12.5);
    let mut delays = vec![];
    let mut buf = [0u8; 512];
    // The bridge may not be listening yet: retry until a first datagram comes through.
    for _ in 0..50 {
        let t0 = Instant::now();
        tx.send_to(sentence.as_bytes(), ("127.0.0.1", port))
            .unwrap();
        // Generous: a loaded machine may add hundreds of ms; what is asserted is the delay's
        // floor (the latency is added, once) and that nothing is lost.
        out.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        if let Ok(n) = out.recv(&mut buf) {
            assert_eq!(
                &buf[..n],
                sentence.as_bytes(),
                "no noise: forwarded as it came"
            );
            delays.push(t0.elapsed());
            if delays.len() == 5 {
                break;
            }
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    assert_eq!(delays.len(), 5);
    assert!(
        delays.iter().all(|d| *d >= Duration::from_millis(300)),
        "{delays:?}"
    );
}

#[test]
fn jet_commands_pass_through_with_their_own_faults() {
    // --commands-from/--commands-to with --duplicate 1: each frame arrives twice, unchanged.
    let plant_side = UdpSocket::bind("127.0.0.1:0").unwrap();
    let to_plant = format!("udp://{}", plant_side.local_addr().unwrap());
    let (mut child, _, cmd_in) = start_ready(|gps_in, cmd_in| {
        [
            "--from",
            &format!("udp://127.0.0.1:{gps_in}"),
            "--to",
            "udp://127.0.0.1:9",
            "--commands-from",
            &format!("udp://127.0.0.1:{cmd_in}"),
            "--commands-to",
            &to_plant,
            "--duplicate",
            "1",
        ]
        .map(String::from)
        .to_vec()
    });
    let f = protocol::JetCommandFrame {
        version: protocol::frame::FRAME_VERSION,
        seq: 3,
        fix_time_ms: 1000,
        flags: 0,
        thrust_n: [1500.0, 2500.0, 3500.0],
        azimuth_rad: [0.1, 0.2, 0.3],
    }
    .encode();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    plant_side
        .set_read_timeout(Some(Duration::from_millis(300)))
        .unwrap();
    let mut got = vec![];
    let mut buf = [0u8; 256];
    for _ in 0..30 {
        tx.send_to(&f, ("127.0.0.1", cmd_in)).unwrap();
        while let Ok(n) = plant_side.recv(&mut buf) {
            got.push(buf[..n].to_vec());
        }
        if got.len() >= 2 {
            break;
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    assert!(
        got.len() >= 2 && got.len() % 2 == 0,
        "{} datagrams",
        got.len()
    );
    assert!(got.iter().all(|g| *g == f), "frames changed in transit");
}

#[test]
fn a_log_replayed_through_the_bridge_comes_out_with_noise_and_the_bridge_stops_at_its_end() {
    let help = Command::new(BIN).arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    for scheme in [
        "udp://",
        "serial://",
        "tcp://",
        "tcp-server://",
        "gpsd://",
        "file://",
    ] {
        assert!(help.contains(scheme), "--help lacks {scheme}:\n{help}");
    }
    // gpsd's JSON is not NMEA: refused with the address to use instead.
    let out = Command::new(BIN)
        .args(["--from", "gpsd://127.0.0.1", "--to", "udp://127.0.0.1:9"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("gpsd://127.0.0.1:2947?nmea"),
        "{err}"
    );

    // 50 epochs of the plant's sentences in a log, replayed at once through ZED-F9P noise.
    let s = Scenario::from_toml_str(
        include_str!("../../fixtures/scenarios/paper-fig14.toml"),
        "fig14",
    )
    .unwrap();
    let mut run = PlantRun::new(&s, None).unwrap();
    let mut log = Vec::new();
    for _ in 0..50 {
        log.extend_from_slice(&GpsEmulator::combined(&run.next_fix().unwrap().unwrap()));
        run.on_command_bytes(&[]);
    }
    let path = std::env::temp_dir().join(format!("bridge-replay-{}.nmea", std::process::id()));
    std::fs::write(&path, &log).unwrap();
    let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
    rx.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new(BIN)
        .args(["--from", &format!("file://{}?rate=0", path.display())])
        .args(["--to", &format!("udp://{}", rx.local_addr().unwrap())])
        .arg("--noise")
        .arg(root.join("fixtures/gps-noise/gpsd_ublox-zed-f9p_hpg1.11.log"))
        .arg("--json")
        .output()
        .unwrap();
    let _ = std::fs::remove_file(&path);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let mut buf = [0u8; 4096];
    let (mut gga, mut moved) = (0, 0);
    let original = String::from_utf8(log).unwrap();
    while let Ok(n) = rx.recv(&mut buf) {
        LineFramer::new().push(&buf[..n], |l| {
            if let Ok(Sentence::Gga { .. }) = parse_sentence(l) {
                gga += 1;
                if !original.contains(std::str::from_utf8(l).unwrap()) {
                    moved += 1;
                }
            }
        });
    }
    assert_eq!(gga, 50, "every fix of the log; summary {summary}");
    assert_eq!(moved, 50, "each moved by the recorded noise");
}

#[tokio::test(flavor = "current_thread")]
async fn a_reader_that_opens_the_pty_late_gets_new_fixes_not_a_backlog() {
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let ready = std::env::temp_dir().join(format!("bridge-late-{}.ready", std::process::id()));
    let _ = std::fs::remove_file(&ready);
    let child = Command::new(BIN)
        .args([
            "--from",
            &format!("udp://127.0.0.1:{port}"),
            "--pty",
            "--json",
        ])
        .arg("--ready-file")
        .arg(&ready)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let info: serde_json::Value = loop {
        if let Ok(t) = std::fs::read_to_string(&ready) {
            break serde_json::from_str(&t).unwrap();
        }
        assert!(std::time::Instant::now() < deadline, "no ready file");
        std::thread::sleep(Duration::from_millis(5));
    };
    let _ = std::fs::remove_file(&ready);
    let path = info["pty"].as_str().unwrap().to_string();
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let s = Scenario::load(&root.join("fixtures/scenarios/paper-fig14.toml")).unwrap();
    let mut run = PlantRun::new(&s, None).unwrap();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let send = |run: &mut PlantRun| {
        let e = run.next_fix().unwrap().unwrap();
        tx.send_to(&GpsEmulator::combined(&e), ("127.0.0.1", port))
            .unwrap();
        run.on_command_bytes(&[]);
        e.fix_time_ms
    };
    // 40 epochs (8 s of fixes) while nobody has the pty open.
    for _ in 0..40 {
        send(&mut run);
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut serial = tokio_serial::new(&path, 115_200)
        .open_native_async()
        .unwrap();
    let newest = send(&mut run);
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    while let Ok(Ok(n)) =
        tokio::time::timeout(Duration::from_millis(300), serial.read(&mut buf)).await
    {
        got.extend_from_slice(&buf[..n]);
    }
    let mut times = vec![];
    LineFramer::new().push(&got, |l| {
        if let Ok(Sentence::Gga { gga, .. }) = parse_sentence(l) {
            times.push(gga.time.unwrap().millis());
        }
    });
    assert!(times.contains(&newest), "the new fix arrives: {times:?}");
    // At most the two epochs PTY_BACKLOG_BYTES allows, not the 40 sent while away.
    assert!(
        times.len() <= 3,
        "a backlog of {} fixes: {times:?}",
        times.len()
    );
    signal_term(&child);
    let out = child.wait_with_output().unwrap();
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        summary["pty_backlog_dropped_bytes"].as_u64().unwrap() > 5_000,
        "{summary}"
    );
}

fn signal_term(child: &std::process::Child) {
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
}

#[test]
fn mcap_logs_every_sentence_passed_on_at_its_own_time() {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = UdpSocket::bind("127.0.0.1:0").unwrap();
    out.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let to = format!("udp://{}", out.local_addr().unwrap());
    let log = std::env::temp_dir().join(format!("bridge-mcap-{}.mcap", std::process::id()));
    let log_arg = log.to_str().unwrap().to_string();
    let (child, port, _) = start_ready(|a, _| {
        vec![
            "--from".into(),
            format!("udp://127.0.0.1:{a}"),
            "--to".into(),
            to.clone(),
            "--mcap".into(),
            log_arg.clone(),
        ]
    });
    let s = Scenario::load(&root.join("fixtures/scenarios/paper-fig14.toml")).unwrap();
    let mut run = PlantRun::new(&s, None).unwrap();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut buf = [0u8; 4096];
    let mut passed = 0;
    for _ in 0..10 {
        let e = run.next_fix().unwrap().unwrap();
        tx.send_to(&GpsEmulator::combined(&e), ("127.0.0.1", port))
            .unwrap();
        if out.recv(&mut buf).is_ok() {
            passed += 1;
        }
    }
    assert_eq!(passed, 10);
    // SIGTERM: the bridge closes its log and stops.
    let pid = child.id().to_string();
    Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    let mut child = child;
    assert!(child.wait().unwrap().success());
    let data = std::fs::read(&log).unwrap();
    let _ = std::fs::remove_file(&log);
    let msgs: Vec<(u64, String)> = mcap::MessageStream::new(&data)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            assert_eq!(m.channel.topic, "/gps/bridged");
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            (m.log_time, v["text"].as_str().unwrap().to_string())
        })
        .collect();
    assert_eq!(msgs.len(), 30, "HDT, GGA and RMC of ten epochs");
    assert!(msgs.iter().any(|(_, t)| t.starts_with("$GPGGA")));
    // 2026-06-01 12:00:00 UTC (the scenario's) to 1.8 s later, in 0.2 s steps, each epoch's
    // three sentences (the HDT first) at its GGA's time.
    let noon = 1_780_315_200_000_000_000u64;
    for (k, epoch) in msgs.chunks(3).enumerate() {
        for (t, text) in epoch {
            assert_eq!(*t, noon + k as u64 * 200_000_000, "{text}");
        }
    }
}

/// User and system CPU time of process `pid` so far, s (Linux's /proc/PID/stat, in ticks).
fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    // Fields after the command's closing parenthesis; utime and stime are the 12th and 13th.
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = rest.split(' ').collect();
    let ticks: f64 = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
    ticks / 100.0
}

#[test]
fn a_command_source_that_ends_is_let_go_not_spun_on() {
    // An empty file as --commands-from: it ends at once. The bridge goes on forwarding GPS
    // and spends no CPU on the ended source (it read it again and again before).
    let empty = std::env::temp_dir().join(format!("no-commands-{}.bin", std::process::id()));
    std::fs::write(&empty, b"").unwrap();
    let (mut child, _, _) = start_ready(|gps_in, _| {
        [
            "--from",
            &format!("udp://127.0.0.1:{gps_in}"),
            "--to",
            "udp://127.0.0.1:9",
            "--commands-from",
            &format!("file://{}?rate=0", empty.display()),
            "--commands-to",
            "udp://127.0.0.1:9",
        ]
        .map(String::from)
        .to_vec()
    });
    let before = cpu_s(child.id());
    std::thread::sleep(Duration::from_secs(1));
    let spent = cpu_s(child.id()) - before;
    let alive = child.try_wait().unwrap().is_none();
    let _ = child.kill();
    let _ = child.wait();
    let _ = std::fs::remove_file(&empty);
    assert!(alive, "the bridge stopped with its command source");
    assert!(spent < 0.2, "{spent} s of CPU in 1 s idle");
}
