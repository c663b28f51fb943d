//! Any scenario file the rig loads runs to its end with finite results; anything else is a
//! clear error, never a panic (issue 22: NaN thrust limits, an idle above the maximum, ω_n of
//! 1e300, a NaN target panicked or ran one constant command for ever). Random hostile values
//! on a shipped scenario's keys, the plant's, the controller's and the bridge's alike, each
//! run in one process for a few seconds.

use proptest::prelude::*;

/// Values a file can hold that have crashed or silently stopped programs.
fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(-1.0),
        Just(1e300),
        Just(1e-300),
        -1e4..1e4f64,
    ]
}

fn toml_f64(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 { "inf".into() } else { "-inf".into() }
    } else {
        format!("{v:e}")
    }
}

/// (table, key) of every numeric value a scenario holds or could.
const KEYS: &[(&str, &str)] = &[
    ("", "omega_n"),
    ("", "duration_s"),
    ("start", "x_m"),
    ("start", "psi_deg"),
    ("start", "u_mps"),
    ("start", "r_radps"),
    ("target", "x_m"),
    ("target", "psi_deg"),
    ("plant", "step_s"),
    ("plant", "deck_girder_height_m"),
    ("platform", "mass_kg"),
    ("platform", "l_ab_m"),
    ("platform", "r_uc_m"),
    ("platform", "h_lc_m"),
    ("platform", "added_mass_coefficient"),
    ("platform", "drag_coefficient"),
    ("jets", "bollard_thrust_at_max_speed_n"),
    ("jets", "min_shaft_speed_rpm"),
    ("jets", "max_shaft_speed_rpm"),
    ("jets", "max_engine_torque_nm"),
    ("site", "lat_deg"),
    ("site", "lon_deg"),
    ("site", "height_m"),
    ("gps", "rate_hz"),
    ("gps", "antenna_x_m"),
    ("gps", "antenna_height_m"),
    ("gps", "start_time_s"),
    ("faults", "latency_ms"),
    ("faults", "jump_m"),
    ("faults", "jump_at_s"),
    ("faults", "jump_for_s"),
    ("faults", "jump_direction_deg"),
    ("faults", "time_shift_s"),
    ("faults", "time_shift_for_s"),
    ("faults", "dropout_probability"),
    ("faults", "lie_burst_m"),
    ("faults", "lie_burst_time_step_s"),
];

fn scenario_text(picks: &[(usize, f64)]) -> String {
    use std::collections::BTreeMap;
    // paper-fig14's case, 3 s long; the picks replace its values or add keys.
    let mut tables: BTreeMap<&str, BTreeMap<&str, String>> = BTreeMap::new();
    let base: [(&str, &[(&str, &str)]); 3] = [
        (
            "",
            &[
                ("name", "\"random\""),
                ("disturbance", "\"A\""),
                ("seed", "7"),
                ("omega_n", "0.04"),
                ("duration_s", "3.0"),
            ],
        ),
        (
            "start",
            &[
                ("x_m", "5.0"),
                ("y_m", "5.0"),
                ("psi_deg", "10.0"),
                ("u_mps", "0.1"),
                ("v_mps", "-0.1"),
                ("r_radps", "0.01"),
            ],
        ),
        (
            "target",
            &[("x_m", "0.0"), ("y_m", "0.0"), ("psi_deg", "0.0")],
        ),
    ];
    for (table, keys) in base {
        for (k, v) in keys {
            tables.entry(table).or_default().insert(k, v.to_string());
        }
    }
    for &(k, v) in picks {
        let (table, key) = KEYS[k];
        tables.entry(table).or_default().insert(key, toml_f64(v));
    }
    let line = |(k, v): (&&str, &String)| format!("{k} = {v}\n");
    let mut text: String = tables
        .remove("")
        .unwrap_or_default()
        .iter()
        .map(line)
        .collect();
    for (table, keys) in tables {
        text += &format!("[{table}]\n");
        text.extend(keys.iter().map(line));
    }
    text
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]
    #[test]
    fn a_random_scenario_is_refused_or_runs_with_finite_results(
        picks in proptest::collection::vec((0..KEYS.len(), value()), 1..4)
    ) {
        let text = scenario_text(&picks);
        let s = match rig::scenario::RigScenario::from_toml_str(&text, "random.toml") {
            Ok(s) => s,
            Err(e) => {
                if std::env::var_os("SHOW_REFUSALS").is_some() {
                    eprintln!("refused: {e:#}");
                }
                return Ok(());
            }
        };
        if std::env::var_os("SHOW_REFUSALS").is_some() {
            eprintln!("runs: {picks:?}");
        }
        // Beyond a minute of plant time the case is about run length, not values: bounded.
        prop_assume!(s.plant.duration_s <= 60.0);
        let cfg = rig::harness::controller_config_from(controller::ControllerConfig::default(), &s);
        let noise = rig::harness::NoiseOptions {
            faults: s.faults.clone(),
            ..rig::harness::NoiseOptions::none()
        };
        let r = std::panic::catch_unwind(|| rig::harness::simulate(&s, cfg, &noise, None, false));
        let r = r.unwrap_or_else(|_| panic!("panicked on\n{text}"));
        if let Ok(r) = r {
            let m = &r.summary.metrics;
            prop_assert!(
                m.energy_avg_kj.is_finite() && m.max_pos_error_second_half_m.is_finite(),
                "{}: {:?}", text, m
            );
        }
    }
}

#[test]
fn the_base_scenario_loads_and_runs() {
    // Without this, every random case could be refused for a reason of the test's own.
    let text = scenario_text(&[(1, 3.0)]);
    let s = rig::scenario::RigScenario::from_toml_str(&text, "base.toml")
        .unwrap_or_else(|e| panic!("{e:#}\n{text}"));
    let cfg = rig::harness::controller_config_from(controller::ControllerConfig::default(), &s);
    let r =
        rig::harness::simulate(&s, cfg, &rig::harness::NoiseOptions::none(), None, false).unwrap();
    assert_eq!(r.controller.fixes, 15, "{:?}", r.controller);
}
