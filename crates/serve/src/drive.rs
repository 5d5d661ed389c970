//! The drive page's WebSocket: a person drives a scenario's episodes by hand.
//!
//! The page keeps the clock — it sends one `step` every dt (times its slow-motion factor) with
//! the steering and acceleration its keys (or gamepad) have ramped to — and the server steps
//! the same environment `nearmiss run` uses and answers with the frame. So a slow network
//! slows the episode down instead of skipping steps, and every episode is one the environment
//! would play with those actions. Finished episodes are saved as human demonstrations
//! ([`crate::human`]) before the page is told so.
//!
//! Messages from the page (JSON): `{"type":"start","mode":M}`, `{"type":"step","steer":S,
//! "accel":A}`, `{"type":"abandon"}`. To the page: `hello` (the scenario's modes, dt, observation
//! names, cameras), `episode` (its index, seed, setting, the scene and the first frame),
//! `frame`, `saved` (or `error`), and after each frame one binary message per camera image
//! ([`crate::frame::image_message`]).

use crate::error::{Result, ServeError};
use crate::frame::{frame_of, image_message, options_for, split, Frame};
use crate::human::{HumanEpisode, HumanStore, Saved};
use axum::extract::ws::{Message, WebSocket};
use nearmiss_scenarios::{Env, Scenario, SettingChoice};
use nearmiss_sim::render::RenderOptions;
use nearmiss_sim::Control;
use serde::Deserialize;
use serde_json::json;
use std::sync::Arc;
use std::time::Instant;

/// A message from the page.
#[derive(Debug, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum Request {
    /// Start the person's next episode of a mode.
    Start {
        /// The mode they will demonstrate.
        mode: String,
    },
    /// One step with this action.
    Step {
        /// Steering, radians (clipped to the scenario's bounds).
        steer: f64,
        /// Acceleration, m/s² (clipped).
        accel: f64,
    },
    /// Drop the episode being driven.
    Abandon,
}

/// An episode being driven.
struct Driving {
    env: Env,
    opts: RenderOptions,
    mode: usize,
    episode: u64,
    actions: Vec<Control>,
    reward: f64,
}

/// One person's drive session in one scenario.
pub struct Session {
    scenario: Arc<Scenario>,
    person: String,
    store: Arc<HumanStore>,
    driving: Option<Driving>,
}

/// What the session answers a request with: JSON, then images.
pub struct Reply {
    /// The JSON message.
    pub json: serde_json::Value,
    /// Camera images (binary messages), after the JSON.
    pub images: Vec<Vec<u8>>,
    /// A finished episode to save (off the async threads) before replying.
    pub to_save: Option<HumanEpisode>,
}

impl Reply {
    fn json(json: serde_json::Value) -> Self {
        Self {
            json,
            images: Vec::new(),
            to_save: None,
        }
    }
}

fn images_of(env: &Env) -> Vec<Vec<u8>> {
    env.observation()
        .images
        .iter()
        .enumerate()
        .map(|(i, im)| image_message(i, im))
        .collect()
}

impl Session {
    /// A session of `person` in `scenario`.
    pub fn new(scenario: Arc<Scenario>, person: String, store: Arc<HumanStore>) -> Self {
        Self {
            scenario,
            person,
            store,
            driving: None,
        }
    }

    /// The first message: what the page needs to set itself up.
    pub fn hello(&self) -> serde_json::Value {
        let s = &self.scenario;
        json!({
            "type": "hello",
            "scenario": s.name(),
            "person": self.person,
            "modes": s.spec.modes.iter().map(|m| m.name.clone()).collect::<Vec<_>>(),
            "dt": s.spec.dt.get(),
            "horizon": s.spec.horizon.get(),
            "components": s.component_names(),
            "cameras": s.cameras.iter().map(|c| c.name.clone()).collect::<Vec<_>>(),
            "action": {
                "steer": [s.spec.action.steering.lo, s.spec.action.steering.hi],
                "accel": [s.spec.action.acceleration.lo, s.spec.action.acceleration.hi],
            },
            "demonstrations": self.store.dir(),
        })
    }

