//! Any fix rate: a receiver slower than the configured 5 Hz is measured and steered at its own
//! rate (the gap, the timeout, the Butterworth's design and the azimuth step follow it), in
//! closed loop against the plant's physics, sentence bytes in and frame bytes out.

use controller::config::EstimatorKind;
use controller::{ControlLoop, ControllerConfig, Counters, Input};
use plant::{JetCommand, Plant, Scenario};
use protocol::nmea::{GgaFields, write_gga, write_hdt};
use protocol::{FrameDecoder, LocalFrame};

const FIG14: &str = include_str!("../../fixtures/scenarios/paper-fig14.toml");

/// `seconds` of closed loop with a fix every `period_s`, each arriving 0 to 0.1 s late (the
/// watchdog ticking every 0.1 s on the monotonic clock, as in real time); returns the largest position
/// error after 600 s, the mean error over the run, and the controller's counters.
fn run(cfg: ControllerConfig, period_s: f64, seconds: f64) -> (f64, f64, Counters) {
    let scenario = Scenario::from_toml_str(FIG14, "fig14").unwrap();
    let mut plant = Plant::new(&scenario).unwrap();
    let local = LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, 0.0);
    let mut core = ControlLoop::new(cfg).unwrap();
    let mut decoder = FrameDecoder::new();
    let (mut max_after, mut sum, mut n) = (0.0f64, 0.0, 0);
    let mut next_tick = 0.0;
    let mut t = 0.0;
    while t < seconds {
        let st = *plant.state();
        let (lat, lon, _) = local.to_geodetic(st.pose.x, st.pose.y, 0.0);
        let heading = (90.0 - st.pose.z.to_degrees()).rem_euclid(360.0);
        let mut bytes = write_hdt("GP", heading).into_bytes();
        let fix = GgaFields::fix(43_200.0 + t, lat, lon);
        bytes.extend(write_gga("GP", &fix).into_bytes());
        let late_s = 0.05 * (n % 3) as f64;
        let arrival = t + late_s;
        while next_tick < arrival {
            core.on_tick(next_tick);
            next_tick += 0.1;
        }
        core.on_bytes(Input::Position, &bytes, arrival);
        decoder.push(&core.take_output(), |f| {
            let f = f.unwrap();
            plant.set_command(JetCommand {
                thrust_n: f.thrust_n,
                azimuth_rad: f.azimuth_rad,
            });
        });
        t += period_s;
        plant.advance_to(t, |_| {});
        let p = plant.state().pose;
        let err = p.x.hypot(p.y);
        if t > 600.0 {
            max_after = max_after.max(err);
        }
        sum += err;
        n += 1;
    }
    (max_after, sum / n as f64, core.counters)
}

fn configured(kind: EstimatorKind) -> ControllerConfig {
    let mut c = ControllerConfig::default();
    c.estimator.kind = kind;
    c
}

#[test]
fn a_1_hz_receiver_under_the_5_hz_configuration_steers_as_well_as_one_configured_for_it() {
    for kind in [EstimatorKind::Kalman, EstimatorKind::Butterworth] {
        // The configuration expects 5 Hz (the default); the receiver reports at 1 Hz.
        let (max_slow, mean_slow, c) = run(configured(kind), 1.0, 900.0);
        let mut told = configured(kind);
        told.estimator.fix_rate_hz = 1.0;
        let (max_told, mean_told, _) = run(told, 1.0, 900.0);
        println!(
            "{kind:?}: measured {max_slow:.2} m / mean {mean_slow:.2} m, configured for 1 Hz \
             {max_told:.2} m / {mean_told:.2} m; {}",
            c.human()
        );
        assert_eq!(c.fix_rate_hz_measured, Some(1.0));
        // Only the intervals before the rate was measured were gaps (two), never again.
        assert!(c.gaps <= 2, "{kind:?}: {} gaps", c.gaps);
        assert_eq!(c.safe_state_entries, 0, "{kind:?}");
        assert!(max_slow < 5.0, "{kind:?}: {max_slow} m after 600 s");
        assert!(
            (mean_slow - mean_told).abs() < 0.05 * mean_told,
            "{kind:?}: mean error {mean_slow} m measured, {mean_told} m configured"
        );
    }
}

#[test]
fn a_half_hertz_receiver_never_enters_the_safe_state_once_measured_and_keeps_station() {
    // Configured for it (the rig's `[gps] rate_hz` does this): never.
    let mut told = ControllerConfig::default();
    told.estimator.fix_rate_hz = 0.5;
    let (max_after, _, c) = run(told, 2.0, 900.0);
    assert_eq!(c.safe_state_entries, 0, "{}", c.human());
    assert!(max_after < 5.0, "{max_after} m after 600 s");
    // Under the 5 Hz default: the second fix, late, may find the controller safe (nothing
    // says yet that 2 s is this receiver's interval); from the second interval on, never.
    let (max_after, _, c) = run(ControllerConfig::default(), 2.0, 900.0);
    assert!(c.safe_state_entries <= 1, "{}", c.human());
    assert_eq!(c.fix_rate_hz_measured, Some(0.5));
    assert!(max_after < 5.0, "{max_after} m after 600 s");
}

#[test]
fn a_5_hz_receiver_is_measured_at_5_hz_and_nothing_changes() {
    let (_, _, c) = run(ControllerConfig::default(), 0.2, 60.0);
    assert_eq!(c.fix_rate_hz_measured, Some(5.0));
    assert_eq!((c.gaps, c.safe_state_entries), (0, 0));
}
