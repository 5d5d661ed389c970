//! The server: what it was given, its routes, and the checks every request passes.
//!
//! Security: it listens on 127.0.0.1 unless told `public`; with `public`, the survey results
//! and export need the admin token made at start. Request bodies are capped at
//! [`BODY_LIMIT`] bytes and WebSocket messages at [`WS_MESSAGE_LIMIT`]; files are served only
//! from the embedded assets ([`crate::assets`]) and, by index, from the recordings found in the
//! run directories given at start — never by a path from a request.

use crate::assets;
use crate::drive::{self, Session};
use crate::error::{Result, ServeError};
use crate::human::{check_person, HumanStore};
use crate::replay::{self, RecordingSet};
use crate::survey::{self, SurveySet};
use axum::extract::ws::WebSocketUpgrade;
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use nearmiss_scenarios::{scenario::builtins, Scenario};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;

/// The largest request body, bytes: answers and starts are tiny.
pub const BODY_LIMIT: usize = 16 * 1024;
/// The largest WebSocket message from a page, bytes: a step is about 50.
pub const WS_MESSAGE_LIMIT: usize = 4 * 1024;

/// What to serve.
#[derive(Clone, Debug)]
pub struct Config {
    /// Listen on every interface instead of 127.0.0.1 only.
    pub public: bool,
    /// The port (0: any free one).
    pub port: u16,
    /// Scenario files offered on the drive page beside the built-ins.
    pub scenarios: Vec<PathBuf>,
    /// Where human demonstrations are written.
    pub demonstrations: PathBuf,
    /// Master seed of the people's episodes.
    pub seed: u64,
    /// Run directories (or recordings files) whose recordings the replay page offers.
    pub runs: Vec<PathBuf>,
    /// Survey directories (`nearmiss survey make`) served at `/survey/ID`.
    pub surveys: Vec<PathBuf>,
}

/// Everything the handlers share.
pub struct AppState {
    scenarios: BTreeMap<String, Arc<Scenario>>,
    human: Arc<HumanStore>,
    replays: Vec<RecordingSet>,
    surveys: BTreeMap<String, Arc<SurveySet>>,
    admin_token: Option<String>,
}

impl AppState {
    /// Loads what `config` names: scenarios, recordings, surveys. Any file that cannot be used
    /// is an error here, at start, rather than a broken page later.
    pub fn load(config: &Config) -> Result<Self> {
        let mut scenarios = BTreeMap::new();
        for (name, _) in builtins() {
            let s = Scenario::load(name)?;
            scenarios.insert(name.to_string(), Arc::new(s));
        }
        for path in &config.scenarios {
            let s = Scenario::load(&path.to_string_lossy())?;
            scenarios.insert(s.name().to_string(), Arc::new(s));
        }
        let mut replays = Vec::new();
        for run in &config.runs {
            for file in replay::find(run)? {
                let label = file
                    .strip_prefix(run)
                    .ok()
                    .filter(|p| !p.as_os_str().is_empty())
                    .map_or_else(
                        || file.display().to_string(),
                        |p| format!("{}/{}", run.display(), p.display()),
                    );
                replays.push(replay::load(&file, label)?);
            }
        }
        let mut surveys = BTreeMap::new();
        for dir in &config.surveys {
            let set = SurveySet::open(dir)?;
            surveys.insert(set.survey.id.clone(), Arc::new(set));
        }
        Ok(Self {
            scenarios,
            human: Arc::new(HumanStore::new(config.demonstrations.clone(), config.seed)),
            replays,
            surveys,
            admin_token: config.public.then(random_token),
        })
    }

    /// The admin token (with `public` only).
    pub fn admin_token(&self) -> Option<&str> {
        self.admin_token.as_deref()
    }

    /// Checks the admin token where one is needed.
    pub fn check_admin(&self, given: Option<&str>) -> Result<()> {
        match &self.admin_token {
            None => Ok(()),
            Some(t) if given.is_some_and(|g| constant_time_eq(g.as_bytes(), t.as_bytes())) => {
                Ok(())
            }
            Some(_) => Err(ServeError::Forbidden),
        }
    }

    /// How many recordings files the replay page offers.
    pub fn replays_len(&self) -> usize {
        self.replays.len()
    }

    /// The surveys, by id.
    pub fn surveys(&self) -> &BTreeMap<String, Arc<SurveySet>> {
        &self.surveys
    }
}

