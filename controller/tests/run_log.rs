//! The logs' completeness and log times in the sans-IO core: three real receiver logs fed to
//! the control loop in reads of every size, from a byte at a time to the whole file in one
//! read (a replay at rate=0 delivers 4 KB reads: dozens of sentences and several fixes each).
//! Every line, fix and command must be an event (so a CSV row and MCAP messages), and the
//! MCAP's clock ([`controller::run_log::LogClock`]) must date them within each log's own UTC:
//! never 1970, never before the log's first date.

mod common;

use common::{RealLog, real_logs, span_ns, without_rmc};
use controller::run_log::{LogClock, LogStart, stamp};
use controller::{ControlLoop, ControllerConfig, Counters, Event, Input};
use protocol::nmea::Date;

/// The loop at `site`, keeping events, fed `text` in reads of `read` bytes; drained after every
/// read as the shells do. Returns its counters, the events and the bytes written to the jets.
fn feed(text: &[u8], site: (f64, f64), read: usize) -> (Counters, Vec<Event>, Vec<u8>) {
    let mut cfg = ControllerConfig::default();
    cfg.site.lat_deg = site.0;
    cfg.site.lon_deg = site.1;
    let mut core = ControlLoop::new(cfg).unwrap();
    core.keep_events();
    let (mut events, mut out) = (Vec::new(), Vec::new());
    for chunk in text.chunks(read) {
        // At rate=0 the monotonic clock barely moves across a replay.
        core.on_bytes(Input::Position, chunk, 0.0);
        core.drain_output_into(&mut out);
        core.drain_events_into(&mut events);
    }
    (core.counters, events, out)
}

/// `events` dated by the MCAP log's clock, falling back to `start`.
fn dated(events: Vec<Event>, start: LogStart) -> Vec<(u64, Event)> {
    let mut clock = LogClock::new(start);
    let mut out = Vec::new();
    for e in events {
        let (s, now_s) = stamp(&e);
        clock.push(s, now_s, e, &mut out);
    }
    clock.finish(&mut out);
    out
}

/// A start no log here says (1999-12-31 00:00 UTC): a message dated by it shows.
const Y2K_EVE: LogStart = LogStart {
    date: Date {
        year: 1999,
        month: 12,
        day: 31,
    },
    time_of_day_s: 0.0,
};

fn text_of(log: &RealLog) -> Vec<u8> {
    let mut text = std::fs::read(&log.path).unwrap();
    // A replay ends a last line that lacks its line end; so does this.
    if text.last() != Some(&b'\n') {
        text.push(b'\n');
    }
    text
}

#[test]
fn every_fix_line_and_command_of_a_real_log_is_an_event_whatever_the_read_size() {
    for log in real_logs() {
        let text = text_of(&log);
        let name = log.path.file_name().unwrap().to_string_lossy().into_owned();
        for read in [1, 7, 100, 4096, text.len()] {
            let (c, events, out) = feed(&text, log.site, read);
            let what = format!("{name} in reads of {read} bytes");
            assert_eq!(c.fixes, log.fixes, "{what}: {c:?}");
            assert_eq!(c.log_events_dropped, 0, "{what}");
            let fixes: Vec<_> = events
                .iter()
                .filter_map(|e| match e {
                    Event::Fix { record, .. } => Some(record),
                    _ => None,
                })
                .collect();
            // The CSV: one row a fix.
            let csv: String = fixes
                .iter()
                .map(|r| controller::process::log_line(r))
                .collect();
            assert_eq!(csv.lines().count() as u64, c.fixes, "{what}");
            let lines = events
                .iter()
                .filter(|e| matches!(e, Event::Received { .. }))
                .count();
            assert_eq!(lines as u64, c.sentences, "{what}");
            // Every command, its bytes those written to the jets, in order.
            let wire: Vec<u8> = events
                .iter()
                .filter_map(|e| match e {
                    Event::Command { wire, .. } => Some(wire.clone()),
                    _ => None,
                })
                .flatten()
                .collect();
            let commands = events
                .iter()
                .filter(|e| matches!(e, Event::Command { .. }))
                .count();
            assert_eq!((commands as u64, &wire), (c.frames, &out), "{what}");
            assert_eq!(c.frames, c.fixes, "{what}: no safe state without ticks");
        }
    }
}

