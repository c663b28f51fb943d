//! Faults of named sensors on the GPS path, sans-IO: an epoch stream written by `protocol`'s
//! writer (HDT, GGA, RMC at 5 Hz, as the plant sends them, with an MWV and a GNS), passed
//! through the path and parsed back with `protocol`'s parser. Each kind does what it says to
//! its own sensor's sentences only, from its start to its end exactly.

use std::path::PathBuf;

use hil_bridge::faults::FaultConfig;
use hil_bridge::noise_injector::NoiseInjector;
use hil_bridge::pipeline::GpsPath;
use hil_bridge::process::build_injector;
use hil_bridge::sensor_faults::{SensorFaultEntry, SensorNames, SensorTimeline};
use protocol::LocalFrame;
use protocol::nmea::{
    Date, GgaFields, LineFramer, RmcFields, Sentence, TimeOfDay, field, parse_sentence_with_limit,
    sentence, write_gga, write_hdt, write_rmc, write_ths,
};

const EPOCHS: usize = 40;
const T0: f64 = 43_200.0;
const LAT0: f64 = -45.88;
const LON0: f64 = 170.5;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures")
        .join(name)
}

/// Epoch k (t = 0.2 k s): the platform moving north 0.11 m and turning 0.1° an epoch, so a
/// held value is told from a fresh one.
fn epoch(k: usize) -> Vec<u8> {
    let t = T0 + 0.2 * k as f64;
    let (lat, lon) = (LAT0 + 1e-6 * k as f64, LON0 + 1e-6 * k as f64);
    let date = Date {
        year: 2026,
        month: 3,
        day: 1,
    };
    let mut s = String::new();
    s += &write_hdt("GP", 30.0 + 0.1 * k as f64);
    s += &write_ths("GP", 30.0 + 0.1 * k as f64, 'A');
    s += &write_gga("GP", &GgaFields::fix(t, lat, lon));
    s += &write_rmc(
        "GP",
        &RmcFields {
            time: TimeOfDay(t),
            valid: true,
            lat_deg: lat,
            lon_deg: lon,
            sog_kn: 0.0,
            cog_deg: 0.0,
            date,
            mode: 'A',
        },
    );
    s += &sentence("WIMWV,045.0,R,10.0,M,A");
    s += &sentence("GPGNS,120000.00,4552.800000,S,17030.000000,E,AA,10,0.9,0.0,0.0,,,S");
    s.into_bytes()
}

fn entries(toml_text: &str) -> FaultConfig {
    let f: FaultConfig = toml::from_str(toml_text).unwrap();
    f.validate().unwrap();
    f
}

/// What the path sends for each epoch (all its chunks joined; empty when nothing went out).
fn through(faults: &FaultConfig, injector: NoiseInjector) -> (Vec<Vec<u8>>, GpsPath) {
    let sensors = SensorTimeline::for_path(&faults.sensor, &SensorNames::default()).unwrap();
    let mut path = GpsPath::new(injector, faults, 1).with_sensor_faults(sensors);
    let mut out = vec![];
    let epochs = (0..EPOCHS)
        .map(|k| {
            out.clear();
            path.on_input(&epoch(k), &mut out);
            out.concat()
        })
        .collect();
    (epochs, path)
}

fn plain(faults: &str) -> (Vec<Vec<u8>>, GpsPath) {
    through(&entries(faults), NoiseInjector::none())
}

/// The lines of a chunk whose address ends in `kind` (`GGA`, `HDT`…), each checked by the parser.
fn lines_of(chunk: &[u8], kind: &str) -> Vec<Vec<u8>> {
    let mut v = vec![];
    LineFramer::new().push(chunk, |l| {
        parse_sentence_with_limit(l, 128).expect("every line parses, its checksum right");
        if field(l, 0).is_some_and(|a| a.ends_with(kind.as_bytes())) {
            v.push(l.to_vec());
        }
    });
    v
}

fn gga(chunk: &[u8]) -> protocol::nmea::Gga {
    match parse_sentence_with_limit(&lines_of(chunk, "GGA")[0], 128).unwrap() {
        Sentence::Gga { gga, .. } => gga,
        _ => unreachable!(),
    }
}

