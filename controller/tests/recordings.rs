//! Every real recording shipped in `fixtures/gps-noise` (and `../shared/gps-noise` when
//! present), fed to the controller with its default configuration, gives exactly the fixes an
//! independent count finds: lines whose text from their last `$` has a valid checksum, fits
//! gpsd's 102 characters, is a GGA of quality 1–5 (or, with `position_sentence = "RMC"`, an RMC
//! with status A and a steerable mode) with a time later than the last one counted, through
//! midnight. A fresh HDT goes in before each line, so only the position sentences decide. The
//! one setting changed is the site: each recording's own place (the default, NESTOR, is
//! thousands of km from all of them, and fixes that far are refused: `outside_site`).

use std::path::{Path, PathBuf};

use controller::config::PositionSentence;
use controller::{ControlLoop, ControllerConfig, Input};
use protocol::nmea::write_hdt;

fn recordings(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            recordings(&p, out);
        } else if p.extension().is_some_and(|x| x == "log" || x == "nmea") {
            out.push(p);
        }
    }
}

/// hhmmss.ss → seconds of the day.
fn time_of_day(f: &str) -> Option<f64> {
    if f.len() < 6 || !f.is_char_boundary(6) {
        return None;
    }
    let (h, m, s): (f64, f64, f64) = (
        f[0..2].parse().ok()?,
        f[2..4].parse().ok()?,
        f[4..].parse().ok()?,
    );
    Some(h * 3600.0 + m * 60.0 + s)
}

fn independent_count(bytes: &[u8], kind: PositionSentence) -> u64 {
    let (mut n, mut last, mut day) = (0, None::<f64>, 0.0);
    for raw in bytes.split(|&b| b == b'\n') {
        let Some(start) = raw.iter().rposition(|&b| b == b'$') else {
            continue;
        };
        let mut line = &raw[start..];
        while let [rest @ .., b'\r' | b' ' | b'\t'] = line {
            line = rest;
        }
        if line.len() + 2 > 102 || !line.iter().all(|b| (0x20..0x7f).contains(b)) {
            continue;
        }
        let text = std::str::from_utf8(line).unwrap();
        let Some((body, sum)) = text[1..].rsplit_once('*') else {
            continue;
        };
        if u8::from_str_radix(sum, 16).ok() != Some(body.bytes().fold(0u8, |a, b| a ^ b))
            || sum.len() != 2
        {
            continue;
        }
        let f: Vec<&str> = body.split(',').collect();
        let ok = match (kind, f[0].get(2..)) {
            (PositionSentence::Gga, Some("GGA")) => {
                f.len() > 6
                    && matches!(f[6], "1" | "2" | "3" | "4" | "5")
                    && !f[2].is_empty()
                    && !f[4].is_empty()
            }
            (PositionSentence::Rmc, Some("RMC")) => {
                f.len() > 5
                    && f[2] == "A"
                    && !f[3].is_empty()
                    && !f[5].is_empty()
                    && !matches!(f.get(12).copied(), Some("E" | "M" | "S" | "N"))
            }
            _ => false,
        };
        let Some(tod) = f.get(1).and_then(|t| time_of_day(t)).filter(|_| ok) else {
            continue;
        };
        let mut t = tod + day;
        if let Some(l) = last
            && t < l - 43_200.0
        {
            day += 86_400.0;
            t += 86_400.0;
        }
        if last.is_none_or(|l| t > l) {
            n += 1;
            last = Some(t);
        }
    }
    n
}

/// Where a recording was made: its first GGA or RMC position (the controller refuses fixes
/// more than `plausibility.site_radius_m` from its site, and the default site is NESTOR).
fn site_of(bytes: &[u8]) -> protocol::Site {
    let mut site = protocol::Site::default();
    let mut found = false;
    protocol::nmea::LineFramer::new().push(bytes, |l| {
        if found {
            return;
        }
        let at = match protocol::nmea::parse_sentence_with_limit(l, 102) {
            Ok(protocol::nmea::Sentence::Gga { gga, .. }) => gga.lat_deg.zip(gga.lon_deg),
            Ok(protocol::nmea::Sentence::Rmc { rmc, .. }) => rmc.lat_deg.zip(rmc.lon_deg),
            _ => None,
        };
        if let Some((lat, lon)) = at {
            (site.lat_deg, site.lon_deg, found) = (lat, lon, true);
        }
    });
    site
}

#[test]
fn every_recordings_valid_fixes_are_taken_with_the_default_config() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut files = vec![];
    recordings(&root.join("fixtures/gps-noise"), &mut files);
    recordings(&root.join("../shared/gps-noise"), &mut files);
    assert!(files.len() >= 10, "the shipped recordings: {files:?}");
    let hdt = write_hdt("GP", 45.0);
    let mut total = 0;
    for p in &files {
        let bytes = std::fs::read(p).unwrap();
        for kind in [PositionSentence::Gga, PositionSentence::Rmc] {
            let cfg = ControllerConfig {
                position_sentence: kind,
                site: site_of(&bytes),
                ..Default::default()
            };
            let mut core = ControlLoop::new(cfg).unwrap();
            for line in bytes.split_inclusive(|&b| b == b'\n') {
                core.on_bytes(Input::Heading, hdt.as_bytes(), 0.0);
                core.on_bytes(Input::Position, line, 0.0);
            }
            // A file's last line may lack its newline; a replay (file://) ends it.
            core.on_bytes(Input::Position, b"\r\n", 0.0);
            let want = independent_count(&bytes, kind);
            assert_eq!(
                core.counters.fixes,
                want,
                "{} ({kind:?}): {:?}",
                p.display(),
                core.counters
            );
            assert_eq!(core.counters.no_heading, 0);
            total += want;
            println!("{} ({kind:?}): {want} fixes", p.display());
        }
    }
    assert!(total > 10_000, "{total} fixes in all");
}
