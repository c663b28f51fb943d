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
    // Measured: 11 737 against 16 914 °/h; 2.82 against 2.85 m; 40 226 against 40 255 kJ.
    assert!(
        travel(&sim) < 0.8 * travel(&kalman),
        "{} vs {}",
        travel(&sim),
        travel(&kalman)
    );
    let worst = |v: &serde_json::Value| v["max_pos_error_second_half_m"].as_f64().unwrap();
    assert!(worst(&sim) <= worst(&kalman) + 0.5);
    let energy = |v: &serde_json::Value| v["energy_avg_kj"].as_f64().unwrap();
    assert!(energy(&sim) <= 1.01 * energy(&kalman));
}