#[test]
fn a_real_logs_messages_are_dated_within_its_own_utc_from_its_first_sentence() {
    for log in real_logs() {
        let text = text_of(&log);
        let name = log.path.file_name().unwrap().to_string_lossy().into_owned();
        let (first, last) = span_ns(&String::from_utf8_lossy(&text));
        for read in [1, 4096, text.len()] {
            let (_, events, _) = feed(&text, log.site, read);
            let n = events.len();
            let d = dated(events, Y2K_EVE);
            assert_eq!(d.len(), n, "{name}: every event dated");
            let times: Vec<u64> = d.iter().map(|(t, _)| *t).collect();
            // The lines before the first timed one (comments are not lines; gpsd's JSON
            // banner, AIS, PASHR are) take its time: the log starts at its first sentence's
            // time, on its first date.
            assert_eq!(times.iter().min(), Some(&first), "{name}, reads of {read}");
            assert_eq!(times.iter().max(), Some(&last), "{name}, reads of {read}");
            // Each fix's messages at the fix's own time.
            for (t, e) in &d {
                if let Event::Fix { time_of_day_s, .. } = e {
                    let day = first - first % 86_400_000_000_000;
                    let want = day + (time_of_day_s * 1e9).round() as u64;
                    assert!(t.abs_diff(want) < 1_000, "{name}: {t} against {want}");
                }
            }
        }
    }
}

#[test]
fn a_gga_only_receiver_is_dated_by_the_start_not_1970() {
    // saab-r4 without its RMCs: GGA (and ZDA, which the controller does not read) only.
    let log = &real_logs()[1];
    let text = without_rmc(&String::from_utf8_lossy(&text_of(log)));
    let (c, events, _) = feed(text.as_bytes(), log.site, 4096);
    assert_eq!(c.fixes, log.fixes, "{c:?}");
    // The wall clock at the start, say 2026-06-01 12:00 UTC: the GGAs' times of day (13:07:11
    // to 13:07:22) are read on the day within 12 h of it.
    let noon = LogStart {
        date: Date {
            year: 2026,
            month: 6,
            day: 1,
        },
        time_of_day_s: 43_200.0,
    };
    let d = dated(events, noon);
    let day = noon.date.unix_ns(0.0);
    let times: Vec<u64> = d.iter().map(|(t, _)| *t).collect();
    assert_eq!(times.iter().min(), Some(&(day + 47_231_000_000_000)));
    assert_eq!(times.iter().max(), Some(&(day + 47_242_000_000_000)));
}

#[test]
fn gpsd_reports_are_events_dated_by_the_tpv_s_own_date() {
    let mut core = ControlLoop::new(ControllerConfig::default()).unwrap();
    core.keep_events();
    let site = ControllerConfig::default().site;
    // Ten reports in one read, as gpsd writes them over TCP: ATT before each TPV.
    let mut read = String::new();
    for k in 0..5 {
        read.push_str(r#"{"class":"ATT","device":"/dev/pts/0","heading":10.0,"mag_st":"T"}"#);
        read.push('\n');
        read.push_str(&format!(
            r#"{{"class":"TPV","device":"/dev/pts/0","mode":3,"time":"2011-06-01T13:07:1{k}.000Z","lat":{},"lon":{}}}"#,
            site.lat_deg, site.lon_deg
        ));
        read.push('\n');
    }
    core.on_gpsd_bytes(Input::Position, read.as_bytes(), 0.0);
    let mut events = Vec::new();
    core.drain_events_into(&mut events);
    assert_eq!(core.counters.fixes, 5, "{:?}", core.counters);
    // And the alarms the loop raised at them (dated by the same clock, checked below).
    let alerts = events
        .iter()
        .filter(|e| matches!(e, Event::Alert { .. }))
        .count();
    assert_eq!(events.len() - alerts, 10 + 2 * 5);
    let d = dated(events, Y2K_EVE);
    let june = Date {
        year: 2011,
        month: 6,
        day: 1,
    };
    // The first ATT at the first TPV's time, every message on the TPVs' date.
    assert_eq!(d[0].0, june.unix_ns(47_230.0));
    assert!(
        d.iter()
            .all(|(t, _)| (june.unix_ns(47_230.0)..=june.unix_ns(47_234.0)).contains(t))
    );
}
