"""Cross-check `nearmiss replay` against CARLO's dynamics, evaluated with numpy.

CARLO's `Entity.tick` keeps the velocity as a 2-vector and derives the speed as its norm
(`(x**2 + y**2) ** 0.5`); it computes with numpy's `arctan`, `tan`, `clip` and `mod`. This
script re-evaluates CARLO's update equations (kinematic bicycle, and the commented-out point-mass
model) in exactly that form, step by step, for seeded random control sequences, runs
`nearmiss replay` on the same inputs and requires agreement to 1e-9 in every coordinate of every
row over 200-step trajectories.

    python3 tests/carlo_reference/carlo_reference.py --nearmiss target/release/nearmiss
    python3 tests/carlo_reference/carlo_reference.py --write-fixtures crates/cli/tests/fixtures

The second form regenerates the fixtures that `cargo test` compares against (so the check also
runs where numpy is absent).
"""

import argparse
import io
import math
import pathlib
import subprocess
import sys

import numpy as np

TOL = 1e-9
CAR_SIZE = (4.0, 2.0)
FRICTION = 0.06


class CarloCar:
    """CARLO's movable RectangleEntity state and tick, term for term."""

    def __init__(self, x, y, heading, speed, min_speed, max_speed, model):
        self.cx, self.cy = float(x), float(y)
        self.heading = float(heading)
        self.vx, self.vy = float(speed * np.cos(heading)), float(speed * np.sin(heading))
        self.acceleration = 0.0
        self.angular_velocity = 0.0
        self.min_speed, self.max_speed = min_speed, max_speed
        self.model = model
        self.rear_dist = max(CAR_SIZE) / 2.0

    @property
    def speed(self):
        return (self.vx ** 2 + self.vy ** 2) ** (1.0 / 2)

    def tick(self, steer, accel, dt):
        speed, heading = self.speed, self.heading
        if self.model == "bicycle":
            lr = self.rear_dist
            lf = lr
            beta = np.arctan(lr / (lf + lr) * np.tan(steer))
            new_angular_velocity = speed * steer
            new_acceleration = accel - FRICTION
            new_speed = np.clip(speed + new_acceleration * dt, self.min_speed, self.max_speed)
            new_heading = heading + ((speed + new_speed) / lr) * np.sin(beta) * dt / 2.0
            angle = (heading + new_heading) / 2.0 + beta
            s = speed + new_speed
            self.cx = float(self.cx + ((s * np.cos(angle)) * dt) * (1.0 / 2.0))
            self.cy = float(self.cy + ((s * np.sin(angle)) * dt) * (1.0 / 2.0))
            nvx, nvy = new_speed * np.cos(new_heading), new_speed * np.sin(new_heading)
        else:
            new_angular_velocity = speed * steer
            new_acceleration = accel - FRICTION * speed
            new_heading = heading + (self.angular_velocity + new_angular_velocity) * dt / 2.0
            new_speed = np.clip(
                speed + (self.acceleration + new_acceleration) * dt / 2.0, self.min_speed, self.max_speed
            )
            mean = (speed + new_speed) / 2.0
            nvx = mean * np.cos((new_heading + heading) / 2.0)
            nvy = mean * np.sin((new_heading + heading) / 2.0)
            self.cx = float(self.cx + ((self.vx + nvx) * dt) * (1.0 / 2.0))
            self.cy = float(self.cy + ((self.vy + nvy) * dt) * (1.0 / 2.0))
        self.heading = float(np.mod(new_heading, 2 * np.pi))
        self.vx, self.vy = float(nvx), float(nvy)
        self.acceleration = float(new_acceleration)
        self.angular_velocity = float(new_angular_velocity)


