use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use super::*;
use crate::design::tests::sample;

/// A fresh directory under the system temp dir, removed on drop.
pub(crate) struct TempDir(pub(crate) PathBuf);

impl TempDir {
    pub(crate) fn new(tag: &str) -> TempDir {
        static N: AtomicUsize = AtomicUsize::new(0);
        let dir = std::env::temp_dir().join(format!(
            "nearmiss-survey-{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        TempDir(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn pid(s: &str) -> ParticipantId {
    ParticipantId::parse(s).unwrap()
}

fn survey() -> Survey {
    sample(&["hreil", "il"], 3)
}

#[test]
fn a_participant_answers_everything_and_gets_the_code() {
    let dir = TempDir::new("flow");
    let s = survey();
    let store = Store::open(&dir.0.join("answers.db"), &s).unwrap();
    let alice = pid("alice");
    let p = store.start(&s, &alice).unwrap();
    assert_eq!(
        p,
        Progress {
            next: Some(0),
            answered: 0,
            total: 8,
            code: None
        }
    );
    assert_eq!(store.start(&s, &alice).unwrap(), p, "start is idempotent");
    let order = s.order(&alice);
    for (k, item) in order.iter().enumerate() {
        let rating = match s.item(item.as_str()).unwrap() {
            crate::Item::Attention(a) => i64::from(a.expected),
            crate::Item::Trajectory(_) => 5,
        };
        let p = store.answer(&s, &alice, item.as_str(), rating).unwrap();
        assert_eq!(p.answered, k + 1);
        if k + 1 < order.len() {
            assert_eq!(p.next, Some(k + 1));
            assert_eq!(p.code, None);
        } else {
            assert_eq!(p.next, None);
            assert_eq!(p.code.as_deref(), Some(s.completion_code(&alice).as_str()));
        }
    }
    let rows = store.participants().unwrap();
    assert_eq!(rows.len(), 1);
    assert!(rows[0].consented && rows[0].completed_at.is_some());
    assert_eq!(rows[0].code, Some(s.completion_code(&alice)));
    assert_eq!(store.answers().unwrap().len(), 8);
    // A retried last answer after completion is still fine and changes nothing.
    let last = store
        .answers()
        .unwrap()
        .into_iter()
        .find(|a| a.item == order[7].as_str())
        .unwrap();
    let again = store.answer(&s, &alice, &last.item, last.rating).unwrap();
    assert_eq!(again.code, Some(s.completion_code(&alice)));
    assert_eq!(store.participants().unwrap(), rows);
}

#[test]
fn bad_answers_are_refused_as_user_errors() {
    let dir = TempDir::new("refuse");
    let s = survey();
    let store = Store::open(&dir.0.join("answers.db"), &s).unwrap();
    let bob = pid("bob");
    let e = store.answer(&s, &bob, "t01", 4).unwrap_err();
    assert!(matches!(e, StoreError::UnknownParticipant(_)), "{e}");
    assert!(e.is_user_error());
    assert!(matches!(
        store.progress(&s, &bob),
        Err(StoreError::UnknownParticipant(_))
    ));
    store.start(&s, &bob).unwrap();
    for (item, rating) in [("t99", 4), ("t01", 0), ("t01", 8), ("a1", -1)] {
        let e = store.answer(&s, &bob, item, rating).unwrap_err();
        assert!(e.is_user_error(), "{e}");
        assert!(
            matches!(
                e,
                StoreError::UnknownItem { .. } | StoreError::BadRating { .. }
            ),
            "{e}"
        );
    }
    store.answer(&s, &bob, "t01", 4).unwrap();
    let same = store.answer(&s, &bob, "t01", 4).unwrap();
    assert_eq!(same.answered, 1, "the same rating again is a no-op");
    let e = store.answer(&s, &bob, "t01", 5).unwrap_err();
    assert!(
        matches!(
            e,
            StoreError::AlreadyAnswered {
                stored: 4,
                given: 5,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.is_user_error() && e.to_string().contains("cannot be changed"));
    assert_eq!(store.answers().unwrap()[0].rating, 4);
    // Consent withdrawn by another writer of the file: answers are refused.
    store
        .lock()
        .execute("UPDATE participants SET consented = 0", [])
        .unwrap();
    let e = store.answer(&s, &bob, "t02", 4).unwrap_err();
    assert!(
        matches!(e, StoreError::NotConsented(_)) && e.is_user_error(),
        "{e}"
    );
    // The CHECK constraint holds even for writers that bypass the API.
    let raw = store.lock().execute(
        "INSERT INTO answers VALUES ('bob', 't03', 'trajectory', 9, 'x')",
        [],
    );
    assert!(raw.is_err());
}

#[test]
fn a_database_of_another_survey_or_design_is_refused() {
    let dir = TempDir::new("meta");
    let path = dir.0.join("answers.db");
    let s = survey();
    drop(Store::open(&path, &s).unwrap());
    let mut other = s.clone();
    other.id = "crossing-1".into();
    let e = Store::open(&path, &other).err().unwrap();
    assert!(
        matches!(e, StoreError::WrongSurvey { .. }) && e.is_user_error(),
        "{e}"
    );
    assert!(e.to_string().contains("another database file"), "{e}");
    let mut changed = s.clone();
    changed.trajectories[0].episode = 77;
    let e = Store::open(&path, &changed).err().unwrap();
    assert!(
        matches!(e, StoreError::DesignChanged { .. }) && e.is_user_error(),
        "{e}"
    );
    // A text fixed: accepted, and the stored survey follows it.
    let mut texts = s.clone();
    texts.title = "Fixed title".into();
    let store = Store::open(&path, &texts).unwrap();
    assert!(store.start(&s, &pid("x")).is_ok(), "same design");
    assert!(matches!(
        store.start(&other, &pid("x")),
        Err(StoreError::WrongSurvey { .. })
    ));
    drop(store);
    let (_, stored) = Store::open_existing(&path).unwrap();
    assert_eq!(stored, texts);
}

#[test]
fn files_that_are_not_survey_stores_are_refused() {
    let dir = TempDir::new("foreign");
    let s = survey();
    let junk = dir.0.join("junk.db");
    std::fs::write(&junk, vec![b'x'; 4096]).unwrap();
    let e = Store::open(&junk, &s).err().unwrap();
    assert!(e.is_user_error(), "{e}");
    let foreign = dir.0.join("foreign.db");
    Connection::open(&foreign)
        .unwrap()
        .execute_batch("CREATE TABLE t (x)")
        .unwrap();
    let e = Store::open(&foreign, &s).err().unwrap();
    assert!(
        matches!(e, StoreError::NotASurveyDatabase { .. }) && e.is_user_error(),
        "{e}"
    );
    let e = Store::open_existing(&dir.0.join("absent.db"))
        .err()
        .unwrap();
    assert!(
        matches!(e, StoreError::Missing(_)) && e.is_user_error(),
        "{e}"
    );
    assert!(
        !dir.0.join("absent.db").exists(),
        "open_existing creates nothing"
    );
    let e = Store::open(&dir.0.join("no/such/dir/a.db"), &s)
        .err()
        .unwrap();
    assert!(e.is_user_error(), "{e}");
}

#[test]
fn eight_threads_of_fifty_answers_all_land() {
    let dir = TempDir::new("threads");
    let s = Arc::new(sample(&["hreil", "il"], 25));
    let store = Arc::new(Store::open(&dir.0.join("answers.db"), &s).unwrap());
    let started = std::time::Instant::now();
    let handles: Vec<_> = (0..8)
        .map(|t| {
            let (s, store) = (Arc::clone(&s), Arc::clone(&store));
            std::thread::spawn(move || {
                let p = pid(&format!("thread-{t}"));
                store.start(&s, &p).unwrap();
                for (k, traj) in s.trajectories.iter().enumerate() {
                    let rating = 1 + ((t + k) % 7) as i64;
                    store.answer(&s, &p, &traj.id, rating).unwrap();
                }
            })
        })
        .collect();
    for h in handles {
        h.join().unwrap();
    }
    let elapsed = started.elapsed();
    let answers = store.answers().unwrap();
    assert_eq!(answers.len(), 400);
    for t in 0..8 {
        let p = pid(&format!("thread-{t}"));
        let progress = store.progress(&s, &p).unwrap();
        assert_eq!((progress.answered, progress.total), (50, 52));
    }
    eprintln!(
        "400 committed answers from 8 threads in {:.0} ms ({:.2} ms each)",
        elapsed.as_secs_f64() * 1e3,
        elapsed.as_secs_f64() * 1e3 / 400.0
    );
}

#[test]
fn answers_survive_a_store_that_was_never_closed() {
    let dir = TempDir::new("forget");
    let path = dir.0.join("answers.db");
    let s = survey();
    let carol = pid("carol");
    let order = s.order(&carol);
    let store = Store::open(&path, &s).unwrap();
    store.start(&s, &carol).unwrap();
    for item in &order[..5] {
        store.answer(&s, &carol, item.as_str(), 3).unwrap();
    }
    // No close, no checkpoint: the answers are in the WAL only.
    std::mem::forget(store);
    assert!(dir.0.join("answers.db-wal").exists());
    let store = Store::open(&path, &s).unwrap();
    assert_eq!(store.answers().unwrap().len(), 5);
    let p = store.progress(&s, &carol).unwrap();
    assert_eq!((p.next, p.answered), (Some(5), 5), "continues where it was");
}

/// Environment variable naming the database the crash child writes to.
const CRASH_DB: &str = "NEARMISS_SURVEY_CRASH_DB";

/// Not a test on its own: run by [`answers_survive_a_crashed_process`] in a child process,
/// which writes answers and aborts (no destructors, no close).
#[test]
fn crash_child() {
    let Some(path) = std::env::var_os(CRASH_DB) else {
        return;
    };
    let s = survey();
    let dave = pid("dave");
    let store = Store::open(Path::new(&path), &s).unwrap();
    store.start(&s, &dave).unwrap();
    for item in &s.order(&dave)[..6] {
        store.answer(&s, &dave, item.as_str(), 6).unwrap();
    }
    std::process::abort();
}

#[test]
fn answers_survive_a_crashed_process() {
    let dir = TempDir::new("abort");
    let path = dir.0.join("answers.db");
    let status = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "store::tests::crash_child", "--test-threads=1"])
        .env(CRASH_DB, &path)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(!status.success(), "the child should have aborted");
    let s = survey();
    let store = Store::open(&path, &s).unwrap();
    let answers = store.answers().unwrap();
    assert_eq!(answers.len(), 6, "{answers:?}");
    assert!(answers
        .iter()
        .all(|a| a.rating == 6 && a.participant == "dave"));
    assert_eq!(store.progress(&s, &pid("dave")).unwrap().next, Some(6));
}
