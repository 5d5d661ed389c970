//! Low-level networks trained side by side, beside the study's stages. One network's training
//! runs on one thread (its hand-written gradient, `nearmiss_learn::branched_gradient`, uses no
//! parallelism at these sizes; under burn a quick-preset scenario ran at 110 % CPU), so on two
//! cores the CoIL network and the plain IL baseline, or two of Merge's CoIL restarts, take the
//! time of one. A network comes out the same either
//! way: its own data, seed and files, nothing shared with another.

use crate::imitation::{train_low_level, ImitationError};
use nearmiss_hreil::low_level::ModelError;
use nearmiss_learn::{Progress, TrainConfig};
use nearmiss_scenarios::Scenario;
use std::any::Any;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

/// At most this many networks train at once (each holds its own copy of the data).
const MAX_WORKERS: usize = 2;

/// Bytes a training holds per value of its data: the data set, its normalised copy and what
/// reading the files holds for a moment.
const BYTES_PER_VALUE: u64 = 3 * 4;

/// A network to train.
pub(crate) struct Job {
    /// Demonstration files.
    pub files: Vec<PathBuf>,
    /// The model directory.
    pub dir: PathBuf,
    /// The plain IL baseline (one branch) rather than CoIL.
    pub plain: bool,
    /// How.
    pub config: TrainConfig,
    /// Continue from the checkpoint in `dir`.
    pub resume: bool,
    /// The model exists (a resumed study): nothing to do.
    pub done: bool,
    /// About how much memory the training holds (from the files' sidecars).
    pub bytes: u64,
}

impl Job {
    /// A job for `dir`; with `resume`, a finished model is kept and a checkpoint continued.
    pub fn new(
        files: &[PathBuf],
        dir: PathBuf,
        plain: bool,
        config: TrainConfig,
        resume: bool,
    ) -> Self {
        let values: u64 = files
            .iter()
            .filter_map(|f| nearmiss_demos::read_sidecar(f).ok())
            .map(|sc| sc.rows * (sc.observation.components.len() as u64 + 2))
            .sum();
        Self {
            bytes: values * BYTES_PER_VALUE,
            files: files.to_vec(),
            resume: resume && dir.join("checkpoints").join("checkpoint.json").exists(),
            done: resume && dir.join("model.json").exists(),
            dir,
            plain,
            config,
        }
    }
}

type Outcome = Result<Result<(), ImitationError>, Box<dyn Any + Send>>;

enum Report {
    Epoch {
        job: usize,
        epoch: usize,
        loss: f64,
    },
    Done {
        job: usize,
        seconds: f64,
        outcome: Outcome,
    },
}

/// Networks training on worker threads; [`Trainers::wait`] collects them. Dropping it lets
/// the running ones finish, skips the queued ones and joins the threads, so nothing writes
/// into the study's directory after the study returned.
pub(crate) struct Trainers {
    reports: mpsc::Receiver<Report>,
    finished: Vec<Option<(f64, Outcome)>>,
    cancel: Arc<AtomicBool>,
    workers: Vec<JoinHandle<()>>,
}

/// A finished network.
pub(crate) struct Finished {
    /// Wall time of its training, seconds (0 when it existed).
    pub seconds: f64,
}

