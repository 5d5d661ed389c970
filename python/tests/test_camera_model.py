"""`nearmiss.load_camera_model`: a camera network trained with the CLI (`train-il --camera`)
drives the Gymnasium camera env, gives the CLI's actions, and is refused elsewhere."""

from __future__ import annotations

import json
import pathlib
import subprocess

import gymnasium
import numpy as np
import pytest

import nearmiss

SCENARIO = "cross-traffic-camera"


def _cli(binary: str, *args: str) -> str:
    out = subprocess.run([binary, *args], check=True, capture_output=True, text=True)
    return out.stdout


@pytest.fixture(scope="module")
def camera_model(nearmiss_bin: str, tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """A camera CoIL network of Cross Traffic: 10 demonstrations per mode, one short epoch."""
    tmp = tmp_path_factory.mktemp("camera")
    data = []
    for mode in nearmiss.Scenario(SCENARIO).mode_names:
        f = tmp / f"{mode}.parquet"
        _cli(nearmiss_bin, "collect", "--scenario", SCENARIO, "--mode", mode, "--episodes", "10",
             "--out", str(f), "--quiet")
        data += ["--data", str(f)]
    out = tmp / "coil"
    _cli(nearmiss_bin, "train-il", "--camera", "--scenario", SCENARIO, *data, "--out", str(out),
         "--epochs", "1", "--samples-per-epoch", "256", "--batch-size", "64", "--quiet")
    return out


def test_a_camera_model_drives_the_gymnasium_env(camera_model: pathlib.Path) -> None:
    model = nearmiss.load_camera_model(camera_model, SCENARIO)
    assert model.branches == ["aggressive", "timid"]
    assert model.cameras == ["front"]
    assert model.card["cameras"][0]["kind"] == "detection"
    env = gymnasium.make(nearmiss.env_id(SCENARIO))
    obs, _ = env.reset(seed=3)
    features = model.features(obs)
    assert features.shape == (model.feature_count,) and features.dtype == np.float32
    low, high = env.action_space.low, env.action_space.high
    for _ in range(20):
        action = model.act(obs, "timid")
        assert action.shape == (2,) and action.dtype == np.float32
        assert np.all(action >= low - 1e-6) and np.all(action <= high + 1e-6)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    # The network sees the image: another image, other features.
    blank = dict(obs, front=np.zeros_like(obs["front"]))
    full = dict(obs, front=np.full_like(obs["front"], 255))
    assert not np.array_equal(model.features(blank), model.features(full))
    env.close()


def test_python_and_the_cli_drive_alike(nearmiss_bin: str, camera_model: pathlib.Path) -> None:
    """The same episode driven from Python (the env, the model's timid branch) and by
    `nearmiss run --policy mode:DIR:timid` ends with the same reward."""
    model = nearmiss.load_camera_model(camera_model, SCENARIO)
    env = nearmiss.LowLevelEnv(SCENARIO)
    out = json.loads(_cli(nearmiss_bin, "run", "--scenario", SCENARIO, "--policy",
                          f"mode:{camera_model}:timid", "--episodes", "1", "--seed", "5",
                          "--json"))
    obs, _ = env.reset(seed=5)
    total, done = 0.0, False
    while not done:
        obs, r, terminated, truncated, _ = env.step(model.act(obs, "timid"))
        total += float(r)
        done = terminated or truncated
    assert total == pytest.approx(out["reward_mean"], abs=1e-9), out


def test_mismatched_models_are_refused(camera_model: pathlib.Path, tmp_path: pathlib.Path) -> None:
    with pytest.raises(ValueError, match="cross-traffic-camera"):
        nearmiss.load_camera_model(camera_model, "halting-car-camera")
    with pytest.raises(ValueError, match="no branch"):
        model = nearmiss.load_camera_model(camera_model, SCENARIO)
        obs, _ = gymnasium.make(nearmiss.env_id(SCENARIO)).reset(seed=0)
        model.act(obs, "reckless")
    with pytest.raises(OSError):
        nearmiss.load_camera_model(tmp_path / "missing", SCENARIO)
    model = nearmiss.load_camera_model(camera_model, SCENARIO)
    obs, _ = gymnasium.make(nearmiss.env_id(SCENARIO)).reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        model.act(dict(obs, front=obs["front"][:40]), "timid")
    with pytest.raises(TypeError):
        model.act(obs["state"], "timid")  # type: ignore[arg-type]
