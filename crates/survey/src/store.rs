//! The answers, in SQLite (bundled, WAL, `synchronous=FULL`).
//!
//! **Durability.** Every call that changes something runs in its own transaction, committed
//! before it returns; with `synchronous=FULL` in WAL mode a commit is on disk (the WAL is
//! synced) when it returns. So a server may acknowledge an answer as soon as
//! [`Store::answer`] returns, and a crash afterwards loses nothing: a participant who comes
//! back continues at [`Progress::next`].
//!
//! **Threads.** A [`Store`] holds one connection behind a `Mutex`, and is `Send + Sync`
//! (share it in an `Arc`). SQLite lets one writer at a time commit whatever the number of
//! connections, and nearly every call here writes or is part of a read-check-write, so a pool
//! would add only waiting and `SQLITE_BUSY` retries; one connection makes the calls of one
//! process strictly serial, which is also what makes "one answer per (participant, item)" a
//! plain check. The cost is an fsync per answer under the lock: about a millisecond, against
//! 200 participants answering every few seconds. Writes take the database's write lock at the
//! start of their transaction (`BEGIN IMMEDIATE`) and a busy timeout of 5 s, so a second
//! process (the analysis reading while the server runs, or a second server) waits rather than
//! failing.
//!
//! **One survey per database.** The `meta` table records the survey's id, its
//! [`Survey::design_hash`] and the survey itself (so `nearmiss survey analyze DB` needs only the
//! database, see [`Store::open_existing`]). Opening a database made for another survey, or for
//! the same id with other items, seed or secret, is refused: answers would be mislabelled.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

use rusqlite::{params, Connection, ErrorCode, OpenFlags, OptionalExtension, TransactionBehavior};
use serde::{Deserialize, Serialize};

use crate::design::{ItemKind, Survey};
use crate::participant::ParticipantId;

/// The schema this version writes; a database with a newer one is refused.
pub const SCHEMA_VERSION: u32 = 1;

/// How long a call waits for another process's write lock before failing.
const BUSY_TIMEOUT: Duration = Duration::from_secs(5);

/// SQLite's current UTC time as ISO 8601 with milliseconds (`2026-12-15T14:22:57.123Z`).
const NOW: &str = "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')";

/// Where a participant is in the survey.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Progress {
    /// Index into the participant's [`Survey::order`] of the first unanswered item; `None`
    /// when every item is answered.
    pub next: Option<usize>,
    /// How many items are answered.
    pub answered: usize,
    /// How many items there are.
    pub total: usize,
    /// The completion code, once every item is answered.
    pub code: Option<String>,
}

/// One stored answer.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct AnswerRow {
    /// Who answered.
    pub participant: String,
    /// The item's id.
    pub item: String,
    /// A trajectory or an attention check.
    pub kind: ItemKind,
    /// The rating, on the survey's scale.
    pub rating: i64,
    /// When it was stored, UTC, ISO 8601 (`2026-12-15T14:22:57.123Z`).
    pub answered_at: String,
}

/// One participant who started.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ParticipantRow {
    /// The participant's id.
    pub id: String,
    /// When they started (gave consent), UTC, ISO 8601.
    pub started_at: String,
    /// Whether they consented.
    pub consented: bool,
    /// When they answered the last item, if they did.
    pub completed_at: Option<String>,
    /// Their completion code, once completed.
    pub code: Option<String>,
}

