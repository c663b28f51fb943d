//! How a multi-run command tells the user how far it is, on stderr: an indicatif bar on a
//! terminal, or where there is none (CI logs, a batch job's output file) a line every few
//! seconds with done/total, the rate and the time left. Also where `--jobs` is checked: the
//! workers that really ran a job are counted as they report.

use std::collections::BTreeSet;
use std::io::IsTerminal;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};

/// Between two progress lines: often enough that a log shows a live job, seldom enough that
/// an hour's campaign leaves a few hundred lines, not thousands.
const LINE_EVERY: Duration = Duration::from_secs(5);

/// `--progress`'s value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum)]
pub enum ProgressMode {
    /// A bar when stderr is a terminal, lines otherwise.
    #[default]
    Auto,
    /// The bar (indicatif draws it only on a terminal).
    Bar,
    /// A line every 5 s (and at the first run done, and at the end): done/total, rate, ETA.
    Lines,
    /// Nothing.
    Off,
}

/// `--jobs` and `--progress`: how a multi-run command spreads its runs over this machine and
/// what it says while it does.
#[derive(Args, Debug, Clone, Default)]
pub struct RunnerArgs {
    /// Worker threads (default: the cores this process may use). The results do not depend
    /// on it: each run is a pure function of its seed.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub jobs: Option<u64>,
    /// Progress on stderr: auto (a bar on a terminal, lines otherwise), bar, lines, off.
    #[arg(long, value_enum, default_value_t = ProgressMode::Auto)]
    pub progress: ProgressMode,
}

impl RunnerArgs {
    /// The worker threads to use.
    pub fn workers(&self) -> usize {
        self.jobs
            .map_or_else(crate::parallel::cores, |j| j as usize)
    }
}

/// What a finished piece of work reports besides its result.
#[derive(Debug, Clone, Copy)]
pub struct Done {
    /// Its wall time, s.
    pub wall_s: f64,
    /// The workers that ran at least one of its jobs.
    pub workers: usize,
}

/// Runs `work` under progress of `len` `unit`s (ticked by the closure it is given, from any
/// thread), labelled `label` (`hil campaign`, `hil campaign shard 2/4`), in `mode`.
// reason: progress timing (rate, ETA, the lines' period) is the shell's; nothing is controlled by it.
#[allow(clippy::disallowed_methods)]
pub fn with_progress<T>(
    mode: ProgressMode,
    label: &str,
    len: u64,
    unit: &str,
    work: impl FnOnce(&(dyn Fn() + Sync)) -> T,
) -> (T, Done) {
    let mode = match mode {
        ProgressMode::Auto if std::io::stderr().is_terminal() => ProgressMode::Bar,
        ProgressMode::Auto => ProgressMode::Lines,
        m => m,
    };
    let start = Instant::now();
    let done = AtomicU64::new(0);
    let workers = Mutex::new(BTreeSet::new());
    let finished = (Mutex::new(false), Condvar::new());
    let line = |n: u64| {
        let elapsed = start.elapsed().as_secs_f64();
        let rate = n as f64 / elapsed.max(1e-9);
        let eta = if n == 0 {
            "ETA unknown".to_string()
        } else {
            format!("ETA {}", duration_text(len.saturating_sub(n) as f64 / rate))
        };
        eprintln!(
            "{label}: {n}/{len} {unit} ({:.0} %), {} {unit}/s, {eta}",
            100.0 * n as f64 / len.max(1) as f64,
            rate_text(rate)
        );
    };
    let bar = (mode == ProgressMode::Bar).then(|| {
        let bar = indicatif::ProgressBar::new(len);
        bar.set_style(
            indicatif::ProgressStyle::with_template(&format!(
                "{{bar:40}} {{pos}}/{{len}} {unit} {{elapsed_precise}} ETA {{eta}}"
            ))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    });
    let tick = || {
        if let Some(w) = crate::parallel::current_worker() {
            workers.lock().unwrap_or_else(|e| e.into_inner()).insert(w);
        }
        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
        if let Some(b) = &bar {
            b.inc(1);
        }
        // The first run done gives the first estimate of the rate: say it at once rather
        // than after a silent period.
        if mode == ProgressMode::Lines && n == 1 && len > 1 {
            line(n);
        }
    };
    let r = std::thread::scope(|scope| {
        if mode == ProgressMode::Lines {
            scope.spawn(|| {
                let (lock, cv) = &finished;
                let mut end = lock.lock().unwrap_or_else(|e| e.into_inner());
                loop {
                    let (g, timeout) = cv
                        .wait_timeout(end, LINE_EVERY)
                        .unwrap_or_else(|e| e.into_inner());
                    end = g;
                    if *end {
                        break;
                    }
                    if timeout.timed_out() {
                        line(done.load(Ordering::Relaxed));
                    }
                }
            });
        }
        let r = work(&tick);
        let (lock, cv) = &finished;
        *lock.lock().unwrap_or_else(|e| e.into_inner()) = true;
        cv.notify_all();
        r
    });
    let wall_s = start.elapsed().as_secs_f64();
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let workers = workers
        .into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .len();
    if mode == ProgressMode::Lines {
        let n = done.load(Ordering::Relaxed);
        eprintln!(
            "{label}: {n}/{len} {unit} in {}, {} {unit}/s, {workers} worker{}",
            duration_text(wall_s),
            rate_text(n as f64 / wall_s.max(1e-9)),
            if workers == 1 { "" } else { "s" }
        );
    }
    (r, Done { wall_s, workers })
}

/// A rate with three significant digits or so.
fn rate_text(rate: f64) -> String {
    if rate >= 10.0 {
        format!("{rate:.0}")
    } else if rate >= 1.0 {
        format!("{rate:.1}")
    } else {
        format!("{rate:.2}")
    }
}

/// Seconds as a person reads them: 42 s, 3 min 20 s, 2 h 05 min.
pub fn duration_text(s: f64) -> String {
    if !s.is_finite() {
        return "unknown".into();
    }
    let s = s.max(0.0);
    if s < 10.0 {
        format!("{s:.1} s")
    } else if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        let m = (s / 60.0).floor();
        format!("{m:.0} min {:02.0} s", (s - 60.0 * m).floor())
    } else {
        let h = (s / 3600.0).floor();
        format!("{h:.0} h {:02.0} min", ((s - 3600.0 * h) / 60.0).floor())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_as_a_person_reads_them() {
        assert_eq!(duration_text(4.25), "4.2 s");
        assert_eq!(duration_text(42.4), "42 s");
        assert_eq!(duration_text(200.0), "3 min 20 s");
        assert_eq!(duration_text(7500.0), "2 h 05 min");
        assert_eq!(duration_text(f64::INFINITY), "unknown");
    }

    #[test]
    fn the_work_is_counted_and_its_workers_too() {
        let jobs: Vec<u32> = (0..6).collect();
        let (r, done) = with_progress(ProgressMode::Off, "test", 6, "runs", |tick| {
            crate::parallel::map(&jobs, 2, |&j| Ok(j + 1), tick)
        });
        assert_eq!(r.unwrap(), vec![1, 2, 3, 4, 5, 6]);
        assert!((1..=2).contains(&done.workers));
    }
}
