//! Where the rig's fixtures come from (the scenarios, the controller's default configuration,
//! the default GPS recordings with their provenance): `--fixtures DIR`, else
//! `$DP_HIL_FIXTURES`, else the source tree the binary was built from while it still exists,
//! else the copies embedded in the binary, written out once to a per-user cache. So an
//! installed `hil` runs from any directory with no source tree.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{Context, Result, bail};
use sha2::{Digest, Sha256};

/// The environment variable naming a fixtures directory.
pub const FIXTURES_ENV: &str = "DP_HIL_FIXTURES";

macro_rules! embed {
    ($($path:literal),* $(,)?) => {
        &[$(($path, include_bytes!(concat!("../../fixtures/", $path)))),*]
    };
}

/// What an installed `hil` carries: every shipped scenario, the controller's default
/// configuration, the default position recording and the heading fallback, and the
/// provenance and licences that go with the recordings.
static EMBEDDED: &[(&str, &[u8])] = embed!(
    "scenarios/calm-fig14.toml",
    "scenarios/calm-short.toml",
    "scenarios/faults-dropout.toml",
    "scenarios/paper-fig14.toml",
    "scenarios/paper-fig16.toml",
    "scenarios/paper-fig16-wind.toml",
    "scenarios/paper-sweep-set1.toml",
    "scenarios/paper-sweep-set2.toml",
    "scenarios/paper-sweep-set3.toml",
    "scenarios/three-gnss.toml",
    "controller/default.toml",
    "gps-noise/gpsd_ublox-zed-f9p_hpg1.11.log",
    "gps-noise/bosch_nmea_navsat_driver_trimble.log",
    "gps-noise/PROVENANCE.md",
    "gps-noise/licenses/gpsd-COPYING.txt",
    "gps-noise/licenses/boschresearch-nmea_navsat_driver-LICENSE.txt",
);

static ROOT: OnceLock<PathBuf> = OnceLock::new();

/// Chooses the fixtures directory once for this process (the `--fixtures` flag, if any).
/// Later calls keep the first choice.
pub fn init(flag: Option<&Path>) -> Result<&'static Path> {
    if let Some(r) = ROOT.get() {
        return Ok(r);
    }
    let root = locate(flag)?;
    Ok(ROOT.get_or_init(|| root))
}

/// The fixtures directory (chosen without a flag if [`init`] was not called).
pub fn root() -> &'static Path {
    ROOT.get_or_init(|| locate(None).unwrap_or_else(|_| PathBuf::from("fixtures")))
}

fn locate(flag: Option<&Path>) -> Result<PathBuf> {
    if let Some(d) = flag {
        return existing(d, "--fixtures");
    }
    if let Some(d) = std::env::var_os(FIXTURES_ENV) {
        return existing(Path::new(&d), FIXTURES_ENV);
    }
    let tree = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures");
    if tree.join("scenarios/paper-fig16.toml").is_file() {
        return Ok(tree);
    }
    materialise()
}

fn existing(d: &Path, from: &str) -> Result<PathBuf> {
    if !d.join("scenarios").is_dir() {
        bail!(
            "{from} names {}, which has no scenarios/ folder (a fixtures directory holds scenarios/, controller/ and gps-noise/)",
            d.display()
        );
    }
    Ok(d.to_path_buf())
}

/// Writes the embedded fixtures to `<cache>/dp-hil/fixtures-<hash>` unless they are there
/// already, and returns that directory.
fn materialise() -> Result<PathBuf> {
    let mut h = Sha256::new();
    for (p, bytes) in EMBEDDED {
        h.update(p.as_bytes());
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(bytes);
    }
    let digest = h.finalize();
    let tag: String = digest[..8].iter().map(|b| format!("{b:02x}")).collect();
    let cache = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir);
    let dir = cache.join("dp-hil").join(format!("fixtures-{tag}"));
    if dir.join(".complete").is_file() {
        return Ok(dir);
    }
    // Written beside, then renamed into place: a concurrent `hil` never sees half a set.
    let tmp = cache
        .join("dp-hil")
        .join(format!(".fixtures-{tag}-{}", std::process::id()));
    for (p, bytes) in EMBEDDED {
        let f = tmp.join(p);
        if let Some(parent) = f.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("creating {}", parent.display()))?;
        }
        std::fs::write(&f, bytes).with_context(|| format!("writing {}", f.display()))?;
    }
    std::fs::write(tmp.join(".complete"), b"")
        .with_context(|| format!("writing {}", tmp.display()))?;
    match std::fs::rename(&tmp, &dir) {
        Ok(()) => Ok(dir),
        // Another process got there first: use its copy.
        Err(_) if dir.join(".complete").is_file() => {
            let _ = std::fs::remove_dir_all(&tmp);
            Ok(dir)
        }
        Err(e) => Err(e).with_context(|| format!("moving the fixtures to {}", dir.display())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_fixtures_equal_the_source_trees() {
        let tree = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures");
        for (p, bytes) in EMBEDDED {
            assert_eq!(
                std::fs::read(tree.join(p)).unwrap(),
                *bytes,
                "{p} differs from the tree"
            );
        }
        // Every shipped scenario is embedded.
        for e in std::fs::read_dir(tree.join("scenarios")).unwrap() {
            let name = format!("scenarios/{}", e.unwrap().file_name().to_string_lossy());
            assert!(
                EMBEDDED.iter().any(|(p, _)| *p == name),
                "{name} is not embedded"
            );
        }
    }

    #[test]
    fn a_named_directory_without_scenarios_is_refused_by_name() {
        let e = locate(Some(Path::new("/nonexistent/fixtures"))).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/fixtures"), "{e}");
    }
}
