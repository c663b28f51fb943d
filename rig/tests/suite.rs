//! The sensor suite and the voting, in process (`InProcessRig`, the recorded noise on each
//! receiver): three-gnss.toml's three receivers with one going wrong (drift, freeze, jump),
//! two that cannot vote, the gyro's cross-check, and re-acceptance; each fault measured
//! against the same run without it (same sea, same noise), so "the platform moved" is the
//! fault's doing, not the sea's.

use rig::harness::{InProcessRig, NoiseOptions, RigOutputs, RigResult, controller_config_for};
use rig::scenario::RigScenario;

fn three_gnss(duration_s: f64, extra: &str) -> RigScenario {
    let path = rig::harness::fixtures_dir().join("scenarios/three-gnss.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let text = text.replace("duration_s = 3600.0", &format!("duration_s = {duration_s}"));
    RigScenario::from_toml_str(&format!("{text}\n{extra}"), "three-gnss+").unwrap()
}

fn run(s: &RigScenario) -> RigResult {
    let noise = NoiseOptions {
        noise: Some(rig::harness::default_noise()),
        seed: s.seed,
        faults: s.faults.clone(),
        ..NoiseOptions::none()
    };
    let outputs = RigOutputs {
        keep_rows: true,
        ..Default::default()
    };
    InProcessRig::new(s, controller_config_for(s), &noise, outputs)
        .unwrap()
        .run_to_end()
        .unwrap()
}

fn reference<'a>(r: &'a RigResult, name: &str) -> &'a controller::voting::ReferenceReport {
    r.references
        .as_ref()
        .unwrap()
        .references
        .iter()
        .find(|x| x.name == name)
        .unwrap()
}

/// Simulated time of a time on the fixes' clock (UTC seconds of day).
fn sim_time(s: &RigScenario, fix_clock_s: f64) -> f64 {
    fix_clock_s - s.gps.start_time_s
}

/// How far the faulted run's platform is from the fault-free one's at simulated time t, m.
fn moved_at(faulted: &RigResult, clean: &RigResult, t_s: f64) -> f64 {
    let at = |r: &RigResult| {
        let row = r
            .rows
            .iter()
            .min_by(|a, b| (a.t_s - t_s).abs().total_cmp(&(b.t_s - t_s).abs()))
            .unwrap();
        (row.x_m, row.y_m)
    };
    let (a, b) = (at(faulted), at(clean));
    (a.0 - b.0).hypot(a.1 - b.1)
}

/// The largest distance between the two runs' platforms from t0 on, m.
fn max_moved_from(faulted: &RigResult, clean: &RigResult, t0_s: f64) -> f64 {
    faulted
        .rows
        .iter()
        .zip(&clean.rows)
        .filter(|(a, _)| a.t_s >= t0_s)
        .map(|(a, b)| (a.x_m - b.x_m).hypot(a.y_m - b.y_m))
        .fold(0.0, f64::max)
}

fn error(sensor: &str, kind: &str, at_s: f64, more: &str) -> String {
    format!("[[sensors.errors]]\nsensor = \"{sensor}\"\nkind = \"{kind}\"\nat_s = {at_s}\n{more}\n")
}

#[test]
fn three_receivers_with_no_fault_raise_nothing_and_average_the_noise() {
    let s = three_gnss(3600.0, "");
    let r = run(&s);
    let v = r.references.as_ref().unwrap();
    assert!(v.events.is_empty(), "{:?}", v.events);
    assert_eq!((v.disagreements, v.heading_disagreements), (0, 0));
    for x in &v.references {
        assert_eq!((x.rejections, x.accepted_fixes), (0, 18_000), "{x:?}");
        // The margins the limits are set with (VotingConfig's comments, the README).
        assert!(x.max_residual_m < 0.7 * 5.0, "{x:?}");
        assert!(x.max_prediction_error_m < 0.5 * 8.0, "{x:?}");
    }
    // The paper-fig16 sea with one receiver: ē 1.68 m; the vote of three averages the noise.
    assert!(
        r.summary.metrics.pos_error_avg_m < 1.5,
        "{}",
        r.summary.metrics.pos_error_avg_m
    );
    assert!(r.summary.metrics.max_pos_error_second_half_m < 5.0);
}

