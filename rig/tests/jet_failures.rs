//! Thruster failure modes through the whole rig: `--jet-failure` and `[[jet_failures]]` are
//! the scenario's timeline, a `lost` entry is `[failure]` to the bit, the summary lists what
//! happened, and over TRC/TRD with `[trc] feedback` the controller's thruster-feedback alarm
//! catches a stuck azimuth and a runaway on the jet that has them.

mod common;
use common::hil;

use controller::config::JetsFormat;
use rig::harness::{InProcessRig, NoiseOptions, RigOutputs, controller_config_for, default_noise};
use rig::scenario::RigScenario;

/// `hil sim --json` of paper-fig16 with `[failure] jet = "A"`, `at_s = 600` before the jet
/// failures existed (main at 328ca26): a `lost` entry must give exactly this trajectory.
const LOST_A_AT_600: &str = "438e9fb6d341d500cff9f03f70481a2eb617c8d9b25d2e770a023804703d36af";

#[test]
fn a_lost_jet_failure_is_the_failure_table_to_the_bit_and_the_summary_says_when() {
    let table = common::paper_fig16_with("failure-table", "[failure]\njet = \"A\"\nat_s = 600.0");
    let entry = common::paper_fig16_with(
        "failure-entry",
        "[[jet_failures]]\njet = \"A\"\nmode = \"lost\"\nat_s = 600.0",
    );
    let by_table = hil(&["sim", "--json", "--scenario", table.to_str().unwrap()]);
    let by_entry = hil(&["sim", "--json", "--scenario", entry.to_str().unwrap()]);
    let by_flag = hil(&["sim", "--json", "--jet-failure", "A:lost@600"]);
    for v in [&by_table, &by_entry, &by_flag] {
        assert_eq!(v["trajectory_sha256"], LOST_A_AT_600);
        let f = &v["jet_failures"];
        assert_eq!(f.as_array().unwrap().len(), 1, "{f}");
        assert_eq!(f[0]["failure"], "A:lost@600");
        assert_eq!(f[0]["jet"], "A");
        assert_eq!(f[0]["mode"], "lost");
        assert_eq!(f[0]["began_s"], 600.0);
        assert!(f[0].get("ended_s").is_none(), "{f}");
        assert_eq!(f[0]["station_held_after"], true, "{f}");
        let worst = f[0]["max_pos_error_after_m"].as_f64().unwrap();
        assert!(worst >= v["max_pos_error_second_half_m"].as_f64().unwrap());
    }
    // Without failures the summary has no such key (its keys as they were).
    let healthy = hil(&["sim", "--json", "--duration", "60"]);
    assert!(healthy.get("jet_failures").is_none());
    // The flag is checked as the file is, naming what is wrong.
    let out = std::process::Command::new(common::HIL)
        .args(["sim", "--json", "--jet-failure", "A:thrust_slow=0@600"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("factor must be within 0 < f ≤ 1, got 0"),
        "{err}"
    );
    let out = std::process::Command::new(common::HIL)
        .args([
            "sim",
            "--jet-failure",
            "B:lost@600",
            "--scenario",
            table.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("2 jets lost"),
        "{err}"
    );
    for p in [table, entry] {
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }
}

/// Seconds from 600 s to the first thruster-feedback alarm on each jet, in paper-fig16 over
/// TRC/TRD with `[trc] feedback = true` and `failure` on jet A at 600 s (None: none within
/// `watch_s` after it), as `hil sim --jets-format trc` runs it.
fn feedback_alarm_delays(failure: &str, watch_s: f64) -> [Option<f64>; 3] {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/scenarios/paper-fig16.toml"
    ))
    .unwrap();
    let mut s =
        RigScenario::from_toml_str(&format!("{text}\n[trc]\nfeedback = true\n"), "fig16").unwrap();
    s.plant
        .add_jet_failures(&[failure.parse().unwrap()], "test")
        .unwrap();
    let mut c = controller_config_for(&s);
    c.jets_format = JetsFormat::Trc;
    c.trc = s.plant.trc.clone();
    let noise = NoiseOptions {
        noise: Some(default_noise()),
        heading_noise: None,
        heading_scale: 1.0,
        seed: s.seed,
        faults: Default::default(),
    };
    let mut rig = InProcessRig::new(&s, c, &noise, RigOutputs::default()).unwrap();
    let mut first = [None; 3];
    while rig.time() < 600.0 + watch_s && rig.step().unwrap() {
        let by_jet = rig.controller().counters.jets_feedback_alarms_by_jet;
        if rig.time() < 600.0 {
            assert_eq!(by_jet, [0; 3], "no alarm before the failure");
        }
        for (f, n) in first.iter_mut().zip(by_jet) {
            if f.is_none() && n > 0 {
                *f = Some(rig.time() - 600.0);
            }
        }
    }
    first
}

