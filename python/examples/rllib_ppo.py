"""RLlib's PPO (new API stack) on a nearmiss high-level env, across Ray EnvRunners.

    python python/examples/rllib_ppo.py                          # a local Ray instance
    python python/examples/rllib_ppo.py --address auto           # inside a Ray cluster
    python python/examples/rllib_ppo.py --iterations 2 --json episodes.json

The environment is ``nearmiss.HighLevelEnv``: each action picks a mode (timid, aggressive),
which drives for ``decision_steps`` low-level steps. RLlib's EnvRunners are separate processes
(on a cluster, other machines) that do not see Gymnasium's registry, so the env is registered
with ``ray.tune.register_env`` under a name and made by a function of its ``env_config``.

Seeding. RLlib seeds env ``v`` of EnvRunner ``w`` with ``seed + w + v`` at its first reset, so
neighbouring EnvRunners' envs would share master seeds and play the same episodes. The env
creator here gives env ``v`` of EnvRunner ``w`` its own nearmiss master seed, derived from
(``--seed``, ``w``, ``v``) by numpy's ``SeedSequence``, and nearmiss plays episodes 0, 1, 2, ...
of it: every episode a worker plays is a known one, and ``nearmiss.HighLevelEnv(...).reset(
seed=m, options={"episode": k})`` replays it. ``--json FILE`` writes every finished episode (its master seed, episode index,
modes and return, per EnvRunner) so that the runs can be checked or replayed; the test
``python/tests/test_rllib.py`` does that.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Any

import gymnasium
import numpy as np

# This file sits next to the package's source folder: import the installed package.
_PYTHON_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _PYTHON_DIR]

import nearmiss  # noqa: E402


def master_seed(seed: int, worker: int, index: int) -> int:
    """The nearmiss master seed of env ``index`` of EnvRunner ``worker``."""
    return int(np.random.SeedSequence([seed, worker, index]).generate_state(1, np.uint64)[0])


class SeededEpisodes(gymnasium.Wrapper):
    """Plays episodes 0, 1, 2, ... of its own master seed, and keeps every finished one (its
    master seed, episode index, modes chosen and return)."""

    def __init__(self, env: gymnasium.Env, seed: int, worker: int, index: int) -> None:
        super().__init__(env)
        self.seed = master_seed(seed, worker, index)
        self.worker, self.index = worker, index
        self.finished: list[dict[str, Any]] = []
        self._current: dict[str, Any] | None = None
        self._started = False

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        # The first reset starts this env's own master seed, whatever seed RLlib passes.
        kwargs.pop("seed", None)
        if not self._started:
            kwargs["seed"] = self.seed
            self._started = True
        obs, info = self.env.reset(**kwargs)
        u = self.env.unwrapped
        self._current = {
            "worker": self.worker,
            "vector_index": self.index,
            "master_seed": int(u.master_seed),
            "episode": int(u.episode),
            "modes": [],
            "return": 0.0,
        }
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        assert self._current is not None
        self._current["modes"].append(int(action))
        self._current["return"] += float(reward)
        if terminated or truncated:
            self.finished.append(self._current)
            self._current = None
        return obs, reward, terminated, truncated, info


_made: dict[int, int] = {}


def make_env(config: Any) -> gymnasium.Env:
    """The env creator registered with Ray: runs inside every EnvRunner, once per env (in
    order, so the n-th env made in an EnvRunner is its env n)."""
    worker = int(getattr(config, "worker_index", 0))
    index = _made.get(worker, 0)
    _made[worker] = index + 1
    env = nearmiss.HighLevelEnv(config.get("scenario", "halting-car"))
    return SeededEpisodes(env, int(config.get("seed", 0)), worker, index)


def episodes_of(runner: Any) -> list[dict[str, Any]]:
    """The finished episodes of an EnvRunner's envs (called on the EnvRunner)."""
    if getattr(runner, "env", None) is None:  # the local EnvRunner, when remote ones sample
        return []
    envs = runner.env.unwrapped.envs if hasattr(runner.env.unwrapped, "envs") else [runner.env]
    return [ep for e in envs for ep in e.get_wrapper_attr("finished")]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--scenario", default="halting-car", choices=nearmiss.SCENARIOS)
    ap.add_argument("--iterations", type=int, default=20, help="training iterations")
    ap.add_argument("--env-runners", type=int, default=2, help="EnvRunner processes")
    ap.add_argument("--envs-per-runner", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--address", help="a Ray cluster (default: start a local instance)")
    ap.add_argument("--json", help="write the iterations' returns and every episode here")
    args = ap.parse_args(argv)

    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.tune.registry import register_env

    if args.address:
        ray.init(address=args.address)
    else:
        # One logical CPU per EnvRunner and one for the learner, whatever the machine has.
        ray.init(num_cpus=max(os.cpu_count() or 1, args.env_runners + 1), include_dashboard=False)
    register_env("nearmiss-high-level", make_env)

    # train-high-level's settings where RLlib has them: 2 x 64 tanh networks, 4 epochs of minibatches of
    # 512, learning rate 3e-4, clip 0.2, GAE 0.95, gamma 0.99.
    steps = args.env_runners * args.envs_per_runner * 128
    config = (
        PPOConfig()
        .environment("nearmiss-high-level", env_config={"scenario": args.scenario, "seed": args.seed})
        .env_runners(
            num_env_runners=args.env_runners,
            num_envs_per_env_runner=args.envs_per_runner,
            rollout_fragment_length=128,
        )
        .training(
            train_batch_size_per_learner=steps,
            minibatch_size=min(512, steps),
            num_epochs=4,
            lr=3e-4,
            clip_param=0.2,
            lambda_=0.95,
            gamma=0.99,
        )
        .rl_module(
            model_config=DefaultModelConfig(fcnet_hiddens=[64, 64], fcnet_activation="tanh")
        )
        .debugging(seed=args.seed)
    )
    algo = config.build_algo()
    returns = []
    for i in range(args.iterations):
        result = algo.train()
        r = result["env_runners"].get("episode_return_mean", math.nan)
        returns.append(float(r) if r is not None else math.nan)
        print(
            f"iteration {i + 1}: episode return mean {returns[-1]:.2f}, "
            f"env steps {result['env_runners'].get('num_env_steps_sampled_lifetime', '?')}",
            flush=True,
        )
    episodes = [ep for eps in algo.env_runner_group.foreach_env_runner(episodes_of) for ep in eps]
    algo.stop()
    ray.shutdown()
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(
                {
                    "scenario": args.scenario,
                    "seed": args.seed,
                    "returns": returns,
                    "episodes": episodes,
                },
                f,
            )
    print(f"{len(episodes)} episodes; last return mean {np.nanmean(returns[-1:]):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
