//! `hil fmea` on three-gnss.toml: the proving-trial table a DP FMEA asks of it (README,
//! "Proving trials"): enough rows, the same table whatever `--jobs`, a quiet baseline, and the
//! rows whose outcome the suite, the alarms and the jets' feedback promise.

mod common;
use common::hil;
use serde_json::Value;

fn row<'a>(t: &'a Value, failure: &str, target: &str) -> &'a Value {
    t["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["failure"] == failure && r["target"] == target)
        .unwrap_or_else(|| panic!("no row {failure} on {target}"))
}

fn alarm_after(r: &Value) -> f64 {
    r["time_to_alarm_s"]
        .as_f64()
        .unwrap_or_else(|| panic!("not detected: {r}"))
}

#[test]
fn the_proving_trial_table_is_whole_deterministic_and_says_what_each_failure_does() {
    // 300 s after each failure (the default is 600): every row below decides within it.
    let args = ["fmea", "--json", "--after", "300", "--progress", "off"];
    let two = hil(&[&args[..], &["--jobs", "2"]].concat());
    let one = hil(&[&args[..], &["--jobs", "1"]].concat());
    assert_eq!(two["rows"], one["rows"], "the table depends on --jobs");
    let rows = two["rows"].as_array().unwrap();
    assert!(rows.len() >= 20, "{} rows", rows.len());
    for r in rows {
        for key in [
            "failure",
            "target",
            "detected",
            "alarm",
            "time_to_alarm_s",
            "isolated",
            "max_pos_error_m",
            "max_heading_error_deg",
            "station_held",
        ] {
            assert!(r.get(key).is_some(), "{key} missing in {r}");
        }
    }

    // Nothing fails: nothing but (at most) a warning is raised, and the station holds.
    let base = row(&two, "none (baseline)", "-");
    assert_eq!(base["detected"], false, "{base}");
    assert_eq!(base["station_held"], true, "{base}");

    // Three receivers vote: one drifting, frozen or jumping is voted out (204), isolated,
    // and the station holds.
    for target in ["gnss1", "gnss2", "gnss3"] {
        for failure in ["drift 0.05 m/s", "freeze", "jump 10 m"] {
            let r = row(&two, failure, target);
            assert_eq!(r["isolated"], true, "{r}");
            assert_eq!(r["station_held"], true, "{r}");
            assert!(r["alarms"].as_array().unwrap().contains(&204.into()), "{r}");
        }
    }
    // A jump or a freeze within the vote's 2 s of suspicion and a fix or two.
    assert!(alarm_after(row(&two, "jump 10 m", "gnss2")) <= 3.0);
    assert!(alarm_after(row(&two, "freeze", "gnss3")) <= 4.0);

    // A receiver's link lost: 205 within the 2 s fix timeout and two fixes; the others
    // steer. The primary's too: its place is taken by gnss2's fixes (`[voting] changeover`),
    // so no loss of position (201, the safe state) though it is the receiver stepped on.
    for target in ["gnss1", "gnss2"] {
        let r = row(&two, "link lost", target);
        assert_eq!(r["alarm"], "205 position_reference_lost", "{r}");
        assert!(alarm_after(r) <= 2.0 + 2.0 * 0.2 + 1.0, "{r}");
        assert_eq!(r["station_held"], true, "{r}");
        assert!(
            !r["alarms"].as_array().unwrap().contains(&201.into()),
            "{r}"
        );
    }

    // The jets link cut for a minute: the drives' TRD silence is the jets unanswered (404)
    // within the fix timeout and a fix; the station cannot be held without jets.
    let r = row(&two, "link lost", "jets");
    assert_eq!(r["alarm"], "404 jets_unanswered", "{r}");
    assert!(alarm_after(r) <= 2.0 + 2.0 * 0.2 + 0.5, "{r}");

    // The compass frozen, jumped or lost: isolated, and the gyro steers (305); the heading
    // is held within the baseline's error and a degree. A frozen one within its 5 s, a jump
    // at its next sentence or two, a lost one within 2.5 fix intervals and a sentence.
    let base_heading = base["max_heading_error_deg"].as_f64().unwrap();
    for (failure, within) in [("freeze", 6.0), ("jump 10°", 1.0), ("link lost", 1.0)] {
        let r = row(&two, failure, "compass");
        assert_eq!(r["alarm"], "305 compass_isolated", "{r}");
        assert!(alarm_after(r) <= within, "{r}");
        assert_eq!(r["isolated"], true, "{r}");
        assert_eq!(r["station_held"], true, "{r}");
        assert!(
            r["max_heading_error_deg"].as_f64().unwrap() < base_heading + 1.0,
            "{r}"
        );
    }
    // A drifting compass cannot be told from a drifting gyro (two sources): alarmed (303),
    // not isolated.
    let r = row(&two, "drift 0.05 °/s", "compass");
    assert_eq!(r["alarm"], "303 heading_references_disagree", "{r}");
    assert_eq!(r["isolated"], false, "{r}");

    // A frozen gyro (the compass's check) is detected as frozen (304) within its 5 s and a fix;
    // it steers nothing, so the station holds.
    let r = row(&two, "freeze", "gyro");
    assert_eq!(r["alarm"], "304 gyro_frozen", "{r}");
    assert!(alarm_after(r) <= 6.0, "{r}");
    assert_eq!(r["station_held"], true, "{r}");

    // A stuck azimuth and a runaway are alarmed on their own jet (the TRD feedback's 15 s and
    // the time the demand takes to move away from the stuck value).
    for jet in ["A", "B", "C"] {
        for failure in ["azimuth_stuck", "runaway"] {
            let r = row(&two, failure, &format!("jet {jet}"));
            assert_eq!(r["detected"], true, "{r}");
            assert!(
                r["alarm"]
                    .as_str()
                    .unwrap()
                    .ends_with(&format!("thruster_fault_{}", jet.to_lowercase())),
                "{r}"
            );
            assert!(alarm_after(r) <= 120.0, "{r}");
        }
    }
}

#[test]
fn with_deselect_on_alarm_a_stuck_azimuth_is_isolated_and_without_it_only_alarmed() {
    // `hil fmea --deselect-on-alarm`: the row's controller takes the jet whose azimuth does
    // not follow out of the allocation (a lost jet) at its thruster alarm.
    use rig::fmea::{Timing, plan, run_trial};
    use rig::harness::{NoiseOptions, default_noise, fixtures_dir};
    let s = rig::scenario::RigScenario::load(&fixtures_dir().join("scenarios/three-gnss.toml"))
        .unwrap();
    let noise = NoiseOptions {
        noise: Some(default_noise()),
        seed: s.plant.seed,
        ..NoiseOptions::none()
    };
    let timing = |deselect_on_alarm| Timing {
        deselect_on_alarm,
        after_s: 300.0,
        ..Timing::default()
    };
    let trials = plan(&s, timing(false)).unwrap();
    let stuck = trials
        .iter()
        .find(|t| t.failure == "azimuth_stuck" && t.target == "jet A")
        .unwrap();
    let alarm_only = run_trial(&s, stuck, timing(false), &noise).unwrap();
    let deselected = run_trial(&s, stuck, timing(true), &noise).unwrap();
    assert!(
        alarm_only.detected && !alarm_only.isolated,
        "{alarm_only:?}"
    );
    assert!(deselected.detected && deselected.isolated, "{deselected:?}");
    // Isolated at the alarm (the TRD feedback's 15 s and the demand moving off the stuck
    // value), and the station held.
    assert_eq!(deselected.time_to_isolation_s, deselected.time_to_alarm_s);
    assert!(deselected.station_held, "{deselected:?}");
}
