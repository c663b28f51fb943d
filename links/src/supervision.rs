//! What every binary's thin shell does the same way: log set-up, the stop signal, and telling
//! a supervisor (the `hil` launcher, or a script) that it is ready and what it did, through
//! files rather than log text, so neither depends on `RUST_LOG` nor on what stdout carries.

use std::io::Write;
use std::path::Path;

/// Set by a supervisor (the `hil` launcher) to its own pid in its children's environment.
pub const PARENT_PID_ENV: &str = "DP_HIL_PARENT_PID";

#[cfg(feature = "io")]
/// A supervised child (see [`PARENT_PID_ENV`]) asks the kernel for SIGTERM when its parent
/// dies, so a `kill -9` of `hil` leaves nothing running: the child stops as on Ctrl-C, its
/// summary written. If the parent is already gone (it died before this call), it exits now.
/// Without the variable (a program started by hand) it does nothing.
pub fn exit_with_parent() {
    let Some(parent) = std::env::var(PARENT_PID_ENV)
        .ok()
        .and_then(|v| v.parse::<i32>().ok())
    else {
        return;
    };
    #[cfg(target_os = "linux")]
    if let Err(e) = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM) {
        say(&format!("cannot ask to end with the parent: {e}"));
    }
    if nix::unistd::getppid().as_raw() != parent {
        say("the supervising process is gone: exiting");
        std::process::exit(1);
    }
}

#[cfg(all(feature = "io", target_os = "linux"))]
/// A sleep to an absolute deadline with the kernel's high-resolution timer (a timerfd woken
/// through tokio's reactor) instead of tokio's 1 ms timer wheel: the plant's publications and
/// the bridge's latency queue are paced to tens of microseconds, not to the next millisecond.
pub struct PreciseTimer {
    fd: tokio::io::unix::AsyncFd<TimerFdHandle>,
}

#[cfg(all(feature = "io", target_os = "linux"))]
/// tokio's `AsyncFd` wants `AsRawFd`; nix's `TimerFd` offers `AsFd`.
struct TimerFdHandle(nix::sys::timerfd::TimerFd);

#[cfg(all(feature = "io", target_os = "linux"))]
impl std::os::fd::AsRawFd for TimerFdHandle {
    fn as_raw_fd(&self) -> std::os::fd::RawFd {
        use std::os::fd::AsFd;
        self.0.as_fd().as_raw_fd()
    }
}

#[cfg(all(feature = "io", target_os = "linux"))]
impl PreciseTimer {
    /// A timer on CLOCK_MONOTONIC (tokio's `Instant` clock), non-blocking and close-on-exec,
    /// registered with the current tokio reactor (so it must be made inside a runtime).
    pub fn new() -> std::io::Result<Self> {
        use nix::sys::timerfd::{ClockId, TimerFd, TimerFlags};
        let fd = TimerFd::new(
            ClockId::CLOCK_MONOTONIC,
            TimerFlags::TFD_NONBLOCK | TimerFlags::TFD_CLOEXEC,
        )?;
        // Deprecated because a borrowed fd could be closed while registered (tokio#8587);
        // this handle owns its timerfd (an OwnedFd) for the AsyncFd's whole life, so it cannot.
        // The sound replacement, AsyncFd::register, is `unsafe`, which the workspace forbids.
        #[allow(deprecated)]
        let fd = tokio::io::unix::AsyncFd::new(TimerFdHandle(fd))?;
        Ok(Self { fd })
    }

    /// [`Self::sleep_until`] a deadline if there is one; never returns without one (for a
    /// `select!` branch that waits on a queue's next due time).
    pub async fn sleep_until_some(
        &mut self,
        deadline: Option<tokio::time::Instant>,
    ) -> std::io::Result<()> {
        match deadline {
            Some(d) => self.sleep_until(d).await,
            None => std::future::pending().await,
        }
    }

