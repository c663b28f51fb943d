//! Thruster failure modes (`[[jet_failures]]`) on the plant's own jets, stepped by hand in a
//! calm sea with commands the test chooses: each mode does to the actuator state what the
//! README says, and nothing before its time. `limit_*` tests check against a bound of the
//! jet's own dynamics (Table 1), the others against the mode's definition.

use std::f64::consts::PI;

use plant::jet_failures::{JetFailure, JetFailureMode};
use plant::{JetCommand, Plant, Scenario};
use platform::Jet;

const CALM: &str = include_str!("../../fixtures/scenarios/calm-short.toml");
const H: f64 = 0.05;

fn calm_with(failures: &[&str], duration_s: f64) -> Scenario {
    let mut s = Scenario::from_toml_str(CALM, "calm-short").unwrap();
    s.duration_s = duration_s;
    let f: Vec<JetFailure> = failures.iter().map(|f| f.parse().unwrap()).collect();
    s.add_jet_failures(&f, "test").unwrap();
    s
}

fn command(thrust_n: f64, azimuth_rad: f64) -> JetCommand {
    JetCommand {
        thrust_n: [thrust_n; 3],
        azimuth_rad: [azimuth_rad; 3],
    }
}

/// Steps `plant` to `t_s`, the command at each step from `cmd(t)`, calling `each` after it.
fn run(plant: &mut Plant, t_s: f64, cmd: impl Fn(f64) -> JetCommand, mut each: impl FnMut(&Plant)) {
    while plant.time() + 0.5 * H <= t_s {
        plant.set_command(cmd(plant.time()));
        plant.step();
        each(plant);
    }
}

#[test]
fn a_stuck_azimuth_stays_within_1e_9_while_its_commands_sweep_and_its_thrust_follows() {
    let mut p = Plant::new(&calm_with(&["A:azimuth_stuck@10+20"], 60.0)).unwrap();
    // The azimuth demand sweeps ±60° every 10 s; the thrust demand steps to 10 kN at 12 s.
    let sweep = |t: f64| {
        let thrust = if t < 12.0 { 2000.0 } else { 10_000.0 };
        command(thrust, (PI / 3.0) * (2.0 * PI * t / 10.0).sin())
    };
    run(&mut p, 10.0, sweep, |_| {});
    let stuck = p.state().jets[0].azimuth_rad;
    let shaft_at_12 = std::cell::Cell::new(0.0);
    let (mut b_moved, mut a_max_dev) = (0.0_f64, 0.0_f64);
    run(&mut p, 30.0, sweep, |p| {
        let j = p.state().jets;
        a_max_dev = a_max_dev.max((j[0].azimuth_rad - stuck).abs());
        b_moved = b_moved.max((j[1].azimuth_rad - stuck).abs());
        if (p.time() - 12.0).abs() < 0.5 * H {
            shaft_at_12.set(j[0].shaft_speed_radps);
        }
    });
    assert!(a_max_dev <= 1e-9, "A moved {a_max_dev} rad while stuck");
    assert!(b_moved > 0.5, "B follows the sweep ({b_moved} rad)");
    // Thrust still follows: A's shaft spun up after the 12-s step as B's did, to the bit.
    let j = p.state().jets;
    assert!(j[0].shaft_speed_radps > shaft_at_12.get() + 20.0, "{j:?}");
    assert_eq!(j[0].shaft_speed_radps, j[1].shaft_speed_radps);
    // Restored at 30 s: it follows the sweep again.
    run(&mut p, 40.0, sweep, |_| {});
    let (a, b) = (p.state().jets[0].azimuth_rad, p.state().jets[1].azimuth_rad);
    assert!((a - b).abs() < 0.05, "A {a} rejoined B {b}");
    let e = p.jet_failure_events();
    assert_eq!((e[0].began_s, e[0].ended_s), (10.0, Some(30.0)));
}

#[test]
fn a_stuck_thrust_holds_the_shaft_while_the_demand_changes_and_the_azimuth_follows() {
    let mut p = Plant::new(&calm_with(&["B:thrust_stuck@30"], 90.0)).unwrap();
    let cmd = |t: f64| {
        let thrust = if t < 30.0 { 8000.0 } else { 500.0 };
        command(thrust, if t < 40.0 { 0.0 } else { 1.0 })
    };
    run(&mut p, 30.0, cmd, |_| {});
    let held = p.state().jets[1];
    run(&mut p, 90.0, cmd, |p| {
        let b = p.state().jets[1];
        assert_eq!(b.shaft_speed_radps, held.shaft_speed_radps);
        assert_eq!(b.engine_torque_nm, held.engine_torque_nm);
    });
    let j = p.state().jets;
    assert!(
        (j[1].azimuth_rad - 1.0).abs() < 1e-6,
        "B turned: {}",
        j[1].azimuth_rad
    );
    assert!(
        j[0].shaft_speed_radps < held.shaft_speed_radps - 20.0,
        "A slowed down"
    );
}

