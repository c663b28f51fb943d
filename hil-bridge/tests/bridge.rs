//! The bridge's GPS path: injected offsets equal the recording's, its spread matches the
//! recording's, corrupted sentences never become fixes, a dropout longer than the
//! controller's fix_timeout drives it to its safe state and back, and hostile bytes are safe.

use std::path::PathBuf;

use controller::{ControlLoop, ControllerConfig, Input};
use hil_bridge::faults::FaultConfig;
use hil_bridge::noise_injector::NoiseInjector;
use hil_bridge::pipeline::GpsPath;
use hil_bridge::process::build_injector;
use hil_bridge::recorded_noise::{RecordedNoise, horizontal_std};
use plant::gps::GpsEmulator;
use plant::{PlantRun, Scenario};
use protocol::nmea::{LineFramer, Sentence, parse_sentence};
use protocol::{FrameDecoder, LocalFrame};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures")
        .join(name)
}

fn scenario() -> Scenario {
    Scenario::load(&fixture("scenarios/paper-fig14.toml")).unwrap()
}

/// Parses a chunk: (GGA lat, lon) and HDT heading, if present.
fn read(chunk: &[u8]) -> (Option<(f64, f64)>, Option<f64>) {
    let (mut pos, mut head) = (None, None);
    LineFramer::new().push(chunk, |l| match parse_sentence(l) {
        Ok(Sentence::Gga { gga, .. }) => pos = Some((gga.lat_deg.unwrap(), gga.lon_deg.unwrap())),
        Ok(Sentence::Hdt { heading, .. }) => head = heading.heading_deg,
        _ => {}
    });
    (pos, head)
}