fn rmc(chunk: &[u8]) -> protocol::nmea::Rmc {
    match parse_sentence_with_limit(&lines_of(chunk, "RMC")[0], 128).unwrap() {
        Sentence::Rmc { rmc, .. } => rmc,
        _ => unreachable!(),
    }
}

fn hdt(chunk: &[u8]) -> Option<f64> {
    match parse_sentence_with_limit(&lines_of(chunk, "HDT")[0], 128).unwrap() {
        Sentence::Hdt { heading, .. } => heading.heading_deg,
        _ => unreachable!(),
    }
}

/// East and north of `b`'s GGA from `a`'s, m.
fn moved(a: &[u8], b: &[u8]) -> (f64, f64) {
    let (ga, gb) = (gga(a), gga(b));
    let [x, y, _] = LocalFrame::new(ga.lat_deg.unwrap(), ga.lon_deg.unwrap(), 0.0).to_local(
        gb.lat_deg.unwrap(),
        gb.lon_deg.unwrap(),
        0.0,
    );
    (x, y)
}

fn t(k: usize) -> f64 {
    0.2 * k as f64
}

#[test]
fn drift_moves_the_position_by_rate_times_time_within_a_millimetre() {
    let (clean, _) = plain("");
    let (drift, path) = plain(
        r#"[[sensor]]
sensor = "gnss1"
kind = "drift"
at_s = 2
for_s = 4
rate_mps = 0.05
direction_deg = 30"#,
    );
    let (s, c) = 30f64.to_radians().sin_cos();
    for k in 0..EPOCHS {
        let since = t(k) - 2.0;
        let (e, n) = moved(&clean[k], &drift[k]);
        if (10..30).contains(&k) {
            assert!(
                (e - 0.05 * since * c).abs() < 1e-3 && (n - 0.05 * since * s).abs() < 1e-3,
                "k={k}: moved {e:.4}, {n:.4}"
            );
        } else {
            assert_eq!(
                drift[k], clean[k],
                "k={k}: outside the window nothing changes"
            );
        }
        // The compass, the wind sensor and the GNS's own fields are another matter.
        assert_eq!(lines_of(&drift[k], "HDT"), lines_of(&clean[k], "HDT"));
        assert_eq!(lines_of(&drift[k], "MWV"), lines_of(&clean[k], "MWV"));
    }
    // Both position sentences of the 20 epochs in [2, 6), bar the first (moved by 0).
    assert_eq!(path.sensors.counters.lines_shifted, 2 * 19);

    let (turning, _) = plain(
        r#"[[sensor]]
sensor = "compass"
kind = "drift"
at_s = 2
rate_dps = 0.5"#,
    );
    for k in 0..EPOCHS {
        let want = 0.5 * (t(k) - 2.0).max(0.0);
        let got = hdt(&turning[k]).unwrap() - hdt(&clean[k]).unwrap();
        assert!(
            (got - want).abs() < 1.5e-3,
            "k={k}: turned {got} not {want}"
        );
        assert_eq!(lines_of(&turning[k], "GGA"), lines_of(&clean[k], "GGA"));
    }
}

#[test]
fn an_offset_starts_and_ends_exactly_on_its_window_the_heading_with_its_epoch() {
    let (clean, _) = plain("");
    let (off, _) = plain(
        r#"[[sensor]]
sensor = "gnss1"
kind = "offset"
at_s = 2
for_s = 1
offset_m = 10
direction_deg = 90

[[sensor]]
sensor = "compass"
kind = "offset"
at_s = 2
for_s = 1
offset_deg = 5"#,
    );
    for k in 0..EPOCHS {
        let inside = (10..15).contains(&k);
        let (e, n) = moved(&clean[k], &off[k]);
        let want_n = if inside { 10.0 } else { 0.0 };
        assert!(
            e.abs() < 1e-3 && (n - want_n).abs() < 1e-3,
            "k={k}: {e:.4}, {n:.4}"
        );
        // The HDT sent before the GGA at t = 2.0 is that epoch's: turned with it.
        let turned = hdt(&off[k]).unwrap() - hdt(&clean[k]).unwrap();
        let want = if inside { 5.0 } else { 0.0 };
        assert!((turned - want).abs() < 1.5e-3, "k={k}: turned {turned}");
        if !inside {
            assert_eq!(off[k], clean[k], "k={k}");
        }
    }
}

