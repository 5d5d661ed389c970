// The replay page: recorded episodes re-simulated by the server, one method or two side by
// side on the same episode, with play/pause, a scrubber, the modes in force as coloured
// timelines, and each step's observation and action.
"use strict";

const $ = (id) => document.getElementById(id);
let files = [], file = null, episode = null, panes = [], step = 0, timer = null;

async function init() {
  files = await NM.api("GET", "/api/replays");
  const sel = $("file");
  if (!files.length) {
    $("listnote").textContent = "No recordings: start nearmiss serve with --run DIR (a reproduce run, or eval --record N).";
    return;
  }
  files.forEach((f) => sel.append(NM.el("option", { value: f.id }, `${f.label} (${f.scenario})`)));
  sel.onchange = () => chooseFile(Number(sel.value));
  const q = new URLSearchParams(location.search);
  chooseFile(Number(q.get("file") || 0), q.get("method"), q.get("beside"), q.get("episode"));
}

function chooseFile(id, methodA, methodB, ep) {
  file = files.find((f) => f.id === id) || files[0];
  $("file").value = file.id;
  const a = $("methodA"), b = $("methodB");
  a.innerHTML = ""; b.innerHTML = '<option value="">(none)</option>';
  for (const m of file.methods) { a.append(NM.el("option", { value: m }, m)); b.append(NM.el("option", { value: m }, m)); }
  a.value = methodA && file.methods.includes(methodA) ? methodA : file.methods.includes("hreil") ? "hreil" : file.methods[0];
  b.value = methodB && file.methods.includes(methodB) ? methodB : "";
  a.onchange = b.onchange = () => load(episode);
  const t = $("episodes");
  t.innerHTML = "";
  t.append(NM.el("tr", {}, NM.el("th", {}, "episode"), NM.el("th", {}, "setting"), ...file.methods.map((m) => NM.el("th", {}, m))));
  for (const e of file.episodes) {
    const row = NM.el("tr", { "data-episode": e.episode, onclick: () => load(e.episode) },
      NM.el("td", {}, String(e.episode)), NM.el("td", {}, e.setting),
      ...file.methods.map((m, i) => NM.el("td", {}, e.time[i] == null ? "–" : `${e.collision[i] ? "✖ " : ""}${e.time[i].toFixed(1)} s`)));
    t.append(row);
  }
  $("listnote").textContent = `${file.episodes.length} episodes of seed ${file.seed}; ✖ = collision`;
  load(ep != null ? Number(ep) : file.episodes[0].episode);
}

async function load(ep) {
  pause();
  episode = ep;
  for (const r of document.querySelectorAll("#episodes tr")) r.classList.toggle("sel", Number(r.dataset.episode) === ep);
  const methods = [$("methodA").value, $("methodB").value].filter((m, i) => m && (i === 0 || m !== $("methodA").value));
  const views = $("views");
  views.innerHTML = "";
  $("timelines").innerHTML = "";
  panes = [];
  for (const m of methods) {
    let r;
    try { r = await NM.api("GET", `/api/replays/${file.id}/${encodeURIComponent(m)}/${ep}`); }
    catch (e) { $("banner").textContent = e.message; $("banner").className = "status bad"; continue; }
    const canvas = NM.el("canvas", { class: "top" });
    const info = NM.el("div", { class: "grid-hud" });
    const box = NM.el("div", { class: "panel" }, NM.el("b", {}, `${m} · episode ${ep} (${r.setting})`), NM.el("br"), canvas, info);
    views.append(box);
    const v = new NM.TopView(canvas);
    v.setScene(r.scene);
    views.classList.toggle("turned", v.turned);
    const tl = NM.el("canvas", { class: "timeline", width: 800, height: 12, title: `${m}: mode in force` });
    $("timelines").append(NM.el("div", {}, NM.el("label", {}, `${m}: `), ...r.modes.map((name, i) => NM.el("span", { class: "mode-chip", style: `background:${NM.MODE_COLOURS[i % 5]}` }, name))), tl);
    drawTimeline(tl, r);
    panes.push({ r, v, info, method: m });
  }
  const n = Math.max(0, ...panes.map((p) => p.r.frames.length - 1));
  $("scrub").max = n;
  $("steps").textContent = n;
  const notes = panes.map((p) => p.r.diverged_at != null ? `${p.method}: this recording diverges from the simulator at step ${p.r.diverged_at} (made by another version)` : p.r.collision_step != null ? `${p.method}: collision at step ${p.r.collision_step}` : `${p.method}: no collision`);
  $("banner").textContent = notes.join(" · ");
  $("banner").className = panes.some((p) => p.r.diverged_at != null) ? "status bad" : "status";
  seek(0);
}

