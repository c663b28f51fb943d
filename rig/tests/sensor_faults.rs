//! What the controller does with each family of sensor fault (`[[faults.sensor]]`), in one
//! process (`InProcessRig`): paper-fig16, 600 s, ZED-F9P noise, the fault at 300 s, each run
//! against the fault-free run of the same seed. The README's "Sensor faults" table is this
//! test's output (`cargo test --release -p rig --test sensor_faults -- --nocapture`).

use hil_bridge::faults::FaultConfig;
use hil_bridge::sensor_faults::SensorFaultEntry;
use rig::harness::{NoiseOptions, RigResult, controller_config_for, default_noise, simulate};
use rig::scenario::RigScenario;

fn scenario() -> RigScenario {
    let mut s = RigScenario::load(&rig::harness::fixtures_dir().join("scenarios/paper-fig16.toml"))
        .unwrap();
    s.plant.duration_s = 600.0;
    s
}

fn run(flags: &[&str]) -> RigResult {
    let s = scenario();
    let faults = FaultConfig {
        sensor: flags
            .iter()
            .map(|f| SensorFaultEntry::from_flag(f).unwrap())
            .collect(),
        ..Default::default()
    };
    faults.validate().unwrap();
    let noise = NoiseOptions {
        noise: Some(default_noise()),
        seed: s.seed,
        faults,
        ..NoiseOptions::none()
    };
    simulate(&s, controller_config_for(&s), &noise, None, true).unwrap()
}

/// The largest distance (m) and heading difference (°) of the platform from where the
/// fault-free run had it at the same time, from 300 s on.
fn excursion(base: &RigResult, r: &RigResult) -> (f64, f64) {
    let (mut d, mut h) = (0.0f64, 0.0f64);
    for (a, b) in base
        .rows
        .iter()
        .zip(&r.rows)
        .filter(|(a, _)| a.t_s >= 300.0)
    {
        assert_eq!(a.t_s, b.t_s);
        d = d.max((a.x_m - b.x_m).hypot(a.y_m - b.y_m));
        let dpsi = (b.psi_rad - a.psi_rad).to_degrees();
        h = h.max(((dpsi + 180.0).rem_euclid(360.0) - 180.0).abs());
    }
    (d, h)
}

