//! No run lost to its outputs: an output that cannot be written is refused before the run
//! (`/dev/full`, a missing folder), and a log that fills its disk during the run stops with an
//! error while control goes on, the summary printed and the exit non-zero; a jets link nobody
//! reads never stops control, nor SIGTERM.

// Tests bound their own wall time (a deadline on a real process).
#![allow(clippy::disallowed_methods)]

use std::net::UdpSocket;
use std::process::Command;

mod epochs;

const BIN: &str = env!("CARGO_BIN_EXE_controller");

fn log_of(n: usize) -> String {
    epochs::epochs(1000.0, 0.2, n)
}

#[test]
fn outputs_that_cannot_be_written_are_refused_before_the_run() {
    let missing = std::env::temp_dir().join("no-such-folder-dp-hil/summary.json");
    for (flag, path) in [
        ("--log", "/dev/full".to_string()),
        ("--mcap", "/dev/full".to_string()),
        ("--summary-file", missing.display().to_string()),
    ] {
        let out = Command::new(BIN)
            .args([
                "--position",
                "udp://127.0.0.1:0",
                "--jets",
                "udp://127.0.0.1:9",
            ])
            .args([flag, &path])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{flag} {path}: {err}");
        assert!(
            err.contains(&format!("{flag} {path}: cannot be written")),
            "{err}"
        );
    }
}

#[test]
fn a_log_that_fills_its_disk_stops_and_control_goes_on() {
    let dir = std::env::temp_dir().join(format!("controller-full-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (file, csv) = (dir.join("gps.nmea"), dir.join("fixes.csv"));
    std::fs::write(&file, log_of(300)).unwrap();
    let jets = UdpSocket::bind("127.0.0.1:0").unwrap();
    // A file-size limit of 16 KiB stands in for a full disk: writes past it fail (EFBIG, with
    // SIGXFSZ ignored as a shell's trap passes on), about 70 fixes into the CSV.
    let cmd = format!(
        "trap '' XFSZ; ulimit -f 16; exec {BIN} --position 'file://{}?rate=0' \
         --jets udp://{} --log {} --json",
        file.display(),
        jets.local_addr().unwrap(),
        csv.display()
    );
    let out = Command::new("bash").args(["-c", &cmd]).output().unwrap();
    let rows = std::fs::read_to_string(&csv).map_or(0, |t| t.lines().count());
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a lost log is an error: {err}");
    assert!(
        err.contains("--log") && err.contains("this log stops here"),
        "{err}"
    );
    let c: serde_json::Value = serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim())
        .unwrap_or_else(|e| panic!("no summary ({e}): {err}"));
    // Every fix steered all the same; the log holds what fitted.
    assert_eq!(
        (&c["fixes"], &c["frames"]),
        (&300.into(), &300.into()),
        "{c}"
    );
    assert!(c["log_write_failures"].as_u64().unwrap() >= 1, "{c}");
    assert!((10..300).contains(&rows), "{rows} rows");
    println!(
        "| `--log` on a full disk (`ulimit -f 16`) | {} of 300 fixes answered, {rows} log rows kept, \
         log_write_failures {}, exit {} |",
        c["fixes"],
        c["log_write_failures"],
        out.status.code().unwrap_or(-1)
    );
}

/// Waits for `child` up to `within`; kills it and fails if it is still running.
fn wait_bounded(
    child: &mut std::process::Child,
    within: std::time::Duration,
) -> std::time::Duration {
    let t0 = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > within {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the controller did not end within {within:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    t0.elapsed()
}

#[test]
fn a_jets_pty_nobody_reads_never_stops_control_nor_sigterm() {
    use std::io::Write;
    use std::process::Stdio;
    use std::time::Duration;
    let dir = std::env::temp_dir().join(format!("controller-stall-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fifo = dir.join("gps.fifo");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    // 20 000 epochs at once: their frames fill the pty's buffer (about 280 fit) long before
    // the end, and nobody opens its other side.
    let mut child = Command::new(BIN)
        .args(["--position", &format!("file://{}?rate=0", fifo.display())])
        .args(["--jets-pty", "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut writer = std::fs::OpenOptions::new().write(true).open(&fifo).unwrap();
    writer.write_all(log_of(20_000).as_bytes()).unwrap();
    // The writer stays open: the controller keeps running, its jets link stalled. Every fix
    // is still taken, and SIGTERM is answered at once.
    std::thread::sleep(Duration::from_millis(1500));
    let t0 = std::time::Instant::now();
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    let _ = wait_bounded(&mut child, Duration::from_secs(5));
    let answered = t0.elapsed();
    drop(writer);
    let out = child.wait_with_output().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        answered < Duration::from_secs(1),
        "SIGTERM answered in {answered:?}"
    );
    assert!(
        !out.status.success(),
        "a stalled jets link is an error: {err}"
    );
    assert!(
        err.contains("does not drain") && err.contains("pty /dev/"),
        "{err}"
    );
    let c: serde_json::Value = serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim())
        .unwrap_or_else(|e| panic!("no summary ({e}): {err}"));
    assert_eq!(c["fixes"], 20_000, "{c}");
    assert!(c["jets_write_stalls"].as_u64().unwrap() >= 1, "{c}");
    assert!(c["jets_writes_dropped"].as_u64().unwrap() > 19_000, "{c}");
    println!(
        "| a jets pty nobody opens, 20 000 fixes at once | {} fixes taken, jets_write_stalls {}, \
         jets_writes_dropped {}, SIGTERM answered in {:.0} ms, exit {} |",
        c["fixes"],
        c["jets_write_stalls"],
        c["jets_writes_dropped"],
        answered.as_secs_f64() * 1e3,
        out.status.code().unwrap_or(-1)
    );
}

#[test]
fn with_stop_on_jets_stall_a_jets_pty_nobody_reads_ends_the_run_naming_it() {
    use std::io::Write;
    use std::process::Stdio;
    use std::time::Duration;
    let dir = std::env::temp_dir().join(format!("controller-stop-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (fifo, summary) = (dir.join("gps.fifo"), dir.join("summary.json"));
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    // What `hil run` gives its controller: the first write that misses its deadline ends the
    // run (the writer stays open, so nothing else would).
    let mut child = Command::new(BIN)
        .args(["--position", &format!("file://{}?rate=0", fifo.display())])
        .args(["--jets-pty", "--json", "--stop-on-jets-stall"])
        .args(["--summary-file", summary.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut writer = std::fs::OpenOptions::new().write(true).open(&fifo).unwrap();
    // The controller may stop reading before the last epoch: a broken pipe is its ending.
    let _ = writer.write_all(log_of(20_000).as_bytes());
    let took = wait_bounded(&mut child, Duration::from_secs(10));
    drop(writer);
    let out = child.wait_with_output().unwrap();
    let written = std::fs::read_to_string(&summary).unwrap_or_default();
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("the run stops (--stop-on-jets-stall)")
            && err.contains("the jets link pty /dev/")
            && err.contains("did not drain 1 time(s)"),
        "{err}"
    );
    assert!(took < Duration::from_secs(5), "ended after {took:?}");
    let c: serde_json::Value = serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim())
        .unwrap_or_else(|e| panic!("no summary ({e}): {err}"));
    assert_eq!(c["jets_write_stalls"], 1, "{c}");
    assert!(c["fixes"].as_u64().unwrap() > 100, "{c}");
    // The supervisor's copy too.
    let f: serde_json::Value = serde_json::from_str(&written).unwrap();
    assert_eq!(f["jets_write_stalls"], 1, "{f}");
}
