//! The sans-IO control loop fed NMEA bytes: time from the fixes, refusals, heading unwrap, the
//! safe state and its bumpless exit, and hostile input.

use proptest::prelude::*;

use controller::config::ControllerConfig;
use controller::{ControlLoop, Input};
use protocol::nmea::{GgaFields, TimeOfDay, write_gga, write_hdt};
use protocol::{FrameDecoder, JetCommandFrame, LocalFrame};

fn gga(t: f64, x: f64, y: f64) -> String {
    let cfg = ControllerConfig::default();
    let (lat, lon, _) =
        LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, 0.0).to_geodetic(x, y, 0.0);
    write_gga("GN", &GgaFields::fix(t, lat, lon))
}

fn frames(core: &mut ControlLoop) -> Vec<JetCommandFrame> {
    let mut v = vec![];
    FrameDecoder::new().push(&core.take_output(), |f| v.push(f.unwrap()));
    v
}

fn epoch(core: &mut ControlLoop, t: f64, x: f64, y: f64, heading: f64) -> Vec<JetCommandFrame> {
    let mut s = write_hdt("GP", heading);
    s.push_str(&gga(t, x, y));
    core.on_bytes(Input::Position, s.as_bytes(), t - 43_000.0);
    frames(core)
}

#[test]
fn one_frame_per_fix_echoing_its_time_and_duplicates_or_old_fixes_refused() {
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    for k in 0..10 {
        let t = 43_200.0 + 0.2 * k as f64;
        let f = epoch(&mut core, t, 1.0, 1.0, 90.0);
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].fix_time_ms, (t * 1000.0).round() as u32);
        assert_eq!(f[0].seq, k);
    }
    assert!(
        epoch(&mut core, 43_200.0 + 1.8, 1.0, 1.0, 90.0).is_empty(),
        "duplicate"
    );
    assert!(
        epoch(&mut core, 43_200.0 + 1.0, 1.0, 1.0, 90.0).is_empty(),
        "out of order"
    );
    assert_eq!(core.counters.duplicate_or_old_fix, 2);
    assert_eq!(epoch(&mut core, 43_200.0 + 2.0, 1.0, 1.0, 90.0).len(), 1);
}

/// A sentence with its checksum and CRLF.
fn sentence(body: &str) -> String {
    let x = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{x:02X}\r\n")
}

#[test]
fn real_receivers_sentences_are_taken_by_default_and_counted() {
    // A Septentrio GGA from the shared recordings (ROSA01TUW): 88 characters, RTK-quality
    // digits. Taken by default, counted as longer than NMEA's 82, refused under strict_nmea.
    let long = "$GPGGA,235942.00,4742.4458616,N,01617.9735217,E,2,20,0.8,623.5201,M,43.2110,M,2.2,0123*40\r\n";
    assert!(long.len() > 82);
    // The receiver is in Austria: the default site (NESTOR, off Greece) refuses it as 1 400 km
    // away; the site where it is takes it.
    let vienna = protocol::Site {
        lat_deg: 47.707,
        lon_deg: 16.300,
        ..Default::default()
    };
    let mut at_nestor = ControlLoop::new(ControllerConfig::default()).unwrap();
    at_nestor.on_bytes(Input::Position, write_hdt("GP", 10.0).as_bytes(), 0.0);
    at_nestor.on_bytes(Input::Position, long.as_bytes(), 0.0);
    assert_eq!(
        (at_nestor.counters.fixes, at_nestor.counters.outside_site),
        (0, 1)
    );
    let feed = |mut cfg: ControllerConfig| {
        cfg.site = vienna;
        let mut core = ControlLoop::new(cfg).unwrap();
        core.on_bytes(Input::Position, write_hdt("GP", 10.0).as_bytes(), 0.0);
        core.on_bytes(Input::Position, long.as_bytes(), 0.0);
        core.counters
    };
    let c = feed(ControllerConfig::default());
    assert_eq!((c.fixes, c.longer_than_82, c.too_long), (1, 1, 0));
    let strict = ControllerConfig {
        strict_nmea: true,
        ..Default::default()
    };
    let c = feed(strict);
    assert_eq!((c.fixes, c.too_long), (0, 1));
    // Dead reckoning (6), manual (7) and simulator (8) fixes are not steered by.
    for (q, fixes) in [(1, 1), (4, 1), (5, 1), (6, 0), (7, 0), (8, 0)] {
        let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
        core.on_bytes(Input::Position, write_hdt("GP", 10.0).as_bytes(), 0.0);
        let gga = sentence(&format!(
            "GPGGA,120000.00,3637.2000,N,02134.8000,E,{q},10,0.9,0.0,M,0.0,M,,"
        ));
        core.on_bytes(Input::Position, gga.as_bytes(), 0.0);
        assert_eq!(core.counters.fixes, fixes, "quality {q}");
        assert_eq!(core.counters.refused_quality, 1 - fixes, "quality {q}");
    }
    // A fix before any heading is counted as that, not as "no fix".
    let mut core = ControlLoop::new(ControllerConfig {
        site: vienna,
        ..Default::default()
    })
    .unwrap();
    core.on_bytes(Input::Position, long.as_bytes(), 0.0);
    assert_eq!((core.counters.no_heading, core.counters.no_fix), (1, 0));
}