#[test]
fn freeze_holds_the_values_bit_for_bit_while_the_times_advance() {
    let (clean, _) = plain("");
    let (frozen, path) = plain(
        r#"[[sensor]]
sensor = "gnss1"
kind = "freeze"
at_s = 2
for_s = 2

[[sensor]]
sensor = "compass"
kind = "freeze"
at_s = 2
for_s = 2"#,
    );
    let fields = |l: &[u8], idx: &[usize]| -> Vec<Vec<u8>> {
        idx.iter().map(|&i| field(l, i).unwrap().to_vec()).collect()
    };
    for k in 0..EPOCHS {
        let (g, c) = (
            &lines_of(&frozen[k], "GGA")[0],
            &lines_of(&clean[k], "GGA")[0],
        );
        let (r, rc) = (
            &lines_of(&frozen[k], "RMC")[0],
            &lines_of(&clean[k], "RMC")[0],
        );
        let h = &lines_of(&frozen[k], "HDT")[0];
        if (10..20).contains(&k) {
            let at_start = &lines_of(&clean[10], "GGA")[0];
            assert_eq!(
                fields(g, &[2, 3, 4, 5, 6, 7, 8, 9]),
                fields(at_start, &[2, 3, 4, 5, 6, 7, 8, 9]),
                "k={k}"
            );
            let rmc_start = &lines_of(&clean[10], "RMC")[0];
            assert_eq!(
                fields(r, &[2, 3, 4, 5, 6]),
                fields(rmc_start, &[2, 3, 4, 5, 6])
            );
            assert_eq!(
                h,
                &lines_of(&clean[10], "HDT")[0],
                "k={k}: the heading of t = 2 s"
            );
            // Times advance as the receiver's clock does.
            assert_eq!(field(g, 1), field(c, 1));
            assert_eq!(fields(r, &[1, 9]), fields(rc, &[1, 9]));
            assert_eq!(gga(&frozen[k]).time, gga(&clean[k]).time);
        } else {
            assert_eq!(frozen[k], clean[k], "k={k}");
        }
    }
    // Frozen: the 9 epochs after the first of the window, GGA, RMC, GNS, HDT and THS each.
    assert_eq!(path.sensors.counters.lines_frozen, 9 * 5);
}

#[test]
fn loss_drops_exactly_the_sensors_sentences_and_not_the_others() {
    let (clean, _) = plain("");
    let (lost, path) = plain(
        r#"[[sensor]]
sensor = "gnss1"
kind = "loss"
at_s = 2
for_s = 1

[[sensor]]
sensor = "compass"
kind = "loss"
at_s = 4
for_s = 0.5

[[sensor]]
sensor = "wind"
kind = "loss"
at_s = 6"#,
    );
    for k in 0..EPOCHS {
        let n = |c: &[u8], kind| lines_of(c, kind).len();
        let gnss_lost = (10..15).contains(&k);
        let compass_lost = (20..23).contains(&k);
        for kind in ["GGA", "RMC", "GNS"] {
            assert_eq!(n(&lost[k], kind), usize::from(!gnss_lost), "k={k} {kind}");
        }
        for kind in ["HDT", "THS"] {
            assert_eq!(
                n(&lost[k], kind),
                usize::from(!compass_lost),
                "k={k} {kind}"
            );
        }
        assert_eq!(n(&lost[k], "MWV"), usize::from(k < 30), "k={k} MWV");
        if !gnss_lost && !compass_lost && k < 30 {
            assert_eq!(lost[k], clean[k]);
        }
    }
    assert_eq!(path.sensors.counters.lines_lost, 5 * 3 + 3 * 2 + 10);
    assert_eq!(path.counters.lines_out, path.counters.lines_in - 31);
}

