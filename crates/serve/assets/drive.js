// The drive page: the keyboard (or a gamepad) ramps steering and acceleration; every dt
// (divided by the speed factor) one step goes to the server, which answers with the frame.
"use strict";

const $ = (id) => document.getElementById(id);
const view = new NM.TopView($("view"));
const held = new Set();
let ws = null, hello = null, clock = null, waiting = false, driving = false;
let steer = 0, accel = 0, lastServerUs = [];

// Full range in half a second of simulated time while a key is held; back to zero as fast
// when released (steering centres itself, the car coasts).
const RAMP_SECONDS = 0.5;

function setStatus(text, bad) {
  $("status").textContent = text;
  $("status").className = bad ? "status bad" : "status";
}

function personId() {
  let p = localStorage.getItem("nearmiss-person");
  if (!p) {
    p = "p" + Math.random().toString(36).slice(2, 10);
    localStorage.setItem("nearmiss-person", p);
  }
  return p;
}

async function loadScenarios() {
  const list = await NM.api("GET", "/api/scenarios");
  const sel = $("scenario");
  const wanted = new URLSearchParams(location.search).get("scenario") || "merge";
  for (const s of list) sel.append(NM.el("option", { value: s.name }, s.name));
  sel.value = list.some((s) => s.name === wanted) ? wanted : list[0].name;
  const mode = new URLSearchParams(location.search).get("mode");
  const speed = new URLSearchParams(location.search).get("speed");
  if (speed) $("speed").value = speed;
  connect(mode);
}

function connect(wantedMode) {
  if (ws) ws.close();
  stopClock();
  const person = $("person").value.trim();
  const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/api/drive?scenario=${encodeURIComponent($("scenario").value)}&person=${encodeURIComponent(person)}`;
  ws = new WebSocket(url);
  ws.binaryType = "arraybuffer";
  ws.onmessage = onMessage;
  ws.onclose = () => { if (driving) setStatus("The connection closed; the episode was not saved.", true); driving = false; buttons(); };
  ws.onerror = () => setStatus("Cannot connect to the server (is the person id 1–64 letters, digits, - or _?).", true);
  ws.onopen = () => { if (wantedMode) ws.wantedMode = wantedMode; };
}

function buttons() {
  $("start").disabled = driving || !hello;
  $("abandon").disabled = !driving;
}

function onMessage(ev) {
  if (ev.data instanceof ArrayBuffer) {
    const index = new Uint8Array(ev.data)[0];
    const c = document.querySelector(`#cameras canvas[data-index="${index}"]`);
    if (c) NM.drawImageMessage(c, ev.data);
    return;
  }
  const m = JSON.parse(ev.data);
  if (m.type === "hello") {
    hello = m;
    const sel = $("mode");
    sel.innerHTML = "";
    for (const name of m.modes) sel.append(NM.el("option", { value: name }, name));
    if (ws.wantedMode && m.modes.includes(ws.wantedMode)) sel.value = ws.wantedMode;
    const cams = $("cameras");
    cams.innerHTML = "";
    m.cameras.forEach((name, i) => cams.append(NM.el("figure", {}, NM.el("canvas", { class: "camera", "data-index": i }), NM.el("figcaption", {}, name))));
    setStatus(`${m.scenario}: pick the mode you will demonstrate and press Start. dt = ${m.dt} s.`);
    buttons();
  } else if (m.type === "episode") {
    view.setScene(m.scene);
    show(m.frame);
    $("episode").textContent = `${m.episode} (${m.mode})`;
    $("setting").textContent = m.setting;
    steer = 0; accel = 0; driving = true; waiting = false;
    buttons();
    setStatus(`Driving ${m.mode}: episode ${m.episode} of seed ${m.seed}.`);
    startClock();
  } else if (m.type === "frame") {
    waiting = false;
    show(m.frame);
    lastServerUs.push(m.server_us);
    if (lastServerUs.length > 50) lastServerUs.shift();
    const mean = lastServerUs.reduce((a, b) => a + b, 0) / lastServerUs.length;
    $("latency").textContent = `${mean.toFixed(0)} µs per step`;
    if (m.end) {
      stopClock();
      driving = false;
      buttons();
      const why = m.end.collision ? "collision" : m.end.destination ? "destination reached" : m.end.truncated ? "time is up" : "left the road";
      setStatus(`Episode over: ${why} after ${m.end.time.toFixed(1)} s (reward ${m.end.reward.toFixed(2)}). Saving…`);
    }
  } else if (m.type === "saved") {
    setStatus(`Saved: ${m.episodes} episode(s), ${m.rows} rows in ${m.data}.`);
    $("saved").append(NM.el("li", {}, `${m.data} — ${m.episodes} episode(s)`));
  } else if (m.type === "abandoned") {
    setStatus("Episode abandoned (not saved).");
  } else if (m.type === "error") {
    waiting = false;
    setStatus(m.message, true);
  }
}