/// 128 random bits in hex, from the operating system's generator: an identifier, not a
/// result, so it is not drawn from a seeded stream.
pub fn random_token() -> String {
    use rand::RngExt;
    let mut rng = rand::rng();
    format!("{:016x}{:016x}", rng.random::<u64>(), rng.random::<u64>())
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// A bound server, ready to run.
pub struct Server {
    listener: tokio::net::TcpListener,
    state: Arc<AppState>,
}

impl Server {
    /// Loads `config` and binds its address.
    pub async fn bind(config: &Config) -> Result<Self> {
        let state = Arc::new(AppState::load(config)?);
        let ip = if config.public {
            IpAddr::V4(Ipv4Addr::UNSPECIFIED)
        } else {
            IpAddr::V4(Ipv4Addr::LOCALHOST)
        };
        let address = SocketAddr::new(ip, config.port);
        let listener = tokio::net::TcpListener::bind(address)
            .await
            .map_err(|source| ServeError::Bind {
                address: address.to_string(),
                source,
            })?;
        Ok(Self { listener, state })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.listener
            .local_addr()
            .expect("a bound listener has an address")
    }

    /// The URL to open (loopback even when public).
    pub fn url(&self) -> String {
        format!("http://127.0.0.1:{}/", self.local_addr().port())
    }

    /// The shared state.
    pub fn state(&self) -> &Arc<AppState> {
        &self.state
    }

    /// Serves until `shutdown` completes.
    pub async fn run(
        self,
        shutdown: impl std::future::Future<Output = ()> + Send + 'static,
    ) -> std::io::Result<()> {
        use axum::serve::ListenerExt;
        // No Nagle: a frame is a JSON message then camera images, and the page answers only
        // after the last; with Nagle and delayed acknowledgements that waits 40 ms a frame.
        let listener = self.listener.tap_io(|tcp| {
            let _ = tcp.set_nodelay(true);
        });
        axum::serve(listener, router(self.state))
            .with_graceful_shutdown(shutdown)
            .await
    }
}

/// Every route.
pub fn router(state: Arc<AppState>) -> Router {
    Router::new()
        .route("/", get(|| async { page("index.html") }))
        .route("/drive", get(|| async { page("drive.html") }))
        .route("/replay", get(|| async { page("replay.html") }))
        .route("/survey/{id}", get(survey_page))
        .route("/results/{id}", get(results_page))
        .route("/assets/{name}", get(asset))
        .route("/favicon.ico", get(|| async { StatusCode::NO_CONTENT }))
        .route("/api/scenarios", get(list_scenarios))
        .route("/api/drive", get(drive_socket))
        .route("/api/replays", get(list_replays))
        .route("/api/replays/{id}/{method}/{episode}", get(replay_episode))
        .route("/api/surveys", get(list_surveys))
        .route("/api/surveys/{id}", get(survey::info))
        .route("/api/surveys/{id}/participants", post(survey::start))
        .route(
            "/api/surveys/{id}/participants/{pid}",
            get(survey::progress),
        )
        .route(
            "/api/surveys/{id}/participants/{pid}/items/{index}",
            get(survey::item),
        )
        .route(
            "/api/surveys/{id}/participants/{pid}/answers",
            post(survey::answer),
        )
        .route("/api/surveys/{id}/results", get(survey::results))
        .route("/api/surveys/{id}/export.csv", get(survey::export_csv))
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .with_state(state)
}

fn page(name: &str) -> Response {
    match assets::get(name) {
        Some((ty, body)) => ([(header::CONTENT_TYPE, ty)], body).into_response(),
        None => StatusCode::NOT_FOUND.into_response(),
    }
}

async fn asset(Path(name): Path<String>) -> Response {
    page(&name)
}

async fn survey_page(State(st): State<Arc<AppState>>, Path(id): Path<String>) -> Response {
    if st.surveys.contains_key(&id) {
        page("survey.html")
    } else {
        ServeError::NotFound(format!("no survey {id:?}")).into_response()
    }
}

async fn results_page(State(st): State<Arc<AppState>>, Path(id): Path<String>) -> Response {
    if st.surveys.contains_key(&id) {
        page("results.html")
    } else {
        ServeError::NotFound(format!("no survey {id:?}")).into_response()
    }
}

async fn list_scenarios(State(st): State<Arc<AppState>>) -> Json<serde_json::Value> {
    let list: Vec<serde_json::Value> = st
        .scenarios
        .values()
        .map(|s| {
            serde_json::json!({
                "name": s.name(),
                "modes": s.spec.mode_names(),
                "dt": s.spec.dt.get(),
                "cameras": s.cameras.iter().map(|c| c.name.clone()).collect::<Vec<_>>(),
            })
        })
        .collect();
    Json(serde_json::Value::Array(list))
}

#[derive(Deserialize)]
struct DriveQuery {
    scenario: String,
    person: String,
}

async fn drive_socket(
    State(st): State<Arc<AppState>>,
    Query(q): Query<DriveQuery>,
    ws: WebSocketUpgrade,
) -> Result<Response> {
    check_person(&q.person)?;
    let scenario = st
        .scenarios
        .get(&q.scenario)
        .cloned()
        .ok_or_else(|| ServeError::NotFound(format!("no scenario {:?}", q.scenario)))?;
    let session = Session::new(scenario, q.person, Arc::clone(&st.human));
    Ok(ws
        .max_message_size(WS_MESSAGE_LIMIT)
        .on_upgrade(move |socket| drive::run(socket, session)))
}

async fn list_replays(State(st): State<Arc<AppState>>) -> Json<Vec<replay::Listing>> {
    Json(
        st.replays
            .iter()
            .enumerate()
            .map(|(i, s)| replay::listing(i, s))
            .collect(),
    )
}

async fn replay_episode(
    State(st): State<Arc<AppState>>,
    Path((id, method, episode)): Path<(usize, String, u64)>,
) -> Result<Json<replay::Replay>> {
    let set = st
        .replays
        .get(id)
        .ok_or_else(|| ServeError::NotFound(format!("no recordings file {id}")))?;
    let rec = replay::find_recording(set, &method, episode)?;
    let st2 = Arc::clone(&st);
    let rec = rec.clone();
    let r = tokio::task::spawn_blocking(move || replay::replay(&st2.replays[id], &method, &rec))
        .await
        .map_err(|e| ServeError::BadRequest(format!("replay failed: {e}")))?;
    Ok(Json(r))
}

async fn list_surveys(State(st): State<Arc<AppState>>) -> Json<Vec<serde_json::Value>> {
    Json(
        st.surveys
            .values()
            .map(|s| serde_json::json!({"id": s.survey.id, "title": s.survey.title, "scenario": s.survey.scenario}))
            .collect(),
    )
}