#[test]
fn midnight_rollover_is_not_out_of_order() {
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    assert_eq!(epoch(&mut core, 86_399.8, 0.0, 0.0, 90.0).len(), 1);
    assert_eq!(epoch(&mut core, 0.0, 0.0, 0.0, 90.0).len(), 1);
    assert_eq!(core.counters.gaps, 0, "0.2 s across midnight is no gap");
}

#[test]
fn heading_across_359_to_0_gives_no_rate_spike() {
    // Heading noise straddling north (the paper's target ψ = 0° is east here; the same holds
    // for any heading crossing the wrap): the ψ rate is exactly what the same noise gives
    // away from the wrap, with every estimator. A wrap bug would show as ~2π / 0.2 s.
    use controller::config::EstimatorKind;
    for kind in [
        EstimatorKind::None,
        EstimatorKind::Butterworth,
        EstimatorKind::Kalman,
    ] {
        let mut cfg = ControllerConfig::default();
        cfg.estimator.kind = kind;
        // Each targets the heading it sits at, so both laws ask the same of the jets (the
        // Kalman filter's input) and only the wrap differs.
        let mut away = ControlLoop::new(cfg.clone()).unwrap();
        cfg.target.psi_deg = 90.0;
        let mut across = ControlLoop::new(cfg).unwrap();
        let mut worst: f64 = 0.0;
        for k in 0..2000 {
            let d = if k % 2 == 0 { -0.2 } else { 0.2 } + 0.001 * k as f64 % 0.1;
            let t = 43_200.0 + 0.2 * k as f64;
            epoch(&mut across, t, 0.0, 0.0, (360.0 + d) % 360.0);
            epoch(&mut away, t, 0.0, 0.0, 90.0 + d);
            let (a, b) = (across.last_record.unwrap(), away.last_record.unwrap());
            assert!(
                (a.rate.z - b.rate.z).abs() < 1e-9 + 1e-6 * b.rate.z.abs(),
                "{kind:?} fix {k}: ψ rate {} across north, {} away from it",
                a.rate.z,
                b.rate.z
            );
            worst = worst.max(a.rate.z.abs());
        }
        assert!(worst < 0.1, "{kind:?}: ψ rate spiked to {worst} rad/s");
        let psi = across.last_record.unwrap().filtered.z;
        assert!(
            (platform::wrap_pi(psi - std::f64::consts::FRAC_PI_2)).abs() < 0.01,
            "ψ = {psi}"
        );
    }
}