#[test]
fn a_wrong_talker_and_stated_qualities_are_what_the_parser_reads() {
    let (clean, _) = plain("");
    let (wrong, _) = plain(
        r#"[[sensor]]
sensor = "gnss1"
kind = "talker"
at_s = 2
talker = "GN"

[[sensor]]
sensor = "gnss1"
kind = "quality"
at_s = 4
for_s = 1
quality = 0

[[sensor]]
sensor = "compass"
kind = "quality"
at_s = 4
for_s = 1
quality = 0

[[sensor]]
sensor = "wind"
kind = "quality"
at_s = 4
for_s = 1
quality = 0"#,
    );
    for k in 0..EPOCHS {
        let talkers: Vec<String> = ["GGA", "RMC", "GNS", "HDT"]
            .iter()
            .map(|kind| {
                let l = &lines_of(&wrong[k], kind)[0];
                String::from_utf8(field(l, 0).unwrap()[..2].to_vec()).unwrap()
            })
            .collect();
        let want = if k >= 10 { "GN" } else { "GP" };
        assert_eq!(talkers, [want, want, want, "GP"], "k={k}");
        let g = gga(&wrong[k]);
        let r = rmc(&wrong[k]);
        if (20..25).contains(&k) {
            assert_eq!(g.quality, 0);
            assert!(!g.has_fix());
            assert!(!r.valid);
            assert_eq!(r.quality(), 0, "status V and mode N");
            assert_eq!(hdt(&wrong[k]), None, "an HDT with nothing to say");
            let ths = &lines_of(&wrong[k], "THS")[0];
            assert_eq!(field(ths, 2), Some(&b"V"[..]));
            assert_eq!(field(&lines_of(&wrong[k], "MWV")[0], 5), Some(&b"V"[..]));
            assert_eq!(field(&lines_of(&wrong[k], "GNS")[0], 6), Some(&b"NN"[..]));
        } else {
            assert_eq!(g.quality, 1);
            assert!(r.valid);
            assert_eq!(hdt(&wrong[k]), hdt(&clean[k]));
            // Positions untouched by either.
            let (e, n) = moved(&clean[k], &wrong[k]);
            assert!(e.abs() < 1e-9 && n.abs() < 1e-9);
        }
    }
}

#[test]
fn noise_scales_the_recorded_noise_by_its_factor() {
    let noise = fixture("gps-noise/gpsd_ublox-zed-f9p_hpg1.11.log");
    let injector = || {
        build_injector(Some(&noise), None, 1.0, 3, &FaultConfig::default())
            .unwrap()
            .0
    };
    let (exact, _) = plain("");
    let (noisy, _) = through(&FaultConfig::default(), injector());
    let scaled = |factor: f64| {
        let f = entries(&format!(
            "[[sensor]]\nsensor = \"gnss1\"\nkind = \"noise\"\nat_s = 2\nfactor = {factor}"
        ));
        through(&f, injector()).0
    };
    let (none, doubled) = (scaled(0.0), scaled(2.0));
    let mut spread = 0.0f64;
    for k in 10..EPOCHS {
        let n = moved(&exact[k], &noisy[k]);
        spread = spread.max(n.0.abs() + n.1.abs());
        let z = moved(&exact[k], &none[k]);
        assert!(
            z.0.abs() < 2e-3 && z.1.abs() < 2e-3,
            "k={k}: factor 0 leaves {z:?}"
        );
        let d = moved(&exact[k], &doubled[k]);
        assert!(
            (d.0 - 2.0 * n.0).abs() < 4e-3 && (d.1 - 2.0 * n.1).abs() < 4e-3,
            "k={k}: {d:?} against 2 × {n:?}"
        );
    }
    assert!(spread > 0.01, "the recording moves the fixes ({spread} m)");
    for k in 0..10 {
        assert_eq!(
            none[k], noisy[k],
            "before the fault, the recording's own noise"
        );
    }
}