function drawTimeline(c, r) {
  const ctx = c.getContext("2d"), n = r.frames.length;
  for (let k = 1; k < n; k++) {
    const f = r.frames[k];
    ctx.fillStyle = f.mode == null ? "#999" : NM.MODE_COLOURS[f.mode % 5];
    ctx.fillRect(((k - 1) / (n - 1)) * c.width, 0, Math.ceil(c.width / (n - 1)) + 1, c.height);
  }
  if (r.collision_step != null) {
    ctx.fillStyle = "#000";
    ctx.fillRect(((r.collision_step - 1) / (n - 1)) * c.width - 2, 0, 4, c.height);
  }
}

function seek(k) {
  step = Math.max(0, Math.min(k, Number($("scrub").max)));
  $("scrub").value = step;
  $("step").textContent = step;
  for (const p of panes) {
    const f = p.r.frames[Math.min(step, p.r.frames.length - 1)];
    const crashed = p.r.collision_step != null && step >= p.r.collision_step;
    p.v.draw(f.movers, crashed ? { collisionAt: p.v.px(f.ego.x, f.ego.y) } : null);
    $("time").textContent = `${f.t.toFixed(1)} s`;
    const rows = [
      ["mode", f.mode == null ? "–" : p.r.modes[f.mode]],
      ["speed", `${f.ego.speed.toFixed(2)} m/s`],
      ["action", f.action ? `steer ${f.action[0].toFixed(3)}, accel ${f.action[1].toFixed(2)}` : "–"],
      ["reward", f.reward.toFixed(3)],
      ["ado car", f.ado_visible ? "visible" : "hidden"],
      ["collision", crashed ? `yes (step ${p.r.collision_step})` : "no"],
      ...p.r.components.map((c, i) => [c, f.observation[i].toFixed(3)]),
    ];
    p.info.innerHTML = "";
    for (const [a, b] of rows) p.info.append(NM.el("div", {}, NM.el("span", { class: "k" }, a), String(b)));
  }
}

function dt() {
  const p = panes[0];
  return p && p.r.frames.length > 1 ? p.r.frames[1].t - p.r.frames[0].t : 0.1;
}

function play() {
  if (timer) return pause();
  if (step >= Number($("scrub").max)) seek(0);
  $("play").textContent = "Pause";
  timer = setInterval(() => {
    if (step >= Number($("scrub").max)) return pause();
    seek(step + 1);
  }, (1000 * dt()) / Number($("speed").value));
}
function pause() { if (timer) clearInterval(timer); timer = null; $("play").textContent = "Play"; }

$("play").onclick = play;
$("speed").onchange = () => { if (timer) { pause(); play(); } };
$("scrub").oninput = () => { pause(); seek(Number($("scrub").value)); };
document.addEventListener("keydown", (e) => {
  if (e.key === " ") { e.preventDefault(); play(); }
  if (e.key === "ArrowRight") { pause(); seek(step + 1); }
  if (e.key === "ArrowLeft") { pause(); seek(step - 1); }
});
init().catch((e) => { $("banner").textContent = e.message; $("banner").className = "status bad"; });
