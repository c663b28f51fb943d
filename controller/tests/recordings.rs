//! Every real recording shipped in `fixtures/gps-noise` (and `../shared/gps-noise` when
//! present), fed to the controller with its default configuration, gives exactly the fixes an
//! independent count finds: lines whose text from their last `$` has a valid checksum, fits
//! gpsd's 102 characters, is a GGA of quality 1–5 (or, with `position_sentence = "RMC"`, an RMC
//! with status A and a steerable mode) with a time later than the last one counted, through
//! midnight. A fresh HDT goes in before each line, so only the position sentences decide.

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
