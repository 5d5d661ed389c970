//! The survey pages' API over [`nearmiss_survey`]: a participant consents, gets an id and an
//! order of items of their own, sees one trajectory at a time (re-simulated from the survey's
//! recordings, with the method and the modes left out: raters are blind to what drove), and
//! answers each on the survey's scale. Every answer is committed to SQLite before the page is
//! told it was stored, so a server killed and restarted loses no acknowledged answer and the
//! participant goes on from their first unanswered item.
//!
//! A participant sees their own progress only; the results and the CSV export are the
//! operator's (with `--public`, behind the admin token).

pub mod make;

use crate::app::AppState;
use crate::error::{Result, ServeError};
use crate::replay::{self, RecordingSet};
use axum::extract::{Path, Query, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use nearmiss_survey::{
    analyze, Analysis, DesignError, Item, ParticipantId, Progress, Store, StoreError, Survey,
};
use serde::Deserialize;
use serde_json::{json, Value};
use std::collections::HashMap;
use std::path::{Path as FsPath, PathBuf};
use std::sync::{Arc, Mutex};

/// The survey file in a survey directory.
pub const SURVEY_FILE: &str = "survey.json";
/// The answers database in a survey directory.
pub const ANSWERS_FILE: &str = "answers.sqlite";

/// A served survey: its design, its answers, its recordings.
pub struct SurveySet {
    /// The directory it was loaded from.
    pub dir: PathBuf,
    /// The design.
    pub survey: Survey,
    /// The answers.
    pub store: Store,
    /// The recordings its trajectories refer to, by file name.
    recordings: HashMap<String, RecordingSet>,
    /// Each trajectory's frames, made once.
    frames: Mutex<HashMap<String, Arc<Value>>>,
}

impl SurveySet {
    /// Opens the survey in `dir` (`survey.json`, its recordings, `answers.sqlite`).
    pub fn open(dir: &FsPath) -> Result<Self> {
        let survey = Survey::load(&dir.join(SURVEY_FILE)).map_err(design)?;
        let store = Store::open(&dir.join(ANSWERS_FILE), &survey).map_err(store)?;
        let mut recordings = HashMap::new();
        for t in &survey.trajectories {
            if !recordings.contains_key(&t.recording) {
                let set = replay::load(&dir.join(&t.recording), t.recording.clone())?;
                recordings.insert(t.recording.clone(), set);
            }
            let set = &recordings[&t.recording];
            replay::find_recording(set, &t.method, t.episode).map_err(|_| ServeError::Input {
                path: dir.join(&t.recording),
                message: format!(
                    "trajectory {} needs episode {} of {}, which is not recorded there",
                    t.id, t.episode, t.method
                ),
            })?;
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            survey,
            store,
            recordings,
            frames: Mutex::new(HashMap::new()),
        })
    }

    /// The frames of trajectory `id`, blind: no method, no modes, no observation.
    fn trajectory(&self, id: &str) -> Result<Arc<Value>> {
        if let Some(v) = self
            .frames
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(id)
        {
            return Ok(Arc::clone(v));
        }
        let t = self
            .survey
            .trajectories
            .iter()
            .find(|t| t.id == id)
            .ok_or_else(|| ServeError::NotFound(format!("no trajectory {id:?}")))?;
        let set = &self.recordings[&t.recording];
        let rec = replay::find_recording(set, &t.method, t.episode)?;
        let r = replay::replay(set, &t.method, rec);
        let frames: Vec<Value> = r
            .frames
            .iter()
            .map(
                |f| json!({"step": f.step, "t": f.t, "movers": f.movers, "collision": f.collision}),
            )
            .collect();
        let v = Arc::new(json!({
            "scene": r.scene,
            "dt": set.scenario.spec.dt.get(),
            "frames": frames,
        }));
        self.frames
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(id.to_string(), Arc::clone(&v));
        Ok(v)
    }
}

fn design(e: DesignError) -> ServeError {
    let user = e.is_user_error();
    if user {
        ServeError::BadRequest(e.to_string())
    } else {
        ServeError::Internal(e.to_string())
    }
}

fn store(e: StoreError) -> ServeError {
    match e {
        StoreError::AlreadyAnswered { .. } => ServeError::Conflict(e.to_string()),
        StoreError::UnknownParticipant(_) => ServeError::NotFound(e.to_string()),
        e if e.is_user_error() => ServeError::BadRequest(e.to_string()),
        e => ServeError::Internal(e.to_string()),
    }
}

fn survey_of(st: &AppState, id: &str) -> Result<Arc<SurveySet>> {
    st.surveys()
        .get(id)
        .cloned()
        .ok_or_else(|| ServeError::NotFound(format!("no survey {id:?}")))
}

fn participant(pid: &str) -> Result<ParticipantId> {
    ParticipantId::parse(pid).map_err(|e| ServeError::BadRequest(e.to_string()))
}

/// What every survey page shows, and the participant's place.
fn public_info(s: &Survey, progress: Option<&Progress>) -> Value {
    json!({
        "id": s.id,
        "title": s.title,
        "consent": s.consent,
        "instructions": s.instructions,
        "question": s.question,
        "scale": s.scale,
        "total": s.item_count(),
        "progress": progress,
    })
}

/// `GET /api/surveys/ID`: the texts, before a participant exists.
pub async fn info(State(st): State<Arc<AppState>>, Path(id): Path<String>) -> Result<Json<Value>> {
    let set = survey_of(&st, &id)?;
    Ok(Json(public_info(&set.survey, None)))
}