#[test]
fn a_receiver_drifting_at_5_cm_a_second_is_rejected_before_the_platform_moves_2_m() {
    let clean = run(&three_gnss(900.0, ""));
    let s = three_gnss(
        900.0,
        &error(
            "gnss2",
            "drift",
            300.0,
            "rate_mps = 0.05\ndirection_deg = 30.0",
        ),
    );
    let r = run(&s);
    let g2 = reference(&r, "gnss2");
    let t = sim_time(&s, g2.first_rejected_at_s.expect("gnss2 rejected"));
    let moved = moved_at(&r, &clean, t);
    eprintln!(
        "drift: rejected {:.1} s after it began, the platform moved {moved:.2} m",
        t - 300.0
    );
    // reject_m = 5 m of drift, give or take the noise's 2.8 m at most, then 2 s.
    assert!(
        t > 300.0 + 2.2 / 0.05 && t < 300.0 + 7.8 / 0.05 + 2.0,
        "{t}"
    );
    assert!(moved < 2.0, "{moved}");
    // And it stays out: the platform never follows the drift.
    assert!(g2.rejected && g2.rejections == 1, "{g2:?}");
    let most = max_moved_from(&r, &clean, 300.0);
    eprintln!("drift: at most {most:.2} m from the clean run's platform after it began");
    assert!(most < 2.0, "{most}");
    assert!(!reference(&r, "gnss1").rejected && !reference(&r, "gnss3").rejected);
    assert!(
        r.summary.metrics.max_pos_error_second_half_m < 5.0,
        "station held"
    );
}

#[test]
fn a_10_m_jump_on_the_primary_is_rejected_within_its_persistence_time() {
    let clean = run(&three_gnss(600.0, ""));
    let s = three_gnss(600.0, &error("gnss1", "jump", 300.0, "offset_m = 10.0"));
    let r = run(&s);
    let g1 = reference(&r, "gnss1");
    let t = sim_time(&s, g1.first_rejected_at_s.expect("gnss1 rejected"));
    eprintln!(
        "jump: rejected {:.1} s after it, moved {:.2} m",
        t - 300.0,
        moved_at(&r, &clean, t)
    );
    // reject_after_s = 2 s of suspicion, weighted out at once meanwhile.
    assert!((302.0 - 1e-6..=302.5).contains(&t), "{t}");
    // Out of the mean from its first fix: what differs after is two receivers' noise
    // averaged instead of three's.
    let most = max_moved_from(&r, &clean, 300.0);
    eprintln!("jump: at most {most:.2} m from the clean run's platform");
    assert!(most < 2.0, "{most}");
    assert!(g1.rejected);
}

#[test]
fn a_frozen_receiver_is_rejected_by_the_freeze_test() {
    let clean = run(&three_gnss(600.0, ""));
    let s = three_gnss(600.0, &error("gnss3", "freeze", 300.0, ""));
    let r = run(&s);
    let g3 = reference(&r, "gnss3");
    let t = sim_time(&s, g3.first_rejected_at_s.expect("gnss3 rejected"));
    eprintln!(
        "freeze: rejected {:.1} s after it, moved {:.2} m",
        t - 300.0,
        moved_at(&r, &clean, t)
    );
    // freeze_after_s = 1 s of equal fixes, then reject_after_s = 2 s.
    assert!(t <= 303.5, "{t}");
    assert_eq!(g3.last_suspicion, controller::voting::Suspicion::Frozen);
    let most = max_moved_from(&r, &clean, 300.0);
    eprintln!("freeze: at most {most:.2} m from the clean run's platform");
    assert!(most < 2.0, "{most}");
}