#[test]
fn limit_a_runaway_reaches_full_speed_as_fast_as_full_demand_does_within_the_spin_up_bound() {
    // Runaway from idle at 5 s with idle demanded, against a healthy jet demanded full.
    let mut runaway = Plant::new(&calm_with(&["C:runaway@5"], 80.0)).unwrap();
    let mut healthy = Plant::new(&calm_with(&[], 80.0)).unwrap();
    let full = platform::JetParams::default().bollard_thrust_at_max_speed_n;
    run(&mut runaway, 5.0, |_| command(0.0, 0.0), |_| {});
    run(&mut healthy, 5.0, |_| command(0.0, 0.0), |_| {});
    let mut reached_s = None;
    let pump = runaway.model().jet.pump;
    run(
        &mut runaway,
        80.0,
        |_| command(0.0, 0.0),
        |p| {
            let w = p.state().jets[2].shaft_speed_radps;
            if reached_s.is_none() && pump.bollard_thrust(w) >= 0.95 * full {
                reached_s = Some(p.time() - 5.0);
            }
        },
    );
    let full_cmd = |_| JetCommand {
        thrust_n: [0.0, 0.0, full],
        azimuth_rad: [0.0; 3],
    };
    run(&mut healthy, 80.0, full_cmd, |_| {});
    let rise = reached_s.expect("never reached 95 % of full thrust");
    // Table 1's inertia and torque bound the spin-up below by I_r Δω / T_max = 14.25 s; the
    // load makes it 38–43 s to 95 % (actuator.rs's test of the healthy jet).
    assert!((14.25..43.0).contains(&rise), "{rise} s");
    let (r, h) = (runaway.state().jets[2], healthy.state().jets[2]);
    assert_eq!(
        r.shaft_speed_radps, h.shaft_speed_radps,
        "the governor asks n_max either way"
    );
    assert!((r.shaft_speed_radps - pump.max_shaft_speed_radps).abs() < 1e-6);
    // The others idle, as demanded.
    assert!((runaway.state().jets[0].shaft_speed_radps - pump.min_shaft_speed_radps).abs() < 1e-6);
}

/// The largest azimuth rate (rad/s) jet A shows turning from 0 to a 180° demand, and its
/// shaft's 10–90 % rise time (s) from idle to a full demand, in `plant`.
fn step_responses(failures: &[&str]) -> (f64, f64) {
    let mut p = Plant::new(&calm_with(failures, 400.0)).unwrap();
    let full = platform::JetParams::default().bollard_thrust_at_max_speed_n;
    let pump = p.model().jet.pump;
    let (lo, hi) = (pump.min_shaft_speed_radps, pump.max_shaft_speed_radps);
    let (mut rate, mut last_az) = (0.0_f64, 0.0);
    let (mut t10, mut t90) = (None, None);
    run(
        &mut p,
        400.0,
        |_| command(full, PI - 1e-6),
        |p| {
            let j = p.state().jets[0];
            rate = rate.max((j.azimuth_rad - last_az).abs() / H);
            last_az = j.azimuth_rad;
            let x = (j.shaft_speed_radps - lo) / (hi - lo);
            if t10.is_none() && x >= 0.1 {
                t10 = Some(p.time());
            }
            if t90.is_none() && x >= 0.9 {
                t90 = Some(p.time());
            }
        },
    );
    (rate, t90.unwrap() - t10.unwrap())
}

#[test]
fn a_slow_azimuth_slews_at_its_factor_of_the_rate_and_a_slow_thrust_rises_by_its_inverse() {
    let (rate, rise) = step_responses(&[]);
    assert!((rate - 0.84).abs() < 1e-9, "Table 1's φ̇_max: {rate}");
    let (slow_rate, same_rise) = step_responses(&["A:azimuth_slow=0.25@0"]);
    assert!((slow_rate - 0.25 * 0.84).abs() < 1e-9, "{slow_rate}");
    assert_eq!(same_rise, rise, "the thrust untouched");
    let (same_rate, slow_rise) = step_responses(&["A:thrust_slow=0.2@0"]);
    assert!((same_rate - 0.84).abs() < 1e-9, "the azimuth untouched");
    // The chain's time scale stretched by 1/0.2: the rise takes five times as long (RK4 at
    // 0.05 s on the slow chain is the healthy chain at 0.01 s, so not to the bit).
    eprintln!("10-90 % rise: healthy {rise:.2} s, thrust_slow=0.2 {slow_rise:.2} s");
    assert!(
        (slow_rise / rise - 5.0).abs() < 0.02,
        "{rise} s → {slow_rise} s"
    );
}

