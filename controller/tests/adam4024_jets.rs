//! The ADAM-4024 jets path's safety: modules that stop answering escalate to the safe state
//! (sans-IO, then the binary against a line nobody answers), and a frame key is refused with
//! that path rather than silently ignored.

// Tests bound their own wall time (a deadline on a real process).
#![allow(clippy::disallowed_methods)]

use std::net::UdpSocket;
use std::process::Command;

use controller::config::{ControllerConfig, JetsFormat};
use controller::control_loop::SafeReason;
use controller::{ControlLoop, Input};
use protocol::frame::FLAG_SAFE_STATE;

mod epochs;

const BIN: &str = env!("CARGO_BIN_EXE_controller");

fn adam_config() -> ControllerConfig {
    ControllerConfig {
        jets_format: JetsFormat::Adam4024,
        ..Default::default()
    }
}

/// The loop at shell time `now_s` (10 Hz ticks): a fix every 0.2 s, and, when `answer`, each
/// command written acknowledged (`>` per CR-ended command) before the next tick.
struct Bench {
    core: ControlLoop,
    now_s: f64,
    k: usize,
    /// When the modules last answered a command.
    answered_s: f64,
}

impl Bench {
    fn tick(&mut self, answer: bool) {
        self.now_s += 0.1;
        if self.k.is_multiple_of(2) {
            let t = 1000.0 + self.now_s;
            let bytes = epochs::epochs(t, 0.2, 1);
            self.core
                .on_bytes(Input::Position, bytes.as_bytes(), self.now_s);
        }
        self.k += 1;
        self.core.on_tick(self.now_s);
        let out = self.core.take_output();
        let commands = out.iter().filter(|&&b| b == b'\r').count();
        if answer && commands > 0 {
            self.answered_s = self.now_s + 0.01;
            let replies = ">\r".repeat(commands);
            self.core
                .on_jets_replies(replies.as_bytes(), self.answered_s);
        }
    }
}

#[test]
fn modules_that_stop_answering_enter_the_safe_state_once_and_control_resumes_when_they_answer() {
    let cfg = adam_config();
    let timeout_s = cfg.fix_timeout_s;
    let mut b = Bench {
        core: ControlLoop::new(cfg).unwrap(),
        now_s: 0.0,
        k: 0,
        answered_s: 0.0,
    };
    for _ in 0..30 {
        b.tick(true);
    }
    assert_eq!(b.core.safe_state(), None);
    assert!(
        b.core.counters.jets_acknowledged > 90,
        "{:?}",
        b.core.counters
    );
    assert_eq!(b.core.counters.jets_timeouts, 0);
    // The modules go quiet.
    let quiet_from = b.now_s;
    while b.core.safe_state().is_none() {
        b.tick(false);
        assert!(b.now_s - quiet_from < 10.0, "never escalated");
    }
    let after = b.now_s - b.answered_s;
    assert_eq!(b.core.safe_state(), Some(SafeReason::JetsUnanswered));
    // Not before the safe state's own timeout after the last answer, and within two ticks
    // of it.
    assert!(
        after > timeout_s && after <= timeout_s + 0.25,
        "escalated {after} s after the last answer"
    );
    assert_eq!(b.core.counters.jets_unanswered_escalations, 1);
    // Fixes keep coming: none is steered; idle, on the held azimuths, every tick, and the
    // escalation is counted once.
    let frames = b.core.counters.frames;
    for _ in 0..20 {
        b.tick(false);
        let c = b.core.last_command.unwrap();
        assert_ne!(c.flags & FLAG_SAFE_STATE, 0, "{c:?}");
        assert_eq!(c.thrust_n, [b.core.allocator().idle_thrust_n; 3]);
    }
    assert_eq!(b.core.counters.frames, frames + 20, "one idle write a tick");
    assert_eq!(b.core.counters.jets_unanswered_escalations, 1);
    assert_eq!(b.core.safe_state(), Some(SafeReason::JetsUnanswered));
    // They answer again: control resumes at the next fix.
    b.tick(true);
    b.tick(true);
    b.tick(true);
    assert_eq!(b.core.safe_state(), None);
    let c = b.core.last_command.unwrap();
    assert_eq!(c.flags & FLAG_SAFE_STATE, 0, "steered again: {c:?}");
    assert_eq!(b.core.counters.jets_unanswered_escalations, 1);
}

#[test]
fn a_controller_whose_modules_never_answer_says_so_goes_safe_and_exits_non_zero() {
    let dir = std::env::temp_dir().join(format!("controller-adam-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("gps.nmea");
    // 20 s of fixes, replayed at once on the log's clock (the modules' deadlines too).
    std::fs::write(&log, epochs::epochs(1000.0, 0.2, 100)).unwrap();
    let modules = UdpSocket::bind("127.0.0.1:0").unwrap();
    let out = Command::new(BIN)
        .args(["--position", &format!("file://{}?rate=0", log.display())])
        .args(["--jets-format", "adam4024", "--json"])
        .args([
            "--jets",
            &format!("udp://{}", modules.local_addr().unwrap()),
        ])
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("safe state: JetsUnanswered") && err.contains("answered nothing"),
        "{err}"
    );
    let c: serde_json::Value = serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim())
        .unwrap_or_else(|e| panic!("no summary ({e}): {err}"));
    assert_eq!(c["jets_unanswered_escalations"], 1, "{c}");
    assert_eq!(c["jets_acknowledged"], 0, "{c}");
    assert!(c["safe_state_entries"].as_u64().unwrap() >= 1, "{c}");
    let fixes = c["fixes"].as_u64().unwrap();
    assert_eq!(fixes, 100, "every fix taken: {c}");
}

#[test]
fn a_frame_key_with_the_adam4024_path_is_refused_at_start_saying_why() {
    let dir = std::env::temp_dir().join(format!("controller-adam-key-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (key, config) = (dir.join("jets.key"), dir.join("c.toml"));
    std::fs::write(&key, b"a key of thirty-two bytes, 256 b").unwrap();
    std::fs::write(&config, format!("auth_key_file = {:?}\n", key.display())).unwrap();
    let t0 = std::time::Instant::now();
    let out = Command::new(BIN)
        .args(["--config", config.to_str().unwrap()])
        .args(["--jets-format", "adam4024"])
        .args([
            "--position",
            "udp://127.0.0.1:0",
            "--jets",
            "udp://127.0.0.1:9",
        ])
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("no room for a MAC"), "{err}");
    assert!(t0.elapsed() < std::time::Duration::from_secs(5));
}