#[test]
fn corrupted_and_hostile_sentences_are_counted_not_fatal() {
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    let good = gga(43_200.0, 0.0, 0.0);
    let mut bad = good.clone().into_bytes();
    bad[20] ^= 0x01;
    core.on_bytes(Input::Position, write_hdt("GP", 10.0).as_bytes(), 0.0);
    core.on_bytes(Input::Position, &bad, 0.0);
    core.on_bytes(Input::Position, b"$GPGGA,1,2,3*00\r\n", 0.0);
    let bad_time =
        protocol::nmea::sentence("GPGGA,996099,3637.2,N,02134.8,E,1,08,1.0,0.0,M,0.0,M,,");
    core.on_bytes(Input::Position, bad_time.as_bytes(), 0.0);
    core.on_bytes(
        Input::Position,
        format!("$GPGGA,{}*00\r\n", "9".repeat(100)).as_bytes(),
        0.0,
    );
    assert_eq!(core.counters.bad_checksum, 2);
    assert_eq!((core.counters.too_long, core.counters.malformed), (1, 1));
    assert!(frames(&mut core).is_empty());
    core.on_bytes(Input::Position, good.as_bytes(), 0.1);
    assert_eq!(
        frames(&mut core).len(),
        1,
        "a good fix after garbage is answered"
    );
}

#[test]
fn no_fix_for_longer_than_fix_timeout_gives_idle_and_held_azimuths_then_a_bumpless_return() {
    // Fixes frozen at one place whatever the jets do: a world only the model-free estimators
    // can be bumpless in (the Kalman filter rightly predicts a drift while the jets idle; its
    // return is tested against the plant in hil-bridge/tests/bridge.rs).
    let mut cfg = ControllerConfig::default();
    cfg.estimator.kind = controller::config::EstimatorKind::Butterworth;
    let mut core = ControlLoop::new(cfg).unwrap();
    let mut last = None;
    for k in 0..300 {
        let t = 43_200.0 + 0.2 * k as f64;
        last = epoch(&mut core, t, 3.0, -2.0, 80.0).pop();
        core.on_tick(t - 43_000.0);
    }
    let last = last.unwrap();
    assert!(core.safe_state().is_none());
    // Fixes stop; the watchdog ticks on.
    let t_stop = 43_200.0 + 0.2 * 299.0 - 43_000.0;
    core.on_tick(t_stop + 1.9);
    assert!(core.safe_state().is_none() && frames(&mut core).is_empty());
    core.on_tick(t_stop + 2.1);
    assert!(core.safe_state().is_some());
    let safe = frames(&mut core);
    assert_eq!(safe.len(), 1);
    let idle = core.allocator().idle_thrust_n;
    assert_eq!(safe[0].thrust_n, [idle; 3]);
    assert_eq!(safe[0].azimuth_rad, last.azimuth_rad, "azimuths held");
    assert_eq!(safe[0].flags & protocol::frame::FLAG_SAFE_STATE, 1);
    // Fixes return 5 s later at the same place: control resumes close to where it was.
    let t_back = 43_200.0 + 0.2 * 299.0 + 5.0;
    let back = epoch(&mut core, t_back, 3.0, -2.0, 80.0);
    assert!(core.safe_state().is_none() && back.len() == 1);
    for i in 0..3 {
        let rel = (back[0].thrust_n[i] - last.thrust_n[i]).abs() / last.thrust_n[i];
        assert!(
            rel < 0.05,
            "jet {i}: {} after vs {} before",
            back[0].thrust_n[i],
            last.thrust_n[i]
        );
    }
    assert_eq!(core.counters.gaps, 1);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]
    #[test]
    fn arbitrary_bytes_never_panic_and_memory_stays_bounded(chunks in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..600), 0..20)) {
        let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
        for (i, c) in chunks.iter().enumerate() {
            core.on_bytes(Input::Position, c, i as f64);
            core.on_bytes(Input::Heading, c, i as f64);
            core.on_tick(i as f64);
            prop_assert!(core.take_output().len() < 4096);
        }
    }

    #[test]
    fn sentence_like_noise_never_panics(s in "\\$[A-Z]{2}(GGA|RMC|HDT|THS),[0-9.,NSEWAVT-]{0,90}\\*[0-9A-F]{2}\r\n") {
        let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
        core.on_bytes(Input::Position, s.as_bytes(), 0.0);
        core.on_tick(10.0);
    }
}

