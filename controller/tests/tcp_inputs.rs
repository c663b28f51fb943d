//! The `controller` binary on live TCP inputs (issue 22, item 5): stopped for 4 s on a
//! `tcp://` source, it answers at most the newest two of the fixes that came meanwhile (the
//! pty's rule), never the backlog in order; a second writer on a `tcp-server://` input is
//! counted in its summary and warned of by name.

// Tests bound their own wall time (a deadline on a real process or socket).
#![allow(clippy::disallowed_methods)]

use std::io::Write;
use std::net::{TcpListener, TcpStream, UdpSocket};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use controller::ControllerConfig;
use protocol::nmea::{GgaFields, write_gga, write_hdt};
use protocol::{FrameDecoder, LocalFrame};

const BIN: &str = env!("CARGO_BIN_EXE_controller");

/// The fix at `t_s` of the day: HDT, GGA and a GSA the controller does not steer by, 224 B,
/// about the plant's epoch (HDT, GGA, RMC).
fn epoch(t_s: f64) -> Vec<u8> {
    let cfg = ControllerConfig::default();
    let local = LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, 0.0);
    let (lat, lon, _) = local.to_geodetic(2.0, 1.0, 0.0);
    let body = format!("GPGSA,A,3,{}1.0,1.0,1.0", "01,".repeat(30));
    let sum = body.bytes().fold(0u8, |a, b| a ^ b);
    let gsa = format!("${body}*{sum:02X}\r\n");
    (write_hdt("GP", 90.0) + &write_gga("GP", &GgaFields::fix(t_s, lat, lon)) + &gsa).into_bytes()
}

/// The answering (not safe-state) frames' fix times, ms of the day, that came on `jets`
/// within `within`.
fn answers(jets: &UdpSocket, within: Duration) -> Vec<u32> {
    jets.set_read_timeout(Some(Duration::from_millis(20)))
        .unwrap();
    let (t0, mut out, mut buf) = (Instant::now(), Vec::new(), [0u8; 256]);
    while t0.elapsed() < within {
        if let Ok(n) = jets.recv(&mut buf) {
            FrameDecoder::new().push(&buf[..n], |f| {
                let f = f.expect("a valid frame");
                if f.flags & protocol::frame::FLAG_SAFE_STATE == 0 {
                    out.push(f.fix_time_ms);
                }
            });
        }
    }
    out
}

fn signal(child: &Child, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
}

/// SIGTERM, then the counters (its `--json` line) and stderr.
fn stop(mut child: Child) -> (serde_json::Value, String) {
    signal(&child, "-TERM");
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > Duration::from_secs(5) {
            let _ = child.kill();
            panic!("controller did not stop on SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    let counters = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {:?} {err}", out.stdout));
    (counters, err)
}

fn controller(position: &str, jets: &UdpSocket) -> Child {
    Command::new(BIN)
        .args(["--position", position])
        .args(["--jets", &format!("udp://{}", jets.local_addr().unwrap())])
        .arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Writes the epochs of `range` (0.2 s apart on the receiver's clock, from 1000 s of the
/// day) to `conn` in real time, at 5 Hz.
fn feed(conn: &mut TcpStream, range: std::ops::Range<u32>) {
    for k in range {
        conn.write_all(&epoch(1000.0 + 0.2 * f64::from(k))).unwrap();
        std::thread::sleep(Duration::from_millis(200));
    }
}

fn fix_ms(k: u32) -> u32 {
    1_000_000 + 200 * k
}

#[test]
fn a_controller_stopped_for_4_s_answers_at_most_the_newest_two_old_fixes() {
    let server = TcpListener::bind("127.0.0.1:0").unwrap();
    let jets = UdpSocket::bind("127.0.0.1:0").unwrap();
    let child = controller(&format!("tcp://{}", server.local_addr().unwrap()), &jets);
    let (mut conn, _) = server.accept().unwrap();
    // 3 s of fixes, each answered.
    feed(&mut conn, 0..15);
    let before = answers(&jets, Duration::from_millis(100));
    assert!(before.len() >= 10, "{before:?}");
    // Stopped (as a loaded machine, a paused VM or a debugger stops it) while 20 fixes come:
    // the kernel holds them all, and hands them over at once when it runs again.
    signal(&child, "-STOP");
    let _ = answers(&jets, Duration::from_millis(50));
    feed(&mut conn, 15..35);
    signal(&child, "-CONT");
    let t_cont = Instant::now();
    let after = std::thread::scope(|s| {
        let a = s.spawn(|| answers(&jets, Duration::from_secs(2)));
        feed(&mut conn, 35..45);
        a.join().unwrap()
    });
    let old: Vec<u32> = after
        .iter()
        .copied()
        .filter(|&ms| (fix_ms(15)..fix_ms(35)).contains(&ms))
        .collect();
    let (counters, err) = stop(child);
    eprintln!(
        "stopped 4 s: {} of the 20 fixes that came meanwhile answered ({old:?}), \
         input_backlog_dropped_lines {}",
        old.len(),
        counters["input_backlog_dropped_lines"]
    );
    assert!(t_cont.elapsed() < Duration::from_secs(10));
    assert!(
        old.len() <= 2 && old.iter().all(|&ms| ms >= fix_ms(33)),
        "fixes from the stop answered: {old:?} (all after it: {after:?}); {err}"
    );
    // The fixes after it are answered again.
    let new = after.iter().filter(|&&ms| ms >= fix_ms(35)).count();
    assert!(new >= 8, "{after:?}");
    let dropped = counters["input_backlog_dropped_lines"].as_u64().unwrap();
    assert!(dropped >= 18 * 3, "{counters}");
    assert!(err.contains("behind"), "{err}");
}

#[test]
fn a_second_writer_on_a_tcp_server_input_is_counted_and_named() {
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let jets = UdpSocket::bind("127.0.0.1:0").unwrap();
    let child = controller(&format!("tcp-server://127.0.0.1:{port}"), &jets);
    let t0 = Instant::now();
    let connect = || loop {
        match TcpStream::connect(("127.0.0.1", port)) {
            Ok(s) => return s,
            Err(e) if t0.elapsed() > Duration::from_secs(10) => panic!("{e}"),
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    };
    let (mut real, mut other) = (connect(), connect());
    for k in 0..10 {
        real.write_all(&epoch(1000.0 + 0.2 * f64::from(k))).unwrap();
        // The second writer repeats the same fix: no lie, but a second source all the same.
        other
            .write_all(&epoch(1000.0 + 0.2 * f64::from(k)))
            .unwrap();
        std::thread::sleep(Duration::from_millis(200));
    }
    let answered = answers(&jets, Duration::from_millis(200));
    let (real_at, other_at) = (real.local_addr().unwrap(), other.local_addr().unwrap());
    let (counters, err) = stop(child);
    assert_eq!(counters["second_writers"], 1, "{counters}");
    let warning = err
        .lines()
        .find(|l| l.contains("second writer"))
        .unwrap_or_else(|| panic!("{err}"));
    assert!(
        warning.contains(&real_at.to_string()) && warning.contains(&other_at.to_string()),
        "{warning}"
    );
    assert!(
        counters["fixes"].as_u64().unwrap() >= 5,
        "{counters} {answered:?}"
    );
}
