//! The web app's rules over HTTP, in process: where it listens, the admin token, body limits,
//! what files it serves, and how the survey API checks what participants send.

use axum::body::Bytes;
use axum::http::{Request, StatusCode};
use http_body_util::{BodyExt, Full};
use hyper_util::client::legacy::Client;
use hyper_util::rt::TokioExecutor;
use nearmiss_hreil::evaluation::{self, EvalConfig, Models, Recordings};
use nearmiss_scenarios::{Scenario, SettingChoice};
use nearmiss_serve::survey::make::{make, MakeConfig};
use nearmiss_serve::{Config, Server};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::sync::Arc;

type HttpClient = Client<hyper_util::client::legacy::connect::HttpConnector, Full<Bytes>>;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nearmiss-serve-app-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A survey of two experts' recorded Merge episodes in `dir/survey`.
fn survey_dir(dir: &Path) -> PathBuf {
    let s = Arc::new(Scenario::builtin("merge").unwrap().unwrap());
    let names = vec!["hreil".to_string(), "timid".to_string()];
    // "hreil" here is the aggressive expert under that name: the API does not care what drove.
    let methods = evaluation::methods(
        &s,
        &Models::default(),
        &["aggressive".into(), "timid".into()],
    )
    .unwrap();
    let cfg = EvalConfig {
        episodes: 4,
        seed: 2,
        setting: SettingChoice::Mixed,
        decision_steps: None,
        record: 4,
        decision: None,
    };
    let mut results = evaluation::evaluate(&s, &Models::default(), &methods, &cfg).unwrap();
    results[0].name = names[0].clone();
    let rec = Recordings::of(&s, cfg.seed, cfg.setting, &results);
    let file = dir.join("recordings.json");
    std::fs::write(&file, serde_json::to_vec(&rec).unwrap()).unwrap();
    let out = dir.join("survey");
    make(&MakeConfig {
        run: file,
        scenario: "merge".into(),
        per_method: 2,
        methods: names,
        seed: 1,
        attention_checks: 1,
        id: Some("t".into()),
        out: out.clone(),
    })
    .unwrap();
    out
}

/// A server running in the background.
struct Running {
    url: String,
    addr: std::net::SocketAddr,
    token: Option<String>,
    stop: tokio::sync::oneshot::Sender<()>,
    task: tokio::task::JoinHandle<std::io::Result<()>>,
}

