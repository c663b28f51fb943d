//! The `plant` binary as a process, driven without a controller by a test responder:
//! hand-made frames (good, corrupted, stale, NaN, out of range, unknown layout), the lockstep
//! timeout, lockstep determinism, and real-time pacing.

// Tests bound their own wall time (a deadline on a real process or socket).
#![allow(clippy::disallowed_methods)]

use std::net::UdpSocket;
use std::process::{Command, Output, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use protocol::JetCommandFrame;
use protocol::frame::FRAME_VERSION;
use protocol::nmea::{LineFramer, Sentence, parse_sentence};

const BIN: &str = env!("CARGO_BIN_EXE_plant");

fn scenario(name: &str) -> String {
    format!(
        "{}/../fixtures/scenarios/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    )
}

/// The GGA fix time (ms of day) and east position in a datagram of the plant's sentences.
fn fix_of(datagram: &[u8]) -> Option<(u32, f64)> {
    let mut out = None;
    LineFramer::new().push(datagram, |l| {
        if let Ok(Sentence::Gga { gga, .. }) = parse_sentence(l) {
            out = Some((gga.time.unwrap().millis(), gga.lon_deg.unwrap()));
        }
    });
    out
}

fn frame(fix_ms: u32, thrust: f64, azimuth: f64) -> JetCommandFrame {
    JetCommandFrame {
        version: FRAME_VERSION,
        seq: 0,
        fix_time_ms: fix_ms,
        flags: 0,
        thrust_n: [thrust; 3],
        azimuth_rad: [azimuth; 3],
    }
}

/// Runs the plant with `args`; a responder thread answers each fix with `answer(k, fix_ms)`
/// (a list of datagrams). Returns the plant's output.
fn run_plant(
    args: &[&str],
    answer: impl Fn(usize, u32) -> Vec<Vec<u8>> + Send + 'static,
) -> Output {
    run_plant_with(args, answer, false).0
}

/// As [`run_plant`]; with `hostile`, the command link accepts only the responder's port
/// (`?from=`), and before each answer a spoofer on another port sends a 20 kN frame for the
/// same fix, the responder's own port sends a one-byte poison datagram, and the answer is sent
/// twice. Also returns every byte the plant sent back to the responder (the ADAM-4024
/// modules' replies).
fn run_plant_with(
    args: &[&str],
    answer: impl Fn(usize, u32) -> Vec<Vec<u8>> + Send + 'static,
    hostile: bool,
) -> (Output, Vec<u8>) {
    let gps = UdpSocket::bind("127.0.0.1:0").unwrap();
    gps.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let cmd_port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let gps_addr = gps.local_addr().unwrap();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    tx.set_nonblocking(true).unwrap();
    let from = tx.local_addr().unwrap();
    let responder = std::thread::spawn(move || {
        let spoofer = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut buf = [0u8; 2048];
        let mut back = Vec::new();
        let drain = |back: &mut Vec<u8>| {
            let mut b = [0u8; 2048];
            while let Ok(n) = tx.recv(&mut b) {
                back.extend_from_slice(&b[..n]);
            }
        };
        let mut k = 0;
        while !stop2.load(Ordering::Relaxed) {
            drain(&mut back);
            let fix = gps.recv(&mut buf).ok().and_then(|n| fix_of(&buf[..n]));
            if let Some((ms, _)) = fix {
                let to = ("127.0.0.1", cmd_port);
                if hostile {
                    let evil = frame(ms, 20_000.0, 1.0).encode();
                    spoofer.send_to(&evil, to).unwrap();
                    tx.send_to(&[0x01], to).unwrap();
                }
                for d in answer(k, ms) {
                    tx.send_to(&d, to).unwrap();
                    if hostile {
                        tx.send_to(&d, to).unwrap();
                    }
                }
                k += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
        drain(&mut back);
        back
    });
    let commands = if hostile {
        format!("udp://127.0.0.1:{cmd_port}?from={from}")
    } else {
        format!("udp://127.0.0.1:{cmd_port}")
    };
    let out = Command::new(BIN)
        .args(args)
        .args([
            "--gps",
            &format!("udp://{gps_addr}"),
            "--commands",
            &commands,
        ])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    stop.store(true, Ordering::Relaxed);
    let back = responder.join().unwrap();
    (out, back)
}

/// The value of column `col` of the truth log's first row at or after `t` s.
fn truth_at(truth: &str, t: f64, col: usize) -> f64 {
    let row = truth
        .lines()
        .skip(1)
        .find(|l| {
            l.split(',')
                .next()
                .and_then(|v| v.parse::<f64>().ok())
                .is_some_and(|x| x >= t)
        })
        .unwrap();
    row.split(',').nth(col).unwrap().parse().unwrap()
}

/// What an ADAM-4024 host writes: the set-up (idle thrust 300 N on `idle_azimuth`) when
/// `setup`, then the six channel writes of `command` (thrust N, azimuth rad on every jet).
fn adam_host_bytes(setup: bool, idle_azimuth: [f64; 3], command: Option<(f64, f64)>) -> Vec<u8> {
    use protocol::adam4024::{Adam4024Config, Adam4024Host, JetSignals};
    let mut host = Adam4024Host::new(&Adam4024Config::default());
    let mut out = Vec::new();
    if setup {
        let idle = JetSignals {
            thrust_n: [300.0; 3],
            azimuth_rad: idle_azimuth,
        };
        host.setup(&idle, 0.0, &mut out);
    }
    if let Some((thrust, azimuth)) = command {
        let cmd = JetSignals {
            thrust_n: [thrust; 3],
            azimuth_rad: [azimuth; 3],
        };
        host.write(&cmd, 0.0, &mut out);
    }
    out
}

fn summary(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "plant failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object on stdout")
}

#[test]
fn hand_made_frames_are_applied_clamped_or_refused_and_counted() {
    let log = std::env::temp_dir().join(format!("plant-truth-{}.csv", std::process::id()));
    let out = run_plant(
        &[
            "--scenario",
            &scenario("calm-short"),
            "--duration",
            "2",
            "--json",
            "--log",
            log.to_str().unwrap(),
        ],
        |k, ms| {
            let good = frame(ms, 3000.0, 0.5).encode();
            match k {
                0 => {
                    let mut corrupted = good.clone();
                    corrupted[10] ^= 0x20;
                    let nan = frame(ms, f64::NAN, 0.0).encode();
                    let mut unknown = frame(ms, 1.0, 0.0);
                    unknown.version = 7;
                    // Out of range: 1 MN and 7 rad, clamped to 20 kN and wrapped to 7 − 2π.
                    vec![
                        corrupted,
                        nan,
                        unknown.encode(),
                        frame(ms, 1e6, 7.0).encode(),
                    ]
                }
                // Answers a fix older than the last one applied (0.4 s ago, before fix 0).
                1 => vec![frame(ms - 400, 9999.0, 1.0).encode(), good],
                _ => vec![good],
            }
        },
    );
    let s = summary(&out);
    assert_eq!(s["fixes_sent"], 10);
    assert_eq!(s["commands_applied"], 10);
    assert_eq!(s["commands"]["bad_crc"], 1);
    assert_eq!(s["commands"]["non_finite"], 1);
    assert_eq!(s["commands"]["bad_layout"], 1);
    assert_eq!(s["commands"]["stale"], 1);
    assert_eq!(s["commands_rejected"], 4);
    assert_eq!(s["commands_clamped"], 1);
    let truth = std::fs::read_to_string(&log).unwrap();
    let _ = std::fs::remove_file(&log);
    let rows: Vec<Vec<f64>> = truth
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 41, "40 steps and the final row");
    // Columns 7 and 9: jet A's commanded thrust and azimuth.
    assert_eq!(
        rows[1][7], 20_000.0,
        "out-of-range thrust clamped to the maximum"
    );
    assert!((rows[1][9] - (7.0 - std::f64::consts::TAU)).abs() < 1e-12);
    assert_eq!(rows[5][7], 3000.0, "the stale 9999 N frame was not applied");
}

#[test]
fn lockstep_without_an_answer_ends_with_an_error_naming_the_link() {
    let out = run_plant(
        &[
            "--scenario",
            &scenario("calm-short"),
            "--lockstep-timeout",
            "0.5",
        ],
        |_, _| vec![],
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no command answering the fix") && err.contains("udp://127.0.0.1:"),
        "{err}"
    );
}

#[test]
fn a_first_fix_nobody_answers_is_sent_again_until_the_peers_are_up() {
    // The README's by-hand start: the first fix leaves before the bridge listens. Here the
    // stand-in ignores what it gets in the first 0.6 s, then answers; the plant resends its
    // t = 0 fix (the same UTC) until then, and the run goes through.
    let started = std::time::Instant::now();
    let seen = Arc::new(std::sync::Mutex::new(Vec::new()));
    let seen2 = seen.clone();
    let out = run_plant(
        &["--scenario", &scenario("calm-short"), "--json"],
        move |k, ms| {
            seen2.lock().unwrap().push(ms);
            if started.elapsed() < Duration::from_millis(600) {
                vec![]
            } else {
                fixed_responder(k, ms)
            }
        },
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let seen = seen.lock().unwrap();
    let first = seen[0];
    assert!(
        seen.iter().take_while(|&&m| m == first).count() >= 2,
        "the first fix was sent {} time(s)",
        seen.iter().take_while(|&&m| m == first).count()
    );
    // Once answered, nothing is sent twice.
    let later = &seen[seen.iter().take_while(|&&m| m == first).count()..];
    assert!(
        later.windows(2).all(|w| w[0] != w[1]),
        "a later fix was resent"
    );
}

#[test]
fn a_user_error_is_one_line_of_causes_and_no_backtrace() {
    let out = Command::new(BIN)
        .args(["--scenario", "/nonexistent/scenario.toml"])
        .args([
            "--gps",
            "udp://127.0.0.1:9",
            "--commands",
            "udp://127.0.0.1:0",
        ])
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("error:") && err.contains("/nonexistent/scenario.toml"),
        "{err}"
    );
    assert!(!err.to_lowercase().contains("backtrace"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert_eq!(
        err.matches("No such file").count(),
        1,
        "each cause once: {err}"
    );
}

/// The plant's stderr for `args` (with links it never opens), which it must refuse.
fn refused(args: &[&str]) -> String {
    let out = Command::new(BIN)
        .args(args)
        .args(["--gps", "udp://127.0.0.1:9"])
        .args(["--commands", "udp://127.0.0.1:0"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{err}");
    err
}

#[test]
fn with_utc_now_the_receivers_say_the_wall_clocks_time_and_lockstep_refuses_it() {
    // A real receiver voted beside the plant's needs the same epochs: its GGA times are the
    // wall clock's, not the scenario's 12:00.
    let gps = UdpSocket::bind("127.0.0.1:0").unwrap();
    gps.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut plant = Command::new(BIN)
        .args(["--scenario", &scenario("calm-short"), "--clock", "realtime"])
        .args(["--utc-now", "--duration", "2"])
        .args(["--gps", &format!("udp://{}", gps.local_addr().unwrap())])
        .args(["--commands", "udp://127.0.0.1:0"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut buf = [0u8; 2048];
    let fix = loop {
        let n = gps.recv(&mut buf).expect("a fix within 5 s");
        if let Some((ms, _)) = fix_of(&buf[..n]) {
            break ms;
        }
    };
    let now_ms = (std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_millis()
        % 86_400_000) as i64;
    let _ = plant.wait();
    // Midnight between the two readings aside, within the second the start takes.
    let off = (i64::from(fix) - now_ms).rem_euclid(86_400_000);
    let off = off.min(86_400_000 - off);
    assert!(
        off < 1_500,
        "GGA at {fix} ms of day, the wall clock at {now_ms}"
    );
    let err = refused(&["--scenario", &scenario("calm-short"), "--utc-now"]);
    assert!(err.contains("--utc-now needs --clock realtime"), "{err}");
}

/// A deterministic stand-in for a controller: the answer is a fixed function of the fix time.
fn fixed_responder(_: usize, ms: u32) -> Vec<Vec<u8>> {
    vec![frame(ms, 2000.0 + (ms % 7000) as f64, -1.0).encode()]
}

#[test]
fn lockstep_runs_of_one_scenario_and_seed_have_one_trajectory_hash() {
    let args = [
        "--scenario",
        &scenario("paper-fig14"),
        "--duration",
        "60",
        "--json",
    ];
    let a = summary(&run_plant(&args, fixed_responder));
    let b = summary(&run_plant(&args, fixed_responder));
    assert_eq!(a["trajectory_sha256"], b["trajectory_sha256"]);
    assert_eq!(a["fixes_sent"], 300);
    let c = summary(&run_plant(
        &[
            "--scenario",
            &scenario("paper-fig16"),
            "--duration",
            "60",
            "--json",
        ],
        fixed_responder,
    ));
    assert_ne!(a["trajectory_sha256"], c["trajectory_sha256"]);
}

#[test]
fn realtime_20_s_publishes_100_fixes_and_reports_jitter() {
    let s = summary(&run_plant(
        &[
            "--scenario",
            &scenario("paper-fig14"),
            "--clock",
            "realtime",
            "--duration",
            "20",
            "--json",
        ],
        fixed_responder,
    ));
    let n = s["fixes_sent"].as_u64().unwrap();
    assert!((99..=101).contains(&n), "{n} fixes in 20 s");
    let wall = s["wall_s"].as_f64().unwrap();
    assert!((19.5..21.5).contains(&wall), "wall {wall} s");
    assert!(s["publish_jitter_p50_ms"].as_f64().unwrap() >= 0.0);
    assert!(
        s["publish_jitter_p99_ms"].as_f64().unwrap()
            >= s["publish_jitter_p50_ms"].as_f64().unwrap()
    );
    assert_eq!(s["clock"], "realtime");
    // From a fix's publication to the plant applying the answer (the test's responder).
    let (l50, l99) = (
        s["command_latency_p50_ms"].as_f64().unwrap(),
        s["command_latency_p99_ms"].as_f64().unwrap(),
    );
    assert!(l50 > 0.0 && l99 >= l50, "{l50} {l99}");
}

#[test]
fn realtime_watchdog_idles_the_jets_when_commands_stop() {
    // Answers for the first 3 s of fixes only; the jets must be commanded idle 2 s later.
    let log = std::env::temp_dir().join(format!("plant-watchdog-{}.csv", std::process::id()));
    let out = run_plant(
        &[
            "--scenario",
            &scenario("calm-short"),
            "--clock",
            "realtime",
            "--duration",
            "8",
            "--json",
            "--log",
            log.to_str().unwrap(),
        ],
        |k, ms| {
            if k < 15 {
                vec![frame(ms, 5000.0, 0.3).encode()]
            } else {
                vec![]
            }
        },
    );
    summary(&out);
    let truth = std::fs::read_to_string(&log).unwrap();
    let _ = std::fs::remove_file(&log);
    // Column 7: jet A's commanded thrust.
    let thrust_at = |t: f64| truth_at(&truth, t, 7);
    assert_eq!(thrust_at(2.0), 5000.0, "commanded while answers come");
    assert_eq!(
        thrust_at(4.0),
        5000.0,
        "held within the 2 s command timeout"
    );
    assert_eq!(thrust_at(6.5), 0.0, "idle after 2 s without a command");
}

#[test]
fn a_heading_link_gets_the_heading_and_the_gps_link_the_position() {
    let gps = UdpSocket::bind("127.0.0.1:0").unwrap();
    let heading = UdpSocket::bind("127.0.0.1:0").unwrap();
    for s in [&gps, &heading] {
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    }
    let cmd_port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let (ga, ha) = (gps.local_addr().unwrap(), heading.local_addr().unwrap());
    let child = std::thread::spawn(move || {
        Command::new(BIN)
            .args([
                "--scenario",
                &scenario("calm-short"),
                "--duration",
                "1",
                "--json",
            ])
            .args([
                "--gps",
                &format!("udp://{ga}"),
                "--heading-gps",
                &format!("udp://{ha}"),
            ])
            .args(["--commands", &format!("udp://127.0.0.1:{cmd_port}")])
            .output()
            .unwrap()
    });
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut buf = [0u8; 2048];
    for _ in 0..5 {
        let n = heading.recv(&mut buf).unwrap();
        let text = String::from_utf8_lossy(&buf[..n]).to_string();
        assert!(
            text.starts_with("$GPHDT,") && !text.contains("GGA"),
            "heading link: {text}"
        );
        let n = gps.recv(&mut buf).unwrap();
        let (ms, _) = fix_of(&buf[..n]).expect("a GGA on the GPS link");
        assert!(!String::from_utf8_lossy(&buf[..n]).contains("HDT"));
        tx.send_to(&frame(ms, 1000.0, 0.0).encode(), ("127.0.0.1", cmd_port))
            .unwrap();
    }
    let s = summary(&child.join().unwrap());
    assert_eq!(s["fixes_sent"], 5);
}

#[test]
fn tcp_readers_of_a_tcp_server_link_each_get_gga_rmc_and_hdt() {
    use std::io::{BufRead, BufReader};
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
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let cmd_port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut plant = Command::new(BIN)
        .args([
            "--scenario",
            &scenario("paper-fig14"),
            "--clock",
            "realtime",
        ])
        .args(["--duration", "3", "--json"])
        .args(["--gps", &format!("tcp-server://127.0.0.1:{port}")])
        .args(["--commands", &format!("udp://127.0.0.1:{cmd_port}")])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Two readers, as OpenCPN and a logger would be; each reads until the plant ends.
    let readers: Vec<_> = (0..2)
        .map(|_| {
            std::thread::spawn(move || {
                let t0 = std::time::Instant::now();
                let stream = loop {
                    match std::net::TcpStream::connect(("127.0.0.1", port)) {
                        Ok(s) => break s,
                        Err(_) if t0.elapsed() < Duration::from_secs(10) => {
                            std::thread::sleep(Duration::from_millis(20))
                        }
                        Err(e) => panic!("the plant's tcp-server did not listen: {e}"),
                    }
                };
                stream
                    .set_read_timeout(Some(Duration::from_secs(10)))
                    .unwrap();
                BufReader::new(stream)
                    .lines()
                    .map_while(Result::ok)
                    .collect::<Vec<String>>()
            })
        })
        .collect();
    let status = plant.wait().unwrap();
    assert!(status.success());
    for r in readers {
        let lines = r.join().unwrap();
        let (mut gga, mut rmc, mut hdt) = (0, 0, 0);
        for l in &lines {
            match parse_sentence(l.trim_end().as_bytes()) {
                Ok(Sentence::Gga { .. }) => gga += 1,
                Ok(Sentence::Rmc { .. }) => rmc += 1,
                Ok(Sentence::Hdt { .. }) => hdt += 1,
                other => panic!("{l:?}: {other:?}"),
            }
        }
        // 3 s at 5 Hz, less what passed before the reader connected.
        assert!(
            gga >= 8 && rmc >= 8 && hdt >= 8,
            "{gga} {rmc} {hdt}: {lines:?}"
        );
    }
}

#[test]
fn spoofed_poisoned_and_repeated_frames_change_nothing() {
    // Lockstep, 60 s: the run a spoofer, one-byte poison datagrams and re-sent frames attack
    // has the trajectory of the quiet run, every real answer applied once, nothing else.
    let args = [
        "--scenario",
        &scenario("paper-fig14"),
        "--duration",
        "60",
        "--json",
    ];
    let quiet = summary(&run_plant_with(&args, fixed_responder, false).0);
    let attacked = summary(&run_plant_with(&args, fixed_responder, true).0);
    assert_eq!(quiet["trajectory_sha256"], attacked["trajectory_sha256"]);
    let c = &attacked["commands"];
    assert_eq!(c["applied"], 300, "{c}");
    assert_eq!(
        c["foreign"], 300,
        "every spoofed frame dropped by the link: {c}"
    );
    // The last fix's copy may come after the run has ended.
    let repeated = c["repeated"].as_u64().unwrap();
    assert!((299..=300).contains(&repeated), "every copy dropped: {c}");
    assert_eq!(c["partial_datagrams"], 300, "{c}");
    assert_eq!(
        (&c["bad_crc"], &c["unknown_fix"]),
        (&0.into(), &0.into()),
        "{c}"
    );
}

#[test]
fn with_a_shared_key_only_frames_tagged_under_it_are_applied() {
    use protocol::frame::FrameKey;
    let dir = std::env::temp_dir().join(format!("plant-key-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let key_file = dir.join("jets.key");
    std::fs::write(&key_file, b"a key of thirty-two bytes, 256 b").unwrap();
    let key = FrameKey::from_file_bytes(b"a key of thirty-two bytes, 256 b").unwrap();
    let forger = FrameKey::from_file_bytes(b"not the key, but just as long!!!").unwrap();
    let args = [
        "--scenario",
        &scenario("paper-fig14"),
        "--duration",
        "60",
        "--json",
        "--auth-key-file",
        key_file.to_str().unwrap(),
    ];
    let tagged = move |k: &FrameKey, ms: u32| {
        let mut v = vec![];
        let f = frame(ms, 2000.0 + (ms % 7000) as f64, -1.0);
        f.encode_keyed_into(Some(k), &mut v);
        v
    };
    let (k1, k2) = (key.clone(), key.clone());
    let quiet = summary(&run_plant(&args, move |_, ms| vec![tagged(&k1, ms)]));
    // From the same port: a 20 kN frame under another key, an untagged one, then the answer.
    let attacked = summary(&run_plant(&args, move |_, ms| {
        let mut evil = vec![];
        frame(ms, 20_000.0, 1.0).encode_keyed_into(Some(&forger), &mut evil);
        vec![evil, frame(ms, 20_000.0, 1.0).encode(), tagged(&k2, ms)]
    }));
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(quiet["trajectory_sha256"], attacked["trajectory_sha256"]);
    assert_eq!(quiet["commands"]["applied"], 300);
    let c = &attacked["commands"];
    assert_eq!(
        (&c["applied"], &c["unauthenticated"]),
        (&300.into(), &600.into()),
        "{c}"
    );
}

#[test]
fn the_emulated_adam4024_modules_answer_as_the_manual_says_and_lockstep_follows_their_writes() {
    // Per fix: the six channel writes (the set-up first, at fix 0), plus a line for a module
    // the bus does not have and a line of garbage, which real modules do not answer.
    let answer = |k: usize, _ms: u32| {
        let mut out = adam_host_bytes(k == 0, [0.0; 3], None);
        out.extend_from_slice(b"#07C0+05.000\rnot a command\r");
        out.extend(adam_host_bytes(false, [0.0; 3], Some((4000.0, 0.25))));
        vec![out]
    };
    let (out, back) = run_plant_with(
        &[
            "--scenario",
            &scenario("calm-short"),
            "--duration",
            "10",
            "--json",
            "--commands-format",
            "adam4024",
        ],
        answer,
        false,
    );
    let s = summary(&out);
    let fixes = s["fixes_sent"].as_u64().unwrap();
    assert_eq!(fixes, 50);
    assert_eq!(
        s["commands_applied"], fixes,
        "the last channel's write answers each fix"
    );
    assert_eq!(s["fixes_unanswered"], 0);
    let a = &s["adam4024"];
    assert_eq!(a["writes"].as_u64(), Some(6 * fixes), "{a}");
    assert_eq!(a["unknown_address"].as_u64(), Some(fixes), "{a}");
    assert_eq!(a["garbage"].as_u64(), Some(fixes), "{a}");
    assert_eq!(a["watchdog_trips"], 0, "{a}");
    // One reply per command the bus has: the set-up's two watchdog lines ("!01", "!02") and
    // six emergency values, then six ">" a fix.
    let text = String::from_utf8(back).unwrap();
    assert!(text.starts_with("!01\r!02\r"), "{text:.40}");
    assert_eq!(text.matches('>').count() as u64, 6 + 6 * fixes);
    assert!(!text.contains('?'), "no refusal: {text:.80}");
}

#[test]
fn in_real_time_the_modules_watchdog_idles_the_jets_when_the_host_goes_quiet() {
    // A host that sets the modules up, commands 9 kN for the first second of fixes, then
    // dies: 3 s later (the watchdog) every channel is at its emergency value, idle thrust.
    let answer = |k: usize, _ms: u32| {
        let command = (k < 5).then_some((9000.0, 0.5));
        vec![adam_host_bytes(k == 0, [0.0, 2.0, -2.0], command)]
    };
    let log = std::env::temp_dir().join(format!("plant-adam-wd-{}.csv", std::process::id()));
    let (out, _) = run_plant_with(
        &[
            "--scenario",
            &scenario("calm-short"),
            "--clock",
            "realtime",
            "--duration",
            "6",
            "--json",
            "--commands-format",
            "adam4024",
            // The plant's own command timeout out of the way: the modules' watchdog acts.
            "--command-timeout",
            "100",
            "--log",
            log.to_str().unwrap(),
        ],
        answer,
        false,
    );
    let s = summary(&out);
    assert_eq!(s["adam4024"]["watchdog_trips"], 2, "{}", s["adam4024"]);
    let truth = std::fs::read_to_string(&log).unwrap();
    let _ = std::fs::remove_file(&log);
    let thrust_cmd_at = |t: f64| truth_at(&truth, t, 7);
    assert!(
        (thrust_cmd_at(2.0) - 9000.0).abs() < 5.0,
        "commanded while the host lives"
    );
    // Last command near t = 0.8 s (plus the line's time); the watchdog fires 3 s later.
    assert!(
        (thrust_cmd_at(3.5) - 9000.0).abs() < 5.0,
        "held within the watchdog's 3 s"
    );
    assert!(
        (thrust_cmd_at(5.5) - 300.0).abs() < 5.0,
        "idle after the watchdog"
    );
}

/// The plant under `key_file`, answered by a controller stand-in whose frames are tagged
/// under another key, with `extra` arguments; its output.
fn run_under_other_key(name: &str, extra: &[&str]) -> Output {
    use protocol::frame::FrameKey;
    let dir = std::env::temp_dir().join(format!("plant-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let key_file = dir.join("jets.key");
    std::fs::write(&key_file, b"a key of thirty-two bytes, 256 b").unwrap();
    let other = FrameKey::from_file_bytes(b"not the key, but just as long!!!").unwrap();
    let calm = scenario("calm-short");
    let mut args = vec![
        "--scenario",
        &calm,
        "--json",
        "--auth-key-file",
        key_file.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let out = run_plant(&args, move |_, ms| {
        let mut v = vec![];
        frame(ms, 2000.0, 0.0).encode_keyed_into(Some(&other), &mut v);
        vec![v]
    });
    let _ = std::fs::remove_dir_all(&dir);
    out
}

#[test]
fn keys_that_differ_are_named_as_such_in_lockstep_with_the_summary_as_far_as_it_went() {
    let out = run_under_other_key("mismatch-lockstep", &["--lockstep-timeout", "0.5"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("no command answering the fix")
            && err
                .contains("failed authentication: do the plant's and the controller's keys differ"),
        "{err}"
    );
    let s: serde_json::Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("no summary ({e}): {err}"));
    assert!(
        s["commands"]["unauthenticated"].as_u64().unwrap() >= 1,
        "{s}"
    );
    assert_eq!(s["commands"]["applied"], 0, "{s}");
    assert!(
        s["failed"]
            .as_str()
            .is_some_and(|f| f.contains("keys differ")),
        "{s}"
    );
}

#[test]
fn keys_that_differ_are_named_as_such_in_real_time_and_the_run_fails() {
    let out = run_under_other_key(
        "mismatch-realtime",
        &[
            "--clock",
            "realtime",
            "--duration",
            "3",
            "--command-timeout",
            "1",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    // The watchdog's error, as it idles the jets, and the exit's.
    assert!(
        err.contains("no valid command for 1.0 s: jets to idle")
            && err
                .contains("failed authentication: do the plant's and the controller's keys differ"),
        "{err}"
    );
    assert!(
        err.contains("failed authentication and none was applied"),
        "{err}"
    );
    let s: serde_json::Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("no summary ({e}): {err}"));
    assert!(
        s["commands"]["unauthenticated"].as_u64().unwrap() >= 10,
        "{s}"
    );
    assert_eq!(s["commands"]["applied"], 0, "{s}");
}

#[test]
fn a_frame_key_with_adam4024_commands_is_refused_at_start_saying_why() {
    let dir = std::env::temp_dir().join(format!("plant-adam-key-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let key_file = dir.join("jets.key");
    std::fs::write(&key_file, b"a key of thirty-two bytes, 256 b").unwrap();
    let err = refused(&[
        "--scenario",
        &scenario("calm-short"),
        "--auth-key-file",
        key_file.to_str().unwrap(),
        "--commands-format",
        "adam4024",
    ]);
    let _ = std::fs::remove_dir_all(&dir);
    assert!(err.contains("no room for a MAC"), "{err}");
}
