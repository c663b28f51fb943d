//! The independent Python controller of `examples/python-dp/` as the tests run it through
//! `hil run --controller-cmd` (its lockstep runs in `example_controller.rs`, its real-time run
//! in `e2e.rs`).
#![allow(dead_code)] // each test crate uses its part

/// Debian's own python3: the command runs without a shell, so PATH's could be another.
pub fn python() -> Option<&'static str> {
    ["/usr/bin/python3", "/usr/local/bin/python3"]
        .into_iter()
        .find(|p| std::path::Path::new(p).exists())
}

/// `--controller-cmd`'s text for the example under `python`.
pub fn command(python: &str) -> String {
    format!(
        "{python} {}/../examples/python-dp/dp_controller.py --position {{position}} --jets {{jets}}",
        env!("CARGO_MANIFEST_DIR")
    )
}

/// Settled, then within 5 m and 10°, every fix answered, and the summary names the program.
pub fn assert_keeps_station(v: &serde_json::Value) {
    assert!(v["settle_s"].as_f64().is_some(), "never settled: {v}");
    let after = v["max_pos_error_after_settle_m"].as_f64().unwrap();
    let heading = v["max_heading_error_after_settle_deg"].as_f64().unwrap();
    assert!(
        after <= 5.0 && heading <= 10.0,
        "{after} m, {heading}°: {v}"
    );
    assert_eq!(v["fixes_unanswered"], 0, "{v}");
    assert!(
        v["controller_cmd"]
            .as_str()
            .unwrap()
            .contains("dp_controller.py")
    );
}
