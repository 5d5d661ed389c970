"""The study at many seeds and scenarios as Ray tasks, merged into one multi-seed summary.

    python -m nearmiss.sweep --seeds 0-9 --out runs/sweep
    python -m nearmiss.sweep --seeds 0-9 --scenarios halting-car,merge --address auto --out /shared/sweep
    python -m nearmiss.sweep --seeds 0,1 --scenarios halting-car --out runs/tiny -- --demonstrations 64

Each (seed, scenario) is one Ray task that runs ``nearmiss reproduce --PRESET --seed S
--scenarios X --out OUT/seed-S/X --quiet`` (plus anything after ``--``). When all have finished,
``nearmiss summarize`` writes ``OUT/summary.md`` and ``OUT/summary.json``: the same summary as
``nearmiss reproduce --seeds``, per scenario and claim at how many seeds it holds, with every
metric's mean and 95 % interval across seeds. Every purpose's episodes are drawn from a hash of
(master seed, purpose, scenario, index), so a task's study is exactly that scenario's part of
the study at that seed, whichever other scenarios run beside it.

Without ``--address`` the tasks run on a Ray instance started on this machine; with it they go
to that cluster (``auto``, ``ray://HOST:10001``, ...). Every node needs the ``nearmiss`` binary
(``--nearmiss`` or ``$NEARMISS_BIN`` names it; the same path on every node). A task sends its
``results.json`` and ``report.md`` back to this process, which writes them under ``OUT``; the
rest of a study (data, models, figures) stays in ``OUT/seed-S/X`` on the node that ran it, so
give a shared file system's path as ``--out`` to keep everything in one place.

A sweep resumes: studies whose ``results.json`` is in ``OUT`` are kept, unfinished ones are
continued with ``reproduce --resume``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Any, Sequence

from . import SCENARIOS


@dataclass(frozen=True)
class Part:
    """One (seed, scenario) study of the sweep."""

    seed: int
    scenario: str

    def directory(self, out: str) -> str:
        return os.path.join(out, f"seed-{self.seed}", self.scenario)


def parse_seeds(text: str) -> list[int]:
    """``K`` (seeds 0..K-1, as ``reproduce --seeds K``), ``A-B`` (inclusive) or ``A,B,...``."""
    text = text.strip()
    try:
        if "," in text:
            seeds = [int(t) for t in text.split(",")]
        elif "-" in text:
            lo, hi = (int(t) for t in text.split("-", 1))
            if hi < lo:
                raise ValueError
            seeds = list(range(lo, hi + 1))
        else:
            k = int(text)
            if k < 1:
                raise ValueError
            seeds = list(range(k))
    except ValueError:
        raise ValueError(
            f"--seeds {text!r}: expected a count K (seeds 0..K-1), a range such as 0-9, or a "
            f"list such as 3,17,40"
        ) from None
    if any(s < 0 or s >= 2**64 for s in seeds):
        raise ValueError(f"--seeds {text!r}: seeds are integers in [0, 2**64)")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds {text!r}: a seed is given twice")
    return seeds


def reproduce_command(
    nearmiss: str, preset: str, part: Part, out: str, extra: Sequence[str], resume: bool
) -> list[str]:
    """The ``nearmiss reproduce`` command line of one part."""
    cmd = [
        nearmiss,
        "reproduce",
        f"--{preset}",
        "--seed",
        str(part.seed),
        "--scenarios",
        part.scenario,
        "--out",
        part.directory(out),
        "--quiet",
        *extra,
    ]
    if resume:
        cmd.append("--resume")
    return cmd


def run_part(cmd: list[str], directory: str, threads: int) -> dict[str, Any]:
    """Runs one part's study (inside a Ray task); returns its results and report as text."""
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    os.makedirs(os.path.dirname(directory), exist_ok=True)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    out: dict[str, Any] = {
        "returncode": done.returncode,
        "seconds": seconds,
        "stderr": done.stderr[-4000:],
        "node": os.uname().nodename,
    }
    if done.returncode == 0:
        for name in ("results.json", "report.md"):
            with open(os.path.join(directory, name), encoding="utf-8") as f:
                out[name] = f.read()
    return out


def write_atomically(path: str, text: str) -> None:
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def holds_line(results_json: str, scenario: str) -> str:
    """``k/n claims hold`` of a part's results."""
    try:
        claims = json.loads(results_json)["claims"][scenario]
        held = sum(1 for c in claims if c.get("verdict") == "holds")
        return f"{held}/{len(claims)} claims hold"
    except (KeyError, TypeError, ValueError):
        return "claims unreadable"


