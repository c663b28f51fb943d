//! Plant physics against analytic truth and the paper's limits. Each test names what it checks
//! against: `analytic_*` a closed-form solution, `limit_*` a bound of Table 1, `determinism_*`
//! bit-identity of the truth record.

use std::f64::consts::PI;

use plant::environment::EnvironmentConfig;
use plant::{JetCommand, Plant, Scenario, TruthRecorder};

const FIG14: &str = include_str!("../../fixtures/scenarios/paper-fig14.toml");

fn scenario(extra: &str) -> Scenario {
    // The fig14 scenario with its top-level keys replaced by `extra` where they clash.
    let mut base: toml::Table = toml::from_str(FIG14).unwrap();
    let over: toml::Table = toml::from_str(extra).unwrap();
    for (k, v) in over {
        base.insert(k, v);
    }
    Scenario::from_toml_str(&toml::to_string(&base).unwrap(), "test").unwrap()
}

fn at_rest() -> &'static str {
    "[start]\nx_m = 0.0\ny_m = 0.0\npsi_deg = 0.0\n"
}

#[test]
fn analytic_free_drift_reaches_current_speed() {
    // No thrust (a jet with zero bollard thrust), steady 1 kn current toward 45°: the relative
    // velocity w obeys m11 ẇ = −3 C_d ρ_w D' w², so w(t) = w0 / (1 + 3 C_d ρ_w D' w0 t / m11).
    // The air is made negligible: a platform moving through still air feels a (real, small)
    // yawing moment from its deck girders, which is not part of the closed form.
    let mut s = scenario(&format!(
        "{}\n[jets]\nbollard_thrust_at_max_speed_n = 0.0\n[platform]\nair_density_kgm3 = 1e-12\n",
        at_rest()
    ));
    s.environment = Some(EnvironmentConfig::steady(1.0, 45.0, 0.0, 0.0));
    let mut plant = Plant::new(&s).unwrap();
    let g = plant.model().geometry.clone();
    let m11 = g.mass_matrix()[(0, 0)];
    let k = g.params.drag_coefficient * g.params.water_density_kgm3 * g.drag_bracket;
    let w0 = platform::KNOT_MPS;
    let current = nalgebra::Vector2::new(1.0, 1.0).normalize() * w0;
    for t_check in [100.0, 600.0, 3600.0] {
        plant.advance_to(t_check, |_| {});
        let st = plant.state();
        let v_inertial = platform::rotation(st.pose.z) * st.nu;
        let w = (current - v_inertial.xy()).norm();
        let expected = w0 / (1.0 + 3.0 * k * w0 * t_check / m11);
        assert!(
            (w - expected).abs() < 0.02 * expected,
            "t={t_check}: |v - v_c| = {w}, analytic {expected}"
        );
        assert!(
            st.nu.z.abs() < 1e-9,
            "a uniform current puts no moment on the centroid: r = {}",
            st.nu.z
        );
    }
    let st = plant.state();
    let v = (platform::rotation(st.pose.z) * st.nu).xy();
    assert!(
        (v - current).norm() < 0.01,
        "after 3600 s the platform moves with the current: {v}"
    );
}

#[test]
fn analytic_steady_wind_force_is_15_at_the_tables_coefficient() {
    // Platform at rest, heading 0, wind 15 kn blowing toward 30° (a table node).
    let mut s = scenario(at_rest());
    s.environment = Some(EnvironmentConfig::steady(0.0, 0.0, 15.0, 30.0));
    let mut plant = Plant::new(&s).unwrap();
    let row = plant.step();
    let w = &plant.model().wind;
    let (cx, cy, ct) = w.coefficients(30f64.to_radians());
    let v = 15.0 * platform::KNOT_MPS;
    let q = 0.5 * 1.22 * v * v;
    let expected = [cx * q * w.a_t, cy * q * w.a_l, ct * q * w.a_l * w.length];
    for i in 0..3 {
        assert!(
            (row.wind_load[i] - expected[i]).abs() <= 1e-9 * expected[0].abs(),
            "component {i}: {} vs {}",
            row.wind_load[i],
            expected[i]
        );
    }
    assert!(
        expected[0] > 0.0 && expected[1] > 0.0,
        "the wind pushes the way it blows"
    );
    assert_eq!(
        row.water_load, [0.0; 3],
        "no current and no waves: no water load at rest"
    );
}

