//! The wave-filtering observer through the whole rig: one trajectory in process and as three
//! processes, and jets that turn less than the Kalman filter's at the same station keeping
//! (README, "Estimators with real GPS noise").

mod common;
use common::hil;

#[test]
fn the_wave_filter_is_one_trajectory_in_process_and_as_processes_and_turns_the_jets_less() {
    let args = ["--json", "--estimator", "wave-filter", "--duration", "600"];
    let sim = hil(&[&["sim"][..], &args].concat());
    let run = hil(&[&["run", "--quiet"][..], &args].concat());
    assert_eq!(sim["trajectory_sha256"], run["trajectory_sha256"]);
    assert_eq!(run["estimator"], "wave-filter");
    let kalman = hil(&["sim", "--json", "--duration", "600"]);
    let travel = |v: &serde_json::Value| v["azimuth_travel_deg_per_h"].as_f64().unwrap();
    // Measured: 6 386 against 16 914 °/h; 39 879 against 40 255 kJ.
    assert!(
        travel(&sim) < 0.5 * travel(&kalman),
        "{} vs {}",
        travel(&sim),
        travel(&kalman)
    );
    // The worst error is bounded over the hour (below): the slower LF estimate settles later
    // (156 s against 114 s), so 600 s's second half still holds some of the approach.
    let energy = |v: &serde_json::Value| v["energy_avg_kj"].as_f64().unwrap();
    assert!(energy(&sim) <= 1.01 * energy(&kalman));
}

#[test]
fn on_paper_fig16_the_wave_filter_turns_the_jets_a_quarter_as_much_on_no_more_fuel() {
    // Issue 25's bounds on the whole hour (README, "Jets that do not chase the waves").
    // Measured: Kalman 24 638 °/h, 193 053 kJ, 3.53 m; the wave filter 6 656 (with the QP
    // 5 898) °/h, 185 022 (184 267) kJ, 3.96 (3.96) m.
    let kalman = hil(&["sim", "--json"]);
    let wave = hil(&["sim", "--json", "--estimator", "wave-filter"]);
    let wave_qp = hil(&[
        "sim",
        "--json",
        "--estimator",
        "wave-filter",
        "--allocation",
        "qp",
    ]);
    let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap();
    for w in [&wave, &wave_qp] {
        assert!(
            f(w, "azimuth_travel_deg_per_h") < 0.3 * f(&kalman, "azimuth_travel_deg_per_h"),
            "{} vs {}",
            f(w, "azimuth_travel_deg_per_h"),
            f(&kalman, "azimuth_travel_deg_per_h")
        );
        assert!(f(w, "energy_avg_kj") <= f(&kalman, "energy_avg_kj"));
        assert!(
            f(w, "max_pos_error_second_half_m") <= f(&kalman, "max_pos_error_second_half_m") + 0.5
        );
    }
    assert!(f(&wave_qp, "azimuth_travel_deg_per_h") <= 6000.0);
    // The whole hour as three processes: the same trajectory (fc0f51d834e4…).
    let run_qp = hil(&[
        "run",
        "--quiet",
        "--json",
        "--estimator",
        "wave-filter",
        "--allocation",
        "qp",
    ]);
    assert_eq!(run_qp["trajectory_sha256"], wave_qp["trajectory_sha256"]);
}
