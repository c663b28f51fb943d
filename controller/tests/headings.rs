//! Headings as users write them (issue 21, item 3): the target as a compass heading, the
//! heading sentences receivers really send (and Trimble's recorded yaw), the safe state that
//! says what is missing, and a run with no heading that says what to do and fails.

// Tests bound their own wall time (a deadline on a real process).
#![allow(clippy::disallowed_methods)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use controller::config::ControllerConfig;
use controller::control_loop::SafeReason;
use controller::{ControlLoop, Input};
use protocol::LocalFrame;
use protocol::nmea::{GgaFields, write_gga, write_hdt};

const BIN: &str = env!("CARGO_BIN_EXE_controller");

/// A controller process, stopped (SIGTERM, then SIGKILL after 5 s) and reaped however the
/// test ends.
struct Reap(Option<std::process::Child>);

impl Reap {
    fn stop(mut self) -> std::process::Output {
        let mut child = self.0.take().unwrap();
        Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status()
            .unwrap();
        let t0 = Instant::now();
        while child.try_wait().unwrap().is_none() && t0.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = child.kill();
        child.wait_with_output().unwrap()
    }
}

impl Drop for Reap {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn gga(cfg: &ControllerConfig, t: f64) -> String {
    let (lat, lon, _) =
        LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, 0.0).to_geodetic(0.0, 0.0, 0.0);
    write_gga("GN", &GgaFields::fix(t, lat, lon))
}

/// The largest yaw moment demanded over 30 s of a platform held at the target's position
/// heading `hdt` (degrees, as the compass says it), and the commands saturated.
fn yaw_demand(cfg: ControllerConfig, hdt: f64) -> (f64, u64) {
    let mut core = ControlLoop::new(cfg.clone()).unwrap();
    let mut most: f64 = 0.0;
    for k in 0..150 {
        let t = 0.2 * f64::from(k);
        let text = write_hdt("HE", hdt) + &gga(&cfg, 43_200.0 + t);
        core.on_bytes(Input::Position, text.as_bytes(), t);
        let r = core.last_record.expect("steered");
        most = most.max(r.allocation.demanded[2].abs());
    }
    (most, core.counters.saturated)
}

#[test]
fn a_target_heading_is_a_compass_heading_as_the_ships_hdt_is() {
    // The user: the ship's compass says 004°, and so does the target.
    let compass = ControllerConfig::from_toml_str("[target]\nheading_deg = 4.0", "c.toml").unwrap();
    assert_eq!(compass.target.psi_deg, 86.0);
    let (at_target, calm) = yaw_demand(compass.clone(), 4.0);
    // The same 4 entered as the paper's ψ (counter-clockwise from east) is 82° away.
    let paper = ControllerConfig::from_toml_str("[target]\npsi_deg = 4.0", "p.toml").unwrap();
    let (off, saturated) = yaw_demand(paper, 4.0);
    assert!(
        at_target < 1.0 && calm == 0,
        "{at_target} N m at the target heading"
    );
    // As issue 21 found: every command saturated.
    assert!(
        off > 1e5 && saturated == 150,
        "{off} N m, {saturated} saturated"
    );
    // Both at once is a mistake said as one, naming the file.
    let e =
        ControllerConfig::from_toml_str("[target]\nheading_deg = 4.0\npsi_deg = 86.0", "b.toml")
            .unwrap_err()
            .to_string();
    assert!(
        e.contains("b.toml") && e.contains("both given") && e.contains("compass heading"),
        "{e}"
    );
}

