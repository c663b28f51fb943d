//! The standard jet interface: the controller writing IEC 61162-1 TRC thruster demands and the
//! plant emulating the drives (TRD back), in one process and as processes over UDP and a
//! second pty pair. Station kept, one trajectory from all of them, a complete set of demands
//! for every fix, and the README's interface description checked against what both ends write
//! and read, so a controller written from the README alone speaks it.

mod common;
use common::hil;

use protocol::nmea::{Sentence, parse_sentence};

fn assert_keeps_station_through_the_drives(v: &serde_json::Value) {
    let fixes = v["fixes_sent"].as_u64().unwrap();
    assert_eq!(
        v["commands_applied"], fixes,
        "a complete set for every fix: {v}"
    );
    assert_eq!(v["fixes_unanswered"], 0);
    let t = &v["trc"];
    assert_eq!(t["sets"], fixes, "{t}");
    assert_eq!(t["demands"].as_u64().unwrap(), 3 * fixes, "{t}");
    assert_eq!(t["responses"].as_u64().unwrap(), 3 * fixes, "{t}");
    for k in [
        "reports",
        "bad_checksum",
        "malformed",
        "framing",
        "unknown_thruster",
        "refused_talker",
        "incomplete",
        "other_sentences",
        "clamped",
        "watchdog_trips",
    ] {
        assert_eq!(t[k], 0, "{k}: {t}");
    }
    let c = &v["controller"];
    assert_eq!(
        c["jets_commands"], t["demands"],
        "every demand reached the drives: {c}"
    );
    assert_eq!(
        c["jets_acknowledged"], t["responses"],
        "every TRD was read: {c}"
    );
    assert_eq!(c["jets_unexpected_replies"], 0, "{c}");
}

#[test]
fn paper_fig16_keeps_station_through_trc_as_the_frames_do() {
    let trc = hil(&["sim", "--json", "--jets-format", "trc"]);
    assert_keeps_station_through_the_drives(&trc);
    assert!(trc["settle_s"].as_f64().is_some(), "never settled: {trc}");
    assert!(trc["max_pos_error_after_settle_m"].as_f64().unwrap() <= 5.0);
    assert!(trc["max_heading_error_after_settle_deg"].as_f64().unwrap() <= 10.0);
    // Whole rpm and 0.1° are another trajectory than the frames' f64s, with the same station
    // keeping and energy.
    let frame = hil(&["sim", "--json"]);
    assert_ne!(frame["trajectory_sha256"], trc["trajectory_sha256"]);
    let (et, ef) = (
        trc["energy_avg_kj"].as_f64().unwrap(),
        frame["energy_avg_kj"].as_f64().unwrap(),
    );
    assert!((et - ef).abs() < 0.01 * ef, "Ē {et} vs {ef} kJ");
}

#[test]
fn one_trajectory_in_process_and_over_udp_and_serial() {
    let sim = hil(&["sim", "--json", "--jets-format", "trc", "--duration", "120"]);
    assert_keeps_station_through_the_drives(&sim);
    let sha = sim["trajectory_sha256"].as_str().unwrap().to_string();
    for transport in ["udp", "serial"] {
        let v = hil(&[
            "run",
            "--quiet",
            "--json",
            "--jets-format",
            "trc",
            "--transport",
            transport,
            "--duration",
            "120",
        ]);
        assert_keeps_station_through_the_drives(&v);
        assert_eq!(v["trajectory_sha256"], sha.as_str(), "{transport}");
    }
}

/// README's "Standard jet interfaces: TRC/TRD" section.
fn readme_section() -> String {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md")).unwrap();
    let start = readme
        .find("### Standard jet interfaces: TRC/TRD")
        .expect("the section");
    let rest = &readme[start..];
    let end = rest[4..].find("\n## ").map_or(rest.len(), |i| i + 4);
    rest[..end].to_string()
}

/// The table's rows: field number → (TRC column, TRD column).
fn field_table(section: &str) -> Vec<(usize, String, String)> {
    section
        .lines()
        .filter_map(|l| {
            let cells: Vec<_> = l.split('|').map(str::trim).collect();
            let n = cells
                .get(1)?
                .parse::<usize>()
                .ok()
                .filter(|n| (1..=8).contains(n))?;
            Some((n, cells.get(2)?.to_string(), cells.get(3)?.to_string()))
        })
        .collect()
}