function show(f) {
  view.draw(f.movers, f.collision ? { collisionAt: view.px(f.ego.x, f.ego.y) } : null);
  $("step").textContent = f.step;
  $("time").textContent = `${f.t.toFixed(1)} s`;
  $("egospeed").textContent = `${f.ego.speed.toFixed(1)} m/s`;
  $("ado").textContent = f.ado_visible ? "visible" : "hidden";
  if (f.action) bars(f.action[0], f.action[1]);
}

function bars(s, a) {
  const sb = hello.action.steer, ab = hello.action.accel;
  const put = (el, v, lo, hi) => {
    const mid = 50, span = v >= 0 ? (v / hi) * 50 : (v / -lo) * 50;
    el.style.left = `${Math.min(mid, mid + span)}%`;
    el.style.width = `${Math.abs(span)}%`;
  };
  put($("steerbar"), s, sb[0], sb[1]);
  put($("accelbar"), a, ab[0], ab[1]);
}

function ramp(value, target, rate, dt) {
  const d = target - value, step = rate * dt;
  return Math.abs(d) <= step ? target : value + Math.sign(d) * step;
}

// Steering and acceleration after dt seconds of simulated time: a gamepad's sticks when one
// is in use, else the keys.
function input(dt) {
  const [slo, shi] = hello.action.steer, [alo, ahi] = hello.action.accel;
  const pads = navigator.getGamepads ? [...navigator.getGamepads()].filter((p) => p) : [];
  const pad = pads.find((p) => p.axes.some((v) => Math.abs(v) > 0.15) || p.buttons.some((b) => b.value > 0.1));
  if (pad) {
    $("input").textContent = `gamepad (${pad.id.slice(0, 24)})`;
    const x = Math.abs(pad.axes[0]) > 0.08 ? pad.axes[0] : 0;
    const throttle = pad.buttons[7] ? pad.buttons[7].value : Math.max(0, -(pad.axes[1] || 0));
    const brake = pad.buttons[6] ? pad.buttons[6].value : Math.max(0, pad.axes[1] || 0);
    steer = x < 0 ? -x * shi : x * slo;
    accel = throttle > brake ? throttle * ahi : -brake * -alo;
    return;
  }
  $("input").textContent = "keyboard";
  const left = held.has("ArrowLeft") || held.has("a"), right = held.has("ArrowRight") || held.has("d");
  const up = held.has("ArrowUp") || held.has("w"), down = held.has("ArrowDown") || held.has("s");
  const steerTarget = left && !right ? shi : right && !left ? slo : 0;
  const accelTarget = up && !down ? ahi : down && !up ? alo : 0;
  steer = ramp(steer, steerTarget, (shi - slo) / RAMP_SECONDS, dt);
  accel = ramp(accel, accelTarget, (ahi - alo) / RAMP_SECONDS, dt);
}

function tick() {
  if (!driving || waiting || !ws || ws.readyState !== WebSocket.OPEN) return;
  input(hello.dt);
  waiting = true;
  // Rounded to 1e-4 so that the logged actions are short and exact in JSON.
  ws.send(JSON.stringify({ type: "step", steer: Math.round(steer * 1e4) / 1e4, accel: Math.round(accel * 1e4) / 1e4 }));
}

function startClock() {
  stopClock();
  clock = setInterval(tick, (1000 * hello.dt) / Number($("speed").value));
}
function stopClock() { if (clock) clearInterval(clock); clock = null; }

function start() {
  if (!hello || driving) return;
  ws.send(JSON.stringify({ type: "start", mode: $("mode").value }));
}

document.addEventListener("keydown", (e) => {
  const k = e.key.length === 1 ? e.key.toLowerCase() : e.key;
  if (["ArrowUp", "ArrowDown", "ArrowLeft", "ArrowRight", " "].includes(k)) e.preventDefault();
  if (k === " " && !e.repeat && document.activeElement.tagName !== "INPUT") start();
  held.add(k);
});
document.addEventListener("keyup", (e) => held.delete(e.key.length === 1 ? e.key.toLowerCase() : e.key));
window.addEventListener("blur", () => held.clear());

$("person").value = new URLSearchParams(location.search).get("person") || personId();
$("person").onchange = () => { localStorage.setItem("nearmiss-person", $("person").value.trim()); connect(); };
$("scenario").onchange = () => connect();
$("speed").onchange = () => { if (driving) startClock(); };
$("start").onclick = start;
$("abandon").onclick = () => { stopClock(); driving = false; buttons(); ws.send(JSON.stringify({ type: "abandon" })); };
loadScenarios().catch((e) => setStatus(e.message, true));
