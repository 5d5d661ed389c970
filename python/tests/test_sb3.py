"""stable-baselines3 runs on the environments as they are (CPU torch, one thread)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import nearmiss

sb3 = pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")


@pytest.fixture(autouse=True)
def one_thread() -> None:
    torch.set_num_threads(1)


@pytest.mark.parametrize("high_level", [True, False])
def test_sb3_env_checker_passes(high_level: bool) -> None:
    from stable_baselines3.common.env_checker import check_env

    env = (
        nearmiss.HighLevelEnv("halting-car")
        if high_level
        else nearmiss.LowLevelEnv("halting-car", normalize_actions=True)
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, warn=True)


def test_ppo_trains_on_a_high_level_env() -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(lambda: nearmiss.HighLevelEnv("halting-car"), n_envs=4, seed=0)
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=128, n_epochs=4, seed=0, device="cpu")
    model.learn(total_timesteps=4096)
    assert model.num_timesteps >= 4096
    # The Monitor wrapper recorded whole episodes (the env's info keys leave "episode" free).
    assert len(model.ep_info_buffer) > 0
    assert all(np.isfinite(e["r"]) for e in model.ep_info_buffer)
    env = nearmiss.HighLevelEnv("halting-car")
    obs, _ = env.reset(seed=1)
    done = False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(int(action))
        obs, _, term, trunc, _ = env.step(action)
        done = term or trunc
