// The survey page: consent → instructions → each item of this participant's own order (a
// clip to watch to its end, then a rating; or an attention check) → the completion code.
// The participant's id stays in this browser, so a reload (or a server restart) continues at
// the first unanswered item; the server stores each answer before it acknowledges it.
"use strict";

const $ = (id) => document.getElementById(id);
const surveyId = decodeURIComponent(location.pathname.split("/").pop());
const api = `/api/surveys/${encodeURIComponent(surveyId)}`;
const key = `nearmiss-survey-${surveyId}`;
const speed = Number(new URLSearchParams(location.search).get("speed") || 1);
const view = new NM.TopView($("view"));
let info = null, participant = localStorage.getItem(key), current = null, anim = null;

function show(section) {
  for (const s of ["consent", "instructions", "item", "done"]) $(s).hidden = s !== section;
}
function fail(e) { $("error").textContent = e.message || String(e); }

async function init() {
  info = await NM.api("GET", api);
  document.title = info.title;
  $("title").textContent = info.title;
  $("consent-text").textContent = info.consent;
  $("instructions-text").textContent = info.instructions;
  $("question").textContent = info.question;
  if (participant) {
    try {
      const p = await NM.api("GET", `${api}/participants/${participant}`);
      return resume(p.progress);
    } catch (e) {
      if (e.status !== 404) throw e;
      localStorage.removeItem(key);
      participant = null;
    }
  }
  show("consent");
}

$("agree").onclick = async () => {
  try {
    const r = await NM.api("POST", `${api}/participants`, { consent: true });
    participant = r.participant;
    localStorage.setItem(key, participant);
    show("instructions");
  } catch (e) { fail(e); }
};
$("begin").onclick = () => NM.api("GET", `${api}/participants/${participant}`).then((p) => resume(p.progress)).catch(fail);

function resume(progress) {
  $("progress").textContent = `${progress.answered} of ${progress.total} answered`;
  if (progress.next == null) {
    $("code").textContent = progress.code || "";
    return show("done");
  }
  if (progress.answered === 0 && $("instructions").hidden && $("item").hidden) return show("instructions");
  loadItem(progress.next);
}

async function loadItem(index) {
  const it = await NM.api("GET", `${api}/participants/${participant}/items/${index}`);
  current = it;
  $("item").dataset.id = it.id;
  $("item").dataset.kind = it.kind;
  show("item");
  $("error").textContent = "";
  $("progress").textContent = `Item ${index + 1} of ${it.total}`;
  const scale = $("scale");
  scale.innerHTML = "";
  scale.append(NM.el("span", { class: "end" }, `${info.scale.min} = ${info.scale.low_label}`));
  for (let r = info.scale.min; r <= info.scale.max; r++) {
    scale.append(NM.el("button", { "data-rating": r, disabled: "", onclick: () => answer(r) }, String(r)));
  }
  scale.append(NM.el("span", { class: "end" }, `${info.scale.max} = ${info.scale.high_label}`));
  if (it.kind === "attention") {
    $("clip").hidden = true;
    $("prompt").hidden = false;
    $("prompt").textContent = it.prompt;
    $("question").hidden = true;
    enableRatings();
  } else {
    $("clip").hidden = false;
    $("prompt").hidden = true;
    $("question").hidden = false;
    play(it.trajectory);
  }
}

function enableRatings() {
  for (const b of $("scale").querySelectorAll("button")) b.disabled = false;
}

// Plays a clip at its own pace (dt per frame, divided by ?speed=); the ratings open when it
// has been seen to the end once.
function play(t) {
  if (anim) clearInterval(anim);
  view.setScene(t.scene);
  let k = 0;
  $("again").disabled = true;
  $("clipnote").textContent = "Watch the clip to the end to rate it.";
  view.draw(t.frames[0].movers);
  anim = setInterval(() => {
    k++;
    if (k >= t.frames.length) {
      clearInterval(anim);
      anim = null;
      $("again").disabled = false;
      $("clipnote").textContent = "";
      $("view").dataset.played = "1";
      enableRatings();
      return;
    }
    const f = t.frames[k];
    view.draw(f.movers);
  }, (1000 * t.dt) / speed);
}
$("again").onclick = () => { if (current && current.trajectory) { const opened = !$("scale").querySelector("button").disabled; play(current.trajectory); if (opened) enableRatings(); } };

async function answer(rating) {
  for (const b of $("scale").querySelectorAll("button")) b.disabled = true;
  // A lost acknowledgement is retried: the same answer again is accepted as the same.
  for (let attempt = 0; ; attempt++) {
    try {
      const progress = await NM.api("POST", `${api}/participants/${participant}/answers`, { item: current.id, rating });
      $("view").dataset.played = "";
      return resume(progress);
    } catch (e) {
      if (e.status && e.status < 500) { fail(e); enableRatings(); return; }
      if (attempt >= 30) { fail(new Error("The server does not answer; your earlier answers are kept. Reload the page later to continue.")); return; }
      $("error").textContent = "Saving… (the server is not answering, retrying)";
      await new Promise((r) => setTimeout(r, 1000));
    }
  }
}

init().catch(fail);
