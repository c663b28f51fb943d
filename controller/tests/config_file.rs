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
    let e = ControllerConfig::from_toml_str("[filter]\ncutoff_hz = 3.0", "y.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("cutoff_hz"), "{e}");
}
