//! `nearmiss bench serve`: the web app under load, on loopback, in one process.
//!
//! - **Drive loop**: one page's WebSocket session stepping episodes as fast as the answers
//!   come back — the round trip (request, step, frame JSON, camera images, reply) and the
//!   server's own step time per frame — on Merge (state only) and on `merge-camera` (three
//!   RGB cameras). Real time at 10 Hz leaves 100 ms per frame.
//! - **Survey**: N participants at once (200 by default), each starting, reading their
//!   progress, then for every item fetching it and answering it, one answer per `think`
//!   interval. Each answer is committed to SQLite (synchronous=FULL) before its reply. Every
//!   request's latency is recorded; any non-2xx reply is an error.
//!
//! Clients and server share the machine's cores, so the latencies include the clients' own
//! work.

use crate::app::{Config, Server};
use crate::error::{Result, ServeError};
use crate::survey::make::{make, MakeConfig};
use axum::body::Bytes;
use axum::http::{Request, StatusCode};
use futures_util::{SinkExt, StreamExt};
use http_body_util::{BodyExt, Full};
use hyper_util::client::legacy::Client;
use hyper_util::rt::TokioExecutor;
use nearmiss_hreil::evaluation::{self, EvalConfig, Models, Recordings};
use nearmiss_scenarios::{Scenario, SettingChoice};
use serde::Serialize;
use serde_json::{json, Value};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

/// What to measure.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    /// Steps of the drive loop per scenario.
    pub drive_steps: usize,
    /// Survey participants at once.
    pub participants: usize,
    /// Pause between one participant's answers.
    pub think: Duration,
}

/// Latency percentiles, milliseconds.
#[derive(Clone, Debug, Serialize)]
pub struct Latency {
    /// Number of samples.
    pub n: usize,
    /// Median.
    pub p50_ms: f64,
    /// 99th percentile.
    pub p99_ms: f64,
    /// Largest.
    pub max_ms: f64,
}

impl Latency {
    fn of(mut v: Vec<f64>) -> Self {
        v.sort_by(f64::total_cmp);
        let q = |p: f64| {
            if v.is_empty() {
                0.0
            } else {
                v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)]
            }
        };
        Self {
            n: v.len(),
            p50_ms: q(0.5),
            p99_ms: q(0.99),
            max_ms: v.last().copied().unwrap_or(0.0),
        }
    }
}

/// The drive loop of one scenario.
#[derive(Clone, Debug, Serialize)]
pub struct DriveResult {
    /// The scenario.
    pub scenario: String,
    /// Cameras sent per frame.
    pub cameras: usize,
    /// Round trip per frame (page → server → page).
    pub round_trip: Latency,
    /// The server's step and frame building per frame.
    pub server_step: Latency,
    /// Frames per second at one page, as fast as replies come, episode starts and the saves
    /// of finished episodes included (a save rebuilds the file from all episodes so far).
    pub frames_per_second: f64,
}