/// What went wrong with the store. The first group are the participant's or the operator's
/// to fix ([`StoreError::is_user_error`]); SQLite failures are ours unless they name a path
/// that cannot be opened.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The item is not in the survey.
    #[error("item {item:?} is not in survey {survey:?}; answer one of the survey's items")]
    UnknownItem {
        /// The item id given.
        item: String,
        /// The survey's id.
        survey: String,
    },
    /// The rating is off the scale.
    #[error("rating {rating} is outside the scale {min}-{max}; choose a whole number from {min} to {max}")]
    BadRating {
        /// The rating given.
        rating: i64,
        /// The scale's lowest rating.
        min: u8,
        /// The scale's highest rating.
        max: u8,
    },
    /// The item was already answered with another rating; answers cannot be changed.
    #[error("item {item:?} was already answered with {stored} by participant {participant}; answers cannot be changed, continue with the next item")]
    AlreadyAnswered {
        /// The participant.
        participant: String,
        /// The item.
        item: String,
        /// The rating stored.
        stored: i64,
        /// The rating refused.
        given: i64,
    },
    /// The participant has not consented.
    #[error("participant {0} has not consented; start the survey (consent page) first")]
    NotConsented(String),
    /// The participant never started.
    #[error("participant {0} is unknown; start the survey (consent page) first")]
    UnknownParticipant(String),
    /// The database belongs to another survey.
    #[error("{}: this database holds answers to survey {stored:?}, not {given:?}; use another database file for this survey", path.display())]
    WrongSurvey {
        /// The database.
        path: PathBuf,
        /// The survey it was made for.
        stored: String,
        /// The survey given.
        given: String,
    },
    /// The database was made for the same survey id with other items, seed or secret.
    #[error("{}: survey {survey:?} has changed since answers were stored (items, methods, episodes, seed, scale or secret differ); restore the survey file that made this database, or give the changed survey a new id and a new database", path.display())]
    DesignChanged {
        /// The database.
        path: PathBuf,
        /// The survey's id.
        survey: String,
    },
    /// The file is an SQLite database but not a survey store, or has a newer schema.
    #[error("{}: {reason}", path.display())]
    NotASurveyDatabase {
        /// The file.
        path: PathBuf,
        /// What is wrong and what to do.
        reason: String,
    },
    /// The database to analyse does not exist.
    #[error("{}: no such database; give the file the survey server wrote", .0.display())]
    Missing(PathBuf),
    /// The survey stored in the database cannot be read back (a damaged database).
    #[error("{}: the survey stored in this database is unreadable: {message}", path.display())]
    StoredSurvey {
        /// The database.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// SQLite failed.
    #[error("{}: {source}", path.display())]
    Sqlite {
        /// The database.
        path: PathBuf,
        /// The cause.
        source: rusqlite::Error,
    },
}

impl StoreError {
    /// Whether the participant or the operator can fix it (exit 2, HTTP 4xx): an unknown item,
    /// a bad rating, a changed answer, no consent, an unknown participant, a database of
    /// another survey, a path that cannot be opened. A failing disk, a corrupt database or a
    /// busy timeout is ours (exit 1, HTTP 5xx).
    pub fn is_user_error(&self) -> bool {
        match self {
            StoreError::UnknownItem { .. }
            | StoreError::BadRating { .. }
            | StoreError::AlreadyAnswered { .. }
            | StoreError::NotConsented(_)
            | StoreError::UnknownParticipant(_)
            | StoreError::WrongSurvey { .. }
            | StoreError::DesignChanged { .. }
            | StoreError::NotASurveyDatabase { .. }
            | StoreError::Missing(_) => true,
            StoreError::StoredSurvey { .. } => false,
            StoreError::Sqlite { source, .. } => matches!(
                source.sqlite_error_code(),
                Some(
                    ErrorCode::CannotOpen
                        | ErrorCode::ReadOnly
                        | ErrorCode::NotADatabase
                        | ErrorCode::PermissionDenied
                )
            ),
        }
    }
}

/// The answer store of one survey (see the module docs).
pub struct Store {
    conn: Mutex<Connection>,
    path: PathBuf,
    survey_id: String,
    design_hash: String,
}

impl Store {
    /// Opens the store of `survey` at `path`, creating the file and its schema if new. Refuses
    /// a database made for another survey, or for this one before its design changed; records
    /// the survey's current texts.
    pub fn open(path: &Path, survey: &Survey) -> Result<Store, StoreError> {
        let conn = Connection::open(path).map_err(|e| sqlite(path, e))?;
        let store = Store::configure(conn, path, survey.id.clone(), survey.design_hash())?;
        {
            let mut conn = store.lock();
            let tx = conn
                .transaction_with_behavior(TransactionBehavior::Immediate)
                .map_err(|e| store.err(e))?;
            match read_meta(&tx, path)? {
                None => create_schema(&tx, survey).map_err(|e| store.err(e))?,
                Some(meta) => {
                    if meta.survey_id != survey.id {
                        return Err(StoreError::WrongSurvey {
                            path: path.to_path_buf(),
                            stored: meta.survey_id,
                            given: survey.id.clone(),
                        });
                    }
                    if meta.design_hash != store.design_hash {
                        return Err(StoreError::DesignChanged {
                            path: path.to_path_buf(),
                            survey: survey.id.clone(),
                        });
                    }
                    // Same design: keep the latest texts (a fixed typo) for the analysis.
                    tx.execute(
                        "UPDATE meta SET value = ?1 WHERE key = 'survey'",
                        [survey_json(survey)],
                    )
                    .map_err(|e| store.err(e))?;
                }
            }
            tx.commit().map_err(|e| store.err(e))?;
        }
        Ok(store)
    }