    /// Returns at `deadline` (at once if it has passed).
    // The timerfd is armed for the time left until a monotonic deadline.
    #[allow(clippy::disallowed_methods)]
    pub async fn sleep_until(&mut self, deadline: tokio::time::Instant) -> std::io::Result<()> {
        use nix::sys::time::TimeSpec;
        use nix::sys::timerfd::{Expiration, TimerSetTimeFlags};
        let left = deadline.saturating_duration_since(tokio::time::Instant::now());
        if left.is_zero() {
            return Ok(());
        }
        self.fd.get_ref().0.set(
            Expiration::OneShot(TimeSpec::from(left)),
            TimerSetTimeFlags::empty(),
        )?;
        loop {
            let mut guard = self.fd.readable().await?;
            // Non-blocking: EAGAIN until it has fired.
            match guard.get_inner().0.wait() {
                Ok(()) => return Ok(()),
                Err(nix::errno::Errno::EAGAIN) => guard.clear_ready(),
                Err(e) => return Err(e.into()),
            }
        }
    }
}

/// Why a shared frame key could not be loaded; both name the file.
#[derive(Debug, thiserror::Error)]
pub enum KeyFileError {
    /// The file could not be read.
    #[error("the key file {}: {source}", path.display())]
    Read {
        /// The file asked for.
        path: std::path::PathBuf,
        /// Why it could not be read.
        source: std::io::Error,
    },
    /// The file was read but holds no usable key (too short).
    #[error("the key file {}: {source}", path.display())]
    Invalid {
        /// The file asked for.
        path: std::path::PathBuf,
        /// What is wrong with its bytes.
        source: protocol::FrameError,
    },
}

/// Largest configuration, scenario or fault file read, bytes: 1 MiB, a hundred times the
/// largest shipped (the controller's commented default, 4 KiB). A TOML parser holds tens of
/// times its input: a 46 MB config took 3.1 GB, and `/dev/zero` reads until memory runs out.
pub const MAX_CONFIG_FILE_BYTES: u64 = 1 << 20;
/// Largest key file read, bytes: 4 KiB (a key is 32 bytes, 64 in hex).
pub const MAX_KEY_FILE_BYTES: u64 = 4 << 10;
/// Largest GPS recording read whole, bytes: 256 MiB, a day of a 5 Hz receiver writing every
/// sentence it has (the shipped recordings are 0.1-1.2 MB).
pub const MAX_RECORDING_BYTES: u64 = 256 << 20;

/// Reads the file at `path` whole, refusing one larger than `max` bytes after reading at most
/// one byte more (a device that never ends, `/dev/zero`, is refused as quickly).
pub fn read_bounded(path: &Path, max: u64) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let mut bytes = Vec::new();
    std::fs::File::open(path)?
        .take(max + 1)
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "larger than {max} bytes: not a file of this kind (a device such as /dev/zero?)"
            ),
        ));
    }
    Ok(bytes)
}

/// [`read_bounded`], as UTF-8 text.
pub fn read_text_bounded(path: &Path, max: u64) -> std::io::Result<String> {
    String::from_utf8(read_bounded(path, max)?).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("not UTF-8 text ({e})"),
        )
    })
}

/// Reads a shared frame key (see [`protocol::frame::FrameKey::from_file_bytes`]).
pub fn load_frame_key(path: &Path) -> Result<protocol::frame::FrameKey, KeyFileError> {
    let bytes = read_bounded(path, MAX_KEY_FILE_BYTES).map_err(|source| KeyFileError::Read {
        path: path.to_owned(),
        source,
    })?;
    protocol::frame::FrameKey::from_file_bytes(&bytes).map_err(|source| KeyFileError::Invalid {
        path: path.to_owned(),
        source,
    })
}

/// This process's peak resident memory so far, MB (Linux's VmHWM); none elsewhere.
pub fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb / 1024.0)
}

/// Writes to stdout, returning the error when it is closed (a pipe whose reader left) rather
/// than panicking as `println!` does.
pub fn print_out(text: &str) -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()
}

/// A binary's end: on error its message and its causes on one line (`error: a: b: c`) and
/// exit status 1. Never a backtrace (what `fn main() -> Result` prints under
/// `RUST_BACKTRACE=1`): a wrong address or a missing file is the user's to fix, and the chain
/// says how; a backtrace is for a panic, which is a bug.
pub fn exit_status<E>(result: Result<(), E>) -> std::process::ExitCode
where
    E: Into<Box<dyn std::error::Error + Send + Sync>>,
{
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            say(&format!("error: {}", error_chain(e.into().as_ref())));
            std::process::ExitCode::FAILURE
        }
    }
}

