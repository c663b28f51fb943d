//! Independent in-process runs spread over worker threads: the sweep's, the capability
//! analysis's and the campaign's. Each job is a pure function of its input (the runs are
//! deterministic by seed), so the results do not depend on which thread ran what, nor on how
//! many threads there were (`--jobs`).

use std::cell::Cell;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::Result;

thread_local! {
    /// The index of the worker this thread is, while it runs [`map`]'s jobs.
    static WORKER: Cell<Option<usize>> = const { Cell::new(None) };
}

/// The cores this process may use: `--jobs`'s default.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(2, |n| n.get())
}

/// Which of [`map`]'s workers the calling thread is (0-based), if it is one: `progress` can
/// count the workers that really ran jobs, which is what `--jobs` is checked by.
pub fn current_worker() -> Option<usize> {
    WORKER.with(Cell::get)
}

/// `f` over every job on `workers` threads (at least one, at most one a job); results in the
/// jobs' order. The first error is returned once every thread has stopped; `progress` is told
/// each completion, on the worker's thread.
pub fn map<T: Sync, R: Send>(
    jobs: &[T],
    workers: usize,
    f: impl Fn(&T) -> Result<R> + Sync,
    progress: impl Fn() + Sync,
) -> Result<Vec<R>> {
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<R>>> = Mutex::new((0..jobs.len()).map(|_| None).collect());
    let first_error = Mutex::new(None);
    let threads = workers.max(1).min(jobs.len().max(1));
    std::thread::scope(|scope| {
        for w in 0..threads {
            let (next, out, first_error, f, progress) = (&next, &out, &first_error, &f, &progress);
            scope.spawn(move || {
                WORKER.with(|c| c.set(Some(w)));
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(job) = jobs.get(i) else {
                        break;
                    };
                    match f(job) {
                        Ok(r) => out.lock().unwrap_or_else(|e| e.into_inner())[i] = Some(r),
                        Err(e) => {
                            first_error
                                .lock()
                                .unwrap_or_else(|e| e.into_inner())
                                .get_or_insert(e);
                        }
                    }
                    progress();
                }
            });
        }
    });
    if let Some(e) = first_error.into_inner().unwrap_or_else(|e| e.into_inner()) {
        return Err(e);
    }
    Ok(out
        .into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_iter()
        .flatten()
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    #[test]
    fn the_workers_are_as_many_as_asked_and_the_results_in_order() {
        let jobs: Vec<u64> = (0..40).collect();
        for workers in [1, 3] {
            let seen = Mutex::new(BTreeSet::new());
            let r = map(
                &jobs,
                workers,
                |&j| {
                    // Long enough that every worker gets a job when there are several.
                    std::thread::sleep(std::time::Duration::from_millis(2));
                    Ok(j * j)
                },
                || {
                    seen.lock().unwrap().insert(current_worker().unwrap());
                },
            )
            .unwrap();
            assert_eq!(r, jobs.iter().map(|j| j * j).collect::<Vec<_>>());
            let seen = seen.into_inner().unwrap();
            assert!(seen.len() <= workers && seen.iter().all(|&w| w < workers));
            if workers == 1 {
                assert_eq!(seen, BTreeSet::from([0]));
            }
        }
        assert_eq!(current_worker(), None, "the caller is no worker");
    }
}
