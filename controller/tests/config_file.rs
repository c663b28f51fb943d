//! The shipped example configuration is the defaults, written out: it loads, equals
//! `ControllerConfig::default()`, and so can never drift from the code.

use controller::ControllerConfig;

#[test]
fn the_example_config_is_the_default_one() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/controller/default.toml");
    let c = ControllerConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(c, ControllerConfig::default());
}

#[test]
fn unknown_keys_and_bad_values_are_refused_with_the_file_named() {
    let e = ControllerConfig::from_toml_str("omega = 0.04", "x.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("x.toml") && e.contains("omega"), "{e}");
    let e = ControllerConfig::from_toml_str(
        "[estimator]\nkind = \"butterworth\"\n[estimator.butterworth]\ncutoff_hz = 3.0",
        "y.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("cutoff_hz") && e.contains("half the fix rate"),
        "{e}"
    );
    // The rule's cutoff is checked too: at ω_n = 1 rad/s, 8 × 3.06 / 2π = 3.9 Hz.
    let e = ControllerConfig::from_toml_str(
        "omega_n = 1.0\n[estimator]\nkind = \"butterworth\"",
        "y.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("half the fix rate"), "{e}");
    // The table before estimators existed is refused by name, not silently ignored.
    let e = ControllerConfig::from_toml_str("[filter]\norder = 2", "old.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("filter") && e.contains("old.toml"), "{e}");
    let e = ControllerConfig::from_toml_str("[estimator]\nkind = \"luenberger\"", "z.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("luenberger"), "{e}");
    let e =
        ControllerConfig::from_toml_str("[estimator.kalman]\nposition_sigma_m = -1.0", "z.toml")
            .unwrap_err()
            .to_string();
    assert!(e.contains("position_sigma_m"), "{e}");
}

#[test]
fn each_estimator_kind_loads_by_name() {
    use controller::config::EstimatorKind;
    for (name, kind) in [
        ("none", EstimatorKind::None),
        ("butterworth", EstimatorKind::Butterworth),
        ("kalman", EstimatorKind::Kalman),
    ] {
        let c = ControllerConfig::from_toml_str(&format!("[estimator]\nkind = \"{name}\""), "k")
            .unwrap();
        assert_eq!(c.estimator.kind, kind);
        assert_eq!(name.parse::<EstimatorKind>().unwrap(), kind);
        assert_eq!(kind.name(), name);
    }
}

#[test]
fn a_device_or_a_huge_file_is_refused_quickly_as_a_config_a_scenario_or_a_key() {
    use std::path::Path;
    let zero = Path::new("/dev/zero");
    let e = ControllerConfig::load(zero).unwrap_err().to_string();
    assert!(
        e.contains("/dev/zero") && e.contains("larger than 1048576 bytes"),
        "{e}"
    );
    let e = plant::scenario::Scenario::load(zero)
        .unwrap_err()
        .to_string();
    assert!(e.contains("/dev/zero") && e.contains("larger than"), "{e}");
    let e = links::supervision::load_frame_key(zero)
        .unwrap_err()
        .to_string();
    assert!(e.contains("/dev/zero"), "{e}");
    // A 2 MiB config (a 16 M-element array took 3.1 GB to parse) is refused unread.
    let big = std::env::temp_dir().join(format!("huge-config-{}.toml", std::process::id()));
    std::fs::write(&big, format!("x = [{}]\n", "0,".repeat(1 << 20))).unwrap();
    let e = ControllerConfig::load(&big).unwrap_err().to_string();
    let _ = std::fs::remove_file(&big);
    assert!(e.contains("larger than"), "{e}");
}

mod random_configs {
    use controller::{ControlLoop, ControllerConfig, Input};
    use links::address::Carries;
    use proptest::prelude::*;
    use protocol::nmea::{GgaFields, write_gga, write_hdt};

    /// Values a config file can hold that have crashed or silently stopped programs: NaN,
    /// infinities, zero, negatives, the huge and the tiny, and ordinary ones.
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

    const KEYS: &[(&str, &str)] = &[
        ("", "omega_n"),
        ("", "fix_timeout_s"),
        ("", "gap_s"),
        ("jets", "bollard_thrust_at_max_speed_n"),
        ("jets", "min_shaft_speed_rpm"),
        ("jets", "max_shaft_speed_rpm"),
        ("jets", "max_engine_torque_nm"),
        ("antenna", "x_m"),
        ("antenna", "y_m"),
        ("site", "lat_deg"),
        ("site", "lon_deg"),
        ("site", "height_m"),
        ("target", "x_m"),
        ("target", "y_m"),
        ("target", "psi_deg"),
        ("target", "heading_deg"),
        ("estimator", "fix_rate_hz"),
        ("estimator.kalman", "position_sigma_m"),
        ("estimator.kalman", "heading_sigma_deg"),
        ("model", "mass_kg"),
        ("model", "drag_coefficient"),
        ("model", "added_mass_coefficient"),
        ("plausibility", "position_gate_m"),
        ("plausibility", "site_radius_m"),
        ("plausibility", "max_fix_lead_s"),
        ("plausibility", "max_yaw_rate_dps"),
        ("plausibility", "resync_after_s"),
    ];

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(600))]
        // Any config the loader takes steers finite commands; anything else is an error,
        // never a panic.
        #[test]
        fn a_random_config_is_refused_or_steers_finite_commands(
            picks in proptest::collection::vec((0..KEYS.len(), value()), 1..4)
        ) {
            let mut tables: std::collections::BTreeMap<&str, Vec<String>> = Default::default();
            let mut seen = std::collections::BTreeSet::new();
            for (k, v) in picks {
                if seen.insert(k) {
                    let (table, key) = KEYS[k];
                    tables.entry(table).or_default().push(format!("{key} = {}", toml_f64(v)));
                }
            }
            let mut text = tables.remove("").unwrap_or_default().join("\n") + "\n";
            for (table, lines) in tables {
                text += &format!("[{table}]\n{}\n", lines.join("\n"));
            }
            let Ok(cfg) = ControllerConfig::from_toml_str(&text, "random.toml") else {
                return Ok(());
            };
            let mut core = ControlLoop::new(cfg.clone()).expect("a loaded config builds its loop");
            let local = protocol::LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, 0.0);
            for k in 0..10 {
                let (lat, lon, _) = local.to_geodetic(1.0, -2.0, 0.0);
                let text = write_hdt("GP", 90.0)
                    + &write_gga("GP", &GgaFields::fix(1000.0 + 0.2 * f64::from(k), lat, lon));
                core.on_input(Input::Position, Carries::Bytes, text.as_bytes(), 0.2 * f64::from(k));
                core.on_tick(0.2 * f64::from(k));
            }
            let mut out = vec![];
            core.drain_output_into(&mut out);
            let mut frames = 0;
            protocol::FrameDecoder::new().push(&out, |f| {
                let f = f.expect("a valid frame");
                frames += 1;
                assert!(
                    f.thrust_n.iter().chain(&f.azimuth_rad).all(|v| v.is_finite()),
                    "{text}: {f:?}"
                );
            });
            prop_assert!(frames > 0, "{}: no command at all", text);
        }
    }
}