    /// Handles one request. `next_episode` is the person's next episode index of a mode (read
    /// from the store by the caller, which may block).
    pub fn handle(
        &mut self,
        req: Request,
        next_episode: impl FnOnce(usize) -> Result<u64>,
    ) -> Result<Reply> {
        match req {
            Request::Start { mode } => {
                let s = Arc::clone(&self.scenario);
                let m = s.spec.mode_index(&mode).ok_or_else(|| {
                    ServeError::BadRequest(format!(
                        "unknown mode {mode:?}; {} has {}",
                        s.name(),
                        s.spec.mode_names().join(", ")
                    ))
                })?;
                let episode = next_episode(m)?;
                let seed = self.store.seed(&s, &self.person, m);
                let mut env = Env::new(Arc::clone(&s), SettingChoice::Mixed);
                env.reset_episode(seed, episode);
                let opts = options_for(env.world());
                let (scene, _) = split(env.world(), &opts);
                let frame = frame_of(&env, &opts, 0, 0.0, Some(m), false);
                let images = images_of(&env);
                let json = json!({
                    "type": "episode",
                    "mode": mode,
                    "episode": episode,
                    // As text: a u64 does not survive a JavaScript number.
                    "seed": seed.to_string(),
                    "setting": env.setting().as_str(),
                    "scene": scene,
                    "frame": frame,
                });
                self.driving = Some(Driving {
                    env,
                    opts,
                    mode: m,
                    episode,
                    actions: Vec::new(),
                    reward: 0.0,
                });
                Ok(Reply {
                    json,
                    images,
                    to_save: None,
                })
            }
            Request::Step { steer, accel } => {
                let start = Instant::now();
                let d = self.driving.as_mut().ok_or_else(|| {
                    ServeError::BadRequest("no episode is being driven: send start first".into())
                })?;
                if !(steer.is_finite() && accel.is_finite()) {
                    return Err(ServeError::BadRequest(format!(
                        "steer and accel must be finite numbers, got {steer} and {accel}"
                    )));
                }
                let out = d
                    .env
                    .step(Control::new(steer, accel))
                    .map_err(|e| ServeError::BadRequest(e.to_string()))?;
                d.actions.push(out.info.applied);
                d.reward += out.reward;
                let n = d.actions.len() as u32;
                let frame: Frame = frame_of(&d.env, &d.opts, n, out.reward, Some(d.mode), true);
                let images = images_of(&d.env);
                let done = out.terminated || out.truncated;
                let mut json = json!({
                    "type": "frame",
                    "frame": frame,
                    "server_us": start.elapsed().as_secs_f64() * 1e6,
                });
                let mut to_save = None;
                if done {
                    let d = self.driving.take().expect("driving");
                    json["end"] = json!({
                        "reward": d.reward,
                        "time": d.env.info().t,
                        "collision": d.env.info().collision,
                        "destination": d.env.info().destination,
                        "truncated": out.truncated,
                    });
                    to_save = Some(HumanEpisode {
                        scenario: Arc::clone(&self.scenario),
                        mode: d.mode,
                        person: self.person.clone(),
                        episode: d.episode,
                        actions: d.actions,
                    });
                }
                Ok(Reply {
                    json,
                    images,
                    to_save,
                })
            }
            Request::Abandon => {
                let had = self.driving.take().is_some();
                Ok(Reply::json(
                    json!({"type": "abandoned", "had_episode": had}),
                ))
            }
        }
    }
}

fn saved_message(saved: &Saved) -> serde_json::Value {
    json!({
        "type": "saved",
        "data": saved.data,
        "episodes": saved.episodes,
        "rows": saved.rows,
    })
}

fn error_message(e: &ServeError) -> String {
    json!({"type": "error", "message": e.to_string()}).to_string()
}

/// Runs a session over `socket` until the page goes away.
pub async fn run(mut socket: WebSocket, mut session: Session) {
    if socket
        .send(Message::Text(session.hello().to_string().into()))
        .await
        .is_err()
    {
        return;
    }
    while let Some(Ok(msg)) = socket.recv().await {
        let text = match msg {
            Message::Text(t) => t,
            Message::Close(_) => break,
            _ => continue,
        };
        let reply = match serde_json::from_str::<Request>(&text) {
            Err(e) => Err(ServeError::BadRequest(format!(
                "expected {{\"type\":\"start\"|\"step\"|\"abandon\", …}}: {e}"
            ))),
            Ok(req) => {
                let store = Arc::clone(&session.store);
                let (scenario, person) = (Arc::clone(&session.scenario), session.person.clone());
                // Reading the store is a small file read; it happens once per episode.
                session.handle(req, |m| store.next_episode(&scenario, m, &person))
            }
        };
        let reply = match reply {
            Ok(r) => r,
            Err(e) => {
                if socket
                    .send(Message::Text(error_message(&e).into()))
                    .await
                    .is_err()
                {
                    break;
                }
                continue;
            }
        };
        if socket
            .send(Message::Text(reply.json.to_string().into()))
            .await
            .is_err()
        {
            break;
        }
        for im in reply.images {
            if socket.send(Message::Binary(im.into())).await.is_err() {
                return;
            }
        }
        if let Some(ep) = reply.to_save {
            let store = Arc::clone(&session.store);
            let saved = tokio::task::spawn_blocking(move || store.save(&ep)).await;
            let msg = match saved {
                Ok(Ok(saved)) => saved_message(&saved).to_string(),
                Ok(Err(e)) => error_message(&e),
                Err(e) => error_message(&ServeError::BadRequest(format!("saving failed: {e}"))),
            };
            if socket.send(Message::Text(msg.into())).await.is_err() {
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Driving an episode to its end hands it over for saving with every applied action.
    #[test]
    fn a_session_drives_an_episode_to_its_end() {
        let s = Arc::new(Scenario::builtin("halting-car").unwrap().unwrap());
        let dir = std::env::temp_dir().join(format!("nearmiss-drive-{}", std::process::id()));
        let store = Arc::new(HumanStore::new(dir.clone(), 1));
        let mut session = Session::new(Arc::clone(&s), "tester".into(), store);
        assert!(
            session
                .handle(
                    Request::Step {
                        steer: 0.0,
                        accel: 1.0
                    },
                    |_| Ok(0)
                )
                .is_err(),
            "no episode yet"
        );
        let r = session
            .handle(
                Request::Start {
                    mode: "timid".into(),
                },
                |_| Ok(0),
            )
            .unwrap();
        assert_eq!(r.json["type"], "episode");
        assert!(session
            .handle(
                Request::Step {
                    steer: f64::NAN,
                    accel: 0.0
                },
                |_| Ok(0)
            )
            .is_err());
        let mut steps = 0;
        let saved = loop {
            let r = session
                .handle(
                    Request::Step {
                        steer: 0.0,
                        accel: 2.0,
                    },
                    |_| Ok(0),
                )
                .unwrap();
            steps += 1;
            assert_eq!(r.json["frame"]["step"], steps);
            if let Some(ep) = r.to_save {
                assert!(r.json["end"].is_object());
                break ep;
            }
            assert!(steps < 100_000);
        };
        assert_eq!(saved.actions.len(), steps as usize);
        assert!(session.driving.is_none());
        let _ = std::fs::remove_dir_all(dir);
    }
}