impl Trainers {
    /// Starts `jobs` (numbered by their position) on up to two threads, in order.
    pub fn start(scenario: Arc<Scenario>, jobs: Vec<Job>) -> Self {
        let n = jobs.len();
        let workers = workers_for(&jobs, available_memory());
        let queue = Arc::new(Mutex::new(
            jobs.into_iter().enumerate().collect::<VecDeque<_>>(),
        ));
        let cancel = Arc::new(AtomicBool::new(false));
        let (tx, reports) = mpsc::channel();
        let workers = (0..workers)
            .map(|_| {
                let (queue, cancel, tx) = (Arc::clone(&queue), Arc::clone(&cancel), tx.clone());
                let scenario = Arc::clone(&scenario);
                std::thread::spawn(move || loop {
                    if cancel.load(Ordering::Relaxed) {
                        return;
                    }
                    let next = queue.lock().map(|mut q| q.pop_front()).unwrap_or(None);
                    let Some((job, j)) = next else { return };
                    let start = Instant::now();
                    let outcome = if j.done {
                        Ok(Ok(()))
                    } else {
                        let progress = tx.clone();
                        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                            train_low_level(
                                &scenario,
                                &j.files,
                                &j.dir,
                                j.plain,
                                &j.config,
                                j.resume,
                                |p| {
                                    if let Progress::Epoch(epoch, loss) = p {
                                        let _ = progress.send(Report::Epoch { job, epoch, loss });
                                    }
                                },
                            )
                            .map(|_| ())
                        }))
                    };
                    let seconds = if j.done {
                        0.0
                    } else {
                        start.elapsed().as_secs_f64()
                    };
                    let failed = !matches!(outcome, Ok(Ok(())));
                    let _ = tx.send(Report::Done {
                        job,
                        seconds,
                        outcome,
                    });
                    if failed {
                        cancel.store(true, Ordering::Relaxed);
                    }
                })
            })
            .collect();
        Self {
            reports,
            finished: (0..n).map(|_| None).collect(),
            cancel,
            workers,
        }
    }

    /// Waits for every job in `jobs`, passing each epoch of any job to `on_epoch(job, epoch,
    /// validation loss)`; the first failure among them is returned, a panic re-raised.
    pub fn wait(
        &mut self,
        jobs: &[usize],
        mut on_epoch: impl FnMut(usize, usize, f64),
    ) -> Result<Vec<Finished>, ImitationError> {
        while jobs.iter().any(|&j| self.finished[j].is_none()) {
            match self.reports.recv() {
                Ok(Report::Epoch { job, epoch, loss }) => on_epoch(job, epoch, loss),
                Ok(Report::Done {
                    job,
                    seconds,
                    outcome,
                }) => self.finished[job] = Some((seconds, outcome)),
                // Every worker has stopped: a job after a failure was skipped.
                Err(_) => break,
            }
        }
        // A failure among these jobs first, then any other (a queued job was skipped after it).
        let failed = jobs
            .iter()
            .copied()
            .chain(0..self.finished.len())
            .find(|&j| matches!(self.finished[j], Some((_, Ok(Err(_)) | Err(_)))));
        if let Some(j) = failed {
            match self.finished[j].take() {
                Some((_, Ok(Err(e)))) => return Err(e),
                Some((_, Err(panic))) => std::panic::resume_unwind(panic),
                _ => {}
            }
        }
        jobs.iter()
            .map(|&j| match &self.finished[j] {
                Some((seconds, _)) => Ok(Finished { seconds: *seconds }),
                None => Err(ImitationError::Model(ModelError::Mismatch {
                    path: String::new(),
                    message: "a training was skipped after another one failed".into(),
                })),
            })
            .collect()
    }
}

/// How many of `jobs` may train at once: up to the cores, and two only where the two largest
/// fit in half of `available` bytes of memory (unknown: 4 GB), so that the full preset's
/// Merge (some 50 million rows per network) trains one network at a time on a small machine.
fn workers_for(jobs: &[Job], available: Option<u64>) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |p| p.get());
    let mut sizes: Vec<u64> = jobs.iter().filter(|j| !j.done).map(|j| j.bytes).collect();
    sizes.sort_unstable_by(|a, b| b.cmp(a));
    let two: u64 = sizes.iter().take(2).sum();
    let fits = two <= available.unwrap_or(8 << 30) / 2;
    let workers = if fits { MAX_WORKERS } else { 1 };
    workers.min(cores).min(sizes.len()).max(1)
}

/// `MemAvailable` of /proc/meminfo, bytes (None elsewhere).
fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

impl Drop for Trainers {
    fn drop(&mut self) {
        self.cancel.store(true, Ordering::Relaxed);
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_job_is_reported_and_the_queue_stops() {
        let scenario = Arc::new(Scenario::load("halting-car").unwrap());
        let missing = vec![PathBuf::from("/nonexistent/nearmiss/a.parquet")];
        let dir = std::env::temp_dir().join(format!("nearmiss-trainers-{}", std::process::id()));
        let jobs = (0..3)
            .map(|k| {
                Job::new(
                    &missing,
                    dir.join(k.to_string()),
                    k == 0,
                    TrainConfig::default(),
                    false,
                )
            })
            .collect();
        let mut t = Trainers::start(scenario, jobs);
        assert!(t.wait(&[0, 1, 2], |_, _, _| {}).is_err());
        assert!(!dir.exists());
    }

    #[test]
    fn two_train_at_once_only_where_the_memory_holds_them() {
        let job = |bytes, done| Job {
            files: Vec::new(),
            dir: PathBuf::new(),
            plain: false,
            config: TrainConfig::default(),
            resume: false,
            done,
            bytes,
        };
        let gb = 1u64 << 30;
        let two = if std::thread::available_parallelism().map_or(1, |p| p.get()) > 1 {
            2
        } else {
            1
        };
        let jobs = [job(3 * gb, false), job(2 * gb, false), job(9 * gb, true)];
        assert_eq!(workers_for(&jobs, Some(10 * gb)), two);
        assert_eq!(workers_for(&jobs, Some(9 * gb)), 1);
        assert_eq!(workers_for(&jobs, None), 1);
        assert_eq!(workers_for(&jobs[1..], None), 1);
        assert_eq!(workers_for(&jobs[..1], Some(100 * gb)), 1);
    }

    #[test]
    fn finished_jobs_are_kept_without_training() {
        let scenario = Arc::new(Scenario::load("halting-car").unwrap());
        let dir =
            std::env::temp_dir().join(format!("nearmiss-trainers-done-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("model.json"), "{}").unwrap();
        let job = Job::new(&[], dir.clone(), true, TrainConfig::default(), true);
        let mut t = Trainers::start(scenario, vec![job]);
        let done = t.wait(&[0], |_, _, _| panic!("no epochs")).unwrap();
        assert_eq!(done[0].seconds, 0.0);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