#[test]
fn trimbles_recorded_yaw_steers_the_controller() {
    // The bridge has always read this recording's $PTNL,AVR; the controller refused it.
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/gps-noise/bosch_nmea_navsat_driver_trimble.log"
    );
    let bytes = std::fs::read(path).unwrap();
    let cfg = ControllerConfig {
        site: protocol::Site {
            lat_deg: 48.773356,
            lon_deg: 8.912102,
            height_m: 417.7 + 48.6,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut core = ControlLoop::new(cfg).unwrap();
    core.on_bytes(Input::Position, &bytes, 0.0);
    let c = core.counters;
    // 120 epochs of AVR (quality 3, RTK fixed) then GGA: each fix is steered by its own yaw.
    assert_eq!((c.headings, c.fixes, c.no_heading), (120, 120, 0), "{c:?}");
    let psi = core.last_record.unwrap().measured.z.to_degrees();
    assert!((72.0..73.5).contains(&psi), "ψ {psi}° (yaw ≈ 17.5°)");
}

#[test]
fn fixes_without_a_heading_put_the_loop_safe_for_no_heading_not_no_fix() {
    let cfg = ControllerConfig::default();
    let mut core = ControlLoop::new(cfg.clone()).unwrap();
    // Nothing for 2 s: no fix. Then GGAs alone, 5 a second: no heading.
    core.on_tick(0.0);
    core.on_tick(2.1);
    assert_eq!(core.safe_state(), Some(SafeReason::NoFix));
    for k in 0..20 {
        let now = 2.2 + 0.2 * f64::from(k);
        core.on_bytes(Input::Position, gga(&cfg, 43_200.0 + now).as_bytes(), now);
        core.on_tick(now);
    }
    assert_eq!(core.safe_state(), Some(SafeReason::NoHeading));
    assert_eq!(core.counters.no_heading, 20);
    let why = core.no_fix_steered().unwrap();
    assert!(why.contains("--heading") && why.contains("HDT"), "{why}");
    // A heading, and the next fix is steered: nothing left to say.
    let text = write_hdt("GP", 90.0) + &gga(&cfg, 43_210.0);
    core.on_bytes(Input::Position, text.as_bytes(), 6.3);
    assert_eq!((core.safe_state(), core.no_fix_steered()), (None, None));
}

/// GGAs alone at 5 Hz from 12:00:00, `n` of them.
fn ggas(n: usize) -> String {
    let cfg = ControllerConfig::default();
    (0..n)
        .map(|k| gga(&cfg, 43_200.0 + 0.2 * k as f64))
        .collect()
}

#[test]
fn a_run_with_no_heading_warns_once_names_the_option_and_exits_non_zero() {
    let dir = std::env::temp_dir().join(format!("controller-headings-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("gga-only.nmea");
    // 3.6 s of fixes replayed in real time: the watchdog's 2 s pass while they arrive.
    std::fs::write(&file, ggas(18)).unwrap();
    let out = Command::new(BIN)
        .args(["--position", &format!("file://{}?rate=1", file.display())])
        .args(["--jets", "udp://127.0.0.1:9", "--json"])
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{}: {err}", out.status);
    assert!(err.contains("safe state: NoHeading"), "{err}");
    assert!(!err.contains("NoFix"), "{err}");
    // One warning for the run, then the exit's error says it again with the counters.
    let advised = err
        .lines()
        .filter(|l| l.contains("WARN") && l.contains("no heading to pair them with"))
        .count();
    assert_eq!(advised, 1, "{err}");
    let last = err.lines().last().unwrap_or_default();
    for says in [
        "error: no fix was steered",
        "--heading",
        "HDT",
        "$PTNL,AVR",
        "no_heading 18",
    ] {
        assert!(last.contains(says), "{says}: {last}");
    }
    // The counters are still written first.
    let counters: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert_eq!(counters["no_heading"], 18, "{counters}");
}

#[tokio::test(flavor = "current_thread")]
async fn a_serial_line_of_garbage_is_called_a_wrong_baud_by_its_baud() {
    use tokio::io::AsyncWriteExt;
    let (mut master, slave) = tokio_serial::SerialStream::pair().expect("pty pair");
    let path = tokio_serial::SerialPort::name(&slave).expect("pty name");
    let child = Command::new(BIN)
        .args(["--position", &format!("serial://{path}?baud=9600")])
        .args(["--jets", "udp://127.0.0.1:9"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let child = Reap(Some(child));
    // NMEA at 4800 baud read at 9600 is bytes of no sentence, with a '$' and a line end now
    // and then: the pty carries them as they are.
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    let garbage: Vec<u8> = (0..200)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            match x % 40 {
                0 => b'$',
                1 => b'\n',
                _ => (x >> 32) as u8,
            }
        })
        .collect();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(1500) {
        master.write_all(&garbage).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let out = child.stop();
    let err = String::from_utf8_lossy(&out.stderr);
    let warned: Vec<&str> = err
        .lines()
        .filter(|l| l.contains("WARN") && l.contains("not one well-formed NMEA sentence"))
        .collect();
    assert_eq!(warned.len(), 1, "{err}");
    for says in [
        "not the 9600 baud configured",
        "4800",
        "?baud=N",
        path.as_str(),
    ] {
        assert!(warned[0].contains(says), "{says}: {}", warned[0]);
    }
    assert!(!out.status.success(), "no fix steered: {err}");
    let last = err.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("error: no fix was steered") && last.contains("9600 baud"),
        "{last}"
    );
}
