//! The paper's results (§5, §6.2) as tests, run in-process by `hil sim`'s code. They check
//! the shape of the paper's findings on this rig's physics; the numbers themselves are this
//! rig's (see README, "Results").

use controller::config::EstimatorKind;
use rig::harness::{NoiseOptions, controller_config_for, default_noise, fixtures_dir, simulate};
use rig::scenario::RigScenario as Scenario;
use rig::sweep::{load_sets, sweep};

fn fig16() -> Scenario {
    Scenario::load(&fixtures_dir().join("scenarios/paper-fig16.toml")).unwrap()
}

fn assert_station_kept(summary: &plant::Summary, what: &str) {
    let s = &summary.metrics;
    let settle = s
        .settle_s
        .unwrap_or_else(|| panic!("{what}: never settled for good"));
    assert!(settle < 600.0, "{what}: settled only at {settle} s");
    assert!(s.max_pos_error_after_settle_m.unwrap() <= 5.0, "{what}");
    assert!(
        s.max_heading_error_after_settle_deg.unwrap() <= 10.0,
        "{what}"
    );
    assert_eq!(summary.sim_s, 3600.0, "{what}: the whole 3600 s");
    assert_eq!(summary.fixes_sent, 18_000);
    assert_eq!(
        summary.commands_applied, 18_000,
        "{what}: every fix answered"
    );
}

#[test]
fn fig16_station_keeping_for_3600_s_under_set_b() {
    let s = fig16();
    let r = simulate(
        &s,
        controller_config_for(&s),
        &NoiseOptions::none(),
        None,
        false,
    )
    .unwrap();
    assert_station_kept(&r.summary, "simulation (Fig. 16)");
}

#[test]
fn fig22_station_keeping_with_real_recorded_gps_noise() {
    let s = fig16();
    let noise = NoiseOptions {
        noise: Some(default_noise()),
        ..NoiseOptions::none()
    };
    let r = simulate(&s, controller_config_for(&s), &noise, None, false).unwrap();
    assert!(
        r.bridge.noise.position_std_m.unwrap() > 1.0,
        "the ZED-F9P noise is on"
    );
    assert!(r.bridge.noise.heading_source.is_some());
    assert_station_kept(&r.summary, "HIL with the ZED-F9P noise (Fig. 22)");
    // Noise costs accuracy: the mean error is larger than without it.
    let clean = simulate(
        &s,
        controller_config_for(&s),
        &NoiseOptions::none(),
        None,
        false,
    )
    .unwrap();
    assert!(r.summary.metrics.pos_error_avg_m > clean.summary.metrics.pos_error_avg_m);
}

fn spearman(x: &[f64], y: &[f64]) -> f64 {
    let rank = |v: &[f64]| {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
        let mut r = vec![0.0; v.len()];
        for (k, &i) in idx.iter().enumerate() {
            r[i] = k as f64;
        }
        r
    };
    let (rx, ry) = (rank(x), rank(y));
    let n = x.len() as f64;
    let d2: f64 = rx.iter().zip(&ry).map(|(a, b)| (a - b).powi(2)).sum();
    1.0 - 6.0 * d2 / (n * (n * n - 1.0))
}

#[test]
fn calm_water_has_no_limit_cycle_from_0_04_to_0_11() {
    // Fig. 14's start in calm water: a stable loop comes to rest; a limit cycle (the old
    // 0.05 Hz filter's, or the idle floor changing side) leaves decimetres in the second half.
    let s = Scenario::load(&fixtures_dir().join("scenarios/calm-fig14.toml")).unwrap();
    for w in [0.04, 0.07, 0.11] {
        let mut s = s.clone();
        s.omega_n = w;
        let c = controller_config_for(&s);
        assert_eq!(c.estimator.kind, EstimatorKind::Kalman, "the default");
        let r = simulate(&s, c, &NoiseOptions::none(), None, false).unwrap();
        let m = &r.summary.metrics;
        assert!(
            m.max_pos_error_second_half_m <= 0.05,
            "ω_n {w}: {} m in the second half",
            m.max_pos_error_second_half_m
        );
        assert!(m.max_heading_error_second_half_deg <= 0.1, "ω_n {w}");
    }
}

#[test]
fn sets_1_and_2_share_disturbance_a_and_set_3_has_b() {
    use plant::{JetCommand, Plant};
    let sets = load_sets(&fixtures_dir().join("scenarios"), &[1, 2, 3]).unwrap();
    let weather = |s: &Scenario| {
        let mut p = Plant::new(s).unwrap();
        p.set_command(JetCommand::idle());
        let mut v = vec![];
        for k in 1..=30 {
            p.advance_to(k as f64 * 10.0, |_| {});
            let r = p.truth_row();
            v.push((
                r.wind_speed_mps,
                r.wind_direction_rad,
                r.current_speed_mps,
                r.current_direction_rad,
            ));
        }
        v
    };
    let (a1, a2, b) = (
        weather(&sets[0].1),
        weather(&sets[1].1),
        weather(&sets[2].1),
    );
    assert_eq!(a1, a2, "one realisation of A for both sets");
    assert_ne!(a1, b);
    // The noise seeds still differ: the sets are different runs.
    assert_ne!(sets[0].1.seed, sets[1].1.seed);
}

#[test]
fn section_5_1_sweep_has_the_papers_shape_in_every_set() {
    let sets = load_sets(&fixtures_dir().join("scenarios"), &[1, 2, 3]).unwrap();
    let grid: Vec<f64> = (2..=11).map(|k| k as f64 / 100.0).collect();
    let rows = sweep(
        &sets,
        &grid,
        &NoiseOptions::none(),
        EstimatorKind::None,
        || {},
    )
    .unwrap();
    assert_eq!(rows.len(), 30);
    for set in 1..=3 {
        let r: Vec<_> = rows.iter().filter(|r| r.set == set).collect();
        let at = |w: f64| r.iter().find(|x| (x.omega_n() - w).abs() < 1e-9).unwrap();
        let e: Vec<f64> = r.iter().map(|x| x.energy_avg_kj()).collect();
        let rho = spearman(&grid, &e);
        assert!(
            rho > 0.9,
            "set {set}: Ē should rise with ω_n (Spearman ρ = {rho:.3})"
        );
        // Reported, not asserted: its size depends on what excites the higher gains (here
        // the waves), which the paper does not pin down (DESIGN.md, "Metrics").
        let ratio = at(0.04).energy_avg_kj() / at(0.11).energy_avg_kj();
        assert!(
            at(0.02).pos_error_avg_m() > at(0.04).pos_error_avg_m(),
            "set {set}: ē(0.02) should exceed ē(0.04)"
        );
        let best = r.iter().min_by(|a, b| a.pi().total_cmp(&b.pi())).unwrap();
        println!(
            "set {set}: PI argmin at ω_n = {:.2} (PI with Ē in kJ: {:.4}); Ē(0.04)/Ē(0.11) = {ratio:.2}",
            best.omega_n(),
            best.pi()
        );
    }
}
