"""CARLO's intersection example on nearmiss.sim: only the imports changed, and the Tk window
became a GIF (``record_frame`` each tick, ``save_gif`` at the end).

    python python/examples/carlo_intersection.py --out intersection.gif
"""

from __future__ import annotations

import argparse

import numpy as np

from nearmiss.sim import Car, Painting, Pedestrian, Point, RectangleBuilding, World


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", default="intersection.gif", help="the animation to write")
    args = ap.parse_args()

    dt = 0.1  # time steps in terms of seconds. In other words, 1/dt is the FPS.
    w = World(dt, width=120, height=120, ppm=4)  # 120 m × 120 m, 4 pixels per metre

    # Sidewalks (paintings: drawn, never collided with) with buildings on top.
    w.add(Painting(Point(71.5, 106.5), Point(97, 27), "gray80"))
    w.add(RectangleBuilding(Point(72.5, 107.5), Point(95, 25)))
    w.add(Painting(Point(8.5, 106.5), Point(17, 27), "gray80"))
    w.add(RectangleBuilding(Point(7.5, 107.5), Point(15, 25)))
    w.add(Painting(Point(8.5, 41), Point(17, 82), "gray80"))
    w.add(RectangleBuilding(Point(7.5, 40), Point(15, 80)))
    w.add(Painting(Point(71.5, 41), Point(97, 82), "gray80"))
    w.add(RectangleBuilding(Point(72.5, 40), Point(95, 80)))
    for x in (18, 19, 20, 21, 22):  # a zebra crossing
        w.add(Painting(Point(x, 81), Point(0.5, 2), "white"))

    c1 = Car(Point(20, 20), np.pi / 2)
    w.add(c1)
    c2 = Car(Point(100, 90), np.pi, "blue")
    c2.velocity = Point(3.0, 0)  # an initial velocity, as in CARLO
    w.add(c2)
    p1 = Pedestrian(Point(28, 81), np.pi)
    p1.max_speed = 10.0
    w.add(p1)

    p1.set_control(0, 0.22)  # no steering, 0.22 m/s² throttle
    c1.set_control(0, 0.35)
    c2.set_control(0, 0.05)
    reported = set()
    for k in range(400):
        if k == 100:  # the first car releases the throttle
            c1.set_control(0, 0)
        elif k == 200:  # and starts braking a little; the second car turns right
            c1.set_control(0, -0.02)
        elif k == 325:
            c1.set_control(0, 0.8)
            c2.set_control(-0.45, 0.3)
        elif k == 367:
            c2.set_control(0, 0.1)
        w.tick()
        w.record_frame()
        if w.collision_exists(p1) and "pedestrian" not in reported:
            reported.add("pedestrian")
            print(f"t = {w.t:.1f} s: the pedestrian was hit")
        elif w.collision_exists() and "any" not in reported:
            reported.add("any")
            print(f"t = {w.t:.1f} s: a collision somewhere")
    frames = w.save_gif(args.out)
    print(f"wrote {args.out} ({frames} frames)")


if __name__ == "__main__":
    main()
