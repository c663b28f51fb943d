//! TRC and TRD as written here, read by a parser no one here wrote: pynmea2 (Debian's
//! python3-nmea2, installed by ./scripts/setup) checks each checksum and splits the fields,
//! and every field is compared with the layout of IEC 61162-1 (`protocol::nmea::thruster`'s
//! table): the thruster number, the RPM value and its mode letter, the pitch and its letter,
//! the azimuth, the operating location and the status.

use std::io::Write;
use std::process::{Command, Stdio};

use protocol::nmea::thruster::{PitchMode, RpmMode, Trc, TrcStatus, Trd, write_trc, write_trd};

/// pynmea2 knows neither sentence: they are declared to it with the standard's layout (field
/// names as IEC 61162-1 gives them), and it checks the checksum and splits the fields.
const PY: &str = r#"
import sys, json, pynmea2
class TRC(pynmea2.TalkerSentence):
    fields = (("Thruster number", "number"), ("RPM demand", "rpm"), ("RPM mode", "rpm_mode"),
              ("Pitch demand", "pitch"), ("Pitch mode", "pitch_mode"),
              ("Azimuth demand", "azimuth"), ("Operating location", "location"),
              ("Sentence status", "status"))
class TRD(pynmea2.TalkerSentence):
    fields = (("Thruster number", "number"), ("RPM response", "rpm"), ("RPM mode", "rpm_mode"),
              ("Pitch response", "pitch"), ("Pitch mode", "pitch_mode"),
              ("Azimuth response", "azimuth"))
for line in sys.stdin:
    m = pynmea2.parse(line.strip(), check=True)
    print(json.dumps({"talker": m.talker, "type": m.sentence_type,
                      "fields": [getattr(m, f[1]) for f in m.fields]}))
"#;

#[test]
fn pynmea2_reads_every_field_where_the_standard_puts_it() {
    let python = "/usr/bin/python3";
    let has_pynmea2 = Command::new(python)
        .args(["-c", "import pynmea2"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(has_pynmea2, "pynmea2 is not installed: run ./scripts/setup");
    let demands = [
        Trc {
            thruster: 1,
            rpm: Some((87.5, RpmMode::Percent)),
            pitch: None,
            azimuth_deg: Some(12.34),
            location: Some('B'),
            status: TrcStatus::Command,
        },
        Trc {
            thruster: 3,
            rpm: Some((-640.0, RpmMode::Rpm)),
            pitch: Some((10.0, PitchMode::Percent)),
            azimuth_deg: None,
            location: None,
            status: TrcStatus::Report,
        },
    ];
    let responses = [Trd {
        thruster: 2,
        rpm: Some((1210.4, RpmMode::Rpm)),
        pitch: Some((-5.25, PitchMode::Degrees)),
        azimuth_deg: Some(359.94),
    }];
    let mut text = String::new();
    for d in &demands {
        text += &write_trc("DP", d);
    }
    for r in &responses {
        text += &write_trd("TH", r);
    }
    let mut child = Command::new(python)
        .args(["-c", PY])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(text.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let read: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let fields = |i: usize| -> Vec<String> {
        read[i]["fields"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(
        (&read[0]["talker"], &read[0]["type"]),
        (&"DP".into(), &"TRC".into())
    );
    // number, RPM, mode, pitch, mode, azimuth (0.1°), location, status
    assert_eq!(fields(0), ["1", "87.5", "P", "", "V", "12.3", "B", "C"]);
    assert_eq!(fields(1), ["3", "-640", "R", "10.0", "P", "", "", "R"]);
    assert_eq!(
        (&read[2]["talker"], &read[2]["type"]),
        (&"TH".into(), &"TRD".into())
    );
    // number, RPM, mode, pitch, mode, azimuth: 359.94° is 359.9
    assert_eq!(fields(2), ["2", "1210", "R", "-5.2", "D", "359.9"]);
}