def find_nearmiss(given: str | None) -> str:
    path = given or os.environ.get("NEARMISS_BIN") or shutil.which("nearmiss")
    if not path:
        raise SystemExit(
            "nearmiss.sweep: no nearmiss binary (build it with `cargo build --release` and pass "
            "--nearmiss target/release/nearmiss, or put it on PATH, or set NEARMISS_BIN)"
        )
    return os.path.abspath(path) if os.path.exists(path) else path


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        k = argv.index("--")
        argv, extra = argv[:k], argv[k + 1 :]
    ap = argparse.ArgumentParser(
        prog="python -m nearmiss.sweep",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--seeds", required=True, help="K, A-B or A,B,... (master seeds)")
    ap.add_argument(
        "--scenarios",
        default=",".join(SCENARIOS),
        help="comma-separated scenarios (default: the paper's five)",
    )
    ap.add_argument("--preset", choices=("quick", "full"), default="quick")
    ap.add_argument("--out", required=True, help="output directory (summary.md, seed-S/X/)")
    ap.add_argument("--address", help="a Ray cluster to use (default: start one here)")
    ap.add_argument(
        "--cpus-per-task", type=int, default=2, help="Ray CPUs (and threads) per study task"
    )
    ap.add_argument("--nearmiss", help="the nearmiss binary (default: $NEARMISS_BIN, PATH)")
    args = ap.parse_args(argv)
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as e:
        ap.error(str(e))
    scenarios = [s for s in args.scenarios.split(",") if s]
    if not scenarios or len(set(scenarios)) != len(scenarios):
        ap.error("--scenarios: one or more distinct names")
    if args.cpus_per_task < 1:
        ap.error("--cpus-per-task must be at least 1")
    nearmiss = find_nearmiss(args.nearmiss)
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)

    parts = [Part(seed, scenario) for seed in seeds for scenario in scenarios]
    todo = [p for p in parts if not os.path.isfile(os.path.join(p.directory(out), "results.json"))]
    kept = len(parts) - len(todo)
    print(
        f"nearmiss.sweep: {len(parts)} studies ({len(seeds)} seeds x {len(scenarios)} scenarios, "
        f"{args.preset} preset), {kept} already finished",
        flush=True,
    )

    failed = 0
    if todo:
        # Imported here: Ray is needed only to run tasks (and is not a dependency of nearmiss).
        ray: Any = importlib.import_module("ray")
        if args.address:
            ray.init(address=args.address, log_to_driver=False)
        else:
            ray.init(num_cpus=os.cpu_count() or 1, include_dashboard=False, log_to_driver=False)
        task = ray.remote(run_part).options(num_cpus=args.cpus_per_task, max_retries=0)
        pending = {}
        for p in todo:
            resume = os.path.isdir(p.directory(out))
            cmd = reproduce_command(nearmiss, args.preset, p, out, extra, resume)
            pending[task.remote(cmd, p.directory(out), args.cpus_per_task)] = p
        done_count = kept
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                p = pending.pop(ready[0])
                r = ray.get(ready[0])
                done_count += 1
                head = f"[{done_count}/{len(parts)}] seed {p.seed} {p.scenario}"
                if r["returncode"] != 0:
                    failed += 1
                    print(f"{head}: FAILED (exit {r['returncode']} on {r['node']})", flush=True)
                    print(r["stderr"], file=sys.stderr, flush=True)
                    continue
                d = p.directory(out)
                os.makedirs(d, exist_ok=True)
                for name in ("results.json", "report.md"):
                    write_atomically(os.path.join(d, name), r[name])
                print(
                    f"{head}: {r['seconds']:.1f} s on {r['node']}, "
                    f"{holds_line(r['results.json'], p.scenario)}",
                    flush=True,
                )
        finally:
            ray.shutdown()

    finished = [p.directory(out) for p in parts if os.path.isfile(os.path.join(p.directory(out), "results.json"))]
    if not finished:
        print("nearmiss.sweep: no study finished", file=sys.stderr)
        return 1
    done = subprocess.run([nearmiss, "summarize", "--out", out, *finished])
    if done.returncode != 0:
        return done.returncode
    if failed:
        print(
            f"nearmiss.sweep: {failed} studies failed (above); the summary has the others. Run "
            f"the same command again to retry them.",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
