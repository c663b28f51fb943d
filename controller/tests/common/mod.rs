//! What the log tests share: three real receiver logs from gpsd's regression suite, where each
//! was recorded, and the span of UTC its own sentences say (read here from the text, not by
//! the controller's parser, so the tests check the controller against the file).

use std::path::PathBuf;

/// One real log to replay.
pub struct RealLog {
    /// The file, under `fixtures/`.
    pub path: PathBuf,
    /// Where it was recorded (its first fix, to a few metres): the `--site` it is replayed at.
    pub site: (f64, f64),
    /// The fixes the controller believes in it (a heading with each), as measured: pinned, so
    /// a change in what the intake takes shows here as well as in the logs.
    pub fixes: u64,
}

/// rst39 (RMC first, 10 Hz GGA, PASHR between), saab-r4 (AIS and GGA before the RMC) and the
/// SkyTraq dual-antenna log (GGA first, HDT and THS after the RMC).
pub fn real_logs() -> Vec<RealLog> {
    let fixtures = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures");
    vec![
        RealLog {
            path: fixtures.join("replays/gpsd_rst39.log"),
            site: (42.095_56, -88.034_02),
            fixes: 20,
        },
        RealLog {
            path: fixtures.join("replays/gpsd_saab-r4.log"),
            site: (50.213_18, -8.114_66),
            fixes: 11,
        },
        RealLog {
            path: fixtures.join("gps-noise/gpsd_skytraq-PX1172RH_DS.log"),
            site: (44.068_79, -121.314_06),
            fixes: 8,
        },
    ]
}

/// Unix ns of `hhmmss.ss` on the day `days` after 1970-01-01.
fn unix_ns(days: i64, hhmmss: &str) -> Option<u64> {
    let h: f64 = hhmmss.get(0..2)?.parse().ok()?;
    let m: f64 = hhmmss.get(2..4)?.parse().ok()?;
    let s: f64 = hhmmss.get(4..)?.parse().ok()?;
    let t = days as f64 * 86_400.0 + h * 3600.0 + m * 60.0 + s;
    Some((t * 1e9).round() as u64)
}

/// Days since 1970-01-01 of an RMC's `ddmmyy` (years 2000–2099, as these logs' are).
fn days(ddmmyy: &str) -> Option<i64> {
    let d: u32 = ddmmyy.get(0..2)?.parse().ok()?;
    let m: u32 = ddmmyy.get(2..4)?.parse().ok()?;
    let y: i32 = 2000 + ddmmyy.get(4..6)?.parse::<i32>().ok()?;
    // Days from the civil date (H. Hinnant), written again here rather than borrowed from the
    // code under test.
    let (y, m) = if m <= 2 { (y - 1, m + 12) } else { (y, m) };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * (m as i32 - 3) + 2) / 5 + d as i32 - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    Some(i64::from(era) * 146_097 + i64::from(doe) - 719_468)
}

/// Whether `line` is a sentence of `kind` from any talker (`$GPGGA`, `$GNGGA`…).
fn is(line: &str, kind: &str) -> bool {
    line.starts_with('$') && line.get(3..6) == Some(kind) && line.get(6..7) == Some(",")
}

/// The UTC its GGAs and RMCs span, Unix ns, all on the date of its first RMC (none of these
/// logs crosses midnight): from the first such sentence to the last.
pub fn span_ns(text: &str) -> (u64, u64) {
    let timed: Vec<Vec<&str>> = text
        .lines()
        .filter(|l| is(l, "GGA") || is(l, "RMC"))
        .map(|l| l.split(',').collect())
        .collect();
    let first_date = timed
        .iter()
        .find(|f| f[0].ends_with("RMC") && f.len() > 9)
        .and_then(|f| days(f[9]))
        .expect("an RMC with a date");
    let times: Vec<u64> = timed
        .iter()
        .filter_map(|f| unix_ns(first_date, f[1]))
        .collect();
    (times[0], *times.iter().max().unwrap())
}

/// The file without its RMC lines: the same receiver as a GGA-only one.
pub fn without_rmc(text: &str) -> String {
    text.lines()
        .filter(|l| !is(l, "RMC"))
        .map(|l| format!("{l}\n"))
        .collect()
}