#[test]
fn over_trc_the_feedback_alarm_names_a_stuck_azimuth_and_a_runaway_within_their_bounds() {
    // A runaway is off its demand once its shaft is 200 rpm over it, and alarms 15 s
    // (`feedback_alarm_s`) later. While the controller chases the drift with a rising demand
    // the shaft can stay within 200 rpm of it, but the spin-up to 95 % of full thrust takes at
    // most 43 s (the jet's own bound, plant/tests/jet_failures.rs), and by then a demand the
    // platform's drift asks of it is far below: 43 + 15 s bounds it.
    let runaway = feedback_alarm_delays("A:runaway@600", 60.0);
    // A stuck azimuth alarms once the demand has turned 15° from it and stayed 15 s: how soon
    // depends on the weather's turning; paper-fig16's jets turn ~25 000°/h.
    let stuck = feedback_alarm_delays("A:azimuth_stuck@600", 120.0);
    eprintln!(
        "first feedback alarm after 600 s (A, B, C): runaway {runaway:?}, azimuth stuck {stuck:?}"
    );
    let a = runaway[0].expect("the runaway alarmed");
    assert!((15.0..58.0).contains(&a), "runaway alarmed after {a} s");
    assert_eq!(runaway[1..], [None, None], "only A");
    let a = stuck[0].expect("the stuck azimuth alarmed");
    assert!(
        (15.0..60.0).contains(&a),
        "stuck azimuth alarmed after {a} s"
    );
}

#[test]
fn with_deselect_on_alarm_a_stuck_azimuth_is_taken_out_and_the_station_holds() {
    // `[trc] deselect_on_alarm` (protocol/src/trc.rs): measured on the whole hour, jet A's
    // azimuth stuck at 600 s loses the station without it (121.6 m) and holds it with it
    // (3.95 m); a runaway (its azimuth still follows) is kept in the allocation: the same run.
    let fb = common::paper_fig16_with("desel-off", "[trc]\nfeedback = true\n");
    let desel = common::paper_fig16_with(
        "desel-on",
        "[trc]\nfeedback = true\ndeselect_on_alarm = true\n",
    );
    let sim = |scenario: &std::path::Path, failure: &str| {
        common::hil(&[
            "sim",
            "--json",
            "--jets-format",
            "trc",
            "--scenario",
            scenario.to_str().unwrap(),
            "--jet-failure",
            failure,
        ])
    };
    let after = |v: &serde_json::Value| {
        v["jet_failures"][0]["max_pos_error_after_m"]
            .as_f64()
            .unwrap()
    };
    let stuck_alarm_only = sim(&fb, "A:azimuth_stuck@600");
    let stuck_deselected = sim(&desel, "A:azimuth_stuck@600");
    assert!(
        after(&stuck_alarm_only) > 10.0,
        "{}",
        after(&stuck_alarm_only)
    );
    assert!(
        after(&stuck_deselected) < 5.0,
        "{}",
        after(&stuck_deselected)
    );
    assert_eq!(
        stuck_deselected["jet_failures"][0]["station_held_after"],
        true
    );
    let runaway = |s: &std::path::Path| sim(s, "A:runaway@600")["trajectory_sha256"].clone();
    assert_eq!(runaway(&fb), runaway(&desel));
    for p in [fb, desel] {
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }
}
