"""Train H-ReIL's high-level policy with stable-baselines3's PPO, then compare it with
the fixed modes on the same evaluation episodes.

    pip install ./python stable-baselines3
    python python/examples/sb3_ppo.py --scenario halting-car --timesteps 50000

The high-level env's action is a driving mode (the scenario's experts here; pass
``--low-level DIR`` for the branches of a model trained with ``nearmiss train-il``); each step
lets the mode drive for ``decision_steps`` low-level steps.
"""

from __future__ import annotations

import argparse

import gymnasium
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import nearmiss


def evaluate(env: gymnasium.Env, act, episodes: int, seed: int) -> dict[str, float]:
    """Mean reward, collision rate (difficult episodes) and success rate over ``episodes``
    episodes of master seed ``seed`` (the same episodes for every policy)."""
    rewards, collisions, difficult, successes = [], 0, 0, 0
    for e in range(episodes):
        obs, info = env.reset(seed=seed, options={"episode": e})
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, info = env.step(act(obs))
            total += r
            done = term or trunc
        rewards.append(total)
        if info["setting"] == "difficult":
            difficult += 1
            collisions += info["collision"]
        successes += info["destination"]
    return {
        "reward": float(np.mean(rewards)),
        "collision rate (difficult)": collisions / max(difficult, 1),
        "success rate": successes / episodes,
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--scenario", default="halting-car", help="built-in name or scenario file")
    ap.add_argument("--low-level", default=None, help="trained low-level model directory")
    ap.add_argument("--timesteps", type=int, default=50_000)
    ap.add_argument("--envs", type=int, default=8)
    ap.add_argument("--eval-episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save", default=None, help="where to save the trained policy (.zip)")
    args = ap.parse_args()
    torch.set_num_threads(1)  # small networks: one thread is fastest

    def make() -> gymnasium.Env:
        return nearmiss.HighLevelEnv(args.scenario, low_level=args.low_level)

    venv = make_vec_env(make, n_envs=args.envs, seed=args.seed)
    model = PPO(
        "MlpPolicy", venv, n_steps=256, batch_size=256, seed=args.seed, device="cpu", verbose=1
    )
    model.learn(total_timesteps=args.timesteps)
    if args.save:
        model.save(args.save)

    env = make()
    eval_seed = 1_000_000 + args.seed  # episodes never seen in training
    policies = {"PPO high-level policy": lambda o: model.predict(o, deterministic=True)[0]}
    for i, name in enumerate(env.mode_names):
        policies[f"always {name}"] = lambda o, i=i: i
    print(f"\n{args.scenario}, {args.eval_episodes} evaluation episodes (master seed {eval_seed})")
    for name, act in policies.items():
        m = evaluate(env, act, args.eval_episodes, eval_seed)
        print(f"  {name:<22} " + "  ".join(f"{k} {v:7.3f}" for k, v in m.items()))


if __name__ == "__main__":
    main()
