"""H-ReIL's PPO (nearmiss train-hl) against stable-baselines3's PPO, measured in the same run.

    NEARMISS_BIN=target/release/nearmiss python python/bench_ppo.py [--timesteps 20000] [--json]

stable-baselines3's PPO trains on CartPole-v1 (its default hyperparameters, one torch thread,
CPU) for ``--timesteps`` environment steps; then ``nearmiss bench ppo --json`` trains the H-ReIL
switcher on Halting Car (over the experts, and over learned modes if ``--low-level DIR`` is
given). Both count environment steps per second of training wall time (rollouts and learning).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import time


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


def nearmiss_ppo(binary: str, low_level: str | None) -> dict:
    cmd = [binary, "bench", "ppo", "--json"]
    if low_level:
        cmd += ["--low-level", low_level]
    return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--timesteps", type=int, default=20_000, help="SB3 training steps")
    ap.add_argument("--low-level", help="a train-il model directory for the learned-modes run")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args()
    binary = os.environ.get("NEARMISS_BIN", "target/release/nearmiss")
    sb3 = sb3_cartpole(args.timesteps)
    runs = {"experts": nearmiss_ppo(binary, None)}
    if args.low_level:
        runs["learned"] = nearmiss_ppo(binary, args.low_level)
    result = {
        "sb3_ppo_cartpole_steps_per_sec": round(sb3),
        "nearmiss": {
            k: {"steps_per_sec": v["steps_per_sec"], "ratio_vs_sb3": v["steps_per_sec"] / sb3}
            for k, v in runs.items()
        },
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"stable-baselines3 PPO, CartPole-v1, 1 torch thread: {sb3:10.0f} steps/s")
    for k, v in result["nearmiss"].items():
        print(
            f"nearmiss train-hl, Halting Car, {k:8}:          {v['steps_per_sec']:10.0f} "
            f"steps/s ({v['ratio_vs_sb3']:.0f}×)"
        )


if __name__ == "__main__":
    main()