/// The survey load.
#[derive(Clone, Debug, Serialize)]
pub struct SurveyResult {
    /// Participants at once.
    pub participants: usize,
    /// Items each answered.
    pub items: usize,
    /// Requests made.
    pub requests: usize,
    /// Replies that were not 2xx (or failed).
    pub errors: usize,
    /// Every request.
    pub all: Latency,
    /// Answers only (each one committed to SQLite before its reply).
    pub answers: Latency,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Everything measured.
#[derive(Clone, Debug, Serialize)]
pub struct BenchResult {
    /// The drive loops.
    pub drive: Vec<DriveResult>,
    /// The survey load.
    pub survey: SurveyResult,
}

/// Runs the benchmark in a temporary directory under `work`.
pub async fn run(config: &BenchConfig, work: &Path) -> Result<BenchResult> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ServeError::Io { path, source }
    };
    std::fs::create_dir_all(work).map_err(io(work))?;
    // Recordings of two experts on Merge, and a survey of them.
    let scenario = Arc::new(Scenario::builtin("merge").expect("merge is built in")?);
    let models = Models::default();
    let names = vec!["aggressive".to_string(), "timid".to_string()];
    let methods = evaluation::methods(&scenario, &models, &names)
        .map_err(|e| ServeError::Internal(e.to_string()))?;
    let cfg = EvalConfig {
        episodes: 12,
        seed: 1,
        setting: SettingChoice::Mixed,
        decision_steps: None,
        record: 12,
        decision: None,
    };
    let results = evaluation::evaluate(&scenario, &models, &methods, &cfg)
        .map_err(|e| ServeError::Internal(e.to_string()))?;
    let recordings = Recordings::of(&scenario, cfg.seed, cfg.setting, &results);
    let rec_file = work.join("recordings.json");
    nearmiss_output::write(
        &rec_file,
        &serde_json::to_vec(&recordings).expect("serialises"),
    )?;
    let survey_dir = work.join("survey");
    let _ = std::fs::remove_dir_all(&survey_dir);
    let survey = make(&MakeConfig {
        run: rec_file,
        scenario: "merge".into(),
        per_method: 4,
        methods: names,
        seed: 3,
        attention_checks: 2,
        id: Some("bench".into()),
        out: survey_dir.clone(),
    })?;
    let server = Server::bind(&Config {
        public: false,
        port: 0,
        scenarios: vec![],
        demonstrations: work.join("human"),
        seed: 0,
        runs: vec![],
        surveys: vec![survey_dir],
    })
    .await?;
    let base = server.url();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let serving = tokio::spawn(server.run(async {
        let _ = stop_rx.await;
    }));

    let mut drive = Vec::new();
    for name in ["merge", "merge-camera"] {
        drive.push(drive_loop(&base, name, config.drive_steps).await?);
    }
    let survey = survey_load(&base, config, survey.item_count()).await;
    let _ = stop_tx.send(());
    let _ = serving.await;
    let _ = std::fs::remove_dir_all(work);
    Ok(BenchResult { drive, survey })
}

fn ws_error(e: impl std::fmt::Display) -> ServeError {
    ServeError::Internal(format!("benchmark WebSocket: {e}"))
}

async fn drive_loop(base: &str, scenario: &str, steps: usize) -> Result<DriveResult> {
    let url = format!(
        "{}api/drive?scenario={scenario}&person=bench",
        base.replacen("http://", "ws://", 1)
    );
    // No Nagle on the client either, as a browser does for WebSockets.
    let (mut ws, _) = tokio_tungstenite::connect_async_with_config(url, None, true)
        .await
        .map_err(ws_error)?;
    let hello = next_json(&mut ws).await?;
    let cameras = hello["cameras"].as_array().map_or(0, Vec::len);
    let (mut round, mut server) = (Vec::new(), Vec::new());
    let start_all = Instant::now();
    let mut in_episode = false;
    while round.len() < steps {
        if !in_episode {
            let start = json!({"type": "start", "mode": "timid"}).to_string();
            ws.send(Message::text(start)).await.map_err(ws_error)?;
            next_json(&mut ws).await?;
            for _ in 0..cameras {
                ws.next().await;
            }
            in_episode = true;
        }
        let t = Instant::now();
        let step = json!({"type": "step", "steer": 0.0, "accel": 0.5}).to_string();
        ws.send(Message::text(step)).await.map_err(ws_error)?;
        let frame = next_json(&mut ws).await?;
        for _ in 0..cameras {
            ws.next().await;
        }
        round.push(t.elapsed().as_secs_f64() * 1e3);
        server.push(frame["server_us"].as_f64().unwrap_or(0.0) / 1e3);
        if frame.get("end").is_some() {
            // The episode is saved as a human demonstration; its reply comes next.
            let saved = next_json(&mut ws).await?;
            if saved["type"] != "saved" {
                return Err(ServeError::Internal(format!(
                    "benchmark episode not saved: {saved}"
                )));
            }
            in_episode = false;
        }
    }
    let secs = start_all.elapsed().as_secs_f64();
    Ok(DriveResult {
        scenario: scenario.into(),
        cameras,
        frames_per_second: round.len() as f64 / secs,
        round_trip: Latency::of(round),
        server_step: Latency::of(server),
    })
}

async fn next_json<S>(ws: &mut S) -> Result<Value>
where
    S: futures_util::Stream<
            Item = std::result::Result<Message, tokio_tungstenite::tungstenite::Error>,
        > + Unpin,
{
    loop {
        match ws.next().await {
            Some(Ok(Message::Text(t))) => {
                let v: Value = serde_json::from_str(&t).map_err(ws_error)?;
                if v["type"] == "error" {
                    return Err(ServeError::Internal(format!("server: {}", v["message"])));
                }
                return Ok(v);
            }
            Some(Ok(_)) => continue,
            Some(Err(e)) => return Err(ws_error(e)),
            None => return Err(ws_error("closed")),
        }
    }
}