#[test]
fn analytic_drift_in_steady_wind_balances_wind_and_drag() {
    // Steady 15 kn wind toward +x_b, no current, no thrust: the terminal speed V satisfies
    // wind(V_wind − V) = 3 C_d ρ_w D' V².
    let mut s = scenario(&format!(
        "{}\n[jets]\nbollard_thrust_at_max_speed_n = 0.0\n",
        at_rest()
    ));
    s.environment = Some(EnvironmentConfig::steady(0.0, 0.0, 15.0, 0.0));
    let mut plant = Plant::new(&s).unwrap();
    plant.advance_to(4000.0, |_| {});
    let u = plant.state().nu.x;
    let g = &plant.model().geometry;
    let k = g.params.drag_coefficient * g.params.water_density_kgm3 * g.drag_bracket;
    let w = &plant.model().wind;
    let vw = 15.0 * platform::KNOT_MPS;
    let wind_force = |v: f64| 0.5 * 1.22 * (vw - v).powi(2) * w.coefficients(0.0).0 * w.a_t;
    let residual = wind_force(u) - 3.0 * k * u * u;
    assert!(
        u > 0.0 && residual.abs() < 0.02 * wind_force(u),
        "u = {u}, residual {residual} N"
    );
}

#[test]
fn limit_jet_turns_180_degrees_no_faster_than_0_84_rad_per_s_and_arrives() {
    let mut plant = Plant::new(&scenario("disturbance = \"calm\"")).unwrap();
    plant.set_command(JetCommand {
        thrust_n: [2000.0; 3],
        azimuth_rad: [PI, -PI / 2.0, 0.0],
    });
    let h = plant.step_s();
    let mut prev = plant.state().jets.map(|j| j.azimuth_rad);
    let mut max_rate: f64 = 0.0;
    let mut min_b: f64 = 0.0;
    for _ in 0..(15.0 / h) as usize {
        plant.step();
        let now = plant.state().jets.map(|j| j.azimuth_rad);
        max_rate = max_rate.max((now[0] - prev[0]).abs() / h);
        min_b = min_b.min(now[1]);
        prev = now;
    }
    assert!(max_rate <= 0.84 + 1e-9, "turn rate {max_rate} rad/s");
    assert!(
        max_rate > 0.83,
        "a 180° turn should reach the rate limit, got {max_rate}"
    );
    assert!(
        (platform::wrap_pi(prev[0] - PI)).abs() < 1e-3,
        "jet A arrived at {}",
        prev[0]
    );
    // Jet B was asked for −π/2 from 0: the short way is negative, never past −π/2.
    assert!((prev[1] + PI / 2.0).abs() < 1e-3 && min_b >= -PI / 2.0 - 1e-3);
}

#[test]
fn limit_thrust_between_idle_and_full_speed_curves_and_torque_within_1323() {
    // Hostile commands: zero, negative, huge, NaN, infinite, alternating; in set A's sea.
    let mut plant = Plant::new(&scenario("")).unwrap();
    let pump = plant.model().jet.pump;
    let commands = [0.0, -5e4, 1e9, f64::NAN, f64::INFINITY, 7000.0, 1e9, 0.0];
    let mut max_torque: f64 = 0.0;
    for (n, &thrust) in commands.iter().enumerate() {
        plant.set_command(JetCommand {
            thrust_n: [thrust, 1e9, thrust],
            azimuth_rad: [n as f64, f64::NAN, -(n as f64)],
        });
        for _ in 0..600 {
            plant.step();
            let t = plant.time();
            let st = *plant.state();
            let loads = plant.loads_now();
            for i in 0..3 {
                let (f, inflow) = (loads.jet_thrust_n[i], loads.jet_inflow_mps[i]);
                let lo = pump.thrust(pump.min_shaft_speed_radps, inflow);
                let hi = pump.thrust(pump.max_shaft_speed_radps, inflow);
                assert!(
                    f >= lo - 1e-9 && f <= hi + 1e-9,
                    "jet {i} thrust {f} outside [{lo}, {hi}] at t={t}"
                );
                let j = st.jets[i];
                assert!(j.engine_torque_nm <= 1323.0 && j.engine_torque_nm >= 0.0);
                assert!(j.azimuth_rad.is_finite());
                max_torque = max_torque.max(j.engine_torque_nm);
            }
        }
    }
    assert!(
        max_torque > 1300.0,
        "full demand should saturate the engine torque, max {max_torque}"
    );
}