#[test]
fn two_receivers_cannot_vote_a_drift_is_a_disagreement() {
    let two = |extra: &str| {
        let path = rig::harness::fixtures_dir().join("scenarios/three-gnss.toml");
        let text = std::fs::read_to_string(path).unwrap();
        let cut = text.find("[[sensors.gnss]]\nname = \"gnss3\"").unwrap();
        let end = text[cut..].find("[sensors.gyro]").unwrap() + cut;
        let text = format!("{}{}", &text[..cut], &text[end..]);
        let text = text.replace("duration_s = 3600.0", "duration_s = 900.0");
        RigScenario::from_toml_str(&format!("{text}\n{extra}"), "two-gnss").unwrap()
    };
    let clean = run(&two(""));
    let cv = clean.references.as_ref().unwrap();
    assert_eq!(cv.references.len(), 2);
    assert_eq!(cv.disagreements, 0, "{:?}", cv.events);
    let r = run(&two(&error(
        "gnss2",
        "drift",
        300.0,
        "rate_mps = 0.05\ndirection_deg = 30.0",
    )));
    let v = r.references.as_ref().unwrap();
    let at = v
        .events
        .iter()
        .find(|e| e.kind == controller::voting::VotingEventKind::Disagreement)
        .expect("a disagreement");
    eprintln!(
        "two receivers: disagreement {:.1} s after the drift began",
        at.t_s - 43_200.0 - 300.0
    );
    assert!(v.disagreement && v.disagreements >= 1);
    // And the alarm monitor raises 203, references disagree, from it (none without the fault).
    let id = controller::alarms::AlarmId::ReferencesDisagree;
    assert!(
        r.controller.alarms.ids().contains(&id),
        "{:?}",
        r.controller.alarms.ids()
    );
    assert!(!clean.controller.alarms.ids().contains(&id));
    assert!(at.t_s - 43_200.0 < 300.0 + 6.0 / 0.05 + 10.0);
}

#[test]
fn with_two_receivers_a_jump_is_isolated_by_the_prediction_test() {
    let path = rig::harness::fixtures_dir().join("scenarios/three-gnss.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let cut = text.find("[[sensors.gnss]]\nname = \"gnss3\"").unwrap();
    let end = text[cut..].find("[sensors.gyro]").unwrap() + cut;
    let text = format!("{}{}", &text[..cut], &text[end..])
        .replace("duration_s = 3600.0", "duration_s = 600.0");
    let s = RigScenario::from_toml_str(
        &format!(
            "{text}\n{}",
            error("gnss2", "jump", 300.0, "offset_m = 10.0")
        ),
        "two-gnss-jump",
    )
    .unwrap();
    let r = run(&s);
    assert!(reference(&r, "gnss2").rejected);
    assert!(!reference(&r, "gnss1").rejected);
}

#[test]
fn a_short_jump_is_rejected_then_taken_back_after_a_minute_of_agreement() {
    let s = three_gnss(
        600.0,
        &error("gnss2", "jump", 200.0, "offset_m = 10.0\nfor_s = 30.0"),
    );
    let r = run(&s);
    let g2 = reference(&r, "gnss2");
    assert_eq!((g2.rejections, g2.reacceptances), (1, 1), "{g2:?}");
    let v = r.references.as_ref().unwrap();
    let back = v
        .events
        .iter()
        .find(|e| e.kind == controller::voting::VotingEventKind::Reaccepted)
        .unwrap();
    // Clear from 230 s on, back after accept_after_s = 60 s of it.
    let t = sim_time(&s, back.t_s);
    assert!((290.0..300.0).contains(&t), "{t}");
}

#[test]
fn a_gyro_off_by_5_degrees_disagrees_with_the_compass() {
    let path = rig::harness::fixtures_dir().join("scenarios/three-gnss.toml");
    let text = std::fs::read_to_string(path)
        .unwrap()
        .replace("duration_s = 3600.0", "duration_s = 120.0")
        .replace("[sensors.gyro]\n", "[sensors.gyro]\nbias_deg = 5.0\n");
    let s = RigScenario::from_toml_str(&text, "gyro-off").unwrap();
    let r = run(&s);
    let v = r.references.as_ref().unwrap();
    assert!(
        v.heading_disagreement && v.heading_disagreements == 1,
        "{v:?}"
    );
    // The compass is steered by: the heading is held as without the gyro.
    assert!(r.summary.metrics.max_heading_error_second_half_deg < 10.0);
}

#[test]
fn without_sensors_there_is_no_voting_and_no_references_key() {
    let s =
        RigScenario::load(&rig::harness::fixtures_dir().join("scenarios/calm-short.toml")).unwrap();
    assert!(controller_config_for(&s).voting.is_default());
    let r = run(&s);
    assert!(r.references.is_none());
    let json = serde_json::to_value(r.run_summary()).unwrap();
    assert!(json.get("references").is_none());
}

