//! A calm-water step against (21)'s analytic response: from rest at a start near the station,
//! the whole rig (`hil sim`, no noise) against the ideal loop's triple pole at −ω_n, by the mean
//! position error over 900 s. At the paper's ω_n = 0.04 starts within 2 m follow it within 10 %;
//! further out the jets' spin-up (README, "Fig. 14's transient") and at higher ω_n the lags the
//! ideal loop leaves out (azimuth, thrust, the 0.2 s sampling) show, and are printed.

use std::path::PathBuf;

mod common;
use common::hil;

/// e(t) of ë⃛ + 3ω ë + 3ω² ė + ω³ e = 0 (the PID (22) on a double integrator) from e(0) = e₀,
/// ė(0) = e₁ and a zero integral: (a + b t + c t²) e^{−ωt}.
fn triple_pole(e0: f64, e1: f64, w: f64, t: f64) -> f64 {
    let e2 = -3.0 * w * e1 - 3.0 * w * w * e0;
    let (a, b) = (e0, e1 + w * e0);
    let c = (e2 + 2.0 * w * b - w * w * a) / 2.0;
    (a + b * t + c * t * t) * (-w * t).exp()
}

/// ē of the analytic response from (x, y) at rest over `duration_s`, by the plant's 0.05 s rows.
fn analytic_mean_error(x: f64, y: f64, w: f64, duration_s: f64) -> f64 {
    let h = 0.05;
    let n = (duration_s / h).round() as usize;
    (0..n)
        .map(|k| {
            let t = k as f64 * h;
            triple_pole(-x, 0.0, w, t).hypot(triple_pole(-y, 0.0, w, t)) * h
        })
        .sum::<f64>()
        / duration_s
}

fn start_at(x: f64, y: f64, psi_deg: f64) -> PathBuf {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/scenarios/calm-fig14.toml"
    ))
    .unwrap();
    let start = base.find("[start]").unwrap();
    let end = base[start..].find("[target]").unwrap() + start;
    let text = format!(
        "{}[start]\nx_m = {x}\ny_m = {y}\npsi_deg = {psi_deg}\n\n{}",
        &base[..start],
        &base[end..]
    );
    let dir = std::env::temp_dir().join(format!("rig-calm-step-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("start-{x}-{y}-{psi_deg}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn near_the_station_a_calm_step_follows_the_triple_pole() {
    for (x, y, psi) in [
        (0.3, 0.0, 0.0),
        (0.5, 0.5, 0.0),
        (1.0, 0.0, 0.0),
        (2.0, -1.0, 5.0),
    ] {
        let scenario = start_at(x, y, psi);
        for w in [0.04, 0.07, 0.11] {
            let v = hil(&[
                "sim",
                "--json",
                "--noise",
                "none",
                "--omega-n",
                &w.to_string(),
                "--scenario",
                scenario.to_str().unwrap(),
            ]);
            let measured = v["pos_error_avg_m"].as_f64().unwrap();
            let analytic = analytic_mean_error(x, y, w, 900.0);
            let off = measured / analytic - 1.0;
            eprintln!(
                "start ({x}, {y}, {psi}°), ω_n {w}: ē {measured:.4} m against {analytic:.4} m \
                 ({:+.1} %)",
                off * 100.0
            );
            if w == 0.04 {
                assert!(
                    off.abs() <= 0.10,
                    "({x}, {y}) at {w}: {:+.1} %",
                    off * 100.0
                );
            }
        }
    }
    std::fs::remove_dir_all(start_at(0.0, 0.0, 0.0).parent().unwrap()).ok();
}