#[test]
fn the_antenna_lever_arm_is_taken_back_to_the_cm() {
    // The antenna 12 m forward and 4 m to starboard (−y_b) of G; the platform at (3, −2)
    // heading ψ = 30° (NMEA 60°). The controller must measure G, not the antenna.
    let mut cfg = ControllerConfig::default();
    cfg.antenna.x_m = 12.0;
    cfg.antenna.y_m = -4.0;
    let mut core = ControlLoop::new(cfg).unwrap();
    let psi = 30f64.to_radians();
    let (s, c) = psi.sin_cos();
    let (gx, gy) = (3.0, -2.0);
    let (ax, ay) = (gx + c * 12.0 + s * 4.0, gy + s * 12.0 - c * 4.0);
    epoch(&mut core, 43_200.0, ax, ay, 60.0);
    let m = core.last_record.unwrap().measured;
    assert!(
        (m.x - gx).abs() < 0.01 && (m.y - gy).abs() < 0.01,
        "measured {m}, CM at ({gx}, {gy})"
    );
    assert!((m.z - psi).abs() < 1e-4);
}

#[test]
fn a_heading_is_judged_by_the_fixes_own_times_as_well_as_the_wall_clock() {
    // A log replayed as fast as it can be read: one HDT, then 3 s of fixes within the same
    // millisecond of wall clock. Those more than fix_timeout_s (2 s) of receiver time after
    // the heading are refused as having none.
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    core.on_bytes(Input::Position, write_hdt("GP", 90.0).as_bytes(), 0.0);
    let mut frames_out = 0;
    for k in 0..=12 {
        let t = 43_200.0 + 0.25 * k as f64;
        core.on_bytes(Input::Position, gga(t, 0.0, 0.0).as_bytes(), 0.001);
        frames_out += frames(&mut core).len();
    }
    assert_eq!((core.counters.fixes, frames_out), (9, 9), "0 … 2.0 s");
    assert_eq!(core.counters.no_heading, 4, "2.25 … 3.0 s");
    // A fresh heading brings the fixes back, stamped with the receivers' latest time.
    core.on_bytes(Input::Position, write_hdt("GP", 90.0).as_bytes(), 0.002);
    core.on_bytes(Input::Position, gga(43_203.25, 0.0, 0.0).as_bytes(), 0.002);
    assert_eq!(core.counters.fixes, 10);
    // Across midnight the age is the short way round.
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    assert_eq!(epoch(&mut core, 86_399.8, 0.0, 0.0, 90.0).len(), 1);
    core.on_bytes(Input::Position, gga(0.4, 0.0, 0.0).as_bytes(), 43_000.0);
    assert_eq!(core.counters.fixes, 2);
}

#[test]
fn rmc_modes_are_judged_by_the_accepted_qualities() {
    use controller::config::PositionSentence;
    for (mode, fixes) in [
        ("A", 1),
        ("D", 1),
        ("R", 1),
        ("F", 1),
        ("E", 0),
        ("S", 0),
        ("M", 0),
    ] {
        let mut core = ControlLoop::new(ControllerConfig {
            position_sentence: PositionSentence::Rmc,
            ..Default::default()
        })
        .unwrap();
        core.on_bytes(Input::Position, write_hdt("GP", 10.0).as_bytes(), 0.0);
        let rmc = sentence(&format!(
            "GPRMC,120000.00,A,3637.2000,N,02134.8000,E,0.1,0.0,010626,,,{mode}"
        ));
        core.on_bytes(Input::Position, rmc.as_bytes(), 0.0);
        assert_eq!(core.counters.fixes, fixes, "mode {mode}");
        assert_eq!(core.counters.refused_quality, 1 - fixes, "mode {mode}");
    }
}

