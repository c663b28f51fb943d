//! `--site first-fix` / `[site] capture = "first-fix"`: a newcomer's receiver, wherever it is,
//! is steered from its first believed fix on. The shipped u-blox ZED-F9P recording (Dunedin,
//! 655 fixes at 1 Hz, thousands of km from the default site) with a heading beside it, as a
//! multiplexer would record the two receivers on one line, replayed at once.

use std::net::UdpSocket;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_controller");
const ZED_F9P: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../fixtures/gps-noise/gpsd_ublox-zed-f9p_hpg1.11.log"
);

/// The recording with an HDT (compass 4°) before each of its lines that carries a GGA.
fn with_heading() -> Vec<u8> {
    let bytes = std::fs::read(ZED_F9P).unwrap();
    let mut out = Vec::with_capacity(bytes.len() * 2);
    for line in bytes.split_inclusive(|&b| b == b'\n') {
        if line.windows(6).any(|w| w == b"$GNGGA") {
            out.extend_from_slice(protocol::nmea::write_hdt("HE", 4.0).as_bytes());
        }
        out.extend_from_slice(line);
    }
    out
}

/// The counters and stderr of a run; `steers`: whether it is to steer a fix (a run that
/// steers none exits 1).
fn run(args: &[&str], dir: &std::path::Path, steers: bool) -> (serde_json::Value, String) {
    let file = dir.join("zed-f9p-with-hdt.log");
    std::fs::write(&file, with_heading()).unwrap();
    let jets = UdpSocket::bind("127.0.0.1:0").unwrap();
    let out = Command::new(BIN)
        .args(["--position", &format!("file://{}?rate=0", file.display())])
        .args(["--jets", &format!("udp://{}", jets.local_addr().unwrap())])
        .args(args)
        .arg("--json")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.success(), steers, "{}: {err}", out.status);
    let c = serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    (c, err)
}

#[test]
fn the_zed_f9p_recording_is_steered_fix_for_fix_from_its_first_fix() {
    let dir = std::env::temp_dir().join(format!("controller-capture-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Without capture: all of it is outside the default site.
    let (c, err) = run(&[], &dir, false);
    assert!(
        err.contains("error: no fix was steered") && err.contains("--site"),
        "{err}"
    );
    assert_eq!(
        (&c["fixes"], &c["outside_site"]),
        (&0.into(), &655.into()),
        "{c}"
    );
    // With the flag, and with the config key: every fix believed and answered.
    let cfg = dir.join("capture.toml");
    std::fs::write(&cfg, "[site]\ncapture = \"first-fix\"\n").unwrap();
    let flag = run(&["--site", "first-fix"], &dir, true);
    let key = run(&["--config", cfg.to_str().unwrap()], &dir, true);
    let _ = std::fs::remove_dir_all(&dir);
    for (c, err) in [flag, key] {
        assert_eq!(
            (
                &c["fixes"],
                &c["outside_site"],
                &c["no_heading"],
                &c["future_fix"]
            ),
            (&655.into(), &0.into(), &0.into(), &0.into()),
            "{c}"
        );
        assert!(c["frames"].as_u64().unwrap() >= 655, "{c}");
        // The recording's place (its header: 45.877591500S 170.500124833E), said loudly.
        let site = &c["site_captured"];
        let (lat, lon) = (site[0].as_f64().unwrap(), site[1].as_f64().unwrap());
        assert!(
            (lat + 45.8775915).abs() < 1e-4 && (lon - 170.5001248).abs() < 1e-4,
            "{site}"
        );
        assert_eq!(
            err.matches("site captured from the first fix").count(),
            1,
            "{err}"
        );
        assert!(err.contains("heading 4.0°"), "{err}");
    }
}
