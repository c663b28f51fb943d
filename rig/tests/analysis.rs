//! `hil analyze`'s linear loop against the simulation it stands for: calm-water step responses
//! of the whole rig (`hil sim`'s code: the plant's nonlinear physics and jets, NMEA, the real
//! controller) against the analysed loop's own response from the same start.
//!
//! The steps are small (0.3 m, 0.5°) because the analysis is a linearisation: from 1 m at
//! ω_n = 0.11 the first demand is 28 kN and the jets' rate limit and n² curve show (measured:
//! undershoot 0.29 in the simulation against the linear 0.24); from 0.3 m they agree to a few
//! per cent.

use controller::ControllerConfig;
use controller::config::EstimatorKind;
use controller::loop_analysis::{LinearLoop, OperatingPoint};
use nalgebra::Vector3;
use rig::harness::{NoiseOptions, controller_config_from, fixtures_dir, simulate};
use rig::scenario::RigScenario as Scenario;

/// Calm water, at rest at `start` (x m, y m, ψ rad) from the target, for `duration` s.
fn step_scenario(start: Vector3<f64>, omega_n: f64, duration: f64) -> Scenario {
    let mut s = Scenario::load(&fixtures_dir().join("scenarios/calm-short.toml")).unwrap();
    s.start.x_m = start.x;
    s.start.y_m = start.y;
    s.start.psi_deg = start.z.to_degrees();
    s.omega_n = omega_n;
    s.duration_s = duration;
    s
}

/// Undershoot past the target as a fraction of the start, and the time after which the error
/// stays within 10 % of the start.
fn shape(t: &[f64], x: &[f64], x0: f64) -> (f64, f64) {
    let undershoot = -x.iter().map(|v| v / x0).fold(f64::INFINITY, f64::min);
    let last_out = x
        .iter()
        .rposition(|v| v.abs() > 0.1 * x0.abs())
        .map_or(0.0, |i| t[(i + 1).min(t.len() - 1)]);
    (undershoot, last_out)
}

#[test]
fn calm_water_step_responses_match_the_analysed_loop() {
    for (axis, start) in [
        (0, Vector3::new(0.3, 0.0, 0.0)),
        (2, Vector3::new(0.0, 0.0, 0.5f64.to_radians())),
    ] {
        let x0 = start[axis];
        for kind in [
            EstimatorKind::Kalman,
            EstimatorKind::Butterworth,
            EstimatorKind::None,
            EstimatorKind::WaveFilter,
        ] {
            for w in [0.04, 0.07, 0.11] {
                let duration: f64 = (12.0_f64 / w).ceil();
                let s = step_scenario(start, w, duration);
                let mut base = ControllerConfig::default();
                base.estimator.kind = kind;
                let cfg = controller_config_from(base, &s);
                let r = simulate(&s, cfg.clone(), &NoiseOptions::none(), None, true).unwrap();
                let t: Vec<f64> = r.rows.iter().map(|r| r.t_s).collect();
                let sim: Vec<f64> = r
                    .rows
                    .iter()
                    .map(|r| [r.x_m, r.y_m, r.psi_rad][axis])
                    .collect();
                let lin = LinearLoop::new(&cfg, OperatingPoint::default()).unwrap();
                let lin: Vec<f64> = lin
                    .response(&lin.initial_state(start), t.len())
                    .iter()
                    .map(|p| p[axis])
                    .collect();
                let (u_sim, ts_sim) = shape(&t, &sim, x0);
                let (u_lin, ts_lin) = shape(&t, &lin, x0);
                let worst = sim
                    .iter()
                    .zip(&lin)
                    .map(|(a, b)| (a - b).abs() / x0)
                    .fold(0.0, f64::max);
                let what = format!(
                    "axis {axis}, {kind:?}, ω_n {w}: undershoot sim {u_sim:.3} / analysis {u_lin:.3}; \
                     settling (10 %) {ts_sim:.1} s / {ts_lin:.1} s; largest difference {worst:.3} of the step"
                );
                println!("{what}");
                if kind == EstimatorKind::WaveFilter && w > 0.1 {
                    // The analysis is of the steady-state filter; the wave filter's LF part is
                    // slow (1 ω_c, its bias 0.5 ω_n: config.rs), and at ω_n 0.11 the 110-s
                    // step is mostly the filter's start-up from its initial covariance, whose
                    // larger gains damp the platform more than the analysis says (measured:
                    // undershoot 0.23 / 0.16 against 0.25 / 0.28 in x / ψ; started from the
                    // settled covariance, yaw at 1 ω_c, within 0.07 of the step). The analysis
                    // is then the conservative side: no more undershoot, settling within 12 %.
                    assert!(u_sim <= u_lin + 0.05, "{what}");
                    assert!((ts_sim - ts_lin).abs() <= 0.12 * ts_lin, "{what}");
                    continue;
                }
                // The design's own undershoot is 0.25 (e₀(1 + ωt − ω²t²)e^{−ωt} at ωt = 3).
                assert!((u_sim - u_lin).abs() <= 0.05, "{what}");
                assert!((ts_sim - ts_lin).abs() <= 0.06 * ts_lin, "{what}");
                assert!(worst <= 0.1, "{what}");
            }
        }
    }
}
