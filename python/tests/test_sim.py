"""nearmiss.sim, the CARLO-compatible API: a CARLO script runs unchanged but for its imports,
and its numbers are the Rust simulator's."""

from __future__ import annotations

import io
import math
import pathlib
import subprocess

import numpy as np
import pytest

from nearmiss.sim import (
    Car,
    CircleBuilding,
    Painting,
    Pedestrian,
    Point,
    RectangleBuilding,
    RingBuilding,
    Truck,
    World,
)


def carlo_intersection_script(out: pathlib.Path) -> dict:
    """CARLO's `example_intersection.py` (its bicycle-model version), with only the imports
    changed and the Tk window replaced by saving pictures."""
    dt = 0.1
    w = World(dt, width=120, height=120, ppm=6)
    w.add(Painting(Point(71.5, 106.5), Point(97, 27), "gray80"))
    w.add(RectangleBuilding(Point(72.5, 107.5), Point(95, 25)))
    w.add(Painting(Point(8.5, 106.5), Point(17, 27), "gray80"))
    w.add(RectangleBuilding(Point(7.5, 107.5), Point(15, 25)))
    w.add(Painting(Point(8.5, 41), Point(17, 82), "gray80"))
    w.add(RectangleBuilding(Point(7.5, 40), Point(15, 80)))
    w.add(Painting(Point(71.5, 41), Point(97, 82), "gray80"))
    w.add(RectangleBuilding(Point(72.5, 40), Point(95, 80)))
    for x in (18, 19, 20, 21, 22):
        w.add(Painting(Point(x, 81), Point(0.5, 2), "white"))
    c1 = Car(Point(20, 20), np.pi / 2)
    w.add(c1)
    c2 = Car(Point(100, 90), np.pi, "blue")
    c2.velocity = Point(5.3, 0)
    w.add(c2)
    p1 = Pedestrian(Point(30, 81), np.pi)
    p1.max_speed = 10.0
    w.add(p1)
    w.render(out / "start.png")
    p1.set_control(0, 0.22)
    c1.set_control(0, 0.35)
    c2.set_control(0, 0.05)
    events = {"pedestrian": None, "any": None}
    for k in range(400):
        if k == 100:
            c1.set_control(0, 0)
        elif k == 170:
            c1.set_control(0, -0.2)
            c2.set_control(-0.1, 0.5)
        elif k == 215:
            c2.set_control(0, 0.5)
        w.tick()
        if k % 40 == 0:
            w.record_frame()
        if w.collision_exists(p1):
            events["pedestrian"] = events["pedestrian"] or k
        elif w.collision_exists():
            events["any"] = events["any"] or k
    frames = w.save_gif(out / "run.gif")
    return {"world": w, "c1": c1, "c2": c2, "p1": p1, "events": events, "frames": frames}


def test_carlo_example_script_runs(tmp_path: pathlib.Path) -> None:
    r = carlo_intersection_script(tmp_path)
    w, c1, c2, p1 = r["world"], r["c1"], r["c2"], r["p1"]
    assert w.t == pytest.approx(40.0)
    assert (tmp_path / "start.png").read_bytes()[1:4] == b"PNG"
    assert (tmp_path / "run.gif").read_bytes()[:6] == b"GIF89a"
    assert r["frames"] == 10
    # c1 drove north (accelerate, coast, brake); the pedestrian walked west; c2 turned right.
    assert c1.center.x == pytest.approx(20.0) and c1.center.y > 40
    assert c1.heading == pytest.approx(np.pi / 2)
    assert p1.center.x < 30 and p1.speed <= 10.0
    assert c2.heading != pytest.approx(np.pi)
    assert len(w.agents) == 16 and len(w.dynamic_agents) == 3
    assert w.agents[-1] is p1


