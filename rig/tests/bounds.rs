//! Every numeric request is checked against a stated range before anything runs: the
//! requests that once allocated 800 GB, ran until stopped, or reached a child as a bad flag.

// reason: tests bound their own wall time.
#![allow(clippy::disallowed_methods)]

use std::process::Command;
use std::time::{Duration, Instant};

const HIL: &str = env!("CARGO_BIN_EXE_hil");

#[test]
fn absurd_requests_are_refused_at_once_with_the_range() {
    let faults = std::env::temp_dir().join(format!("bounds-faults-{}.toml", std::process::id()));
    std::fs::write(&faults, "latency_ms = 1e12\n").unwrap();
    for (args, want) in [
        (vec!["sim", "--duration", "1e12"], "1e6"),
        (vec!["run", "--duration", "1e12"], "1e6"),
        (vec!["sweep", "--omega-n", "0.01:100:1e-9"], "at most 1000"),
        (vec!["sim", "--heading-noise-scale=-1"], "0..=100"),
        (
            vec!["run", "--auth-key-file", "/no/such.key"],
            "the key file /no/such.key",
        ),
        (
            vec!["sim", "--faults", faults.to_str().unwrap()],
            "latency_ms must be within 0..=10000",
        ),
        // Outputs that cannot take a byte, refused before the run, not after it.
        (
            vec!["sim", "--mcap", "/dev/full"],
            "--mcap /dev/full: cannot be written",
        ),
        (
            vec!["sim", "--truth-log", "/no/such/folder/t.csv"],
            "--truth-log /no/such/folder/t.csv: cannot be written",
        ),
        // Devices that never end, as files the rig reads whole.
        (
            vec!["sim", "--scenario", "/dev/zero"],
            "larger than 1048576 bytes",
        ),
        (
            vec!["sim", "--faults", "/dev/zero"],
            "larger than 1048576 bytes",
        ),
        (
            vec!["sim", "--auth-key-file", "/dev/zero"],
            "larger than 4096 bytes",
        ),
        (
            vec!["sim", "--noise", "/dev/zero"],
            "larger than 268435456 bytes",
        ),
    ] {
        let t0 = Instant::now();
        let out = Command::new(HIL).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} ran");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "{args:?} was not refused at once"
        );
    }
    let _ = std::fs::remove_file(&faults);
}