/// An error and its causes, `: `-joined; a cause whose text its error already ends with (an
/// error that both names its source in its message and returns it as `source()`) is said once.
pub fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let t = c.to_string();
        if !text.ends_with(&t) {
            text.push_str(": ");
            text.push_str(&t);
        }
        cause = c.source();
    }
    text
}

/// A line on stderr; a closed stderr is no reason to die, so its error is dropped.
pub fn say(line: &str) {
    let _ = writeln!(std::io::stderr().lock(), "{line}");
}

#[cfg(feature = "io")]
/// Logs to stderr through `tracing`, filtered by `RUST_LOG` (default `default_filter`),
/// coloured only on a terminal.
pub fn init_tracing(default_filter: &str) {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| default_filter.into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}

#[cfg(feature = "io")]
/// Resolves on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
        Ok(t) => t,
        Err(_) => return tokio::signal::ctrl_c().await.unwrap_or(()),
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
    }
}

/// Fails now, not after the run, if a file cannot be written at `path`: a file that exists
/// and is not a regular one (a device: `/dev/full`) takes one byte written to it; otherwise
/// its folder takes a one-byte probe file, written, synced and removed (a missing folder, a
/// read-only one, a full disk are all said here). Nothing at `path` itself is created.
pub fn check_output_path(path: &Path) -> std::io::Result<()> {
    use std::io::Write;
    if let Ok(meta) = std::fs::metadata(path) {
        if meta.is_dir() {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "is a folder, not a file",
            ));
        }
        if !meta.is_file() {
            let mut f = std::fs::OpenOptions::new().write(true).open(path)?;
            return f.write_all(b"\n").and_then(|()| f.flush());
        }
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let probe = dir.join(format!(".dp-hil-write-test-{}", std::process::id()));
    let written = std::fs::File::create(&probe).and_then(|mut f| {
        f.write_all(b"x")?;
        f.sync_all()
    });
    let _ = std::fs::remove_file(&probe);
    written
}

/// Writes `json` to `path` so that a reader polling for the file never sees half of it (a
/// temporary file beside it, then a rename).
pub fn write_file_atomically(path: &Path, json: &str) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".part");
    std::fs::write(&tmp, json)?;
    std::fs::rename(&tmp, path)
}

/// `--ready-file`: once the links are open, one JSON object (`{"ready": true, …}`, e.g. the
/// bridge's pty) written to the file, if one was asked for.
pub fn announce_ready(path: Option<&Path>, extra: &[(&str, &str)]) -> std::io::Result<()> {
    let Some(path) = path else { return Ok(()) };
    let mut json = String::from("{\"ready\":true");
    for (k, v) in extra {
        json.push_str(&format!(",{}:{}", quote(k), quote(v)));
    }
    json.push('}');
    write_file_atomically(path, &json)
}

/// A JSON string literal.
fn quote(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot read scenario x.toml: {0}")]
    struct Outer(#[source] std::io::Error);

    #[derive(Debug, thiserror::Error)]
    #[error("loading the run")]
    struct Top(#[source] Outer);

    #[test]
    fn a_cause_already_in_its_errors_text_is_said_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        assert_eq!(
            error_chain(&Top(Outer(io))),
            "loading the run: cannot read scenario x.toml: No such file"
        );
    }

    #[test]
    fn the_ready_file_is_one_json_object_with_its_fields_escaped() {
        let dir = std::env::temp_dir().join(format!("ready-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.ready");
        announce_ready(Some(&p), &[("pty", "/dev/pts/7"), ("odd", "a\"b\\c\n")]).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert_eq!(
            text,
            r#"{"ready":true,"pty":"/dev/pts/7","odd":"a\"b\\c\u000a"}"#
        );
        assert!(!dir.join("x.ready.part").exists());
        announce_ready(None, &[]).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }
}