async fn start(config: Config) -> Running {
    let server = Server::bind(&config).await.unwrap();
    let addr = server.local_addr();
    let token = server.state().admin_token().map(String::from);
    let (stop, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(server.run(async {
        let _ = rx.await;
    }));
    Running {
        url: format!("http://127.0.0.1:{}/", addr.port()),
        addr,
        token,
        stop,
        task,
    }
}

impl Running {
    async fn stop(self) {
        let _ = self.stop.send(());
        self.task.await.unwrap().unwrap();
    }
}

async fn call(
    client: &HttpClient,
    method: &str,
    url: &str,
    body: Option<Vec<u8>>,
) -> (StatusCode, Value) {
    let mut req = Request::builder().method(method).uri(url);
    if body.is_some() {
        req = req.header("content-type", "application/json");
    }
    let req = req
        .body(Full::new(Bytes::from(body.unwrap_or_default())))
        .unwrap();
    let resp = client.request(req).await.unwrap();
    let status = resp.status();
    let bytes = resp.into_body().collect().await.unwrap().to_bytes();
    (
        status,
        serde_json::from_slice(&bytes).unwrap_or(Value::Null),
    )
}

fn config(dir: &Path, public: bool, surveys: Vec<PathBuf>) -> Config {
    Config {
        public,
        port: 0,
        scenarios: vec![],
        demonstrations: dir.join("human"),
        seed: 0,
        runs: vec![dir.to_path_buf()],
        surveys,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_server_checks_what_it_is_sent() {
    let dir = tmp("rules");
    let survey = survey_dir(&dir);
    let server = start(config(&dir, false, vec![survey])).await;
    let url = server.url.clone();
    assert!(server.addr.ip().is_loopback(), "loopback unless --public");
    assert!(server.token.is_none());
    let c: HttpClient = Client::builder(TokioExecutor::new()).build_http();

    // Only embedded assets; nothing from the file system.
    for bad in [
        "assets/..%2F..%2FCargo.toml",
        "assets/Cargo.toml",
        "assets/%2Fetc%2Fpasswd",
    ] {
        let (st, _) = call(&c, "GET", &format!("{url}{bad}"), None).await;
        assert_eq!(st, StatusCode::NOT_FOUND, "{bad}");
    }
    // Replays by index only.
    let (st, _) = call(&c, "GET", &format!("{url}api/replays/99/timid/0"), None).await;
    assert_eq!(st, StatusCode::NOT_FOUND);

    let api = format!("{url}api/surveys/t");
    let (st, _) = call(
        &c,
        "POST",
        &format!("{api}/participants"),
        Some(br#"{"consent":false}"#.to_vec()),
    )
    .await;
    assert_eq!(st, StatusCode::BAD_REQUEST, "no consent, no participant");
    let (st, v) = call(
        &c,
        "POST",
        &format!("{api}/participants"),
        Some(br#"{"consent":true}"#.to_vec()),
    )
    .await;
    assert_eq!(st, StatusCode::OK);
    let pid = v["participant"].as_str().unwrap().to_string();
    let (_, item) = call(
        &c,
        "GET",
        &format!("{api}/participants/{pid}/items/0"),
        None,
    )
    .await;
    let id = item["id"].as_str().unwrap().to_string();
    assert!(
        item.get("trajectory")
            .is_none_or(|t| t.get("method").is_none()),
        "raters are blind"
    );
    let answer = |item: &str, rating: i64| {
        json!({"item": item, "rating": rating})
            .to_string()
            .into_bytes()
    };
    let at = format!("{api}/participants/{pid}/answers");
    assert_eq!(
        call(&c, "POST", &at, Some(answer(&id, 0))).await.0,
        StatusCode::BAD_REQUEST
    );
    assert_eq!(
        call(&c, "POST", &at, Some(answer(&id, 8))).await.0,
        StatusCode::BAD_REQUEST
    );
    assert_eq!(
        call(&c, "POST", &at, Some(answer("nope", 3))).await.0,
        StatusCode::BAD_REQUEST
    );
    assert_eq!(
        call(&c, "POST", &at, Some(b"{\"item\":1}".to_vec()))
            .await
            .0
            .as_u16()
            / 100,
        4
    );
    let (st, p) = call(&c, "POST", &at, Some(answer(&id, 5))).await;
    assert_eq!((st, p["answered"].as_u64()), (StatusCode::OK, Some(1)));
    // A retried answer is the same answer; a changed one is refused.
    assert_eq!(
        call(&c, "POST", &at, Some(answer(&id, 5))).await.0,
        StatusCode::OK
    );
    assert_eq!(
        call(&c, "POST", &at, Some(answer(&id, 2))).await.0,
        StatusCode::CONFLICT
    );
    // Another id sees nothing of this participant.
    let (st, _) = call(&c, "GET", &format!("{api}/participants/someoneelse"), None).await;
    assert_eq!(st, StatusCode::NOT_FOUND);
    // Bodies are capped.
    let big = vec![b' '; 64 * 1024];
    assert_eq!(
        call(&c, "POST", &at, Some(big)).await.0,
        StatusCode::PAYLOAD_TOO_LARGE
    );
    // Locally the results are open.
    assert_eq!(
        call(&c, "GET", &format!("{api}/results"), None).await.0,
        StatusCode::OK
    );
    server.stop().await;
    let _ = std::fs::remove_dir_all(dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn public_results_need_the_admin_token() {
    let dir = tmp("public");
    let survey = survey_dir(&dir);
    let server = start(config(&dir, true, vec![survey])).await;
    let url = server.url.clone();
    assert!(server.addr.ip().is_unspecified(), "every interface");
    let token = server.token.clone().unwrap();
    assert_eq!(token.len(), 32);
    let c: HttpClient = Client::builder(TokioExecutor::new()).build_http();
    let api = format!("{url}api/surveys/t");
    for path in ["results", "export.csv"] {
        assert_eq!(
            call(&c, "GET", &format!("{api}/{path}"), None).await.0,
            StatusCode::FORBIDDEN
        );
        let wrong = format!("{api}/{path}?token=0000");
        assert_eq!(call(&c, "GET", &wrong, None).await.0, StatusCode::FORBIDDEN);
        let right = format!("{api}/{path}?token={token}");
        assert_eq!(
            call(&c, "GET", &right, None).await.0,
            StatusCode::OK,
            "{path}"
        );
    }
    // Participants need no token.
    let (st, _) = call(
        &c,
        "POST",
        &format!("{api}/participants"),
        Some(br#"{"consent":true}"#.to_vec()),
    )
    .await;
    assert_eq!(st, StatusCode::OK);
    server.stop().await;
    let _ = std::fs::remove_dir_all(dir);
}
