//! The wind feed-forward in process (`InProcessRig`, no GPS noise: the excursion is the law's,
//! not the recording's wander): on paper-fig16-wind.toml it shrinks the excursion past the far
//! side of the circle (README "Wind feed-forward": 5.36 m at 62.7 s → 3.45 m with gain 1,
//! 4.41 m with 0.5), reports what it fed forward, and off (the default) the wind sensor
//! changes nothing: the run is paper-fig16's, hash for hash.

use rig::harness::{InProcessRig, NoiseOptions, RigOutputs, RigResult, controller_config_for};
use rig::scenario::RigScenario;

/// The scenario's first 150 s: the excursion peaks at 62 s.
fn scenario(name: &str) -> RigScenario {
    let path = rig::harness::fixtures_dir().join(format!("scenarios/{name}.toml"));
    let text = std::fs::read_to_string(path).unwrap();
    let text = text.replace("duration_s = 3600.0", "duration_s = 150.0");
    RigScenario::from_toml_str(&text, name).unwrap()
}

fn run(s: &RigScenario, gain: Option<f64>) -> RigResult {
    let mut cfg = controller_config_for(s);
    if let Some(g) = gain {
        cfg.wind_feedforward.enabled = true;
        cfg.wind_feedforward.gain = g;
    }
    let outputs = RigOutputs {
        keep_rows: true,
        ..Default::default()
    };
    InProcessRig::new(s, cfg, &NoiseOptions::none(), outputs)
        .unwrap()
        .run_to_end()
        .unwrap()
}

/// The largest distance from the target (0, 0) after the closest approach of the first
/// 120 s: the excursion past the far side, m.
fn excursion(r: &RigResult) -> f64 {
    let e: Vec<(f64, f64)> = r
        .rows
        .iter()
        .map(|row| (row.t_s, row.x_m.hypot(row.y_m)))
        .collect();
    let (t_min, _) = e
        .iter()
        .copied()
        .filter(|p| p.0 <= 120.0)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    e.iter()
        .filter(|p| p.0 >= t_min)
        .map(|p| p.1)
        .fold(0.0, f64::max)
}

#[test]
fn feed_forward_shrinks_the_excursion_and_off_leaves_the_run_unchanged() {
    let wind = scenario("paper-fig16-wind");
    let off = run(&wind, None);
    let plain = run(&scenario("paper-fig16"), None);
    assert_eq!(
        off.summary.trajectory_sha256, plain.summary.trajectory_sha256,
        "a wind sensor the controller does not feed forward changes nothing"
    );
    assert_eq!(off.controller.wind_feedforward_mean_n, None);
    let full = run(&wind, Some(1.0));
    let half = run(&wind, Some(0.5));
    let (e_off, e_full, e_half) = (excursion(&off), excursion(&full), excursion(&half));
    // Measured 5.36, 3.45 and 4.41 m: asserted with a margin of a third of each gain.
    assert!((5.0..5.7).contains(&e_off), "off: {e_off} m");
    assert!(
        e_full < 0.75 * e_off,
        "gain 1: {e_full} m against {e_off} m"
    );
    assert!(
        e_full < e_half && e_half < 0.9 * e_off,
        "gain 0.5: {e_half} m between {e_full} and {e_off} m"
    );
    // What it fed forward: set B's wind load, below the ≈ 11.6 kN the jets hold against
    // current and wind together (9.2 kN over these 150 s, 5.8 kN over the hour), every MWV
    // taken.
    let c = &full.controller;
    let mean = c.wind_feedforward_mean_n.unwrap();
    assert!((4000.0..11_600.0).contains(&mean), "mean {mean} N");
    assert_eq!(c.wind_mwv_taken, Some(150));
    assert_eq!(c.wind_mwv_refused, Some(0));
    let half_mean = half.controller.wind_feedforward_mean_n.unwrap();
    assert!(
        (half_mean / mean - 0.5).abs() < 0.05,
        "{half_mean} / {mean}"
    );
}