    /// Opens an existing store (never creates one) and returns it with the survey it was made
    /// for, as `nearmiss survey analyze DB` needs.
    pub fn open_existing(path: &Path) -> Result<(Store, Survey), StoreError> {
        if !path.exists() {
            return Err(StoreError::Missing(path.to_path_buf()));
        }
        let flags = OpenFlags::SQLITE_OPEN_READ_WRITE
            | OpenFlags::SQLITE_OPEN_URI
            | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        let conn = Connection::open_with_flags(path, flags).map_err(|e| sqlite(path, e))?;
        let store = Store::configure(conn, path, String::new(), String::new())?;
        let meta = {
            let conn = store.lock();
            read_meta(&conn, path)?.ok_or_else(|| StoreError::NotASurveyDatabase {
                path: path.to_path_buf(),
                reason:
                    "an empty database, not a survey store; give the file the survey server wrote"
                        .into(),
            })?
        };
        let survey: Survey =
            serde_json::from_str(&meta.survey).map_err(|e| StoreError::StoredSurvey {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
        if survey.design_hash() != meta.design_hash {
            return Err(StoreError::StoredSurvey {
                path: path.to_path_buf(),
                message: "its design hash does not match the one recorded".into(),
            });
        }
        let store = Store {
            survey_id: survey.id.clone(),
            design_hash: meta.design_hash,
            ..store
        };
        Ok((store, survey))
    }

    fn configure(
        conn: Connection,
        path: &Path,
        survey_id: String,
        design_hash: String,
    ) -> Result<Store, StoreError> {
        conn.busy_timeout(BUSY_TIMEOUT)
            .map_err(|e| sqlite(path, e))?;
        // journal_mode answers with the mode in force; anything but WAL (e.g. a read-only
        // directory) would silently lose the concurrency and durability promised above.
        let mode: String = conn
            .query_row("PRAGMA journal_mode=WAL", [], |r| r.get(0))
            .map_err(|e| sqlite(path, e))?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(StoreError::NotASurveyDatabase {
                path: path.to_path_buf(),
                reason: format!(
                    "could not switch the database to WAL mode (it stays in {mode:?}); put it on a local, writable file system"
                ),
            });
        }
        conn.execute_batch("PRAGMA synchronous=FULL; PRAGMA foreign_keys=ON;")
            .map_err(|e| sqlite(path, e))?;
        Ok(Store {
            conn: Mutex::new(conn),
            path: path.to_path_buf(),
            survey_id,
            design_hash,
        })
    }

    /// The database file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Records that `participant` consented and started (idempotent: a second call changes
    /// nothing) and returns where they are.
    pub fn start(
        &self,
        survey: &Survey,
        participant: &ParticipantId,
    ) -> Result<Progress, StoreError> {
        self.check_survey(survey)?;
        let mut conn = self.lock();
        let tx = conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(|e| self.err(e))?;
        tx.execute(
            &format!(
                "INSERT INTO participants (id, started_at, consented) VALUES (?1, {NOW}, 1)
                 ON CONFLICT (id) DO UPDATE SET consented = 1"
            ),
            [participant.as_str()],
        )
        .map_err(|e| self.err(e))?;
        let progress = progress_in(&tx, survey, participant).map_err(|e| self.err(e))?;
        tx.commit().map_err(|e| self.err(e))?;
        Ok(progress)
    }

    /// Stores `participant`'s `rating` of `item`, committed to disk before returning. The same
    /// rating again is accepted (a retried request); another rating for an answered item is
    /// refused ([`StoreError::AlreadyAnswered`]). The answer that completes the survey also
    /// records the completion and its code.
    pub fn answer(
        &self,
        survey: &Survey,
        participant: &ParticipantId,
        item: &str,
        rating: i64,
    ) -> Result<Progress, StoreError> {
        self.check_survey(survey)?;
        let kind = survey
            .item(item)
            .ok_or_else(|| StoreError::UnknownItem {
                item: item.to_string(),
                survey: survey.id.clone(),
            })?
            .kind();
        if !survey.scale.contains(rating) {
            return Err(StoreError::BadRating {
                rating,
                min: survey.scale.min,
                max: survey.scale.max,
            });
        }
        let mut conn = self.lock();
        let tx = conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(|e| self.err(e))?;
        self.check_consented(&tx, participant)?;
        let stored: Option<i64> = tx
            .query_row(
                "SELECT rating FROM answers WHERE participant = ?1 AND item = ?2",
                [participant.as_str(), item],
                |r| r.get(0),
            )
            .optional()
            .map_err(|e| self.err(e))?;
        match stored {
            Some(s) if s == rating => {}
            Some(s) => {
                return Err(StoreError::AlreadyAnswered {
                    participant: participant.to_string(),
                    item: item.to_string(),
                    stored: s,
                    given: rating,
                })
            }
            None => {
                tx.execute(
                    &format!(
                        "INSERT INTO answers (participant, item, kind, rating, answered_at)
                         VALUES (?1, ?2, ?3, ?4, {NOW})"
                    ),
                    params![participant.as_str(), item, kind.as_str(), rating],
                )
                .map_err(|e| self.err(e))?;
            }
        }
        let mut progress = progress_in(&tx, survey, participant).map_err(|e| self.err(e))?;
        if progress.next.is_none() && progress.code.is_none() {
            let code = survey.completion_code(participant);
            tx.execute(
                &format!(
                    "UPDATE participants SET completed_at = {NOW}, code = ?2
                     WHERE id = ?1 AND completed_at IS NULL"
                ),
                [participant.as_str(), &code],
            )
            .map_err(|e| self.err(e))?;
            progress.code = Some(code);
        }
        tx.commit().map_err(|e| self.err(e))?;
        Ok(progress)
    }

    /// Where `participant` is: the next unanswered item of their order, counts, and their
    /// code once complete.
    pub fn progress(
        &self,
        survey: &Survey,
        participant: &ParticipantId,
    ) -> Result<Progress, StoreError> {
        self.check_survey(survey)?;
        let conn = self.lock();
        self.check_consented(&conn, participant)?;
        progress_in(&conn, survey, participant).map_err(|e| self.err(e))
    }

    /// Every answer of every participant, for the analysis and the export (never for a
    /// participant-facing call), ordered by participant, then time.
    pub fn answers(&self) -> Result<Vec<AnswerRow>, StoreError> {
        let conn = self.lock();
        let mut stmt = conn
            .prepare(
                "SELECT participant, item, kind, rating, answered_at FROM answers
                 ORDER BY participant, answered_at, item",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([], |r| {
                let kind: String = r.get(2)?;
                Ok(AnswerRow {
                    participant: r.get(0)?,
                    item: r.get(1)?,
                    // The CHECK constraint admits only these two values.
                    kind: ItemKind::parse(&kind).unwrap_or(ItemKind::Trajectory),
                    rating: r.get(3)?,
                    answered_at: r.get(4)?,
                })
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.err(e))
    }

    /// Every participant who started, ordered by id.
    pub fn participants(&self) -> Result<Vec<ParticipantRow>, StoreError> {
        let conn = self.lock();
        let mut stmt = conn
            .prepare(
                "SELECT id, started_at, consented, completed_at, code FROM participants ORDER BY id",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([], |r| {
                Ok(ParticipantRow {
                    id: r.get(0)?,
                    started_at: r.get(1)?,
                    consented: r.get(2)?,
                    completed_at: r.get(3)?,
                    code: r.get(4)?,
                })
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.err(e))
    }

    fn lock(&self) -> MutexGuard<'_, Connection> {
        // A panic while holding the lock rolled its transaction back (Transaction's drop), so
        // the connection is still consistent.
        self.conn.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn err(&self, source: rusqlite::Error) -> StoreError {
        sqlite(&self.path, source)
    }

    fn check_survey(&self, survey: &Survey) -> Result<(), StoreError> {
        if survey.id != self.survey_id {
            return Err(StoreError::WrongSurvey {
                path: self.path.clone(),
                stored: self.survey_id.clone(),
                given: survey.id.clone(),
            });
        }
        if survey.design_hash() != self.design_hash {
            return Err(StoreError::DesignChanged {
                path: self.path.clone(),
                survey: survey.id.clone(),
            });
        }
        Ok(())
    }

    fn check_consented(&self, conn: &Connection, p: &ParticipantId) -> Result<(), StoreError> {
        let consented: Option<bool> = conn
            .query_row(
                "SELECT consented FROM participants WHERE id = ?1",
                [p.as_str()],
                |r| r.get(0),
            )
            .optional()
            .map_err(|e| self.err(e))?;
        match consented {
            None => Err(StoreError::UnknownParticipant(p.to_string())),
            Some(false) => Err(StoreError::NotConsented(p.to_string())),
            Some(true) => Ok(()),
        }
    }
}

fn sqlite(path: &Path, source: rusqlite::Error) -> StoreError {
    StoreError::Sqlite {
        path: path.to_path_buf(),
        source,
    }
}

fn survey_json(survey: &Survey) -> String {
    // A Survey is plain strings and numbers: serialising cannot fail.
    serde_json::to_string(survey).unwrap_or_default()
}

struct Meta {
    survey_id: String,
    design_hash: String,
    survey: String,
}

/// The `meta` table's contents; `None` for an empty database. A database with other tables
/// and no `meta`, or a newer schema, is refused.
fn read_meta(conn: &Connection, path: &Path) -> Result<Option<Meta>, StoreError> {
    let not_ours = |reason: String| StoreError::NotASurveyDatabase {
        path: path.to_path_buf(),
        reason,
    };
    let tables: Vec<String> = conn
        .prepare("SELECT name FROM sqlite_master WHERE type = 'table'")
        .and_then(|mut s| s.query_map([], |r| r.get(0))?.collect())
        .map_err(|e| sqlite(path, e))?;
    if tables.is_empty() {
        return Ok(None);
    }
    if !tables.iter().any(|t| t == "meta") {
        return Err(not_ours(
            "an SQLite database that is not a survey store (no meta table); choose another file"
                .into(),
        ));
    }
    let get = |key: &str| -> Result<Option<String>, StoreError> {
        conn.query_row("SELECT value FROM meta WHERE key = ?1", [key], |r| r.get(0))
            .optional()
            .map_err(|e| sqlite(path, e))
    };
    let version = get("schema_version")?.unwrap_or_default();
    match version.parse::<u32>() {
        Ok(v) if v == SCHEMA_VERSION => {}
        Ok(v) if v > SCHEMA_VERSION => {
            return Err(not_ours(format!(
                "schema version {v} is newer than this nearmiss reads ({SCHEMA_VERSION}); use a newer nearmiss"
            )))
        }
        _ => return Err(not_ours(format!("unknown schema version {version:?}"))),
    }
    let need = |key: &str| -> Result<String, StoreError> {
        get(key)?.ok_or_else(|| not_ours(format!("the meta table lacks {key:?} (a damaged store)")))
    };
    Ok(Some(Meta {
        survey_id: need("survey_id")?,
        design_hash: need("design_hash")?,
        survey: need("survey")?,
    }))
}

fn create_schema(conn: &Connection, survey: &Survey) -> rusqlite::Result<()> {
    // The scale's bounds are u8s from a validated survey, so formatting them into the SQL is
    // safe; a CHECK keeps any other writer of the file on the scale too.
    let (min, max) = (survey.scale.min, survey.scale.max);
    conn.execute_batch(&format!(
        "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
         CREATE TABLE participants (
             id TEXT PRIMARY KEY,
             started_at TEXT NOT NULL,
             consented INTEGER NOT NULL CHECK (consented IN (0, 1)),
             completed_at TEXT,
             code TEXT
         );
         CREATE TABLE answers (
             participant TEXT NOT NULL REFERENCES participants (id),
             item TEXT NOT NULL,
             kind TEXT NOT NULL CHECK (kind IN ('trajectory', 'attention')),
             rating INTEGER NOT NULL CHECK (rating BETWEEN {min} AND {max}),
             answered_at TEXT NOT NULL,
             PRIMARY KEY (participant, item)
         ) WITHOUT ROWID;"
    ))?;
    let mut insert = conn.prepare("INSERT INTO meta (key, value) VALUES (?1, ?2)")?;
    insert.execute(["schema_version", &SCHEMA_VERSION.to_string()])?;
    insert.execute(["survey_id", &survey.id])?;
    insert.execute(["design_hash", &survey.design_hash()])?;
    insert.execute(["survey", &survey_json(survey)])?;
    Ok(())
}

fn progress_in(
    conn: &Connection,
    survey: &Survey,
    participant: &ParticipantId,
) -> rusqlite::Result<Progress> {
    let answered: HashSet<String> = conn
        .prepare("SELECT item FROM answers WHERE participant = ?1")?
        .query_map([participant.as_str()], |r| r.get(0))?
        .collect::<Result<_, _>>()?;
    let code: Option<String> = conn
        .query_row(
            "SELECT code FROM participants WHERE id = ?1",
            [participant.as_str()],
            |r| r.get(0),
        )
        .optional()?
        .flatten();
    let order = survey.order(participant);
    Ok(Progress {
        next: order.iter().position(|i| !answered.contains(i.as_str())),
        answered: order
            .iter()
            .filter(|i| answered.contains(i.as_str()))
            .count(),
        total: order.len(),
        code,
    })
}

#[cfg(test)]
pub(crate) mod tests;