fn fields(line: &str) -> Vec<String> {
    let body = &line[1..line.find('*').unwrap()];
    body.split(',').skip(1).map(String::from).collect()
}

#[test]
fn every_trc_and_trd_field_both_ends_write_and_read_is_the_readmes() {
    let section = readme_section();
    let table = field_table(&section);
    let example = |prefix: &str| -> Vec<String> {
        section
            .lines()
            .filter(|l| l.starts_with(prefix))
            .map(String::from)
            .collect()
    };
    let (trcs, trds) = (example("$RCTRC,"), example("$RCTRD,"));
    assert_eq!(
        (trcs.len(), trds.len()),
        (3, 3),
        "the README's example exchange"
    );

    // The controller writes the README's TRC for the README's command, byte for byte.
    let cfg = controller::config::ControllerConfig::default();
    let mut line = controller::trc_line::TrcLine::new(&cfg.trc, &cfg.jets);
    let mut out = Vec::new();
    let phi = |alpha: f64| protocol::trc::jet_azimuth_rad(alpha);
    line.write(
        &[5000.0, 20_000.0, 0.0],
        &[phi(0.0), phi(90.0), phi(225.0)],
        0.0,
        &mut out,
    );
    let written = String::from_utf8(out).unwrap();
    assert_eq!(
        written.lines().collect::<Vec<_>>(),
        trcs,
        "the controller's TRC for thrusts 5000, 20000, 0 N pushing ahead, to starboard, aft-to-port"
    );

    // Each field as the table says: TRC has fields 1-8, TRD 1-6.
    let trc_rows: Vec<_> = table.iter().filter(|r| !r.1.starts_with('—')).collect();
    let trd_rows: Vec<_> = table.iter().filter(|r| !r.2.starts_with('—')).collect();
    assert_eq!(trc_rows.len(), 8, "{table:?}");
    assert_eq!(trd_rows.len(), 6, "{table:?}");
    for l in &trcs {
        let f = fields(l);
        assert_eq!(f.len(), 8, "{l}");
        assert!(["1", "2", "3"].contains(&f[0].as_str()), "{l}");
        assert_eq!(
            (f[2].as_str(), f[3].as_str(), f[4].as_str()),
            ("R", "", "V"),
            "{l}"
        );
        assert_eq!((f[6].as_str(), f[7].as_str()), ("B", "C"), "{l}");
        for (i, letter) in [(2, "`R`"), (4, "`V`"), (6, "`B`"), (7, "`C`")] {
            assert!(
                table[i].1.contains(letter),
                "TRC field {}: {:?}",
                i + 1,
                table[i]
            );
        }
        assert!(f[1].parse::<u32>().is_ok(), "whole rpm: {l}");
        assert_eq!(f[5].split('.').nth(1).map(str::len), Some(1), "0.1°: {l}");
    }

    // The shaft speed ⇄ thrust table: rpm, thrust, twice a row, as both ends map them.
    let curve = line.curve();
    let mut rows = 0;
    for l in section.lines().filter(|l| l.contains(" | | ")) {
        let num = |c: &str| -> Option<f64> {
            let digits: String = c
                .split(" (")
                .next()?
                .chars()
                .filter(|ch| *ch != ' ')
                .collect();
            digits.parse().ok()
        };
        let cells: Vec<_> = l.split('|').map(str::trim).collect();
        for pair in [(1, 2), (4, 5)] {
            let (Some(rpm), Some(thrust)) = (num(cells[pair.0]), num(cells[pair.1])) else {
                continue;
            };
            assert!((curve.thrust_for_rpm(rpm) - thrust).abs() <= 0.5, "{l}");
            assert!((curve.rpm_for_thrust(thrust) - rpm).abs() < 0.5, "{l}");
            rows += 1;
        }
    }
    assert_eq!(rows, 8, "the README's rpm ⇄ thrust table");

    // The plant reads them: a complete set, every demand taken, and writes the README's TRD.
    let scenario = plant::scenario::Scenario::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/scenarios/paper-fig16.toml"
    )))
    .unwrap();
    let mut run = plant::run::PlantRun::new(&scenario, None).unwrap();
    run.set_commands_format(protocol::jets::JetsFormat::Trc)
        .unwrap();
    run.publish();
    assert!(
        run.on_command_bytes(written.as_bytes()),
        "the set answers the fix"
    );
    let c = run.trc_counters().unwrap();
    assert_eq!((c.demands, c.sets, c.clamped), (3, 1, 0), "{c:?}");
    let cmd = run.plant().command();
    assert!((cmd.thrust_n[0] - 5000.0).abs() < 1e-9, "{cmd:?}");
    assert!((cmd.thrust_n[1] - 20_000.0).abs() < 1e-9, "{cmd:?}");
    assert!(
        (cmd.thrust_n[2] - 1250.0).abs() < 1e-9,
        "0 N is idle: {cmd:?}"
    );
    let mut replies = Vec::new();
    run.take_replies(&mut replies);
    let replies = String::from_utf8(replies).unwrap();
    assert_eq!(
        replies.lines().collect::<Vec<_>>(),
        trds,
        "the plant's TRD at the start of paper-fig16 (jets idle on their initial azimuths)"
    );
    for l in &trds {
        let f = fields(l);
        assert_eq!(f.len(), 6, "{l}");
        assert_eq!(
            (f[2].as_str(), f[3].as_str(), f[4].as_str()),
            ("R", "", "V"),
            "{l}"
        );
        for (i, letter) in [(2, "`R`"), (4, "`V`")] {
            assert!(
                table[i].2.contains(letter),
                "TRD field {}: {:?}",
                i + 1,
                table[i]
            );
        }
        match parse_sentence(l.as_bytes()).unwrap() {
            Sentence::Trd { talker, .. } => assert_eq!(talker, "RC"),
            other => panic!("{other:?}"),
        }
    }
    // And the controller reads them back as the jets' achieved state.
    line.on_bytes(replies.as_bytes(), 0.0);
    assert_eq!(line.counters.responses, 3);
    assert_eq!(line.counters.unexpected(), 0);
}