#[test]
fn the_counters_read_as_one_line_with_only_what_happened() {
    let c = controller::Counters {
        fixes: 3,
        frames: 4,
        bad_checksum: 2,
        no_heading: 1,
        ..Default::default()
    };
    assert_eq!(
        c.human(),
        "3 fixes answered with 4 frames (0 safe-state entries); bad_checksum 2, no_heading 1"
    );
}

/// Feeds a GGA alone (no heading) at `t`, wall clock `now`.
fn gga_at(core: &mut ControlLoop, t: f64, x: f64, y: f64, now: f64) -> usize {
    core.on_bytes(Input::Position, gga(t, x, y).as_bytes(), now);
    frames(core).len()
}

#[test]
fn one_future_dated_gga_is_refused_and_a_real_time_jump_is_believed_after_five() {
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    for k in 0..10 {
        let t = 43_200.0 + 0.2 * k as f64;
        assert_eq!(epoch(&mut core, t, 1.0, 1.0, 90.0).len(), 1);
    }
    // One sentence an hour ahead (a spoofer, a receiver glitch): refused, nothing else lost.
    assert_eq!(gga_at(&mut core, 46_802.0, 1.0, 1.0, 202.0), 0);
    for k in 10..20 {
        let t = 43_200.0 + 0.2 * k as f64;
        assert_eq!(
            epoch(&mut core, t, 1.0, 1.0, 90.0).len(),
            1,
            "fix {k} after the lie"
        );
    }
    assert_eq!((core.counters.future_fix, core.counters.resyncs), (1, 0));
    // The receiver's clock really jumps by an hour (the wall clock does not): five refused,
    // then believed.
    let mut answered = vec![];
    for k in 20..30 {
        let t = 43_200.0 + 3_600.0 + 0.2 * k as f64;
        let mut s = write_hdt("GP", 90.0);
        s.push_str(&gga(t, 1.0, 1.0));
        core.on_bytes(Input::Position, s.as_bytes(), 200.0 + 0.2 * k as f64);
        answered.push(frames(&mut core).len());
    }
    assert_eq!(
        answered,
        [0, 0, 0, 0, 1, 1, 1, 1, 1, 1],
        "{:?}",
        core.counters
    );
    assert_eq!(
        (core.counters.future_fix, core.counters.resyncs),
        (5, 1),
        "{:?}",
        core.counters
    );
}

#[test]
fn a_lying_first_fix_cannot_lock_out_the_real_ones() {
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    core.on_bytes(Input::Position, write_hdt("GP", 90.0).as_bytes(), 0.0);
    // The first fix of the run is a day-old replay... then the real ones, "older".
    assert_eq!(gga_at(&mut core, 80_000.0, 1.0, 1.0, 0.0), 1);
    let answered: Vec<usize> = (0..8)
        .map(|k| epoch(&mut core, 43_200.0 + 0.2 * k as f64, 1.0, 1.0, 90.0).len())
        .collect();
    assert_eq!(answered, [0, 0, 0, 0, 1, 1, 1, 1]);
    assert_eq!(
        (core.counters.duplicate_or_old_fix, core.counters.resyncs),
        (4, 1)
    );
    // A frozen receiver repeating one sentence is never believed as a new time base.
    for _ in 0..20 {
        gga_at(&mut core, 43_201.4, 1.0, 1.0, 1.0);
    }
    assert_eq!(core.counters.resyncs, 1);
}

