//! Every real NMEA recording shipped in `fixtures/gps-noise` (and in `../shared/gps-noise`
//! when present) parses without a panic, and the fixes the parser counts equal an independent
//! count: lines whose text from their last `$` has a valid XOR checksum, fits the limit, and
//! is a GGA with a non-zero quality (or an RMC with status A, or a valid HDT/THS).

use std::path::{Path, PathBuf};

use protocol::nmea::{LineFramer, MAX_LINE_BYTES, Sentence, parse_sentence_with_limit};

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

#[derive(Debug, Default, PartialEq, Clone, Copy)]
struct Count {
    gga_fix: u64,
    rmc_valid: u64,
    heading: u64,
}

fn by_parser(bytes: &[u8], limit: usize) -> Count {
    let mut c = Count::default();
    let mut f = LineFramer::new();
    let mut each = |line: &[u8]| match parse_sentence_with_limit(line, limit) {
        Ok(Sentence::Gga { gga, .. }) if gga.has_fix() => c.gga_fix += 1,
        Ok(Sentence::Rmc { rmc, .. }) if rmc.valid => c.rmc_valid += 1,
        Ok(Sentence::Hdt { heading, .. } | Sentence::Ths { heading, .. }) if heading.is_valid() => {
            c.heading += 1
        }
        _ => {}
    };
    f.push(bytes, &mut each);
    f.finish(&mut each);
    c
}

fn naive(bytes: &[u8], limit: usize) -> Count {
    let mut c = Count::default();
    for raw in bytes.split(|&b| b == b'\n') {
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        let Some(start) = raw.iter().rposition(|&b| b == b'$') else {
            continue;
        };
        let line = &raw[start..];
        if line.len() + 2 > limit
            || line.len() > MAX_LINE_BYTES
            || !line.iter().all(|b| (0x20..0x7f).contains(b))
        {
            continue;
        }
        let text = std::str::from_utf8(line).unwrap();
        let Some((body, sum)) = text[1..].rsplit_once('*') else {
            continue;
        };
        let x = body.bytes().fold(0u8, |a, b| a ^ b);
        if sum.len() != 2 || u8::from_str_radix(sum, 16).ok() != Some(x) {
            continue;
        }
        let f: Vec<&str> = body.split(',').collect();
        match f[0].get(2..) {
            Some("GGA")
                if f.len() > 6
                    && !f[6].is_empty()
                    && f[6] != "0"
                    && !f[2].is_empty()
                    && !f[1].is_empty() =>
            {
                c.gga_fix += 1
            }
            Some("RMC") if f.len() > 2 && f[2] == "A" => c.rmc_valid += 1,
            Some("HDT") if f.len() > 1 && !f[1].is_empty() => c.heading += 1,
            Some("THS")
                if f.len() > 2 && !f[1].is_empty() && matches!(f[2], "A" | "E" | "M" | "S") =>
            {
                c.heading += 1
            }
            _ => {}
        }
    }
    c
}

#[test]
fn every_recording_parses_and_its_fixes_are_counted() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut files = vec![];
    recordings(&root.join("fixtures/gps-noise"), &mut files);
    recordings(&root.join("../shared/gps-noise"), &mut files);
    assert!(
        files.len() >= 10,
        "expected the shipped recordings, found {files:?}"
    );
    for p in &files {
        let bytes = std::fs::read(p).unwrap();
        for limit in [82, 128] {
            let (ours, theirs) = (by_parser(&bytes, limit), naive(&bytes, limit));
            assert_eq!(ours, theirs, "{} at limit {limit}", p.display());
        }
        let lenient = by_parser(&bytes, 128);
        assert!(
            lenient.gga_fix + lenient.rmc_valid > 0,
            "{}: no fixes at all",
            p.display()
        );
        println!(
            "{}: {lenient:?}, at 82: {:?}",
            p.display(),
            by_parser(&bytes, 82)
        );
    }
}

proptest::proptest! {
    #[test]
    fn arbitrary_bytes_never_panic_the_framer_or_parser(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..4096)) {
        let mut f = LineFramer::new();
        f.push(&bytes, |line| {
            let _ = parse_sentence_with_limit(line, 128);
        });
        proptest::prop_assert!(f.pending() <= MAX_LINE_BYTES);
    }
}