#[test]
fn other_sensors_entries_leave_the_stream_as_it_was_with_noise_too() {
    let noise = fixture("gps-noise/gpsd_ublox-zed-f9p_hpg1.11.log");
    let injector = || {
        build_injector(Some(&noise), None, 1.0, 3, &FaultConfig::default())
            .unwrap()
            .0
    };
    let (without, _) = through(&FaultConfig::default(), injector());
    // gnss2 and gyro are another path's; a drift of 0 is this path's, and sends its lines
    // through the sensor faults' dating and parsing, which must change nothing.
    let f = entries(
        r#"[[sensor]]
sensor = "gnss2"
kind = "loss"
at_s = 0

[[sensor]]
sensor = "gyro"
kind = "drift"
at_s = 1
rate_dps = 1

[[sensor]]
sensor = "gnss1"
kind = "drift"
at_s = 0
rate_mps = 0

[[sensor]]
sensor = "compass"
kind = "offset"
at_s = 0
offset_deg = 0"#,
    );
    let (with, path) = through(&f, injector());
    assert!(!path.sensors.is_empty());
    assert_eq!(with, without);
    assert_eq!(path.sensors.counters, Default::default());
    let others = entries("[[sensor]]\nsensor = \"gnss2\"\nkind = \"loss\"\nat_s = 0");
    let mine = SensorTimeline::for_path(&others.sensor, &SensorNames::default()).unwrap();
    assert!(mine.is_empty(), "gnss2 is not this path's");
    // Named so, they are this path's.
    let names = SensorNames {
        position: "gnss2".into(),
        heading: "gyro".into(),
        wind: "wind".into(),
    };
    let timeline = SensorTimeline::for_path(&f.sensor, &names).unwrap();
    assert!(!timeline.is_empty());
}

#[test]
fn entries_are_refused_naming_the_entry() {
    let refused = |text: &str| -> String {
        let f: FaultConfig = toml::from_str(&format!(
            "[[sensor]]\nsensor = \"gnss1\"\nkind = \"loss\"\nat_s = 1\n\n[[sensor]]\n{text}"
        ))
        .unwrap();
        f.validate().unwrap_err().to_string()
    };
    for (text, says) in [
        (
            "sensor = \"gnss1\"\nkind = \"wobble\"\nat_s = 1",
            "faults.sensor[1] (gnss1 wobble): unknown kind \"wobble\"",
        ),
        (
            "sensor = \"gnss1\"\nkind = \"loss\"\nat_s = nan",
            "at_s must be within 0..=1e6, got NaN",
        ),
        (
            "sensor = \"gnss1\"\nkind = \"loss\"\nat_s = 1\nfor_s = -5",
            "for_s must be within (0, 1e6], got -5",
        ),
        (
            "sensor = \"gnss1\"\nkind = \"drift\"\nat_s = 1",
            "takes one of rate_mps",
        ),
        (
            "sensor = \"gnss1\"\nkind = \"drift\"\nat_s = 1\nrate_mps = inf",
            "rate_mps must be within",
        ),
        (
            "sensor = \"gnss1\"\nkind = \"freeze\"\nat_s = 1\nrate_mps = 1",
            "rate_mps is not a key of a freeze",
        ),
        (
            "sensor = \"compass\"\nkind = \"talker\"\nat_s = 1\ntalker = \"gn\"",
            "talker must be two capital letters",
        ),
        (
            "sensor = \"gnss1\"\nkind = \"quality\"\nat_s = 1\nquality = 12",
            "quality must be 0–9",
        ),
        (
            "sensor = \"gnss 1\"\nkind = \"loss\"\nat_s = 1",
            "is not a sensor name",
        ),
        (
            "sensor = \"gnss1\"\nkind = \"noise\"\nat_s = 1\nfactor = -1",
            "factor must be within 0..=100",
        ),
    ] {
        let e = refused(text);
        assert!(e.contains(says), "{text:?}: {e}");
        assert!(e.starts_with("faults.sensor[1]"), "{e}");
    }
    let unknown_key: Result<FaultConfig, _> =
        toml::from_str("[[sensor]]\nsensor = \"gnss1\"\nkind = \"loss\"\nat_s = 1\nrat_mps = 1");
    assert!(unknown_key.unwrap_err().to_string().contains("rat_mps"));
    // A heading's drift on the position receiver fits no sentence of it: refused by the path.
    let f = entries("[[sensor]]\nsensor = \"gnss1\"\nkind = \"drift\"\nat_s = 1\nrate_dps = 1");
    let e = SensorTimeline::for_path(&f.sensor, &SensorNames::default()).unwrap_err();
    assert!(e.to_string().contains("position receiver"), "{e}");
    let f = entries("[[sensor]]\nsensor = \"wind\"\nkind = \"noise\"\nat_s = 1\nfactor = 2");
    let e = SensorTimeline::for_path(&f.sensor, &SensorNames::default()).unwrap_err();
    assert!(e.to_string().contains("wind sensor"), "{e}");
}

