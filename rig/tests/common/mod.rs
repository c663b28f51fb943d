//! What the rig's integration tests share: running the installed-style `hil` binary.

use std::process::Command;

pub mod python_dp;

pub const HIL: &str = env!("CARGO_BIN_EXE_hil");

/// Runs `hil ARGS`, which must succeed, and parses its stdout as one JSON object.
#[allow(dead_code)] // not every test file runs hil for its JSON
pub fn hil(args: &[&str]) -> serde_json::Value {
    let out = Command::new(HIL).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "hil {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// paper-fig16 with `extra` TOML appended, written to a fresh file named `name` in the
/// temporary folder (the caller removes it).
#[allow(dead_code)]
pub fn paper_fig16_with(name: &str, extra: &str) -> std::path::PathBuf {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/scenarios/paper-fig16.toml"
    ))
    .unwrap();
    let dir = std::env::temp_dir().join(format!("rig-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, format!("{base}\n{extra}\n")).unwrap();
    path
}
