"""Python-side throughput of the nearmiss environments (and highway-env's, if installed).

    python python/bench.py                      # all measurements, a table
    python python/bench.py --json               # the same as JSON
    python python/bench.py --scenario merge --seconds 5

Each measurement runs for about ``--seconds`` of wall time after a short warm-up and counts
environment steps (for a vector env: steps × number of copies). Actions are random, drawn once
up front so that drawing them is not measured; episodes reset as they end (inside ``step`` for
the vector envs, with ``reset()`` for the single ones).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from typing import Callable

# This file sits next to the package's source folder (python/nearmiss, without the compiled
# extension): import the installed package, not that folder.
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _HERE]

# numpy's OpenBLAS starts a thread per core that spins on a core of its own for long after
# import (6 % of the samples in a perf profile of the single-env loop, none of it in work this
# benchmark asks for), and it shared the machine's two cores with the environments' threads:
# the single env measured 0.61–1.09 M steps/s in three runs with it, 1.08–1.10 M without.
# Nothing measured here calls BLAS, so the benchmark keeps OpenBLAS to one thread unless the
# caller says otherwise.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402

import nearmiss  # noqa: E402


def timed(run_for: Callable[[float], int], seconds: float) -> float:
    """Steps per second of ``run_for(budget) -> steps``, after a warm-up of a tenth."""
    run_for(seconds / 10)
    t0 = time.perf_counter()
    steps = run_for(seconds)
    return steps / (time.perf_counter() - t0)


def single(env: gymnasium.Env, actions: list) -> Callable[[float], int]:
    """A loop of ``env.step`` over pre-drawn actions, resetting at episode ends."""
    env.reset(seed=0)
    step, reset, k = env.step, env.reset, len(actions)

    def run_for(budget: float) -> int:
        # Steps in chunks between clock reads; chunks grow to 1,000 steps for fast envs and
        # stay small for slow ones (highway-env), so that the budget holds for both.
        n, chunk, i = 0, 1, 0
        start = time.perf_counter()
        end = start + budget
        while True:
            t0 = time.perf_counter()
            if t0 >= end:
                return n
            for _ in range(chunk):
                _, _, term, trunc, _ = step(actions[i])
                i = (i + 1) % k
                if term or trunc:
                    reset()
            n += chunk
            if chunk < 1000 and time.perf_counter() - t0 < 0.001:
                chunk *= 2

    return run_for


def vector(envs: gymnasium.vector.VectorEnv, actions: list) -> Callable[[float], int]:
    """A loop of ``envs.step`` (auto-reset) over pre-drawn batches of actions."""
    envs.reset(seed=0)
    step, k = envs.step, len(actions)

    def run_for(budget: float) -> int:
        n, end = 0, time.perf_counter() + budget
        while time.perf_counter() < end:
            for i in range(10):
                step(actions[i % k])
            n += 10 * envs.num_envs
        return n

    return run_for


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--scenario",
        default="cross-traffic",
        choices=nearmiss.SCENARIOS + nearmiss.CAMERA_SCENARIOS,
    )
    ap.add_argument("--seconds", type=float, default=3.0, help="wall time per measurement")
    ap.add_argument("--num-envs", type=int, default=1024, help="copies in the vector env")
    ap.add_argument(
        "--rounds",
        type=int,
        default=40,
        help="turns of the vector env against Rust alone (each side runs --seconds / --rounds)",
    )
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args()

    rng = np.random.default_rng(0)
    low = nearmiss.LowLevelEnv(args.scenario)
    space = low.action_space
    acts = [rng.uniform(space.low, space.high).astype(np.float32) for _ in range(997)]
    n = args.num_envs
    batches = [rng.uniform(space.low, space.high, (n, 2)).astype(np.float32) for _ in range(7)]
    modes = [rng.integers(0, 2, n) for _ in range(7)]

    results: list[tuple[str, float]] = []

    def measure(name: str, run_for: Callable[[float], int]) -> None:
        results.append((name, timed(run_for, args.seconds)))
        if not args.json:
            print(f"{name:<58} {results[-1][1]:>14,.0f}", flush=True)

    if not args.json:
        print(f"{'measurement (' + args.scenario + ')':<58} {'env steps/s':>14}")
    measure("low-level env, nearmiss.LowLevelEnv", single(low, acts))
    measure(
        "low-level env, gymnasium.make (checker, order wrappers)",
        single(gymnasium.make(nearmiss.env_id(args.scenario)), acts),
    )
    # The vector env against the same copies and actions stepped in Rust alone, measured in
    # turns (--rounds rounds of --seconds / --rounds each, medians reported), so that the
    # machine's drift affects both sides alike; the ratio is the median of the rounds' ratios.
    # Every other round measures Rust alone first, so that a drift within a round favours
    # neither side. Many short rounds rather than a few long ones: this machine's speed swings
    # by up to 40 % within seconds, and a round's two sides, run back to back, then share more
    # of the same phase (ten rounds of half a second gave round ratios of 0.69–1.12 in one run).
    baseline = nearmiss._nearmiss._rust_vec_steps_per_second
    stacked = np.stack(batches)
    cpus = os.cpu_count()
    sides = {
        f"low-level vector env, {n} copies, make_vec ({cpus} threads)": vector(
            gymnasium.make_vec(
                nearmiss.env_id(args.scenario), num_envs=n, vectorization_mode="vector_entry_point"
            ),
            batches,
        ),
        f"  the same in Rust alone (no Python), {cpus} threads": lambda budget: baseline(
            low.scenario, n, stacked, budget, None
        ),
        f"low-level vector env, {n} copies, 1 thread": vector(
            nearmiss.LowLevelVectorEnv(n, args.scenario, num_threads=1), batches
        ),
        "  the same in Rust alone (no Python), 1 thread": lambda budget: baseline(
            low.scenario, n, stacked, budget, 1
        ),
    }
    rounds: dict[str, list[float]] = {k: [] for k in sides}
    if args.rounds < 1:
        ap.error("--rounds must be at least 1")
    budget = max(args.seconds / args.rounds, 0.02)
    pairs = [list(sides)[:2], list(sides)[2:]]
    for r in range(args.rounds):
        for pair in pairs:
            for name in pair if r % 2 == 0 else pair[::-1]:
                run = sides[name]
                if name.startswith("  the same in Rust"):
                    rounds[name].append(run(budget))  # already steps/s (timed in Rust)
                else:
                    rounds[name].append(timed(run, budget))
    names = list(sides)
    for name in names:
        results.append((name, float(np.median(rounds[name]))))
        if not args.json:
            print(f"{name:<58} {results[-1][1]:>14,.0f}", flush=True)
    round_ratios = {
        f"vector env / Rust alone, {cpus} threads": np.array(rounds[names[0]])
        / np.array(rounds[names[1]]),
        "vector env / Rust alone, 1 thread": np.array(rounds[names[2]])
        / np.array(rounds[names[3]]),
    }
    ratios = {k: float(np.median(v)) for k, v in round_ratios.items()}
    quartiles = {k: [float(q) for q in np.percentile(v, [25, 75])] for k, v in round_ratios.items()}
    if not args.json:
        for k, v in ratios.items():
            lo, hi = (100 * q for q in quartiles[k])
            spread = f"(rounds' quartiles {lo:.1f}–{hi:.1f}%)"
            print(f"  {k:<56} {100 * v:>13.1f}%   {spread}", flush=True)
    measure(
        f"low-level vector env, {n} copies, copy=True",
        vector(nearmiss.LowLevelVectorEnv(n, args.scenario, copy=True), batches),
    )
    measure(
        "high-level env (experts, t_s low-level steps per step)",
        single(nearmiss.HighLevelEnv(args.scenario), [0, 1, 1, 0, 1]),
    )
    measure(
        f"high-level vector env, {n} copies",
        vector(nearmiss.HighLevelVectorEnv(n, args.scenario), modes),
    )
    try:
        import highway_env  # noqa: F401

        hw = gymnasium.make("highway-fast-v0")
        hw_acts = [hw.action_space.sample() for _ in range(97)]
        measure("highway-env highway-fast-v0 (for comparison)", single(hw, hw_acts))
    except ImportError:
        if not args.json:
            print("(highway-env is not installed: pip install highway-env to compare)")

    if args.json:
        print(
            json.dumps(
                {
                    "scenario": args.scenario,
                    "seconds": args.seconds,
                    "num_envs": n,
                    "cpus": os.cpu_count(),
                    "python": platform.python_version(),
                    "openblas_threads": os.environ["OPENBLAS_NUM_THREADS"],
                    "steps_per_second": dict(results),
                    "rounds": args.rounds,
                    "ratios": ratios,
                    "ratio_quartiles": quartiles,
                    "ratio_of_each_round": {
                        k: [round(float(x), 4) for x in v] for k, v in round_ratios.items()
                    },
                },
                indent=2,
            )
        )


if __name__ == "__main__":
    main()