#[test]
fn a_flag_is_the_entry_it_spells_and_survives_the_launchers_toml() {
    let flag = SensorFaultEntry::from_flag("gnss1:drift@300+60,rate=0.05,dir=0").unwrap();
    let f = entries(
        r#"[[sensor]]
sensor = "gnss1"
kind = "drift"
at_s = 300
for_s = 60
rate_mps = 0.05
direction_deg = 0"#,
    );
    assert_eq!(flag, f.sensor[0]);
    assert_eq!(
        SensorFaultEntry::from_flag("compass:freeze@300")
            .unwrap()
            .for_s,
        None
    );
    for bad in [
        "gnss1drift@3",
        "gnss1:drift",
        "gnss1:drift@x",
        "gnss1:drift@1,rate",
        "gnss1:drift@1,speed=2",
    ] {
        assert!(SensorFaultEntry::from_flag(bad).is_err(), "{bad}");
    }
    // `hil run` hands the bridge its faults as a TOML file.
    let all = FaultConfig {
        sensor: vec![
            flag,
            SensorFaultEntry::from_flag("compass:talker@5,talker=HE").unwrap(),
        ],
        dropout_windows: vec![[1.0, 2.0]],
        ..Default::default()
    };
    let text = toml::to_string(&all).unwrap();
    let back: FaultConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, all, "{text}");
    assert!(
        !toml::to_string(&FaultConfig::default())
            .unwrap()
            .contains("sensor")
    );
}

fn mwv(chunk: &[u8]) -> protocol::nmea::Mwv {
    let l = &lines_of(chunk, "MWV")[0];
    match parse_sentence_with_limit(l, 200) {
        Ok(Sentence::Mwv { mwv, .. }) => mwv,
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_wind_vanes_offset_or_drift_turns_its_angle_and_leaves_its_speed_and_the_rest() {
    // A vane mounted askew (30°) from 2 s, then drifting 1 °/s from 4 s as well.
    let (clean, _) = plain("");
    let (off, path) = plain(
        "[[sensor]]\nsensor = \"wind\"\nkind = \"offset\"\nat_s = 2\noffset_deg = 30\n\n\
         [[sensor]]\nsensor = \"wind\"\nkind = \"drift\"\nat_s = 4\nrate_dps = 1",
    );
    for k in 0..EPOCHS {
        let t = 0.2 * k as f64;
        let (a, b) = (mwv(&clean[k]), mwv(&off[k]));
        let want = 45.0 + if t >= 2.0 { 30.0 } else { 0.0 } + if t >= 4.0 { t - 4.0 } else { 0.0 };
        assert!((b.angle_deg.unwrap() - want).abs() < 1e-3, "k={k}: {b:?}");
        assert_eq!(
            (b.speed_mps, b.relative, b.valid),
            (a.speed_mps, true, true)
        );
        for kind in ["GGA", "RMC", "HDT", "THS", "GNS"] {
            assert_eq!(
                lines_of(&off[k], kind),
                lines_of(&clean[k], kind),
                "k={k} {kind}"
            );
        }
    }
    assert_eq!(path.sensors.counters.lines_shifted, 30);
}
