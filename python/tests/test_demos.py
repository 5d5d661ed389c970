"""Demonstrations: the Parquet files of `nearmiss collect` open in pandas, and their episodes
are the environment's (same seeds, same first observations, same trajectories)."""

from __future__ import annotations

import json
import pathlib
import subprocess

import numpy as np
import pytest

import nearmiss

pd = pytest.importorskip("pandas")


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory, nearmiss_bin: str) -> pathlib.Path:
    out = tmp_path_factory.mktemp("demos") / "halting-car-timid.parquet"
    subprocess.run(
        [
            nearmiss_bin,
            "collect",
            "--scenario",
            "halting-car",
            "--mode",
            "timid",
            "--episodes",
            "12",
            "--seed",
            "9",
            "--out",
            str(out),
            "--quiet",
        ],
        check=True,
    )
    return out


def test_parquet_opens_in_pandas(demos: pathlib.Path) -> None:
    df = pd.read_parquet(demos)
    scenario = nearmiss.Scenario("halting-car")
    for col in [
        "episode",
        "step",
        "t",
        "setting",
        *scenario.observation_names,
        "steer",
        "accel",
        "mode",
        "mode_index",
        "reward",
        "terminated",
        "truncated",
        "collision",
        "destination",
    ]:
        assert col in df.columns, col
    assert sorted(df["episode"].unique()) == list(range(12))
    assert set(df["mode"].astype(str)) == {"timid"}
    ends = df.groupby("episode").tail(1)
    assert (ends["terminated"] | ends["truncated"]).all()
    sidecar = json.loads(pathlib.Path(str(demos) + ".json").read_text())
    assert sidecar  # a JSON description beside the data


def test_recorded_episodes_replay_in_the_python_env(demos: pathlib.Path) -> None:
    df = pd.read_parquet(demos)
    env = nearmiss.LowLevelEnv("halting-car")
    names = env.observation_names
    for episode, rows in df.groupby("episode"):
        obs, info = env.reset(seed=9, options={"episode": int(episode)})
        recorded = rows[names].to_numpy(np.float32)
        # Same seed and episode index: the very same first observation, bit for bit.
        np.testing.assert_array_equal(obs, recorded[0])
        setting = {0: "difficult", 1: "easy"}.get(rows["setting"].iloc[0], rows["setting"].iloc[0])
        assert info["setting"] == str(setting)
        # Replaying the recorded (float32-rounded) actions follows the recorded trajectory.
        actions = rows[["steer", "accel"]].to_numpy(np.float32)
        for k in range(min(30, len(rows) - 1)):
            obs, *_ = env.step(actions[k])
            np.testing.assert_allclose(obs, recorded[k + 1], atol=1e-3)