fn run_hash(s: &Scenario, seconds: f64) -> String {
    let mut plant = Plant::new(s).unwrap();
    plant.set_command(JetCommand {
        thrust_n: [4000.0, 6000.0, 5000.0],
        azimuth_rad: [0.5, 2.5, -1.0],
    });
    let mut rec = TruthRecorder::new(None).unwrap();
    plant.advance_to(seconds, |r| rec.record(r).unwrap());
    rec.record(&plant.truth_row()).unwrap();
    rec.finish().0
}

#[test]
fn a_truth_log_that_fills_its_disk_stops_and_the_record_and_its_hash_go_on() {
    // A sink that takes 10 000 bytes, then fails as a full disk does.
    struct Full(usize);
    impl std::io::Write for Full {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            if self.0 < b.len() {
                return Err(std::io::Error::other("No space left on device"));
            }
            self.0 -= b.len();
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let s = scenario("duration_s = 10.0");
    let record = |sink: Option<Box<dyn std::io::Write + Send>>| {
        let mut plant = Plant::new(&s).unwrap();
        let mut rec = TruthRecorder::new(sink).unwrap();
        plant.advance_to(10.0, |r| rec.record(r).unwrap());
        rec.record(&plant.truth_row()).unwrap();
        assert_eq!(rec.rows(), 201, "every row recorded");
        rec
    };
    let full = record(Some(Box::new(Full(10_000))));
    assert!(full.sink_error().is_some());
    let (hash, error) = full.finish();
    assert!(error.unwrap().to_string().contains("No space left"));
    assert_eq!(hash, record(None).finish().0, "the hash of the whole run");
}

#[test]
fn determinism_same_seed_same_record_different_seed_different_record() {
    let a = scenario("disturbance_seed = 5");
    let b = scenario("disturbance_seed = 6");
    assert_eq!(run_hash(&a, 120.0), run_hash(&a, 120.0));
    assert_ne!(run_hash(&a, 120.0), run_hash(&b, 120.0));
}

#[test]
fn truth_record_has_one_row_per_step_and_a_header() {
    let s = scenario("duration_s = 2.0");
    let mut plant = Plant::new(&s).unwrap();
    let buf = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    struct Shared(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);
    impl std::io::Write for Shared {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let mut rec = TruthRecorder::new(Some(Box::new(Shared(buf.clone())))).unwrap();
    plant.advance_to(2.0, |r| rec.record(r).unwrap());
    rec.record(&plant.truth_row()).unwrap();
    assert_eq!(rec.rows(), 41);
    assert!(rec.finish().1.is_none());
    let text = String::from_utf8(buf.lock().unwrap().clone()).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 42);
    let cols = lines[0].split(',').count();
    assert!(lines.iter().all(|l| l.split(',').count() == cols));
    assert!(lines[0].starts_with("t_s,x_m,y_m,psi_rad") && lines[41].starts_with("2,"));
}

#[test]
fn every_shipped_scenario_loads_and_bad_ones_are_refused_with_the_reason() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/scenarios");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let s = Scenario::load(&p).unwrap_or_else(|e| panic!("{e}"));
            Plant::new(&s).unwrap();
            n += 1;
        }
    }
    assert!(n >= 5);
    let missing = Scenario::load(std::path::Path::new("/nonexistent/x.toml"))
        .unwrap_err()
        .to_string();
    assert!(missing.contains("/nonexistent/x.toml"), "{missing}");
    let e = Scenario::from_toml_str("name = 1", "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.toml"), "{e}");
    let mut t: toml::Table = toml::from_str(FIG14).unwrap();
    t.insert(
        "plant".into(),
        toml::Value::Table(toml::from_str("step_s = 0.03").unwrap()),
    );
    let e = Scenario::from_toml_str(&toml::to_string(&t).unwrap(), "s.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("step_s"), "{e}");
    let e = Scenario::from_toml_str(
        &FIG14.replace("disturbance = \"A\"", "disturbance = \"C\""),
        "d.toml",
    )
    .unwrap_err();
    assert!(e.to_string().contains("d.toml"));
}