#[test]
fn an_azimuth_offset_settles_beside_the_demand_while_the_drives_encoder_reads_the_demand() {
    let mut p = Plant::new(&calm_with(&["B:azimuth_offset=-12.5@5"], 40.0)).unwrap();
    let demand = 0.5;
    run(&mut p, 40.0, |_| command(3000.0, demand), |_| {});
    let j = p.state().jets;
    let want = demand - 12.5_f64.to_radians();
    assert!(
        (j[1].azimuth_rad - want).abs() < 1e-6,
        "{} vs {want}",
        j[1].azimuth_rad
    );
    assert!((j[0].azimuth_rad - demand).abs() < 1e-6);
    let (_, encoder) = p.drive_feedback();
    assert!(
        (encoder[1] - demand).abs() < 1e-6,
        "the encoder reads {}",
        encoder[1]
    );
    assert_eq!(
        encoder[0], j[0].azimuth_rad,
        "a healthy drive reads its azimuth"
    );
}

#[test]
fn a_jet_failure_entry_that_cannot_be_run_is_refused_naming_it() {
    let entry = |e: &str| format!("{CALM}\n[[jet_failures]]\n{e}\n");
    let ok = Scenario::from_toml_str(
        &entry("jet = \"B\"\nmode = \"azimuth_slow\"\nfactor = 0.2\nat_s = 600.0\nfor_s = 60.0"),
        "f",
    )
    .unwrap();
    assert_eq!(
        ok.jet_failures,
        vec![JetFailure {
            factor: Some(0.2),
            for_s: Some(60.0),
            ..JetFailure::new(Jet::B, JetFailureMode::AzimuthSlow, 600.0)
        }]
    );
    for (e, says) in [
        (
            "jet = \"D\"\nmode = \"lost\"\nat_s = 1.0",
            "unknown variant `D`",
        ),
        (
            "jet = \"A\"\nmode = \"stuck\"\nat_s = 1.0",
            "unknown variant `stuck`",
        ),
        ("jet = \"A\"\nmode = \"lost\"", "missing field `at_s`"),
        (
            "jet = \"A\"\nmode = \"lost\"\nat_s = -1.0",
            "jet_failures[0] A:lost@-1: at_s must be 0 or more",
        ),
        (
            "jet = \"A\"\nmode = \"lost\"\nat_s = nan",
            "at_s must be 0 or more",
        ),
        (
            "jet = \"A\"\nmode = \"thrust_slow\"\nat_s = 1.0\nfactor = nan",
            "jet_failures[0] A:thrust_slow=NaN@1: factor must be within 0 < f ≤ 1",
        ),
        (
            "jet = \"A\"\nmode = \"thrust_slow\"\nat_s = 1.0\nfactor = 0.0",
            "0 < f ≤ 1, got 0",
        ),
        (
            "jet = \"A\"\nmode = \"azimuth_slow\"\nat_s = 1.0\nfactor = 2.0",
            "0 < f ≤ 1, got 2",
        ),
        (
            "jet = \"A\"\nmode = \"azimuth_slow\"\nat_s = 1.0",
            "needs factor",
        ),
        (
            "jet = \"A\"\nmode = \"runaway\"\nat_s = 1.0\nfactor = 0.5",
            "runaway takes no factor",
        ),
        (
            "jet = \"A\"\nmode = \"lost\"\nat_s = 1.0\nfor_s = 5.0",
            "lost for good",
        ),
        (
            "jet = \"A\"\nmode = \"lost\"\nat_s = 1.0\ntypo = 5.0",
            "unknown field `typo`",
        ),
        (
            "jet = \"A\"\nmode = \"lost\"\nat_s = 1.0\n[[jet_failures]]\njet = \"B\"\nmode = \"lost\"\nat_s = 2.0",
            "2 jets lost",
        ),
    ] {
        let err = Scenario::from_toml_str(&entry(e), "f.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains(says), "{e}: {err}");
        assert!(err.contains("f.toml"), "{err}");
    }
    // `[failure]` and a lost entry are two jets lost too.
    let both = format!(
        "{}[failure]\njet = \"C\"\n",
        entry("jet = \"A\"\nmode = \"lost\"\nat_s = 1.0")
    );
    assert!(
        Scenario::from_toml_str(&both, "f")
            .unwrap_err()
            .to_string()
            .contains("2 jets lost")
    );
    // Nothing in force before its time, nothing after the run: a healthy scenario's record.
    let late = calm_with(&["A:runaway@1000"], 20.0);
    let mut p = Plant::new(&late).unwrap();
    let mut q = Plant::new(&calm_with(&[], 20.0)).unwrap();
    run(&mut p, 20.0, |t| command(4000.0, t / 10.0), |_| {});
    run(&mut q, 20.0, |t| command(4000.0, t / 10.0), |_| {});
    assert_eq!(p.state(), q.state());
    assert!(p.jet_failure_events().is_empty());
}
