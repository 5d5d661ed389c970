"""RLlib's PPO on a nearmiss high-level env across two Ray EnvRunners (CI runs this in the RLlib
venv, with the gymnasium version RLlib pins; it skips where Ray is not installed)."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from collections import defaultdict

import pytest

import nearmiss
from conftest import REPO

pytest.importorskip("ray.rllib", reason="RLlib is not installed (pip install 'ray[rllib]')")

EXAMPLE = REPO / "python" / "examples" / "rllib_ppo.py"


def example_module():
    spec = importlib.util.spec_from_file_location("rllib_ppo", EXAMPLE)
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_two_iterations_on_two_env_runners_play_the_seeded_episodes(tmp_path) -> None:
    out = tmp_path / "run.json"
    seed = 7
    subprocess.run(
        [
            sys.executable,
            str(EXAMPLE),
            "--iterations",
            "2",
            "--env-runners",
            "2",
            "--envs-per-runner",
            "2",
            "--seed",
            str(seed),
            "--json",
            str(out),
        ],
        check=True,
        timeout=900,
        cwd=tmp_path,
    )
    doc = json.loads(out.read_text())
    assert len(doc["returns"]) == 2 and all(math.isfinite(r) for r in doc["returns"])
    episodes = doc["episodes"]
    envs = defaultdict(list)
    for e in episodes:
        envs[(e["worker"], e["vector_index"])].append(e)
    # Both EnvRunners (worker indices 1 and 2), each with its two envs, finished episodes.
    assert set(envs) == {(1, 0), (1, 1), (2, 0), (2, 1)}, sorted(envs)
    master_seed = example_module().master_seed
    for (w, v), played in envs.items():
        # Each env plays episodes 0, 1, 2, ... of its own master seed, derived from the seed.
        assert {e["master_seed"] for e in played} == {master_seed(seed, w, v)}
        assert [e["episode"] for e in played] == list(range(len(played)))
    assert len({e["master_seed"] for e in episodes}) == 4, "no two envs share episodes"
    # Every episode is the one its (master seed, episode) names: replayed with the same modes,
    # a fresh env gives the same return, bit for bit, and ends where it ended.
    for e in episodes[:: max(1, len(episodes) // 25)]:
        env = nearmiss.HighLevelEnv("halting-car")
        env.reset(seed=e["master_seed"], options={"episode": e["episode"]})
        total, ended = 0.0, False
        for k, mode in enumerate(e["modes"]):
            assert not ended
            _, r, terminated, truncated, _ = env.step(mode)
            total += float(r)
            ended = terminated or truncated
        assert ended and total == e["return"], e