#[test]
fn a_fix_far_from_the_prediction_or_off_the_site_is_refused() {
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    let mut k = 0;
    let mut next = |core: &mut ControlLoop, x: f64, y: f64| {
        let t = 43_200.0 + 0.2 * k as f64;
        k += 1;
        epoch(core, t, x, y, 90.0).len()
    };
    for _ in 0..20 {
        assert_eq!(next(&mut core, 2.0, -1.0), 1);
    }
    // One GGA 1 km off: refused; the next good one is answered.
    assert_eq!(next(&mut core, 1002.0, -1.0), 0);
    assert_eq!(next(&mut core, 2.0, -1.0), 1);
    assert_eq!(core.counters.implausible_position, 1);
    // A fix at 90° N (5 900 km away): refused before anything else.
    let pole = write_gga(
        "GP",
        &GgaFields {
            time: TimeOfDay(43_300.0),
            lat_deg: 90.0,
            lon_deg: 0.0,
            quality: 1,
            satellites: 10,
            hdop: 0.9,
            altitude_m: 0.0,
            geoid_separation_m: 0.0,
        },
    );
    core.on_bytes(Input::Position, pole.as_bytes(), 300.0);
    assert_eq!(core.counters.outside_site, 1);
    // The platform really is 40 m away (fixes were lost while it drifted): believed after five.
    let answered: Vec<usize> = (0..7).map(|_| next(&mut core, 42.0, -1.0)).collect();
    assert_eq!(answered, [0, 0, 0, 0, 1, 1, 1]);
    assert_eq!(
        (core.counters.implausible_position, core.counters.resyncs),
        (5, 1)
    );
    let r = core.last_record.unwrap();
    assert!(
        (r.filtered.x - 42.0).abs() < 1.0,
        "the estimator restarted there: {r:?}"
    );
}

#[test]
fn a_180_degree_heading_flip_is_refused_and_carries_no_two_pi() {
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    let mut psi = vec![];
    for k in 0..40 {
        let t = 43_200.0 + 0.2 * k as f64;
        // HDT 90° is ψ = 0; once, at k = 20, the dual-antenna ambiguity says 270°.
        let h = if k == 20 { 270.0 } else { 90.0 };
        epoch(&mut core, t, 0.0, 0.0, h);
        psi.push(core.last_record.unwrap().measured.z);
    }
    assert_eq!(core.counters.implausible_heading, 1);
    assert!(
        psi.iter().all(|p| p.abs() < 1e-9),
        "no flip, no 2π: {psi:?}"
    );
    // The heading really is the other way now (antennas swapped): re-anchored after five.
    for k in 40..50 {
        epoch(&mut core, 43_200.0 + 0.2 * k as f64, 0.0, 0.0, 270.0);
    }
    assert_eq!(
        (core.counters.implausible_heading, core.counters.resyncs),
        (5, 1)
    );
    let z = core.last_record.unwrap().measured.z;
    assert!((z.abs() - std::f64::consts::PI).abs() < 1e-9, "{z}");
}

