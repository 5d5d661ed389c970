"""H-ReIL's PPO (nearmiss train-high-level) against stable-baselines3's PPO, measured in the same run.

    NEARMISS_BIN=target/release/nearmiss python python/bench_ppo.py [--timesteps 40000] [--json]

The comparison is on the same environment with the same hyper-parameters: stable-baselines3's
PPO trains on ``nearmiss/HaltingCar-HighLevel-v0`` (the same high-level environment P_h^{t_s}
over the rule-based experts, the scenario's t_s) with train-high-level's settings — 16 environments,
128 steps per rollout, 4 epochs of 4 minibatches (512 samples), separate 2×64 ReLU actor and
critic, learning rate 2.5e-4, γ 0.99, λ 0.95, clip 0.2, entropy 0.01 — on one torch thread (CPU),
its 16 environments in a DummyVecEnv (one process, as train-high-level's are in one). Then ``nearmiss
bench ppo --json`` trains the high-level policy on Halting Car (over the experts, and over learned modes if
``--low-level DIR`` is given). Both count high-level environment steps per second of training
wall time (rollouts and learning). The two are measured in turn, ``--rounds`` times (nearmiss's
side is itself the median of five trainings), and the ratio reported is the median of the
rounds' ratios. SB3 on CartPole-v1 with its default hyper-parameters is
shown beside it, labelled, as the reference the README used to quote.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

# The installed package, not the source tree beside this script (which has no extension).
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _HERE]


def sb3_cartpole(timesteps: int) -> float:
    """Environment steps per second of SB3's PPO on CartPole-v1, one torch thread."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    model = PPO("MlpPolicy", "CartPole-v1", device="cpu", seed=0, verbose=0)
    model.learn(2048)  # warm-up (imports, first rollout)
    t0 = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    return timesteps / (time.perf_counter() - t0)


def sb3_same_env(timesteps: int) -> float:
    """High-level steps per second of SB3's PPO on nearmiss/HaltingCar-HighLevel-v0 with
    train-high-level's hyper-parameters (see the module docstring), one torch thread."""
    import gymnasium
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    import nearmiss  # noqa: F401  (registers the environments)

    torch.set_num_threads(1)
    env = make_vec_env(lambda: gymnasium.make("nearmiss/HaltingCar-HighLevel-v0"), n_envs=16, seed=0)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=128,
        batch_size=512,
        n_epochs=4,
        learning_rate=2.5e-4,
        gamma=0.99,
        gae_lambda=0.95,
        clip_range=0.2,
        ent_coef=0.01,
        vf_coef=0.5,
        max_grad_norm=0.5,
        policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=torch.nn.ReLU),
        device="cpu",
        seed=0,
        verbose=0,
    )
    model.learn(2048)  # warm-up (imports, first rollout)
    t0 = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    return timesteps / (time.perf_counter() - t0)


def nearmiss_ppo(binary: str, low_level: str | None) -> dict:
    cmd = [binary, "bench", "ppo", "--json"]
    if low_level:
        cmd += ["--low-level", low_level]
    return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--timesteps", type=int, default=40_000, help="SB3 training steps")
    ap.add_argument("--low-level", help="a train-il model directory for the learned-modes run")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="rounds of (SB3, nearmiss) in turn; the ratio is the median of the rounds' ratios",
    )
    args = ap.parse_args()
    binary = os.environ.get("NEARMISS_BIN", "target/release/nearmiss")
    # In turns, so that a drift of the machine's speed meets both sides alike.
    sb3_each, ours_each = [], []
    for _ in range(max(1, args.rounds)):
        sb3_each.append(sb3_same_env(args.timesteps))
        ours_each.append(nearmiss_ppo(binary, None))
    sb3 = statistics.median(sb3_each)
    ratio = statistics.median(o["steps_per_sec"] / s for o, s in zip(ours_each, sb3_each))
    cartpole = sb3_cartpole(args.timesteps)
    median_run = dict(ours_each[0], steps_per_sec=statistics.median(o["steps_per_sec"] for o in ours_each))
    runs = {"experts": median_run}
    if args.low_level:
        runs["learned"] = nearmiss_ppo(binary, args.low_level)
    result = {
        "rounds": len(sb3_each),
        "sb3_ppo_same_env_steps_per_sec_each": [round(v) for v in sb3_each],
        "nearmiss_experts_steps_per_sec_each": [o["steps_per_sec"] for o in ours_each],
        "ratio_vs_sb3_same_env_each": [o["steps_per_sec"] / s for o, s in zip(ours_each, sb3_each)],
        "sb3_ppo_same_env_steps_per_sec": round(sb3),
        "sb3_ppo_cartpole_defaults_steps_per_sec": round(cartpole),
        "nearmiss": {
            k: {
                "steps_per_sec": v["steps_per_sec"],
                "ratio_vs_sb3_same_env": ratio if k == "experts" else v["steps_per_sec"] / sb3,
            }
            for k, v in runs.items()
        },
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"stable-baselines3 PPO, HaltingCar-HighLevel-v0, train-high-level's settings: {sb3:10.0f} steps/s")
    print(f"  (stable-baselines3 PPO, CartPole-v1, its defaults:              {cartpole:10.0f} steps/s)")
    print(
        "  per round: "
        + ", ".join(
            f"SB3 {s:.0f} / nearmiss {o['steps_per_sec']:.0f} = {o['steps_per_sec'] / s:.1f}×"
            for s, o in zip(sb3_each, ours_each)
        )
    )
    for k, v in result["nearmiss"].items():
        print(
            f"nearmiss train-high-level, Halting Car, over the {k:8}:                 {v['steps_per_sec']:10.0f} "
            f"steps/s ({v['ratio_vs_sb3_same_env']:.1f}× SB3 on the same env)"
        )


if __name__ == "__main__":
    main()
