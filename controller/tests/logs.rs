//! `controller --log` and `--mcap` replaying three real receiver logs (gpsd's regression
//! logs, `fixtures/replays` and `fixtures/gps-noise`): as many CSV rows and MCAP fix messages
//! as the `fixes` counter of `--json`, every sentence and command in the MCAP, and no log time
//! before the log's first date (nor after its last sentence). At rate=0 the replay hands the
//! controller 4 KB reads, dozens of sentences and several fixes each; at rate=10 one epoch a
//! read, so the lines before the first RMC come in reads of their own (where the log used to
//! put them in 1970).

// Tests bound their own wall time, and the GGA-only log is dated by the wall clock.
#![allow(clippy::disallowed_methods)]

mod common;

use std::collections::BTreeMap;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::Command;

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

fn replay(file: &Path, site: (f64, f64), rate: f64, dir: &Path) -> Replay {
    let (csv, mcap) = (dir.join("fixes.csv"), dir.join("run.mcap"));
    let jets = UdpSocket::bind("127.0.0.1:0").unwrap();
    let out = Command::new(BIN)
        .args([
            "--position",
            &format!("file://{}?rate={rate}", file.display()),
        ])
        .args(["--jets", &format!("udp://{}", jets.local_addr().unwrap())])
        .args(["--site", &format!("{},{}", site.0, site.1)])
        .args(["--log", csv.to_str().unwrap()])
        .args(["--mcap", mcap.to_str().unwrap()])
        .arg("--json")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}: {err}", out.status);
    let counters: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().map(|h| h.to_string() + "\n"),
        Some(controller::process::LOG_HEADER.to_string())
    );
    let csv_rows = lines.count() as u64;
    let bytes = std::fs::read(&mcap).unwrap();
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
    assert_eq!(c("log_events_dropped"), 0, "{what}");
}

fn name(log: &RealLog) -> String {
    log.path.file_name().unwrap().to_string_lossy().into_owned()
}

#[test]
fn three_real_logs_replayed_at_once_log_every_fix_sentence_and_command_on_their_own_dates() {
    for log in real_logs() {
        let dir = scratch(&name(&log));
        let text = std::fs::read_to_string(&log.path).unwrap();
        let (first, last) = span_ns(&text);
        for rate in [0.0, 10.0] {
            let what = format!("{} at rate={rate}", name(&log));
            let r = replay(&log.path, log.site, rate, &dir);
            assert_complete(&r, &what);
            if rate == 0.0 {
                assert_eq!(r.counters["fixes"], log.fixes, "{what}");
            }
            // From the log's first sentence on its first date (the lines before its first
            // RMC wait for that date), to its last (a safe-state command after it, in a paced
            // replay, at most the watchdog's seconds after).
            let (lo, hi) = (r.times.iter().min(), r.times.iter().max());
            assert_eq!(lo, Some(&first), "{what}: the first message");
            assert!(
                hi.is_some_and(|&t| (last..last + 5_000_000_000).contains(&t)),
                "{what}: the last message at {hi:?}, the log's last sentence at {last}"
            );
        }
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
    assert_complete(&r, "GGA-only saab-r4");
    assert_eq!(r.counters["fixes"], log.fixes);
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
}
