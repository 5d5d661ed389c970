"""`nearmiss.load_run` and `nearmiss.evaluate` on a tiny run trained with the CLI, checked
against `nearmiss eval --run … --json` (the same numbers, exactly)."""

from __future__ import annotations

import json
import math
import pathlib
import shutil
import subprocess
import time

import numpy as np
import pytest

import nearmiss

SCENARIO = "halting-car"


def _cli(binary: str, *args: str) -> str:
    out = subprocess.run([binary, *args], check=True, capture_output=True, text=True)
    return out.stdout


def _study_config(binary: str, tmp: pathlib.Path) -> pathlib.Path:
    """A real study `config.json` (master seed 7): `nearmiss reproduce` writes it first, and is
    stopped as soon as it has."""
    out = tmp / "reproduce"
    p = subprocess.Popen(
        [binary, "reproduce", "--quick", "--out", str(out), "--scenarios", SCENARIO,
         "--seed", "7", "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 30
        while not (out / "config.json").exists():
            assert p.poll() is None, "nearmiss reproduce ended before writing config.json"
            assert time.monotonic() < deadline, "nearmiss reproduce wrote no config.json in 30 s"
            time.sleep(0.05)
        time.sleep(0.2)  # written atomically; let the rename settle
    finally:
        p.kill()
        p.wait()
    return out / "config.json"


@pytest.fixture(scope="module")
def tiny_run(nearmiss_bin: str, tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """STUDY/halting-car with models/coil, models/il (10 demonstrations per mode, 2 epochs) and
    models/hreil (256 PPO steps over the CoIL modes), beside a study config.json."""
    tmp = tmp_path_factory.mktemp("study")
    study = tmp / "study"
    run = study / SCENARIO
    (run / "data").mkdir(parents=True)
    shutil.copy(_study_config(nearmiss_bin, tmp), study / "config.json")
    data = []
    for mode in nearmiss.Scenario(SCENARIO).mode_names:
        f = run / "data" / f"{mode}.parquet"
        _cli(nearmiss_bin, "collect", "--scenario", SCENARIO, "--mode", mode, "--episodes", "10",
             "--out", str(f), "--quiet")
        data += ["--data", str(f)]
    small = ["--epochs", "2", "--samples-per-epoch", "512", "--quiet"]
    _cli(nearmiss_bin, "train-il", "--scenario", SCENARIO, *data, "--out",
         str(run / "models" / "coil"), *small)
    _cli(nearmiss_bin, "train-il", "--plain", "--scenario", SCENARIO, *data, "--out",
         str(run / "models" / "il"), *small)
    _cli(nearmiss_bin, "train-high-level", "--scenario", SCENARIO, "--low-level",
         str(run / "models" / "coil"), "--out", str(run / "models" / "hreil"),
         "--timesteps", "256", "--quiet")
    return run


def _same(python: dict, cli: dict) -> None:
    """Exactly equal, NaN in Python where the CLI's JSON has null."""
    assert set(python) == set(cli)
    for k, v in cli.items():
        if v is None:
            assert math.isnan(python[k]), k
        else:
            assert python[k] == v, (k, python[k], v)


def test_load_run_policies(tiny_run: pathlib.Path) -> None:
    run = nearmiss.load_run(tiny_run)
    modes = list(run.scenario.mode_names)
    assert list(run.policies) == ["hreil", "il", *modes]
    assert run.has == {"coil": True, "il": True, "hreil": True}
    env = nearmiss.LowLevelEnv(SCENARIO)
    obs, _ = env.reset(seed=3)
    batch = np.stack([obs, obs * 0.5, obs + 1.0]).astype(np.float32)
    for name, policy in run.policies.items():
        a = policy(obs)
        assert isinstance(a, tuple) and len(a) == 2 and all(math.isfinite(x) for x in a), name
        b = policy(batch)
        assert b.shape == (3, 2) and b.dtype == np.float32, name
        # The batch's rows are the single calls.
        for row, o in zip(b, batch):
            assert tuple(float(x) for x in row) == policy(o), name
    # H-ReIL acts with its most probable mode's branch.
    hreil = run["hreil"]
    probs = hreil.mode_probabilities(batch)
    assert probs.shape == (3, len(modes)) and np.allclose(probs.sum(axis=1), 1.0, atol=1e-5)
    chosen = hreil.modes(batch)
    assert list(chosen) == list(np.argmax(probs, axis=1))
    for o, m in zip(batch, chosen):
        assert hreil(o) == run[modes[m]](o)
    # A policy drives the environment.
    terminated = truncated = False
    steps = 0
    while not (terminated or truncated) and steps < 50:
        obs, _, terminated, truncated, _ = env.step(np.asarray(run["il"](obs), np.float32))
        steps += 1


def test_evaluate_matches_the_cli(nearmiss_bin: str, tiny_run: pathlib.Path) -> None:
    run = nearmiss.load_run(tiny_run)
    episodes = 24
    table, summary = nearmiss.evaluate(run, episodes=episodes)
    cli = json.loads(
        _cli(nearmiss_bin, "eval", "--scenario", SCENARIO, "--run", str(tiny_run), "--episodes",
             str(episodes), "--json", "--out", str(tiny_run / "eval" / "cli.json"))
    )
    # The default seed is the study's evaluation stream, not master seed 0's.
    assert cli["seed"] == run.eval_seed
    assert run.eval_seed != nearmiss._nearmiss.RunCore(nearmiss.Scenario(SCENARIO)).default_seed
    assert list(summary) == run.methods == ["hreil", "il", "aggressive", "timid", "random"]
    assert set(summary) == set(cli["methods"])
    for method, expected in cli["methods"].items():
        _same(summary[method], expected)
        assert set(summary[method]) == set(nearmiss.run.SUMMARY_FIELDS)
    assert list(table.columns) == list(nearmiss.run.EPISODE_COLUMNS)
    assert len(table) == episodes * len(summary)
    for method, rows in table.groupby("method"):
        assert list(rows["episode"]) == list(range(episodes))
        assert rows["reward"].mean() == pytest.approx(summary[method]["reward_mean"], abs=1e-9)
    # The same episodes for every method (common random numbers): the same settings.
    settings = table.pivot(index="episode", columns="method", values="setting")
    assert (settings.nunique(axis=1) == 1).all()


def test_evaluate_seed_setting_and_experts(nearmiss_bin: str, tiny_run: pathlib.Path) -> None:
    _, summary = nearmiss.evaluate(
        str(tiny_run), methods=["hreil", "timid"], episodes=10, seed=11, setting="difficult",
        decision="greedy",
    )
    cli = json.loads(
        _cli(nearmiss_bin, "eval", "--scenario", SCENARIO, "--run", str(tiny_run), "--methods",
             "hreil,timid", "--episodes", "10", "--seed", "11", "--setting", "difficult",
             "--greedy", "--json", "--out", str(tiny_run / "eval" / "cli-11.json"))
    )
    for method, expected in cli["methods"].items():
        _same(summary[method], expected)
    # A scenario alone: its rule-based experts, master seed 0's evaluation stream.
    table, summary = nearmiss.evaluate(SCENARIO, episodes=6)
    assert set(summary) == {*nearmiss.Scenario(SCENARIO).mode_names, "random"}
    cli = json.loads(
        _cli(nearmiss_bin, "eval", "--scenario", SCENARIO, "--experts", "--methods",
             ",".join(summary), "--episodes", "6", "--json")
    )
    for method, expected in cli["methods"].items():
        _same(summary[method], expected)


def test_errors_are_python_exceptions(tiny_run: pathlib.Path, tmp_path: pathlib.Path) -> None:
    with pytest.raises(OSError, match="not a run directory"):
        nearmiss.load_run(tmp_path / "missing")
    with pytest.raises(ValueError, match="not a built-in scenario"):
        nearmiss.load_run(tmp_path)
    # Models for another scenario.
    with pytest.raises(ValueError, match="scenario"):
        nearmiss.load_run(tiny_run, scenario="merge")
    # A corrupt model card.
    broken = tmp_path / SCENARIO
    shutil.copytree(tiny_run / "models", broken / "models")
    (broken / "models" / "il" / "model.json").write_text("{ not json")
    with pytest.raises(ValueError):
        nearmiss.load_run(broken)
    # Unreadable weights.
    shutil.rmtree(broken / "models")
    shutil.copytree(tiny_run / "models", broken / "models")
    (broken / "models" / "coil" / "model.safetensors").unlink()
    with pytest.raises(OSError):
        nearmiss.load_run(broken)
    run = nearmiss.load_run(tiny_run)
    with pytest.raises(ValueError, match="components"):
        run["il"](np.zeros(3, np.float32))
    with pytest.raises(ValueError, match="finite"):
        run["il"](np.full(len(run.scenario.observation_names), np.nan, np.float32))
    with pytest.raises(KeyError, match="no policy"):
        run["nope"]
    with pytest.raises(ValueError, match="unknown method"):
        nearmiss.evaluate(run, methods=["nope"], episodes=1)
    with pytest.raises(ValueError, match="needs"):
        nearmiss.evaluate(SCENARIO, methods=["hreil"], episodes=1)
    with pytest.raises(ValueError, match="episodes"):
        nearmiss.evaluate(run, methods=["timid"], episodes=0)
    with pytest.raises(ValueError, match="setting"):
        nearmiss.evaluate(run, methods=["timid"], episodes=1, setting="hard")


def test_study_seeds(nearmiss_bin: str, tiny_run: pathlib.Path) -> None:
    """The default seed is the study's `evaluation[0]`; its training streams are refused, as by
    `nearmiss eval`, unless allowed."""
    seeds = json.loads((tiny_run.parent / "config.json").read_text())["seeds"][SCENARIO]
    run = nearmiss.load_run(tiny_run)
    assert run.eval_seed == seeds["evaluation[0]"]
    ppo = seeds["ppo[0]"]
    with pytest.raises(ValueError, match="trained on those episodes"):
        nearmiss.evaluate(run, methods=["timid"], episodes=2, seed=ppo)
    refused = subprocess.run(
        [nearmiss_bin, "eval", "--scenario", SCENARIO, "--run", str(tiny_run), "--methods",
         "timid", "--episodes", "2", "--seed", str(ppo), "--json"],
        capture_output=True, text=True,
    )
    assert refused.returncode == 2, refused.stderr
    _, summary = nearmiss.evaluate(
        run, methods=["timid"], episodes=2, seed=ppo, allow_training_episodes=True
    )
    assert summary["timid"]["episodes"] == 2