#[test]
fn the_bridges_sensor_faults_by_name_act_on_the_suites_receivers() {
    // `[[faults.sensor]]` naming gnss2 goes on gnss2's own path (and nowhere else): the
    // bridge's freeze (its last sentence repeated, the time going on) is caught as frozen.
    let s = three_gnss(
        400.0,
        "[[faults.sensor]]\nsensor = \"gnss2\"\nkind = \"freeze\"\nat_s = 300\n",
    );
    let r = run(&s);
    let g2 = reference(&r, "gnss2");
    let t = sim_time(&s, g2.first_rejected_at_s.expect("gnss2 rejected"));
    assert!((300.0..305.0).contains(&t), "{t}");
    assert_eq!(g2.last_suspicion, controller::voting::Suspicion::Frozen);
    assert!(!reference(&r, "gnss1").rejected && !reference(&r, "gnss3").rejected);
}

fn run_with(s: &RigScenario, edit: impl FnOnce(&mut controller::ControllerConfig)) -> RigResult {
    let noise = NoiseOptions {
        noise: Some(rig::harness::default_noise()),
        seed: s.seed,
        faults: s.faults.clone(),
        ..NoiseOptions::none()
    };
    let mut cfg = controller_config_for(s);
    edit(&mut cfg);
    InProcessRig::new(s, cfg, &noise, RigOutputs::default())
        .unwrap()
        .run_to_end()
        .unwrap()
}

#[test]
fn the_primary_silent_for_a_minute_the_others_keep_station_and_it_takes_over_again() {
    // gnss1's fixes are the ones the controller steps on: lost from 300 s for 60 s, gnss2's
    // (the first accepted further reference) are taken in their place through the intake's
    // checks and voted with gnss3's; no safe state, and gnss1 steps again when it is back.
    let lost = "[[faults.sensor]]\nsensor = \"gnss1\"\nkind = \"loss\"\nat_s = 300\nfor_s = 60\n";
    let s = three_gnss(480.0, lost);
    let r = run_with(&s, |_| {});
    let c = &r.controller;
    assert_eq!(c.safe_state_entries, 0, "{c:?}");
    // 300 epochs in the outage, less the one before the silence is known (1.5 intervals).
    assert!((295..=300).contains(&c.substitute_fixes), "{c:?}");
    assert_eq!(c.gaps, 0, "the track went on: {c:?}");
    let clean = run_with(&three_gnss(480.0, ""), |_| {});
    let moved = max_moved_from(&r, &clean, 300.0);
    assert!(moved < 1.5, "{moved} m from the fault-free run");
    assert!(r.summary.metrics.max_pos_error_second_half_m < 5.0);
    // Off, the same outage is the safe state after fix_timeout_s, however many agree.
    let off = run_with(&s, |cfg| cfg.voting.changeover = false);
    assert!(
        off.controller.safe_state_entries >= 1,
        "{:?}",
        off.controller
    );
    assert_eq!(off.controller.substitute_fixes, 0);
}

#[test]
fn the_compass_lost_for_a_minute_the_gyro_steers_and_gives_it_back_after_a_minute_of_agreement() {
    // `[voting] heading_changeover`: the compass silent from 300 s for 60 s is isolated
    // within 2.5 fix intervals, the gyro's heading steered by; when the compass is back it
    // is judged (passed over) for accept_after_s, 60 s of agreement, then steered by again.
    let lost = "[[faults.sensor]]\nsensor = \"compass\"\nkind = \"loss\"\nat_s = 300\nfor_s = 60\n";
    let s = three_gnss(600.0, lost);
    let r = run_with(&s, |_| {});
    let c = &r.controller;
    assert_eq!(c.safe_state_entries, 0, "{c:?}");
    assert_eq!(c.heading_changeovers, 1, "{c:?}");
    // The minute of agreement at 5 Hz, give or take the sentence the return falls on.
    assert!(
        (295..=305).contains(&c.compass_headings_passed_over),
        "{c:?}"
    );
    // The gyro steered for the outage and that minute.
    assert!((590..=610).contains(&c.gyro_headings), "{c:?}");
    let clean = run_with(&three_gnss(600.0, ""), |_| {});
    assert!(max_moved_from(&r, &clean, 300.0) < 1.0);
    // Off, the same outage is the safe state (no heading) after fix_timeout_s.
    let off = run_with(&s, |cfg| cfg.voting.heading_changeover = false);
    assert!(
        off.controller.safe_state_entries >= 1,
        "{:?}",
        off.controller
    );
    assert_eq!(off.controller.gyro_headings, 0);
}