#[test]
fn offsets_equal_the_recordings_and_the_spread_matches_it() {
    let noise = fixture("gps-noise/gpsd_ublox-zed-f9p_hpg1.11.log");
    let rec = RecordedNoise::load(&noise).unwrap();
    let series = rec.position.clone().unwrap();
    let (injector, summary) =
        build_injector(Some(&noise), None, 1.0, 3, &FaultConfig::default()).unwrap();
    assert!(
        summary
            .heading_source
            .as_deref()
            .unwrap()
            .ends_with("bosch_nmea_navsat_driver_trimble.log"),
        "F9P has no heading: the fallback is used"
    );
    let mut path = GpsPath::new(injector, &FaultConfig::default(), 3);
    // One full ping-pong period of the 654 s record, at 5 Hz, platform held still.
    let n = (2.0 * series.duration() * 5.0) as usize;
    let mut s = scenario();
    s.duration_s = n as f64 * 0.2 + 1.0;
    let mut run = PlantRun::new(&s, None).unwrap();
    let local = LocalFrame::new(s.site.lat_deg, s.site.lon_deg, 0.0);
    let (mut e, mut nn) = (vec![], vec![]);
    let mut chunks = vec![];
    for k in 0..n {
        let ep = run.next_fix().unwrap().expect("a fix within the scenario");
        run.on_command_bytes(&[]);
        chunks.clear();
        path.on_input(&GpsEmulator::combined(&ep), &mut chunks);
        assert_eq!(chunks.len(), 1);
        let (pos, head) = read(&chunks[0]);
        let (lat, lon) = pos.unwrap();
        let [x, y, _] = local.to_local(lat, lon, 0.0);
        let [x0, y0, _] = local.to_local(ep.lat_deg, ep.lon_deg, 0.0);
        let want = path.injector.position_offset(0.2 * k as f64);
        assert!(
            (x - x0 - want.east).abs() < 0.005 && (y - y0 - want.north).abs() < 0.005,
            "k={k}: offset {},{} vs {want:?}",
            x - x0,
            y - y0
        );
        // HDT precedes GGA in an epoch, so it carries the heading noise of the previous fix's time.
        let dh = (head.unwrap() - ep.heading_deg + 540.0).rem_euclid(360.0) - 180.0;
        let want_h = path
            .injector
            .heading_offset(if k == 0 { 0.0 } else { 0.2 * (k - 1) as f64 });
        assert!(
            (dh - want_h).abs() < 0.0011,
            "k={k}: heading offset {dh} vs {want_h}"
        );
        e.push(x - x0);
        nn.push(y - y0);
    }
    let m = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (me, mn) = (m(&e), m(&nn));
    let std = (e
        .iter()
        .zip(&nn)
        .map(|(a, b)| (a - me).powi(2) + (b - mn).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    let rec_std = horizontal_std(&series);
    assert!(
        (std / rec_std - 1.0).abs() < 0.05,
        "injected σ {std:.3} m vs recording σ {rec_std:.3} m"
    );
    assert!(
        (1.2..1.6).contains(&rec_std),
        "the F9P record's spread (README: 1.42 m), got {rec_std}"
    );
}

#[test]
fn the_loop_has_no_jump() {
    let rec = RecordedNoise::load(&fixture("gps-noise/gpsd_ublox-zed-f9p_hpg1.11.log")).unwrap();
    let s = rec.position.unwrap();
    let d = s.duration();
    for t in [d - 0.1, 2.0 * d - 0.1] {
        let (a, b) = (s.at(0.0, t), s.at(0.0, t + 0.2));
        assert!(
            (a.east - b.east).hypot(a.north - b.north) < 0.2,
            "step at the loop point t={t}: {a:?} → {b:?}"
        );
    }
}

/// NMEA's XOR checksum misses two flips of the same bit in one sentence, and a flipped case
/// of a hex letter in the checksum (4F/4f) is the same checksum; so the test is that every
/// intact GGA becomes a fix and every fix the controller accepts is the true position.
#[test]
fn corrupted_sentences_never_become_wrong_fixes_and_intact_ones_all_become_fixes() {
    let faults = FaultConfig {
        corrupt_byte_rate: 0.002,
        ..Default::default()
    };
    let mk = |f: &FaultConfig| GpsPath::new(NoiseInjector::none(), f, 9);
    let (mut corrupted, mut clean) = (mk(&faults), mk(&FaultConfig::default()));
    let s = scenario();
    let mut run = PlantRun::new(&s, None).unwrap();
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    let (mut a, mut b) = (vec![], vec![]);
    let mut intact_gga = 0;
    for k in 0..3000 {
        let ep = run.next_fix().unwrap().expect("a fix within the scenario");
        run.on_command_bytes(&[]);
        let bytes = GpsEmulator::combined(&ep);
        a.clear();
        b.clear();
        corrupted.on_input(&bytes, &mut a);
        clean.on_input(&bytes, &mut b);
        let mut want = vec![];
        LineFramer::new().push(&b[0], |l| want.push(l.to_vec()));
        LineFramer::new().push(&a[0], |l| {
            if l.windows(3).any(|w| w == b"GGA") && want.iter().any(|w| w == l) {
                intact_gga += 1;
            }
        });
        let before = core.counters.fixes;
        core.on_bytes(Input::Position, &a[0], 0.2 * k as f64);
        if core.counters.fixes > before {
            let m = core.last_record.unwrap().measured;
            let p = run.plant().state().pose;
            assert!(
                (m.x - p.x).abs() < 0.01 && (m.y - p.y).abs() < 0.01,
                "k={k}: accepted fix at {m} is not the truth {p}"
            );
        }
    }
    let c = core.counters;
    assert!(
        corrupted.counters.lines_corrupted > 50,
        "{:?}",
        corrupted.counters
    );
    assert!(
        c.fixes >= intact_gga && c.fixes <= intact_gga + 5,
        "{} fixes for {intact_gga} intact GGAs",
        c.fixes
    );
    assert!(c.bad_checksum > 20, "refusals counted: {c:?}");
}

#[test]
fn a_dropout_longer_than_fix_timeout_gives_the_safe_state_and_control_comes_back() {
    let faults = FaultConfig {
        dropout_windows: vec![[60.0, 65.0]],
        ..Default::default()
    };
    let mut path = GpsPath::new(NoiseInjector::none(), &faults, 1);
    let s = scenario();
    let mut run = PlantRun::new(&s, None).unwrap();
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    let idle = core.allocator().idle_thrust_n;
    let mut chunks = vec![];
    let (mut safe_frames, mut entered_at, mut left_at) = (0, None, None);
    for k in 0..600 {
        let t = 0.2 * k as f64;
        let ep = run.next_fix().unwrap().expect("a fix within the scenario");
        chunks.clear();
        path.on_input(&GpsEmulator::combined(&ep), &mut chunks);
        for c in &chunks {
            core.on_bytes(Input::Position, c, t);
        }
        core.on_tick(t + 0.1);
        let was_safe = core.safe_state().is_some();
        FrameDecoder::new().push(&core.take_output(), |f| {
            let f = f.unwrap();
            if f.flags & protocol::frame::FLAG_SAFE_STATE != 0 {
                assert_eq!(f.thrust_n, [idle; 3]);
                safe_frames += 1;
            }
            run.on_command_bytes(&f.encode());
        });
        if was_safe && entered_at.is_none() {
            entered_at = Some(t);
        }
        if entered_at.is_some() && left_at.is_none() && !was_safe {
            left_at = Some(t);
        }
    }
    let (entered, left) = (
        entered_at.expect("safe state entered"),
        left_at.expect("and left"),
    );
    // The last fix is at 59.8 s; the watchdog tick 2.1 s later (at 61.9 s) finds it stale.
    assert!(
        (61.7..62.1).contains(&entered),
        "entered at {entered} s: 2 s after the last fix at 59.8 s"
    );
    assert!(
        (64.9..65.3).contains(&left),
        "left at {left} s when fixes returned at 65 s"
    );
    // One idle frame per watchdog tick (5 Hz here) from 61.9 s to 65 s.
    assert!(
        (15..=17).contains(&safe_frames),
        "idle frames while safe: {safe_frames}"
    );
    assert_eq!(core.counters.safe_state_entries, 1);
    assert_eq!(path.counters.epochs_dropped, 25);
}

proptest::proptest! {
    #[test]
    fn hostile_bytes_never_panic_and_output_stays_proportionate(chunks in proptest::collection::vec(proptest::collection::vec(proptest::prelude::any::<u8>(), 0..2000), 0..10)) {
        let faults = FaultConfig { corrupt_byte_rate: 0.01, duplicate_probability: 0.1, reorder_probability: 0.1, dropout_probability: 0.1, ..Default::default() };
        let noise = fixture("gps-noise/gpsd_ublox-zed-f9p_hpg1.11.log");
        let (inj, _) = build_injector(Some(&noise), None, 1.0, 5, &faults).unwrap();
        let mut path = GpsPath::new(inj, &faults, 5);
        let mut out = vec![];
        let mut total_in = 0;
        for c in &chunks {
            total_in += c.len();
            path.on_input(c, &mut out);
        }
        let total_out: usize = out.iter().map(|c| c.len()).sum();
        // Rewriting adds at most a few characters a line, duplication doubles a chunk.
        proptest::prop_assert!(total_out <= 3 * total_in + 64);
    }
}

#[test]
fn load_of_gga_rmc_hdt_at_5_hz_against_9600_baud() {
    // The plant's sentences as sent (HDT, GGA, RMC), 100 epochs: the mean epoch size × 5 Hz
    // against 960 B/s (8N1). Printed for the README; asserted to be the documented 80–90 %.
    let s = scenario();
    let mut run = PlantRun::new(&s, None).unwrap();
    let mut bytes = 0;
    for _ in 0..100 {
        bytes +=
            GpsEmulator::combined(&run.next_fix().unwrap().expect("a fix within the scenario"))
                .len();
        run.on_command_bytes(&[]);
    }
    let load = bytes as f64 / 100.0 * 5.0;
    let fraction = load / 960.0;
    println!(
        "GGA+RMC+HDT at 5 Hz: {load:.0} B/s = {:.0} % of 9600 baud",
        fraction * 100.0
    );
    assert!((0.75..0.95).contains(&fraction), "{fraction}");
    // And a queue bounded at 2 kB under 4800 baud (twice the capacity) drops, never grows.
    let mut q = links::SerialLine::new(4800).with_capacity(2048);
    for k in 0..500 {
        q.send(k as f64 * 0.2, vec![b'x'; (load / 5.0) as usize]);
        while q.pop_due(k as f64 * 0.2).is_some() {}
        assert!(q.queued_bytes() <= 2048);
    }
    assert!(q.dropped_chunks > 100);
}
