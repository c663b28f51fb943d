//! Any fix rate end to end: paper-fig16 with the receivers at `[gps] rate_hz` 1 and 0.5 Hz keeps
//! station as at 5 Hz, in-process and as three processes over UDP and over the pty (one
//! trajectory per rate), and in real time at 0.5 Hz the controller never goes safe between
//! two fixes.

mod common;

use common::{hil, paper_fig16_with};

/// paper-fig16 at `rate_hz`, in a folder of its own for the test `test`.
fn at_rate(test: &str, rate_hz: f64) -> std::path::PathBuf {
    paper_fig16_with(
        &format!("{test}-rate-{rate_hz}"),
        &format!("[gps]\nrate_hz = {rate_hz}"),
    )
}

fn f(v: &serde_json::Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

#[test]
fn slow_receivers_keep_station_as_the_5_hz_one_does() {
    let five = hil(&["sim", "--json"]);
    let settle_5 = f(&five, "settle_s");
    let second_half_5 = f(&five, "max_pos_error_second_half_m");
    for rate in [1.0, 0.5] {
        let path = at_rate("keep", rate);
        let s = path.to_str().unwrap();
        let run = hil(&["sim", "--scenario", s, "--json"]);
        let c = &run["controller"];
        println!(
            "{rate} Hz: settle {} s (5 Hz: {settle_5}), second-half max {:.2} m (5 Hz: \
             {second_half_5:.2}), Ē {:.0} kJ, {} gaps, {} safe-state entries",
            f(&run, "settle_s"),
            f(&run, "max_pos_error_second_half_m"),
            f(&run, "energy_avg_kj"),
            c["gaps"],
            c["safe_state_entries"]
        );
        assert_eq!(f(c, "fix_rate_hz_measured"), rate);
        assert_eq!(c["safe_state_entries"], 0);
        assert_eq!(c["gaps"], 0);
        if rate == 1.0 {
            assert!(f(&run, "settle_s") <= 1.2 * settle_5);
            assert!((f(&run, "max_pos_error_second_half_m") - second_half_5).abs() <= 0.5);
        }
        assert!(f(&run, "max_pos_error_after_settle_m") <= 5.0);
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }
}

#[test]
fn one_trajectory_per_rate_in_process_and_as_processes() {
    for rate in [1.0, 0.5] {
        let path = at_rate("same", rate);
        let s = path.to_str().unwrap();
        let want =
            hil(&["sim", "--scenario", s, "--duration", "600", "--json"])["trajectory_sha256"]
                .clone();
        for transport in ["udp", "serial"] {
            let run = hil(&[
                "run",
                "--scenario",
                s,
                "--duration",
                "600",
                "--transport",
                transport,
                "--quiet",
                "--json",
            ]);
            assert_eq!(run["trajectory_sha256"], want, "{rate} Hz over {transport}");
            assert_eq!(run["controller"]["safe_state_entries"], 0);
        }
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }
}

#[test]
fn in_real_time_a_half_hertz_receiver_is_never_silent_between_fixes() {
    // 20 s of wall clock: ten fixes 2 s apart; the old 2 s timeout would go safe whenever a
    // fix came a tick late.
    let path = at_rate("realtime", 0.5);
    let run = hil(&[
        "run",
        "--scenario",
        path.to_str().unwrap(),
        "--duration",
        "20",
        "--clock",
        "realtime",
        "--quiet",
        "--json",
    ]);
    let c = &run["controller"];
    assert_eq!(c["safe_state_entries"], 0, "{c}");
    assert!(c["fixes"].as_u64().unwrap() >= 9, "{c}");
    std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
}