def cases():
    """Seeded cases covering turning, braking to rest, max-speed clipping and heading wrap."""
    rng = np.random.default_rng(20200712)
    out = []
    for i in range(12):
        model = "bicycle" if i < 8 else "point-mass"
        n = 200
        steer = rng.uniform(-0.5, 0.5, n) * (rng.uniform() < 0.8)
        if i % 4 == 1:  # long hard left turns: the heading wraps past 2π
            steer = np.full(n, 0.45 if model == "bicycle" else 0.3)
        accel = rng.uniform(-3.5, 2.0, n)
        if i % 4 == 2:  # brake to rest, then sit, then go
            accel = np.concatenate([np.full(60, -3.5), np.zeros(40), np.full(100, 2.0)])
        max_speed = float("inf") if i % 3 == 0 else float(rng.uniform(4.0, 12.0))
        init = (float(rng.uniform(-50, 50)), float(rng.uniform(-50, 50)),
                float(rng.uniform(0, 2 * np.pi)), float(rng.uniform(0, 10)))
        dt = 0.1 if i % 5 else 0.065
        out.append(dict(name=f"case{i:02d}_{model}", model=model, init=init, dt=dt,
                        min_speed=0.0, max_speed=max_speed, steer=steer, accel=accel))
    return out


def controls_csv(case):
    lines = ["steer,accel"] + [f"{s!r},{a!r}" for s, a in zip(case["steer"].tolist(), case["accel"].tolist())]
    return "\n".join(lines) + "\n"


def reference_csv(case):
    x, y, h, v = case["init"]
    car = CarloCar(x, y, h, v, case["min_speed"], case["max_speed"], case["model"])
    rows = ["t,x,y,heading,speed"]
    # nearmiss prints the initial heading wrapped into [0, 2π), as every later one.
    rows.append(f"{0.0!r},{car.cx!r},{car.cy!r},{float(np.mod(h, 2 * np.pi))!r},{float(car.speed)!r}")
    for k, (s, a) in enumerate(zip(case["steer"].tolist(), case["accel"].tolist()), start=1):
        car.tick(s, a, case["dt"])
        rows.append(f"{k * case['dt']!r},{car.cx!r},{car.cy!r},{car.heading!r},{float(car.speed)!r}")
    return "\n".join(rows) + "\n"


def replay_args(case):
    x, y, h, v = case["init"]
    return ["--init", f"{x!r},{y!r},{h!r},{v!r}", "--dt", repr(case["dt"]),
            "--min-speed", repr(case["min_speed"]), "--max-speed", repr(case["max_speed"]),
            "--model", case["model"]]


def parse(text):
    rows = list(io.StringIO(text))
    assert rows[0].strip() == "t,x,y,heading,speed", rows[0]
    return np.array([[float(c) for c in r.split(",")] for r in rows[1:] if r.strip()])


def angle_diff(a, b):
    d = np.abs(a - b)
    return np.minimum(d, 2 * np.pi - d)


def compare(ours, ref, name):
    if ours.shape != ref.shape:
        return f"{name}: shape {ours.shape} != reference {ref.shape}"
    err = np.abs(ours - ref)
    err[:, 3] = angle_diff(ours[:, 3], ref[:, 3])  # 2π and 0 are the same heading
    worst = err.max()
    if not worst <= TOL:
        row, col = np.unravel_index(err.argmax(), err.shape)
        return f"{name}: max error {worst:.3e} at row {row}, column {'txyhv'[col]}"
    print(f"  {name}: max abs error {worst:.2e} over {len(ref) - 1} steps")
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nearmiss", help="path to the nearmiss binary to check")
    ap.add_argument("--write-fixtures", type=pathlib.Path, help="write fixtures to this directory")
    args = ap.parse_args()
    failures = []
    for case in cases():
        ref = reference_csv(case)
        if args.write_fixtures:
            d = args.write_fixtures
            d.mkdir(parents=True, exist_ok=True)
            (d / f"{case['name']}.controls.csv").write_text(controls_csv(case))
            (d / f"{case['name']}.expected.csv").write_text(ref)
            (d / f"{case['name']}.args").write_text("\n".join(replay_args(case)) + "\n")
        if args.nearmiss:
            proc = subprocess.run([args.nearmiss, "replay", "--controls", "-", *replay_args(case)],
                                  input=controls_csv(case), capture_output=True, text=True)
            if proc.returncode != 0:
                failures.append(f"{case['name']}: nearmiss replay failed: {proc.stderr.strip()}")
                continue
            msg = compare(parse(proc.stdout), parse(ref), case["name"])
            if msg:
                failures.append(msg)
    for f in failures:
        print("FAIL", f, file=sys.stderr)
    if args.nearmiss:
        print(f"{len(cases()) - len(failures)} passed, {len(failures)} failed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