type HttpClient = Client<hyper_util::client::legacy::connect::HttpConnector, Full<Bytes>>;

/// One request: its latency (ms), status and body.
async fn request(
    client: &HttpClient,
    method: &str,
    url: &str,
    body: Option<Value>,
) -> (f64, StatusCode, Bytes) {
    let t = Instant::now();
    let mut req = Request::builder().method(method).uri(url);
    let bytes = match body {
        Some(b) => {
            req = req.header("content-type", "application/json");
            Bytes::from(b.to_string())
        }
        None => Bytes::new(),
    };
    let req = req.body(Full::new(bytes)).expect("a valid request");
    match client.request(req).await {
        Ok(resp) => {
            let status = resp.status();
            let body = resp
                .into_body()
                .collect()
                .await
                .map(|b| b.to_bytes())
                .unwrap_or_default();
            (t.elapsed().as_secs_f64() * 1e3, status, body)
        }
        Err(_) => (
            t.elapsed().as_secs_f64() * 1e3,
            StatusCode::BAD_GATEWAY,
            Bytes::new(),
        ),
    }
}

async fn participant(
    client: HttpClient,
    base: String,
    think: Duration,
    offset: Duration,
) -> (Vec<f64>, Vec<f64>, usize) {
    let (mut all, mut answers, mut errors) = (Vec::new(), Vec::new(), 0usize);
    tokio::time::sleep(offset).await;
    let api = format!("{base}api/surveys/bench");
    let (ms, st, body) = request(
        &client,
        "POST",
        &format!("{api}/participants"),
        Some(json!({"consent": true})),
    )
    .await;
    all.push(ms);
    if !st.is_success() {
        return (all, answers, 1);
    }
    let v: Value = serde_json::from_slice(&body).unwrap_or_default();
    let pid = v["participant"].as_str().unwrap_or_default().to_string();
    let total = v["info"]["total"].as_u64().unwrap_or(0) as usize;
    let (ms, st, _) = request(&client, "GET", &format!("{api}/participants/{pid}"), None).await;
    all.push(ms);
    errors += usize::from(!st.is_success());
    for index in 0..total {
        let (ms, st, body) = request(
            &client,
            "GET",
            &format!("{api}/participants/{pid}/items/{index}"),
            None,
        )
        .await;
        all.push(ms);
        if !st.is_success() {
            errors += 1;
            continue;
        }
        let item: Value = serde_json::from_slice(&body).unwrap_or_default();
        tokio::time::sleep(think).await;
        let rating = 1 + (index % 7) as i64;
        let body = json!({"item": item["id"], "rating": rating});
        let (ms, st, _) = request(
            &client,
            "POST",
            &format!("{api}/participants/{pid}/answers"),
            Some(body),
        )
        .await;
        all.push(ms);
        answers.push(ms);
        errors += usize::from(!st.is_success());
    }
    (all, answers, errors)
}

async fn survey_load(base: &str, config: &BenchConfig, items: usize) -> SurveyResult {
    let client: HttpClient = Client::builder(TokioExecutor::new()).build_http();
    let start = Instant::now();
    let n = config.participants.max(1);
    let tasks: Vec<_> = (0..n)
        .map(|k| {
            // Arrivals spread over one think interval, as people do not all click at once.
            let offset = config.think.mul_f64(k as f64 / n as f64);
            tokio::spawn(participant(
                client.clone(),
                base.to_string(),
                config.think,
                offset,
            ))
        })
        .collect();
    let (mut all, mut answers, mut errors) = (Vec::new(), Vec::new(), 0);
    for t in tasks {
        match t.await {
            Ok((a, b, e)) => {
                all.extend(a);
                answers.extend(b);
                errors += e;
            }
            Err(_) => errors += 1,
        }
    }
    SurveyResult {
        participants: n,
        items,
        requests: all.len(),
        errors,
        all: Latency::of(all),
        answers: Latency::of(answers),
        seconds: start.elapsed().as_secs_f64(),
    }
}
