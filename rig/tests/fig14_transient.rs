//! Fig. 14's transient, traced to its cause: from (5 m, 5 m) under disturbance A the platform
//! drifts out past 10 m at every ω_n from 0.04 to 0.11 because the jets take 40 s from idle to
//! full thrust, and Table 1's rotor inertia with its engine torque alone make that at least
//! 14.25 s (plant::actuator's test). With a tenth of the inertia the excursion is the start's
//! own 7.07 m within a quarter of a metre, as the linear loop (21) has it: the excess is the
//! paper's actuator data, not the law (README, "Departures from the paper").

use std::path::PathBuf;

mod common;
use common::hil;

fn fig14_with(name: &str, extra: &str) -> PathBuf {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/scenarios/paper-fig14.toml"
    ))
    .unwrap();
    let dir = std::env::temp_dir().join(format!("rig-fig14-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, format!("{base}\n{extra}\n")).unwrap();
    path
}

fn excursion(scenario: &std::path::Path, omega_n: f64) -> (f64, f64) {
    let v = hil(&[
        "sim",
        "--json",
        "--scenario",
        scenario.to_str().unwrap(),
        "--omega-n",
        &omega_n.to_string(),
    ]);
    (
        v["max_pos_error_m"].as_f64().unwrap(),
        v["max_pos_error_at_s"].as_f64().unwrap(),
    )
}

#[test]
fn the_excursion_is_the_jets_spin_up_and_goes_with_a_lighter_rotor() {
    let paper = fig14_with("paper", "");
    let light = fig14_with("light", "[jets]\nrotor_inertia_kgm2 = 15.0");
    let start = 5.0f64.hypot(5.0);
    for omega_n in [0.04, 0.07, 0.11] {
        let (e, at) = excursion(&paper, omega_n);
        let (l, l_at) = excursion(&light, omega_n);
        eprintln!(
            "ω_n {omega_n}: {e:.2} m at {at:.1} s with Table 1's rotor; {l:.2} m at {l_at:.1} s \
             with a tenth of it"
        );
        assert!(e > start + 3.0 && at > 25.0, "{omega_n}: {e} m at {at} s");
        assert!(
            l < start + 0.5 && l_at < 10.0,
            "{omega_n}: {l} m at {l_at} s"
        );
    }
    std::fs::remove_dir_all(paper.parent().unwrap()).ok();
}
