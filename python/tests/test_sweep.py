"""`python -m nearmiss.sweep`: studies per (seed, scenario) as Ray tasks on a local Ray
instance, merged into the same summary as `nearmiss reproduce --seeds` (CI runs this in the
RLlib venv; it skips where Ray is not installed)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytest.importorskip("ray", reason="Ray is not installed (pip install ray)")

TINY = ["--demonstrations", "64", "--timesteps", "2048", "--eval-episodes", "20"]


def test_two_tasks_give_the_summary_of_reproduce_seeds(tmp_path, nearmiss_bin) -> None:
    out = tmp_path / "sweep"
    cmd = [
        sys.executable,
        "-m",
        "nearmiss.sweep",
        "--seeds",
        "4,11",
        "--scenarios",
        "halting-car",
        "--out",
        str(out),
        "--cpus-per-task",
        "1",
        "--nearmiss",
        nearmiss_bin,
        "--",
        *TINY,
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "[2/2]" in done.stdout, done.stdout
    for seed in (4, 11):
        r = json.loads((out / f"seed-{seed}" / "halting-car" / "results.json").read_text())
        assert r["seed"] == seed
    swept = json.loads((out / "summary.json").read_text())
    assert swept["seeds"] == [4, 11]

    # The same study through `nearmiss reproduce --seeds`: the same summary, wall times aside.
    ref = tmp_path / "reference"
    subprocess.run(
        [nearmiss_bin, "reproduce", "--quick", "--scenarios", "halting-car", "--seeds", "4,11",
         "--quiet", "--out", str(ref), *TINY],
        check=True,
        capture_output=True,
        timeout=900,
    )
    reference = json.loads((ref / "summary.json").read_text())
    swept["seconds"] = reference["seconds"] = None
    assert swept == reference

    # A second run keeps the finished studies and starts no task.
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "2 already finished" in again.stdout and "[1/2]" not in again.stdout


def test_bad_seeds_are_refused() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "nearmiss.sweep", "--seeds", "9-3", "--out", "/tmp/never"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2 and "--seeds" in done.stderr
