//! Verdicts for CI: `--accept` and a scenario's `[acceptance]` judge a run's summary, the exit
//! status says met (0), not met (1) or the rig failed (2), the summary carries the verdict, and
//! `--junit` writes a report that Python's own XML parser (not this project's code) reads back
//! with a test case per criterion and the failures where they belong.

use std::process::Command;

const HIL: &str = env!("CARGO_BIN_EXE_hil");

fn scratch(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("acceptance-{}-{name}", std::process::id()))
}

fn hil(args: &[&str]) -> (i32, serde_json::Value, String) {
    let out = Command::new(HIL).args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    let v = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    (out.status.code().unwrap_or(-1), v, err)
}

/// The JUnit file as Python's xml.etree reads it: (suite tests, suite failures, [(case name,
/// failure message or "")]).
fn junit(path: &std::path::Path) -> (u64, u64, Vec<(String, String)>) {
    const PY: &str = r#"
import sys, json, xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
assert root.tag == "testsuites", root.tag
suites = root.findall("testsuite")
assert len(suites) == 1, len(suites)
s = suites[0]
cases = [(c.get("name"), (c.find("failure").get("message") if c.find("failure") is not None else ""))
         for c in s.findall("testcase")]
print(json.dumps([int(s.get("tests")), int(s.get("failures")), cases]))
"#;
    let out = Command::new("python3")
        .args(["-c", PY])
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice::<(u64, u64, Vec<(String, String)>)>(&out.stdout).unwrap()
}

#[test]
fn criteria_met_pass_and_criteria_missed_fail_with_what_and_by_how_much() {
    let xml = scratch("met.xml");
    let (code, v, err) = hil(&[
        "sim",
        "--json",
        "--duration",
        "600",
        "--accept",
        "max_pos_error_second_half_m<=5,controller.resyncs==0,fixes_unanswered==0",
        "--junit",
        xml.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["acceptance"]["passed"], true, "{v}");
    let (tests, failures, cases) = junit(&xml);
    assert_eq!((tests, failures), (3, 0));
    assert_eq!(cases[0].0, "max_pos_error_second_half_m<=5");
    // The same run, a criterion it cannot meet: exit 1, the summary says by how much.
    let (code, v, err) = hil(&[
        "sim",
        "--json",
        "--duration",
        "600",
        "--accept",
        "max_pos_error_second_half_m<=0.001,controller.resyncs==0",
        "--junit",
        xml.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "{err}");
    let j = &v["acceptance"]["judgements"][0];
    assert_eq!(j["passed"], false, "{v}");
    let by = j["by"].as_f64().unwrap();
    let value = v["max_pos_error_second_half_m"].as_f64().unwrap();
    assert!((by - (value - 0.001)).abs() < 1e-9, "{j}");
    assert!(
        err.contains("acceptance not met: max_pos_error_second_half_m<=0.001"),
        "{err}"
    );
    let (tests, failures, cases) = junit(&xml);
    let _ = std::fs::remove_file(&xml);
    assert_eq!((tests, failures), (2, 1));
    assert!(cases[0].1.contains("past the limit by"), "{cases:?}");
    assert_eq!(cases[1].1, "");
}

#[test]
fn a_scenarios_acceptance_table_is_judged_and_a_rig_failure_is_exit_2() {
    let scenario = scratch("scenario.toml");
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/scenarios/calm-short.toml"
    ))
    .unwrap();
    std::fs::write(
        &scenario,
        format!("{base}\n[acceptance]\ncriteria = [\"max_pos_error_second_half_m <= 0.0001\"]\n"),
    )
    .unwrap();
    let s = scenario.to_str().unwrap();
    // In one process and as three: the scenario's own criterion, not met.
    for cmd in ["sim", "run"] {
        let (code, v, err) = hil(&[cmd, "--json", "--scenario", s]);
        assert_eq!(code, 1, "{cmd}: {err}");
        assert_eq!(v["acceptance"]["passed"], false, "{cmd}: {v}");
    }
    // The rig cannot run (a controller configuration that does not exist): 2, not 1.
    let (code, _, err) = hil(&[
        "sim",
        "--json",
        "--scenario",
        s,
        "--controller-config",
        "/nonexistent.toml",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("exit status 2") && err.contains("/nonexistent.toml"),
        "{err}"
    );
    // Without criteria the same failure is the usual 1.
    let (code, _, _) = hil(&["sim", "--json", "--controller-config", "/nonexistent.toml"]);
    assert_eq!(code, 1);
    // A criterion that is not one is refused, naming it; --junit without criteria too.
    std::fs::write(
        &scenario,
        format!("{base}\n[acceptance]\ncriteria = [\"settle_s = 3\"]\n"),
    )
    .unwrap();
    let (code, _, err) = hil(&["sim", "--scenario", s]);
    assert_ne!(code, 0);
    assert!(
        err.contains("settle_s = 3") && err.contains("no comparison"),
        "{err}"
    );
    let (code, _, err) = hil(&["sim", "--duration", "5", "--junit", "/tmp/x.xml"]);
    assert_ne!(code, 0);
    assert!(err.contains("--junit needs acceptance criteria"), "{err}");
    let _ = std::fs::remove_file(&scenario);
}

/// Every suite of a JUnit file as Python's xml.etree reads it: (name, tests, failures).
fn junit_suites(path: &std::path::Path) -> Vec<(String, u64, u64)> {
    const PY: &str = r#"
import sys, json, xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
print(json.dumps([(s.get("name"), int(s.get("tests")), int(s.get("failures")))
                  for s in root.findall("testsuite")]))
"#;
    let out = Command::new("python3")
        .args(["-c", PY])
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn each_campaign_seed_and_each_sweep_row_is_a_suite() {
    let xml = scratch("many.xml");
    let x = xml.to_str().unwrap();
    let (code, v, err) = hil(&[
        "campaign",
        "--seeds",
        "3",
        "--duration",
        "600",
        "--json",
        "--accept",
        "max_pos_error_second_half_m<=5,settle_s<=600",
        "--junit",
        x,
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["acceptance"]["runs"], 3, "{v}");
    let suites = junit_suites(&xml);
    assert_eq!(suites.len(), 3, "{suites:?}");
    assert!(suites[0].0.contains("seed 16"), "{suites:?}");
    assert!(suites.iter().all(|s| s.1 == 2 && s.2 == 0), "{suites:?}");
    // A sweep over two ω_n with a criterion only one row meets: exit 1, that row failed.
    let (code, v, err) = hil(&[
        "sweep",
        "--sets",
        "1",
        "--omega-n",
        "0.04,0.06",
        "--json",
        "--accept",
        "omega_n<=0.05",
        "--junit",
        x,
    ]);
    assert_eq!(code, 1, "{err}");
    assert_eq!(
        v["acceptance"]["runs_failed"],
        serde_json::json!(["set 1 ω_n 0.060"]),
        "{v}"
    );
    let suites = junit_suites(&xml);
    let _ = std::fs::remove_file(&xml);
    assert_eq!(
        suites.iter().map(|s| s.2).collect::<Vec<_>>(),
        [0, 1],
        "{suites:?}"
    );
    assert!(err.contains("set 1 ω_n 0.060: omega_n<=0.05"), "{err}");
}
