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