/// The body of a start.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartBody {
    /// The participant agreed to the consent page.
    pub consent: bool,
}

/// `POST /api/surveys/ID/participants`: a new participant who consented.
pub async fn start(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
    Json(body): Json<StartBody>,
) -> Result<Json<Value>> {
    let set = survey_of(&st, &id)?;
    if !body.consent {
        return Err(ServeError::BadRequest(
            "the survey starts only after consent".into(),
        ));
    }
    let p = ParticipantId::random();
    let s2 = Arc::clone(&set);
    let p2 = p.clone();
    let progress = blocking(move || s2.store.start(&s2.survey, &p2).map_err(store)).await?;
    Ok(Json(json!({
        "participant": p.as_str(),
        "info": public_info(&set.survey, Some(&progress)),
    })))
}

/// `GET /api/surveys/ID/participants/PID`: where the participant is.
pub async fn progress(
    State(st): State<Arc<AppState>>,
    Path((id, pid)): Path<(String, String)>,
) -> Result<Json<Value>> {
    let set = survey_of(&st, &id)?;
    let p = participant(&pid)?;
    let s2 = Arc::clone(&set);
    let progress = blocking(move || s2.store.progress(&s2.survey, &p).map_err(store)).await?;
    Ok(Json(public_info(&set.survey, Some(&progress))))
}

/// `GET /api/surveys/ID/participants/PID/items/INDEX`: the participant's INDEX-th item.
pub async fn item(
    State(st): State<Arc<AppState>>,
    Path((id, pid, index)): Path<(String, String, usize)>,
) -> Result<Json<Value>> {
    let set = survey_of(&st, &id)?;
    let p = participant(&pid)?;
    let s2 = Arc::clone(&set);
    let p2 = p.clone();
    let progress = blocking(move || s2.store.progress(&s2.survey, &p2).map_err(store)).await?;
    let order = set.survey.order(&p);
    let item_id = order
        .get(index)
        .ok_or_else(|| ServeError::NotFound(format!("item {index} of {}", order.len())))?;
    let item = set.survey.item(item_id.as_str()).ok_or_else(|| {
        ServeError::Internal(format!(
            "item {item_id:?} of the order is not in the survey"
        ))
    })?;
    let base =
        json!({"index": index, "total": order.len(), "id": item_id.as_str(), "progress": progress});
    let mut v = base;
    match item {
        Item::Attention(a) => {
            v["kind"] = json!("attention");
            v["prompt"] = json!(a.prompt);
        }
        Item::Trajectory(t) => {
            let s2 = Arc::clone(&set);
            let tid = t.id.clone();
            v["kind"] = json!("trajectory");
            v["trajectory"] = (*blocking(move || s2.trajectory(&tid)).await?).clone();
        }
    }
    Ok(Json(v))
}

/// The body of an answer.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnswerBody {
    /// The item's id.
    pub item: String,
    /// The rating.
    pub rating: i64,
}

/// `POST /api/surveys/ID/participants/PID/answers`: stores one answer (committed before the
/// reply), returns the progress.
pub async fn answer(
    State(st): State<Arc<AppState>>,
    Path((id, pid)): Path<(String, String)>,
    Json(body): Json<AnswerBody>,
) -> Result<Json<Progress>> {
    let set = survey_of(&st, &id)?;
    let p = participant(&pid)?;
    let progress = blocking(move || {
        set.store
            .answer(&set.survey, &p, &body.item, body.rating)
            .map_err(store)
    })
    .await?;
    Ok(Json(progress))
}

/// The admin token, from `?token=`.
#[derive(Deserialize)]
pub struct TokenQuery {
    token: Option<String>,
}

fn analysis_of(set: &SurveySet) -> Result<Analysis> {
    let answers = set.store.answers().map_err(store)?;
    let participants = set.store.participants().map_err(store)?;
    Ok(analyze(&set.survey, &answers, &participants))
}

/// `GET /api/surveys/ID/results`: the analysis (admin).
pub async fn results(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
    Query(q): Query<TokenQuery>,
) -> Result<Json<Value>> {
    st.check_admin(q.token.as_deref())?;
    let set = survey_of(&st, &id)?;
    let analysis = blocking(move || analysis_of(&set)).await?;
    Ok(Json(
        json!({"analysis": analysis, "text": analysis.to_text()}),
    ))
}

/// `GET /api/surveys/ID/export.csv`: every answer as CSV (admin).
pub async fn export_csv(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
    Query(q): Query<TokenQuery>,
) -> Result<Response> {
    st.check_admin(q.token.as_deref())?;
    let set = survey_of(&st, &id)?;
    let csv = blocking(move || {
        let answers = set.store.answers().map_err(store)?;
        Ok(nearmiss_survey::csv_text(&set.survey, &answers))
    })
    .await?;
    Ok((
        StatusCode::OK,
        [
            (header::CONTENT_TYPE, "text/csv; charset=utf-8"),
            (
                header::CONTENT_DISPOSITION,
                "attachment; filename=\"answers.csv\"",
            ),
        ],
        csv,
    )
        .into_response())
}

/// Runs blocking work (SQLite, files, re-simulation) off the async threads.
async fn blocking<T: Send + 'static>(f: impl FnOnce() -> Result<T> + Send + 'static) -> Result<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ServeError::Internal(format!("a worker failed: {e}")))?
}
