"""`nearmiss serve` in a real browser: headless Debian Chromium over WebDriver (selenium).

The three pages are driven the way a person would use them — key presses on the drive page,
Play and the scrubber on the replay page, clicks through consent, clips and ratings on the
survey — and what they leave behind is checked: the human demonstrations train with
`nearmiss train-il`, the survey's SQLite database holds every answer, `nearmiss survey analyze`
agrees with a hand computation, and a server killed with SIGKILL mid-survey loses no
acknowledged answer. Screenshots of each page go to $NEARMISS_SCREENSHOTS (docs/img when
asked) so that people can look at them.

Needs: NEARMISS_BIN (the release binary), /usr/bin/chromium and /usr/bin/chromedriver.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import sqlite3
import subprocess
import time
from pathlib import Path

import pandas as pd
import pytest
from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys
from selenium.webdriver.support.ui import WebDriverWait

BIN = os.environ.get("NEARMISS_BIN", "target/release/nearmiss")
SHOTS = os.environ.get("NEARMISS_SCREENSHOTS")


def nearmiss(*args: str, cwd: Path) -> str:
    r = subprocess.run([os.path.abspath(BIN), *args], cwd=cwd, capture_output=True, text=True)
    assert r.returncode == 0, f"nearmiss {' '.join(args)} failed:\n{r.stdout}\n{r.stderr}"
    return r.stdout


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """`nearmiss serve` on a fixed port, restartable (for the SIGKILL test)."""

    def __init__(self, work: Path):
        self.work = work
        self.port = free_port()
        self.proc: subprocess.Popen | None = None

    def start(self) -> None:
        args = [
            os.path.abspath(BIN), "serve", "--port", str(self.port),
            "--run", "run", "--survey", "survey", "--survey", "survey-kill",
            "--demonstrations", "human", "--seed", "11",
        ]
        self.proc = subprocess.Popen(args, cwd=self.work, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        first = self.proc.stdout.readline()
        assert first.startswith("nearmiss serve: http://127.0.0.1:"), first + self.proc.stderr.read()
        self.url = first.split(": ", 1)[1].strip()

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=10)


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """A run with recorded episodes of H-ReIL (a high-level policy over the experts), Aggressive and
    Timid on Merge, and two surveys made from it."""
    w = tmp_path_factory.mktemp("serve")
    nearmiss("train-high-level", "--scenario", "merge", "--experts", "--timesteps", "20000",
             "--out", "run/models/hreil", "--quiet", cwd=w)
    nearmiss("eval", "--scenario", "merge", "--experts", "--high-level", "run/models/hreil",
             "--methods", "hreil,aggressive,timid", "--episodes", "50", "--record", "8",
             "--out", "run/eval/results.json", cwd=w)
    for out, sid in [("survey", "merge-test"), ("survey-kill", "merge-kill")]:
        nearmiss("survey", "make", "--run", "run", "--scenario", "merge", "--per-method", "2",
                 "--methods", "hreil,aggressive,timid", "--attention-checks", "1",
                 "--id", sid, "--out", out, cwd=w)
    return w


@pytest.fixture(scope="module")
def server(work):
    s = Server(work)
    s.start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def browser():
    opts = webdriver.ChromeOptions()
    opts.binary_location = "/usr/bin/chromium"
    for a in ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
              "--disable-background-networking", "--disable-component-update", "--disable-sync",
              "--disable-dev-shm-usage", "--window-size=1400,1000"]:
        opts.add_argument(a)
    d = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=opts)
    d.set_page_load_timeout(30)
    yield d
    d.quit()


def shot(browser, name: str) -> None:
    if SHOTS:
        Path(SHOTS).mkdir(parents=True, exist_ok=True)
        browser.save_screenshot(str(Path(SHOTS) / f"serve-{name}.png"))


def wait_text(browser, element_id: str, needle: str, timeout: float = 60) -> str:
    WebDriverWait(browser, timeout).until(
        lambda d: needle in d.find_element(By.ID, element_id).text,
        f"#{element_id} never showed {needle!r}",
    )
    return browser.find_element(By.ID, element_id).text


def drive(browser, server, mode: str, keys: list[str], episodes: int) -> None:
    """Drives `episodes` episodes of `mode` on Merge with `keys` held, at 8× speed."""
    browser.get(f"{server.url}drive?scenario=merge&mode={mode}&speed=8&person=tester")
    wait_text(browser, "status", "press Start")
    for k in range(episodes):
        ActionChains(browser).send_keys(Keys.SPACE).perform()
        wait_text(browser, "status", f"Driving {mode}")
        held = ActionChains(browser)
        for key in keys:
            held.key_down(key)
        held.perform()
        if k == 0:
            time.sleep(0.6)
            shot(browser, f"drive-{mode}")
            assert int(browser.find_element(By.ID, "step").text) > 3, "the episode advances"
        wait_text(browser, "status", f"Saved: {k + 1} episode(s)", timeout=120)
        release = ActionChains(browser)
        for key in keys:
            release.key_up(key)
        release.perform()


def test_drive_records_human_demonstrations_that_train(work, server, browser):
    # Aggressive: full throttle and a pull to the left (the merge); timid: no keys (coast).
    # train-il holds out 10 % of each mode's episodes, so it needs 10 of each.
    drive(browser, server, "aggressive", [Keys.ARROW_UP, Keys.ARROW_LEFT], 10)
    drive(browser, server, "timid", [], 10)
    data = work / "human" / "merge"
    files = sorted(p.name for p in data.glob("*.parquet"))
    assert files == ["aggressive-tester.parquet", "timid-tester.parquet"], files
    side = json.loads((data / "aggressive-tester.parquet.json").read_text())
    assert side["driver"] == "human" and side["person"] == "tester" and side["episodes"] == 10
    rows = pd.read_parquet(data / "aggressive-tester.parquet")
    assert len(rows) == side["rows"] > 50
    assert sorted(rows["episode"].unique()) == list(range(10))
    # The aggressive driver held the throttle: the recorded accelerations reach the bound.
    assert rows["accel"].max() > 0.9 * side["action"]["high"][1]
    out = nearmiss("train-il", "--scenario", "merge", "--data", str(data / "aggressive-tester.parquet"),
                   "--data", str(data / "timid-tester.parquet"), "--out", "human-coil",
                   "--epochs", "2", "--samples-per-epoch", "2000", "--quiet", cwd=work)
    assert (work / "human-coil" / "model.safetensors").exists(), out
    nearmiss("run", "--scenario", "merge", "--policy", "mode:human-coil:aggressive", "--episodes", "5", cwd=work)
    # A study whose Merge modes are these people's: no expert demonstrations are collected.
    nearmiss("reproduce", "--quick", "--scenarios", "merge", "--human-demonstrations", "merge=human",
             "--timesteps", "2048", "--eval-episodes", "20", "--out", "study", "--quiet", cwd=work)
    cfg = json.loads((work / "study" / "config.json").read_text())
    given = cfg["human_demonstrations"]["merge"]
    assert sorted(given) == ["aggressive", "timid"] and not cfg["noise_injection"]
    assert given["aggressive"][0]["sha256"] == side["data"]["sha256"]
    assert not list((work / "study" / "merge" / "data").glob("*.parquet")), "nothing collected"
    assert (work / "study" / "merge" / "models" / "coil" / "model.json").exists()


def test_replay_plays_pauses_and_scrubs(server, browser):
    browser.get(f"{server.url}replay?method=hreil&beside=timid")
    WebDriverWait(browser, 30).until(lambda d: int(d.find_element(By.ID, "steps").text) > 20)
    assert len(browser.find_elements(By.CSS_SELECTOR, "#views canvas.top")) == 2, "side by side"
    browser.find_element(By.ID, "play").click()
    WebDriverWait(browser, 30).until(lambda d: int(d.find_element(By.ID, "step").text) >= 8)
    shot(browser, "replay")
    browser.find_element(By.ID, "play").click()  # pause
    paused = int(browser.find_element(By.ID, "step").text)
    time.sleep(0.6)
    assert int(browser.find_element(By.ID, "step").text) == paused, "paused"
    browser.execute_script(
        "const s = document.getElementById('scrub'); s.value = 20; s.dispatchEvent(new Event('input'));")
    assert browser.find_element(By.ID, "step").text == "20"
    body = browser.find_element(By.ID, "views").text
    assert "ego.x" in body and "mode" in body, "the observation and the mode are shown"


def answer_survey(browser, server, survey: dict, sid: str, rate, stop_after: int | None = None) -> int:
    """Completes (or answers `stop_after` items of) survey `sid` as a new participant; `rate`
    maps (kind, method or expected) to a rating. Returns the number of answers acknowledged."""
    browser.get(f"{server.url}survey/{sid}?speed=25")
    browser.execute_script("localStorage.clear()")
    browser.get(f"{server.url}survey/{sid}?speed=25")
    WebDriverWait(browser, 20).until(lambda d: d.find_element(By.ID, "agree").is_displayed())
    browser.find_element(By.ID, "agree").click()
    WebDriverWait(browser, 20).until(lambda d: d.find_element(By.ID, "begin").is_displayed())
    browser.find_element(By.ID, "begin").click()
    return continue_survey(browser, survey, rate, stop_after)


def continue_survey(browser, survey: dict, rate, stop_after: int | None = None, done: int = 0) -> int:
    methods = {t["id"]: t["method"] for t in survey["trajectories"]}
    expected = {a["id"]: a["expected"] for a in survey["attention_checks"]}
    total = len(methods) + len(expected)
    answered = done
    while answered < total and (stop_after is None or answered < stop_after):
        WebDriverWait(browser, 30).until(
            lambda d: d.find_element(By.ID, "progress").text == f"Item {answered + 1} of {total}")
        WebDriverWait(browser, 30).until(
            lambda d: d.find_elements(By.CSS_SELECTOR, "#scale button:not([disabled])"))
        section = browser.find_element(By.ID, "item")
        item, kind = section.get_attribute("data-id"), section.get_attribute("data-kind")
        r = rate(kind, methods.get(item, expected.get(item)))
        if answered == 1 and kind == "trajectory":
            shot(browser, "survey")
        browser.find_element(By.CSS_SELECTOR, f'#scale button[data-rating="{r}"]').click()
        answered += 1
    if answered == total:
        wait_text(browser, "code", "", timeout=20)
        WebDriverWait(browser, 20).until(lambda d: len(d.find_element(By.ID, "code").text) == 10)
    else:
        WebDriverWait(browser, 30).until(
            lambda d: d.find_element(By.ID, "progress").text == f"Item {answered + 1} of {total}")
    return answered


def welch(a: list[float], b: list[float]) -> tuple[float, float]:
    ma, mb = sum(a) / len(a), sum(b) / len(b)
    va = sum((x - ma) ** 2 for x in a) / (len(a) - 1)
    vb = sum((x - mb) ** 2 for x in b) / (len(b) - 1)
    se2 = va / len(a) + vb / len(b)
    t = (ma - mb) / math.sqrt(se2)
    df = se2**2 / ((va / len(a)) ** 2 / (len(a) - 1) + (vb / len(b)) ** 2 / (len(b) - 1))
    return t, df


def test_survey_three_participants_and_the_analysis(work, server, browser):
    survey = json.loads((work / "survey" / "survey.json").read_text())
    # Three raters: each likes H-ReIL best; the third fails the attention check (excluded).
    plans = [
        {"hreil": 6, "aggressive": 3, "timid": 4},
        {"hreil": 7, "aggressive": 2, "timid": 5},
        {"hreil": 5, "aggressive": 5, "timid": 5},
    ]
    for k, plan in enumerate(plans):
        def rate(kind, what, plan=plan, k=k):
            if kind == "attention":
                return what if k < 2 else (what % 7) + 1
            return plan[what]
        answer_survey(browser, server, survey, "merge-test", rate)
    db = work / "survey" / "answers.sqlite"
    con = sqlite3.connect(db)
    n_answers = con.execute("select count(*) from answers").fetchone()[0]
    n_people = con.execute("select count(*) from participants").fetchone()[0]
    con.close()
    items = len(survey["trajectories"]) + len(survey["attention_checks"])
    assert (n_answers, n_people) == (3 * items, 3)
    analysis = json.loads(nearmiss("survey", "analyze", str(db), "--json", "--csv", "answers.csv",
                                   "--figure", "figure", cwd=work))
    assert analysis["participants"]["included"] == 2
    # By hand: two raters × two trajectories per method.
    per = {m: [float(p[m]) for p in plans[:2] for _ in range(2)] for m in ["hreil", "aggressive", "timid"]}
    means = {m["method"]: m["ratings"]["mean"] for m in analysis["methods"]}
    for m, xs in per.items():
        assert means[m] == pytest.approx(sum(xs) / len(xs))
    for c in analysis["comparisons"]:
        t, df = welch(per["hreil"], per[c["method"]])
        assert c["welch"]["t"] == pytest.approx(t) and c["welch"]["df"] == pytest.approx(df)
    csv = pd.read_csv(work / "answers.csv")
    assert len(csv) == 3 * items and set(csv["rating"]) <= set(range(1, 8))
    assert (work / "figure" / "ratings.png").exists()
    browser.get(f"{server.url}results/merge-test")
    wait_text(browser, "text", "H-ReIL")
    shot(browser, "results")


def test_sigkill_mid_survey_loses_no_acknowledged_answer(work, server, browser):
    survey = json.loads((work / "survey-kill" / "survey.json").read_text())

    def rate(kind, what):
        return what if kind == "attention" else 4

    acknowledged = answer_survey(browser, server, survey, "merge-kill", rate, stop_after=3)
    server.kill()
    server.start()
    browser.refresh()
    con = sqlite3.connect(work / "survey-kill" / "answers.sqlite")
    stored = con.execute("select count(*) from answers").fetchone()[0]
    con.close()
    assert stored == acknowledged == 3
    # The same participant (the id is in the browser) continues at the fourth item.
    done = continue_survey(browser, survey, rate, done=3)
    assert done == len(survey["trajectories"]) + len(survey["attention_checks"])