#[test]
fn each_kind_of_sensor_fault_does_to_the_run_what_the_controller_makes_of_it() {
    // Every row is run and printed before any is judged, so one failure shows the whole table.
    let mut failed: Vec<String> = vec![];
    macro_rules! check {
        ($c:expr) => {
            let ok: bool = $c;
            if !ok {
                failed.push(stringify!($c).to_string());
            }
        };
        ($c:expr, $($m:tt)+) => {
            let ok: bool = $c;
            if !ok {
                failed.push(format!("{}: {}", stringify!($c), format!($($m)+)));
            }
        };
    }
    let base = run(&[]);
    let c0 = base.controller;
    println!(
        "| fault (from 300 s) | what the bridge did | what the controller counted | \
         largest departure from the fault-free run: position, heading |"
    );
    println!("|---|---|---|---|");
    let row = |name: &str, flags: &[&str]| {
        let r = run(flags);
        let (d, h) = excursion(&base, &r);
        let s = r.bridge.sensor_faults;
        let c = r.controller;
        let bridge = [
            ("lost", s.lines_lost),
            ("frozen", s.lines_frozen),
            ("shifted", s.lines_shifted),
            ("requalified", s.lines_requalified),
            ("retalked", s.lines_retalked),
        ]
        .iter()
        .filter(|(_, n)| *n > 0)
        .map(|(k, n)| format!("{k} {n}"))
        .collect::<Vec<_>>()
        .join(", ");
        let counted = [
            ("refused_quality", c.refused_quality - c0.refused_quality),
            (
                "refused_heading_quality",
                c.refused_heading_quality - c0.refused_heading_quality,
            ),
            ("no_heading", c.no_heading - c0.no_heading),
            ("no_fix", c.no_fix - c0.no_fix),
            (
                "implausible_position",
                c.implausible_position - c0.implausible_position,
            ),
            (
                "implausible_heading",
                c.implausible_heading - c0.implausible_heading,
            ),
            ("resyncs", c.resyncs - c0.resyncs),
            ("gaps", c.gaps - c0.gaps),
            (
                "safe_state_entries",
                c.safe_state_entries - c0.safe_state_entries,
            ),
        ]
        .iter()
        .filter(|(_, n)| *n > 0)
        .map(|(k, n)| format!("{k} +{n}"))
        .collect::<Vec<_>>()
        .join(", ");
        println!(
            "| {name} (`{}`) | {bridge} | {} | {d:.2} m, {h:.2}° |",
            flags.join("` `"),
            if counted.is_empty() {
                "nothing"
            } else {
                &counted
            }
        );
        (r, d, h)
    };

    // A wrong talker is still a GPS fix to this controller (it takes any talker).
    let (r, d, _) = row("wrong talker", &["gnss1:talker@300+60,talker=GN"]);
    check!(r.bridge.sensor_faults.lines_retalked == 2 * 300);
    check!(r.summary.trajectory_sha256 == base.summary.trajectory_sha256);
    check!(d == 0.0);

    // Within the 25 m gate: followed, the platform put 10 m off.
    // The loop's step response overshoots the 10 m a little.
    let (r, d, _) = row("10 m offset, 120 s", &["gnss1:offset@300+120,m=10,dir=90"]);
    check!(r.controller.implausible_position == c0.implausible_position);
    check!((8.0..16.0).contains(&d), "{d}");

    // Past the gate: refused, then believed again once the lie has lasted (re-acceptance).
    let (r, d, _) = row("50 m offset, 120 s", &["gnss1:offset@300+120,m=50,dir=90"]);
    check!(r.controller.implausible_position > c0.implausible_position);
    check!(r.controller.resyncs > c0.resyncs);
    check!(d > 25.0, "{d}");

    // A slow drift passes every check: followed, 15 m by the end.
    let (r, d, _) = row("drift 0.05 m/s", &["gnss1:drift@300,rate=0.05,dir=0"]);
    check!(r.controller.implausible_position == c0.implausible_position);
    check!((10.0..17.0).contains(&d), "{d}");

    // Frozen: fixes still arrive, dated, all saying the same place.
    let (r, _, _) = row("position frozen 60 s", &["gnss1:freeze@300+60"]);
    check!(r.bridge.sensor_faults.lines_frozen == 2 * (300 - 1));
    check!(r.controller.safe_state_entries == c0.safe_state_entries);
    let (r, _, _) = row("heading frozen 60 s", &["compass:freeze@300+60"]);
    check!(r.bridge.sensor_faults.lines_frozen == 300 - 1);

    // A 10° heading jump is past the yaw-rate check (5 °/s + 5°): refused, then believed
    // again once it has lasted, and the platform turned to it.
    let (r, _, h) = row(
        "heading offset 10°, 120 s",
        &["compass:offset@300+120,deg=10"],
    );
    check!(r.controller.implausible_heading > c0.implausible_heading);
    check!(h > 5.0, "{h}");
    row("heading drift 0.05 °/s", &["compass:drift@300,dps=0.05"]);

    // No fix for 10 s: refused by its quality, and the loop goes to its safe state.
    let (r, _, _) = row("quality 0, 10 s", &["gnss1:quality@300+10,quality=0"]);
    check!(r.bridge.sensor_faults.lines_requalified == 2 * 50);
    check!(r.controller.refused_quality + r.controller.no_fix > c0.refused_quality + c0.no_fix);
    check!(r.controller.safe_state_entries > c0.safe_state_entries);

    let (r, _, _) = row("position lost 10 s", &["gnss1:loss@300+10"]);
    check!(r.bridge.sensor_faults.lines_lost == 2 * 50);
    check!(r.controller.safe_state_entries > c0.safe_state_entries);
    row("heading lost 10 s", &["compass:loss@300+10"]);

    let (_, d, _) = row("noise × 5, 120 s", &["gnss1:noise@300+120,factor=5"]);
    check!(d > 0.0);

    // Several at once on one timeline.
    row(
        "offset 10 m then frozen, heading drifting",
        &[
            "gnss1:offset@300,m=10,dir=0",
            "gnss1:freeze@400+60",
            "compass:drift@300+200,dps=0.02",
        ],
    );
    assert!(failed.is_empty(), "{failed:#?}");
}

#[test]
fn a_sensor_fault_naming_no_sensor_of_the_scenario_is_refused_by_name() {
    // A typo (or a wrong case) would strike nothing and the trial pass for the wrong reason.
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/scenarios/three-gnss.toml"
    );
    for (mode, name) in [("sim", "gnss9"), ("run", "GNSS2")] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_hil"))
            .args([mode, "--json", "--scenario", scenario, "--duration", "10"])
            .args(["--sensor-fault", &format!("{name}:loss@5")])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{mode} {name}: {err}");
        assert!(
            err.contains(&format!("has no sensor \"{name}\""))
                && err.contains("gnss1, compass, gnss2, gnss3, gyro, wind"),
            "{err}"
        );
    }
}