def test_dynamics_match_nearmiss_replay(tmp_path: pathlib.Path, nearmiss_bin: str) -> None:
    """A car under a control sequence: nearmiss.sim and `nearmiss replay` (the Rust simulator,
    checked against CARLO's equations) agree bit for bit, in both dynamics models."""
    rng = np.random.default_rng(4)
    controls = np.column_stack([rng.uniform(-0.4, 0.4, 200), rng.uniform(-2, 2, 200)])
    csv = tmp_path / "c.csv"
    csv.write_text("steer,accel\n" + "".join(f"{float(s)!r},{float(a)!r}\n" for s, a in controls))
    for model in ("bicycle", "point-mass"):
        out = subprocess.run(
            [
                nearmiss_bin,
                "replay",
                "--init",
                "3,4,0.7,6",
                "--controls",
                str(csv),
                "--model",
                model,
            ],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        ref = np.loadtxt(io.StringIO(out), delimiter=",", skiprows=1)
        w = World(0.1, 1000, 1000)
        car = Car(Point(3, 4), 0.7)
        car.model = model
        car.speed = 6.0
        w.add(car)
        rows = [(w.t, car.x, car.y, car.heading, car.speed)]
        for s, a in controls:
            car.set_control(s, a)
            w.tick()
            rows.append((w.t, car.x, car.y, car.heading, car.speed))
        np.testing.assert_array_equal(np.array(rows)[:, 1:], ref[:, 1:], err_msg=model)


def test_bicycle_step_by_hand() -> None:
    # CARLO's kinematic bicycle, l_r = 2, friction 0.06: from rest facing +x with u = 1.06 the
    # net acceleration is 1, so after one 0.1 s tick v = 0.1 and x = (0 + 0.1) · 0.1 / 2.
    w = World(0.1, 50, 50)
    c = Car(Point(0, 0), 0.0)
    w.add(c)
    c.set_control(0.0, 1.06)
    w.tick()
    assert c.speed == pytest.approx(0.1, abs=1e-15)
    assert c.x == pytest.approx(0.005, abs=1e-15)
    assert c.acceleration == pytest.approx(1.0)
    assert (c.inputSteering, c.inputAcceleration) == (0.0, 1.06)
    assert c.velocity == Point(0.1, 0.0)
    assert (c.xp, c.yp) == (0.1, 0.0)


def test_entities_and_attributes() -> None:
    c = Car(Point(10, 10), 0.0)
    assert c.color == "red" and c.size == Point(4, 2) and c.friction == 0.06
    assert c.movable and c.collidable and c.min_speed == 0 and math.isinf(c.max_speed)
    assert c.model == "bicycle" and c.rear_dist == 2.0
    assert len(c.corners) == 4 and c.edge_centers.shape == (4, 2)
    np.testing.assert_allclose(c.edge_centers[0], [12, 10])
    p = Pedestrian(Point(0, 0), 0.0)
    assert p.radius == 0.5 and p.friction == 0.2 and p.color == "LightSalmon3"
    b = RectangleBuilding(Point(5, 5), Point(2, 2))
    assert not b.movable and b.speed == 0 and b.color == "gray26"
    with pytest.raises(AttributeError, match="does not move"):
        _ = b.max_speed
    with pytest.raises(TypeError, match="does not move"):
        b.set_control(0, 1)
    ring = RingBuilding(Point(0, 0), 5, 10)
    assert (ring.inner_radius, ring.outer_radius) == (5, 10)
    disc = CircleBuilding(Point(0, 0), 3)
    assert disc.radius == 3
    paint = Painting(Point(0, 0), Point(1, 1), "white")
    assert not paint.collidable and paint.color == "white"
    t = Truck(Point(0, 0), 0.0)
    assert t.size == Point(10, 3)
    c.color = "green"
    assert c.color == "green"
    c.color = "gray50"
    with pytest.raises(ValueError, match="unknown colour"):
        c.color = "not-a-colour"
    with pytest.raises(ValueError, match="NaN"):
        c.set_control(float("nan"), 0)
    with pytest.raises(ValueError, match="finite"):
        c.center = Point(float("inf"), 0)
    with pytest.raises(ValueError, match="inner_radius < outer_radius"):
        RingBuilding(Point(0, 0), 5, 4)
    c.center = (1, 2)
    assert c.center == Point(1, 2)


def test_collisions_and_distances() -> None:
    w = World(0.1, 100, 100)
    a = Car(Point(10, 10), 0.0)
    b = Car(Point(13.9, 10), 0.0)
    house = RectangleBuilding(Point(50, 50), Point(10, 10))
    zebra = Painting(Point(10, 10), Point(30, 0.5), "white")
    for e in (a, b, house, zebra):
        w.add(e)
    assert a.collidesWith(b) and a.collides_with(b)
    # As in CARLO, collidesWith is geometry alone; the world's checks skip paintings.
    assert a.collidesWith(zebra)
    assert w.collision_exists(a) and w.collision_exists()
    b.center = Point(30, 10)
    assert not w.collision_exists(a), "the painting under the car does not count"
    b.center = Point(13.9, 10)
    assert not w.collision_exists(house)
    assert {frozenset(map(id, p)) for p in w.colliding_pairs()} == {frozenset((id(a), id(b)))}
    assert a.distanceTo(house) == pytest.approx(math.hypot(45 - 12, 45 - 11))
    assert a.distanceTo(Point(10, 10)) == 0.0
    assert Point(0, 0).distanceTo(Point(3, 4)) == 5.0
    assert Point(10, 10).isInside(a)
    b.center = Point(30, 10)
    assert not w.collision_exists()
    other = Car(Point(0, 0), 0.0)
    with pytest.raises(ValueError, match="not in this world"):
        w.collision_exists(other)
    with pytest.raises(ValueError, match="already in a world"):
        w.add(a)
    w.add(a.copy())
    assert w.collision_exists()


def test_visibility_through_a_building() -> None:
    # Cross Traffic's corner: the building south-east of the intersection hides the cross
    # street until the ego is in the intersection.
    w = World(0.1, 120, 120)
    w.add(RectangleBuilding(Point(72.5, 40), Point(95, 80)))
    ego = Car(Point(20, 60), np.pi / 2)
    ado = Car(Point(105, 90), np.pi, "blue")
    w.add(ego)
    w.add(ado)
    assert not w.is_visible(ego, ado)
    ego.center = Point(20, 86)
    assert w.is_visible(ego, ado)
    assert not w.is_visible(ego, ado, range=10)
    assert w.visible(ego, ado, half_angle=np.pi)


def test_entities_outside_a_world_tick_alone_and_copy() -> None:
    c = Car(Point(0, 0), 0.0)
    c.speed = 5.0
    d = c.copy()
    c.tick(0.1)
    assert c.x == pytest.approx(0.5 - 0.06 * 0.1 * 0.1 / 2)
    assert d.x == 0.0 and d.speed == 5.0


def test_reset_and_close() -> None:
    w = World(0.1, 50, 50)
    house = RectangleBuilding(Point(25, 25), Point(4, 4))
    car = Car(Point(5, 5), 0.0)
    w.add(house)
    w.add(car)
    car.set_control(0, 1)
    for _ in range(10):
        w.tick()
    x = car.x
    w.reset()
    assert w.t == 0 and w.dynamic_agents == [] and w.static_agents == [house]
    assert car.x == x, "a removed entity keeps its state"
    w.add(car)
    assert w.agents == [house, car]
    w.close()
    assert w.agents == [] and len(w) == 0


def test_render_returns_an_image(tmp_path: pathlib.Path) -> None:
    w = World(0.1, 40, 30, ppm=5)
    w.add(Car(Point(20, 10), 0.0))
    img = w.render()
    assert img.shape == (150, 200, 3) and img.dtype == np.uint8
    # The car is red around pixel (x = 20·5, y = (30 − 10)·5).
    assert tuple(img[100, 95]) == (255, 0, 0)
    w.render(tmp_path / "w.svg")
    assert "<svg" in (tmp_path / "w.svg").read_text()
    with pytest.raises(ValueError, match=".png or .svg"):
        w.render(tmp_path / "w.jpg")


def test_subclasses_with_their_own_constructors() -> None:
    """CARLO scripts subclass the agents with constructors of their own."""

    class Ambulance(Car):
        def __init__(self, name: str, x: float) -> None:
            super().__init__(Point(x, 5), 0.0, "white")
            self.name = name
            self.max_speed = 30.0

    a = Ambulance("a1", 12)
    assert (a.name, a.center, a.color, a.max_speed, a.size) == (
        "a1",
        Point(12, 5),
        "white",
        30.0,
        Point(4, 2),
    )
    w = World(0.1, 50, 50)
    w.add(a)
    a.set_control(0, 2)
    w.tick()
    b = a.copy()
    assert isinstance(b, Ambulance) and b.name == "a1" and b.x == a.x and b.speed == a.speed
    w.add(b)
    assert w.collision_exists(b)
