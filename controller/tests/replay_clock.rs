//! A replayed log is judged by its own clock: at `rate=0` (the README's way for CI) the
//! replay outruns the wall clock by design, and a log with gaps of minutes must keep every
//! valid fix a real-time feed of the same receiver would keep (no `future_fix`), while its
//! gaps still count as the silences they were (the safe state, once each).

use std::net::UdpSocket;
use std::process::Command;

mod epochs;

const BIN: &str = env!("CARGO_BIN_EXE_controller");

/// HDT + GGA epochs at 1 Hz from `from_s` of the day.
fn epochs(from_s: f64, n: usize) -> String {
    epochs::epochs(from_s, 1.0, n)
}

fn replay(log: &str, rate: &str) -> serde_json::Value {
    let dir = std::env::temp_dir().join(format!(
        "controller-replay-clock-{}-{rate}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("log.nmea");
    std::fs::write(&file, log).unwrap();
    let jets = UdpSocket::bind("127.0.0.1:0").unwrap();
    let out = Command::new(BIN)
        .args([
            "--position",
            &format!("file://{}?rate={rate}", file.display()),
        ])
        .args(["--jets", &format!("udp://{}", jets.local_addr().unwrap())])
        .arg("--json")
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}: {err}", out.status);
    serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap()
}

#[test]
fn a_log_with_gaps_of_minutes_replayed_at_once_keeps_every_fix() {
    // Three minutes of a 1 Hz receiver, with outages of 5 and 10 minutes between them: read
    // in milliseconds, 60 fixes in a row already lead the wall clock by a minute (twice
    // max_fix_lead_s), and each outage by many more.
    let log = epochs(1000.0, 60) + &epochs(1360.0, 60) + &epochs(2020.0, 60);
    let c = replay(&log, "0");
    assert_eq!(
        (
            &c["fixes"],
            &c["future_fix"],
            &c["resyncs"],
            &c["implausible_position"],
            &c["no_heading"],
        ),
        (&180.into(), &0.into(), &0.into(), &0.into(), &0.into()),
        "{c}"
    );
    // Each outage is a silence on the log's clock, as it was at sea: the safe state once each,
    // and control resumed.
    // Gaps: the two outages, and the first two intervals of a 1 Hz receiver under the 5 Hz
    // configuration, before its rate is measured at the third.
    assert_eq!(
        (&c["safe_state_entries"], &c["gaps"]),
        (&2.into(), &4.into()),
        "{c}"
    );
    assert_eq!(c["fix_rate_hz_measured"], 1.0, "{c}");
}

#[test]
fn a_replay_at_any_rate_is_judged_alike() {
    // The same log at its own pace sped up 20 times and at once: the same counters (not the
    // frames: in the safe state the shell writes idle frames on its wall-clock tick, which keep
    // real jets' watchdogs fed whatever the log's clock says).
    let log = epochs(1000.0, 40) + &epochs(1040.0 + 3.0, 10);
    let fast = replay(&log, "20");
    let at_once = replay(&log, "0");
    for k in [
        "fixes",
        "future_fix",
        "gaps",
        "safe_state_entries",
        "no_heading",
    ] {
        assert_eq!(fast[k], at_once[k], "{k}: {fast} vs {at_once}");
    }
    assert_eq!(
        (&fast["fixes"], &fast["gaps"], &fast["safe_state_entries"]),
        (&50.into(), &3.into(), &1.into()),
        "{fast}"
    );
}