#[test]
fn thruster_feedback_alarms_on_a_lost_jet_and_never_on_healthy_ones() {
    let healthy = common::paper_fig16_with("trc-feedback", "[trc]\nfeedback = true");
    let lost = common::paper_fig16_with(
        "trc-feedback-lost",
        "[trc]\nfeedback = true\n[failure]\njet = \"A\"\nat_s = 600.0",
    );
    let run = |s: &std::path::Path| {
        hil(&[
            "sim",
            "--json",
            "--jets-format",
            "trc",
            "--scenario",
            s.to_str().unwrap(),
        ])
    };
    let (on, off) = (
        run(&healthy),
        hil(&["sim", "--json", "--jets-format", "trc"]),
    );
    assert_eq!(
        on["controller"]["jets_feedback_alarms"], 0,
        "{}",
        on["controller"]
    );
    // An alarm only: the commands, and so the trajectory, are the same.
    assert_eq!(on["trajectory_sha256"], off["trajectory_sha256"]);
    let v = run(&lost);
    let alarms = v["controller"]["jets_feedback_alarms"].as_u64().unwrap();
    assert!(alarms >= 1, "a jet frozen from 600 s: {}", v["controller"]);
    for p in [healthy, lost] {
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }
}

#[test]
fn a_stuck_azimuth_is_alarmed_and_deselected_over_udp_as_in_process() {
    // `[trc] feedback` and `deselect_on_alarm`: the drives' TRD are dated by the fix they
    // answer (the fixes' clock, not the wall clock lockstep outruns), and taken before the next
    // fix: the alarm, the deselection and the trajectory are the in-process rig's.
    let dir = std::env::temp_dir().join(format!("trc-deselect-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("s.toml");
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/scenarios/paper-fig16.toml"
    ))
    .unwrap();
    std::fs::write(
        &scenario,
        base + "\n[trc]\nfeedback = true\ndeselect_on_alarm = true\n",
    )
    .unwrap();
    let args = |mode: &'static [&'static str]| -> Vec<String> {
        mode.iter()
            .map(|s| s.to_string())
            .chain(
                [
                    "--json",
                    "--jets-format",
                    "trc",
                    "--duration",
                    "120",
                    "--jet-failure",
                    "A:azimuth_stuck@30",
                    "--scenario",
                ]
                .map(String::from),
            )
            .chain([scenario.display().to_string()])
            .collect()
    };
    let run = |mode| {
        let a = args(mode);
        hil(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let sim = run(&["sim"]);
    let udp = run(&["run", "--quiet"]);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(sim["controller"]["jets_feedback_alarms"], 1, "{sim}");
    assert_eq!(udp["controller"]["jets_feedback_alarms"], 1, "{udp}");
    assert_eq!(sim["trajectory_sha256"], udp["trajectory_sha256"]);
}
