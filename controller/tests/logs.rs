//! `controller --log` and `--mcap` fed three real receiver logs (gpsd's regression logs,
//! `fixtures/replays` and `fixtures/gps-noise`): as many CSV rows and MCAP fix messages as the
//! `fixes` counter of `--json`, every sentence and command in the MCAP, and no log time before
//! the log's first date (nor after its last sentence). Replayed from the file (`file://`, at
//! rate=0 and rate=10) the controller reads the lines of one time at a time, so the lines before
//! the first RMC come in reads of their own (where the log used to put them in 1970); written
//! at once down a TCP connection, it reads 4 KB at a time, dozens of sentences and several
//! fixes a read (where the log used to keep the last fix of each).

// Tests bound their own wall time, and the GGA-only log is dated by the wall clock.
#![allow(clippy::disallowed_methods)]

mod common;

use std::collections::BTreeMap;
use std::io::Write as _;
use std::net::{TcpListener, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{RealLog, real_logs, span_ns, without_rmc};

const BIN: &str = env!("CARGO_BIN_EXE_controller");

/// What one replay left: its counters, its CSV rows, and its MCAP's messages per topic with
/// every log time.
struct Replay {
    counters: serde_json::Value,
    csv_rows: u64,
    topics: BTreeMap<String, u64>,
    times: Vec<u64>,
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("controller-logs-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The controller's arguments for `position`, logging into `dir`, and its jets socket.
fn controller(position: &str, site: (f64, f64), dir: &Path) -> (Command, UdpSocket) {
    let jets = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut cmd = Command::new(BIN);
    cmd.args(["--position", position])
        .args(["--jets", &format!("udp://{}", jets.local_addr().unwrap())])
        .args(["--site", &format!("{},{}", site.0, site.1)])
        .args(["--log", dir.join("fixes.csv").to_str().unwrap()])
        .args(["--mcap", dir.join("run.mcap").to_str().unwrap()])
        .arg("--json");
    (cmd, jets)
}

/// What a run that printed `stdout` (its `--json`) left in `dir`.
fn read_back(stdout: &[u8], dir: &Path) -> Replay {
    let counters: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(stdout).trim()).unwrap();
    let text = std::fs::read_to_string(dir.join("fixes.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().map(|h| h.to_string() + "\n"),
        Some(controller::process::LOG_HEADER.to_string())
    );
    let csv_rows = lines.count() as u64;
    let bytes = std::fs::read(dir.join("run.mcap")).unwrap();
    let (mut topics, mut times) = (BTreeMap::new(), Vec::new());
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        *topics.entry(m.channel.topic.clone()).or_insert(0u64) += 1;
        times.push(m.log_time);
    }
    Replay {
        counters,
        csv_rows,
        topics,
        times,
    }
}

/// `file` replayed at `rate` (the controller stops at its end).
fn replay(file: &Path, site: (f64, f64), rate: f64, dir: &Path) -> Replay {
    let position = format!("file://{}?rate={rate}", file.display());
    let (mut cmd, _jets) = controller(&position, site, dir);
    let out = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}: {err}", out.status);
    read_back(&out.stdout, dir)
}

/// `file` written in one go to the controller's TCP connection (as a multiplexer that
/// buffered it would); stopped by SIGTERM once its commands have stopped coming.
fn over_tcp(file: &Path, site: (f64, f64), dir: &Path) -> Replay {
    let server = TcpListener::bind("127.0.0.1:0").unwrap();
    let position = format!("tcp://{}", server.local_addr().unwrap());
    let (mut cmd, jets) = controller(&position, site, dir);
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (mut conn, _) = server.accept().unwrap();
    conn.write_all(&std::fs::read(file).unwrap()).unwrap();
    // Until no command has come for a second (the safe state's idle commands, 2 s after the
    // last fix, are not waited for).
    jets.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let (t0, mut last, mut buf) = (Instant::now(), Instant::now(), [0u8; 256]);
    while last.elapsed() < Duration::from_secs(1) && t0.elapsed() < Duration::from_secs(20) {
        if jets.recv(&mut buf).is_ok() {
            last = Instant::now();
        }
    }
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    let t1 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t1.elapsed() > Duration::from_secs(5) {
            let _ = child.kill();
            panic!("controller did not stop on SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    drop(conn);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}: {err}", out.status);
    read_back(&out.stdout, dir)
}

/// From the log's first sentence on its first date (the lines before its first RMC wait for
/// that date), to its last (a safe-state command after it at most the watchdog's seconds
/// after).
fn assert_dated_by_the_log(r: &Replay, (first, last): (u64, u64), what: &str) {
    let (lo, hi) = (r.times.iter().min(), r.times.iter().max());
    assert_eq!(lo, Some(&first), "{what}: the first message");
    assert!(
        hi.is_some_and(|&t| (last..last + 5_000_000_000).contains(&t)),
        "{what}: the last message at {hi:?}, the log's last sentence at {last}"
    );
}

/// Every fix a CSV row and two MCAP messages, every sentence and command one.
fn assert_complete(r: &Replay, what: &str) {
    let c = |k: &str| r.counters[k].as_u64().unwrap();
    let topic = |t: &str| r.topics.get(t).copied().unwrap_or(0);
    let fixes = c("fixes");
    assert!(fixes > 0, "{what}: {}", r.counters);
    assert_eq!(
        (
            r.csv_rows,
            topic("/controller/fix"),
            topic("/gps/received/fix")
        ),
        (fixes, fixes, fixes),
        "{what}: CSV rows and MCAP fixes against the counters {}",
        r.counters
    );
    assert_eq!(topic("/gps/received"), c("sentences"), "{what}");
    assert_eq!(topic("/jets/command/sent"), c("frames"), "{what}");
    assert_eq!(r.counters["log_events_dropped"], 0, "{what}");
}

fn name(log: &RealLog) -> String {
    log.path.file_name().unwrap().to_string_lossy().into_owned()
}

#[test]
fn three_real_logs_replayed_log_every_fix_sentence_and_command_on_their_own_dates() {
    for log in real_logs() {
        let dir = scratch(&name(&log));
        let span = span_ns(&std::fs::read_to_string(&log.path).unwrap());
        for rate in [0.0, 10.0] {
            let what = format!("{} at rate={rate}", name(&log));
            let r = replay(&log.path, log.site, rate, &dir);
            assert_dated_by_the_log(&r, span, &what);
            assert_complete(&r, &what);
            if rate == 0.0 {
                assert_eq!(r.counters["fixes"], log.fixes, "{what}");
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn three_real_logs_in_4_kb_reads_over_tcp_log_every_fix_sentence_and_command() {
    for log in real_logs() {
        let dir = scratch(&format!("tcp-{}", name(&log)));
        let span = span_ns(&std::fs::read_to_string(&log.path).unwrap());
        let what = format!("{} over TCP", name(&log));
        let r = over_tcp(&log.path, log.site, &dir);
        assert_complete(&r, &what);
        assert_dated_by_the_log(&r, span, &what);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn a_gga_only_log_is_dated_on_the_wall_clocks_day_not_1970() {
    // saab-r4 without its RMCs (its ZDAs, which the controller does not read, stay): no line
    // says a date, so the log's times of day are read on the day within 12 h of the wall
    // clock at the controller's start.
    let log = &real_logs()[1];
    let dir = scratch("gga-only");
    let file = dir.join("gga-only.log");
    std::fs::write(
        &file,
        without_rmc(&std::fs::read_to_string(&log.path).unwrap()),
    )
    .unwrap();
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    let r = replay(&file, log.site, 0.0, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    // 13:07:11, its first GGA, on one of the days around the wall clock's.
    const DAY: u64 = 86_400_000_000_000;
    let first_gga = 47_231_000_000_000;
    let lo = *r.times.iter().min().unwrap();
    assert_eq!(lo % DAY, first_gga, "{lo}");
    assert!(
        lo.abs_diff(wall) <= DAY / 2 + 60_000_000_000,
        "{lo} against {wall}"
    );
    let span = r.times.iter().max().unwrap() - lo;
    assert_eq!(span, 11_000_000_000, "13:07:11 to 13:07:22");
    assert_complete(&r, "GGA-only saab-r4");
    assert_eq!(r.counters["fixes"], log.fixes);
}