#[test]
fn every_line_fix_and_command_of_one_big_read_is_an_event_in_order() {
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    // Nothing is kept unless asked for.
    epoch(&mut core, 43_199.8, 0.0, 0.0, 90.0);
    let mut events = Vec::new();
    core.drain_events_into(&mut events);
    assert!(events.is_empty());
    core.keep_events();
    // 20 epochs in one read (a replay at rate=0), with a GSV between them.
    let mut read = String::new();
    for k in 0..20 {
        read.push_str(&write_hdt("GP", 90.0));
        read.push_str(&gga(43_200.0 + 0.2 * f64::from(k), 0.5, 0.5));
        read.push_str(&sentence("GPGSV,1,1,00"));
    }
    let before = core.counters;
    core.on_bytes(Input::Position, read.as_bytes(), 300.0);
    let sent = frames(&mut core);
    core.drain_events_into(&mut events);
    let c = core.counters;
    assert_eq!((c.fixes - before.fixes, sent.len()), (20, 20));
    let (mut lines, mut fixes, mut commands) = (0, 0, 0);
    for (k, e) in events.iter().enumerate() {
        match e {
            controller::Event::Received { text, time, .. } => {
                lines += 1;
                assert_eq!(time.is_some(), text.contains("GGA"), "{text}");
            }
            controller::Event::Fix {
                time_of_day_s,
                record,
                ..
            } => {
                // Right after the GGA that made it, at its time.
                let controller::Event::Received { time: Some(t), .. } = &events[k - 1] else {
                    panic!("{:?}", events[k - 1])
                };
                assert_eq!(t.time_of_day_s, *time_of_day_s);
                assert_eq!(*time_of_day_s, 43_200.0 + 0.2 * f64::from(fixes));
                assert!((record.fix_time_s - time_of_day_s).abs() < 1e-9);
                fixes += 1;
            }
            controller::Event::Command {
                frame,
                wire,
                time_of_day_s,
                ..
            } => {
                // Right after its fix, its wire bytes the frame's own.
                assert!(matches!(events[k - 1], controller::Event::Fix { .. }));
                assert_eq!(*frame, sent[commands]);
                assert_eq!(*wire, frame.encode());
                assert_eq!(
                    time_of_day_s.map(|t| (t * 1000.0).round() as u32),
                    Some(frame.fix_time_ms)
                );
                commands += 1;
            }
            // An alarm's sentence: after the read's fixes and commands.
            controller::Event::Alert { .. } => {}
        }
    }
    assert_eq!((lines, fixes, commands), (60, 20, 20));
    assert_eq!(c.sentences - before.sentences, 60);
    // The safe state's command, when fixes stop, is one too, answering no fix.
    core.on_tick(303.0);
    core.drain_events_into(&mut events);
    // (Then the alarms it raises: loss of position, heading lost.)
    assert!(matches!(
        events
            .iter()
            .rev()
            .find(|e| !matches!(e, controller::Event::Alert { .. })),
        Some(controller::Event::Command {
            time_of_day_s: None,
            ..
        })
    ));
    assert_eq!(core.counters.log_events_dropped, 0);
}

#[test]
fn events_not_drained_are_held_up_to_max_events_and_counted_past_it() {
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    core.keep_events();
    let hdt = write_hdt("GP", 90.0);
    let n = controller::control_loop::MAX_EVENTS + 10;
    for _ in 0..n {
        core.on_bytes(Input::Position, hdt.as_bytes(), 0.0);
    }
    let mut events = Vec::new();
    core.drain_events_into(&mut events);
    assert_eq!(events.len(), controller::control_loop::MAX_EVENTS);
    assert_eq!(core.counters.log_events_dropped, 10);
    // Drained, the queue takes events again; what steers was never held up.
    core.on_bytes(Input::Position, hdt.as_bytes(), 0.0);
    events.clear();
    core.drain_events_into(&mut events);
    assert_eq!(events.len(), 1);
    assert_eq!(core.counters.headings, n as u64 + 1);
}

/// gpsd's ATT then TPV for time of day `t` on `date` (YYYY-MM-DD), at (1, 1) m.
fn gpsd_epoch(core: &mut ControlLoop, date: &str, t: f64, now: f64) -> usize {
    let site = ControllerConfig::default().site;
    let (lat, lon, _) = LocalFrame::new(site.lat_deg, site.lon_deg, 0.0).to_geodetic(1.0, 1.0, 0.0);
    let (h, m, s) = ((t / 3600.0) as u32, ((t % 3600.0) / 60.0) as u32, t % 60.0);
    let read = format!(
        "{{\"class\":\"ATT\",\"device\":\"/dev/ttyS0\",\"heading\":90.0,\"mag_st\":\"T\"}}\n\
         {{\"class\":\"TPV\",\"device\":\"/dev/ttyS0\",\"mode\":3,\
         \"time\":\"{date}T{h:02}:{m:02}:{s:06.3}Z\",\"lat\":{lat:.9},\"lon\":{lon:.9}}}\n"
    );
    core.on_gpsd_bytes(Input::Position, read.as_bytes(), now);
    frames(core).len()
}

