"""The examples run (with tiny budgets)."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


def run(script: str, *args: str) -> str:
    return subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        check=True,
        capture_output=True,
        text=True,
        timeout=300,
    ).stdout


def test_carlo_intersection(tmp_path: pathlib.Path) -> None:
    out = run("carlo_intersection.py", "--out", str(tmp_path / "i.gif"))
    assert "400 frames" in out and "pedestrian was hit" in out
    assert (tmp_path / "i.gif").read_bytes()[:6] == b"GIF89a"


def test_cleanrl_ppo() -> None:
    pytest.importorskip("torch")
    out = run(
        "cleanrl_ppo.py", "--total-timesteps", "4096", "--num-envs", "16", "--num-steps", "64"
    )
    assert "iter    4" in out and "SPS" in out


def test_sb3_ppo(tmp_path: pathlib.Path) -> None:
    pytest.importorskip("stable_baselines3")
    out = run(
        "sb3_ppo.py",
        "--timesteps",
        "1024",
        "--envs",
        "2",
        "--eval-episodes",
        "5",
        "--save",
        str(tmp_path / "ppo.zip"),
    )
    assert "PPO high-level policy" in out and "always timid" in out
    assert (tmp_path / "ppo.zip").exists()