#[test]
fn a_date_is_judged_as_the_time_of_day_is() {
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    let mut now = 0.0;
    let mut step = |core: &mut ControlLoop, date: &str, t: f64| {
        now += 0.2;
        gpsd_epoch(core, date, t, now)
    };
    for k in 0..10 {
        assert_eq!(
            step(&mut core, "2026-06-01", 43_200.0 + 0.2 * f64::from(k)),
            1
        );
    }
    // The time of day goes on, the date is a GPS week rollover (1024 weeks back), once: old.
    assert_eq!(step(&mut core, "2006-10-16", 43_202.0), 0);
    assert_eq!(core.counters.duplicate_or_old_fix, 1, "{:?}", core.counters);
    // A day ahead, the time of day right: a future fix.
    assert_eq!(step(&mut core, "2026-06-02", 43_202.2), 0);
    assert_eq!(core.counters.future_fix, 1, "{:?}", core.counters);
    // The real receiver goes on, believed, and across midnight its date turns with the time.
    assert_eq!(step(&mut core, "2026-06-01", 43_202.4), 1);
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    let mut now = 0.0;
    let answered: Vec<usize> = (0..10)
        .map(|k| {
            now += 0.2;
            let t = 86_399.2 + 0.2 * f64::from(k);
            let (date, t) = if t >= 86_400.0 {
                ("2026-06-02", t - 86_400.0)
            } else {
                ("2026-06-01", t)
            };
            gpsd_epoch(&mut core, date, t, now)
        })
        .collect();
    assert_eq!(answered, [1; 10], "{:?}", core.counters);
    // A receiver whose date really was wrong (a cold start's 1980) is believed once its new
    // date has held for a second of agreeing fixes, as a clock jump is.
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    let mut now = 0.0;
    for k in 0..5 {
        now += 0.2;
        assert_eq!(
            gpsd_epoch(&mut core, "1980-01-06", 43_200.0 + 0.2 * f64::from(k), now),
            1
        );
    }
    let answered: Vec<usize> = (5..12)
        .map(|k| {
            now += 0.2;
            gpsd_epoch(&mut core, "2026-06-01", 43_200.0 + 0.2 * f64::from(k), now)
        })
        .collect();
    assert_eq!(answered, [0, 0, 0, 0, 1, 1, 1], "{:?}", core.counters);
    assert_eq!((core.counters.future_fix, core.counters.resyncs), (4, 1));
}

#[test]
fn a_frozen_heading_raises_its_alarm_after_5_s_of_fixes_and_a_moving_one_clears_it() {
    use controller::control_loop::AlarmId;
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    core.keep_alerts();
    // On station, the heading moving by the recorded noise's thousandths of a degree.
    let mut t = 43_200.0;
    for k in 0..50 {
        let noise = if k % 2 == 0 { 0.0 } else { 0.003 };
        epoch(&mut core, t, 0.0, 0.0, 90.0 + noise);
        core.on_tick(t - 43_000.0);
        t += 0.2;
    }
    assert!(!core.alarm_active(AlarmId::HeadingFrozen));
    // The same HDT text from now on while the fixes advance.
    let frozen_at = t;
    while !core.alarm_active(AlarmId::HeadingFrozen) {
        epoch(&mut core, t, 0.0, 0.0, 90.25);
        core.on_tick(t - 43_000.0);
        t += 0.2;
        assert!(t < frozen_at + 10.0, "never raised");
    }
    let after = t - 0.2 - frozen_at;
    assert!((after - 5.0).abs() < 0.21, "raised after {after} s");
    let mut alerts = Vec::new();
    core.drain_alerts_into(&mut alerts);
    let text = String::from_utf8(alerts).unwrap();
    assert!(text.contains(",302,A,V,DP heading frozen"), "{text}");
    assert_eq!(core.counters.alarms.get(AlarmId::HeadingFrozen).times, 1);
    epoch(&mut core, t, 0.0, 0.0, 90.251);
    assert!(!core.alarm_active(AlarmId::HeadingFrozen));
}
