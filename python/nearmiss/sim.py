"""A CARLO-compatible 2D driving simulator, backed by nearmiss's Rust simulator.

CARLO scripts port by changing their imports::

    # from world import World
    # from agents import Car, RectangleBuilding, Pedestrian, Painting
    # from geometry import Point
    from nearmiss.sim import World, Car, RectangleBuilding, Pedestrian, Painting, Point

The classes keep CARLO's names and semantics — ``World(dt, width, height, ppm)``, ``add``,
``tick``, ``collision_exists``, ``Car(center, heading, color)``, ``set_control``,
``collidesWith``, ``distanceTo``, ``center``, ``heading``, ``velocity``, ``speed``,
``min_speed``, ``max_speed``, ``friction``, ``inputSteering``, ``inputAcceleration``, … — with
snake_case aliases (``collides_with``, ``distance_to``, ``input_steering``, …). Dynamics are
CARLO's kinematic bicycle model (``entity.model = "point-mass"`` for its point-mass model);
headings are kept in [0, 2π); collisions and distances are exact. The numbers are those of
the Rust simulator (and of ``nearmiss replay``) to the last bit.

Differences from CARLO:

- ``World.render()`` opens no window: it returns the picture as an ``(height, width, 3)``
  uint8 array, and ``render("frame.png")`` (or ``.svg``) also saves it; ``record_frame()``
  after each tick and ``save_gif("run.gif")`` make an animation.
- ``entity.center`` (and ``velocity``, ``size``) return new :class:`Point` objects: assign a new
  point (``car.center = Point(1, 2)``) rather than changing one in place.
- Colours are CARLO's Tk names that nearmiss knows (``"red"``, ``"blue"``, ``"gray26"``,
  ``"gray80"``, ``"white"``, ``"LightSalmon3"``, ``"green"``, any ``"grayNN"``, …) or ``#rrggbb``.
- Extras: :class:`Truck`, :meth:`World.is_visible` (line of sight, as the scenarios' occlusion).
"""

from __future__ import annotations

import math
import os
from typing import Any, Iterator, Union, cast

import numpy as np

from . import _common, _nearmiss

__all__ = [
    "World",
    "Point",
    "Entity",
    "Car",
    "Truck",
    "Pedestrian",
    "RectangleBuilding",
    "CircleBuilding",
    "RingBuilding",
    "Painting",
]


class Point:
    """A point or vector in the plane, metres (CARLO's ``geometry.Point``)."""

    __slots__ = ("x", "y")

    def __init__(self, x: float, y: float) -> None:
        self.x = float(x)
        self.y = float(y)

    def __str__(self) -> str:
        return f"Point({self.x}, {self.y})"

    __repr__ = __str__

    def __add__(self, other: "Point") -> "Point":
        return Point(self.x + other.x, self.y + other.y)

    def __sub__(self, other: "Point") -> "Point":
        return Point(self.x - other.x, self.y - other.y)

    def __mul__(self, k: float) -> "Point":
        return Point(k * self.x, k * self.y)

    __rmul__ = __mul__

    def __truediv__(self, k: float) -> "Point":
        return self.__mul__(1.0 / k)

    def __neg__(self) -> "Point":
        return Point(-self.x, -self.y)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Point) and self.x == other.x and self.y == other.y

    def __hash__(self) -> int:
        return hash((self.x, self.y))

    def __iter__(self) -> Iterator[float]:
        yield self.x
        yield self.y

    def norm(self, p: int = 2) -> float:
        """The p-norm (Euclidean by default)."""
        return (abs(self.x) ** p + abs(self.y) ** p) ** (1.0 / p)

    def dot(self, other: "Point") -> float:
        """Dot product."""
        return self.x * other.x + self.y * other.y

    def distanceTo(self, other: Union["Point", "Entity"]) -> float:
        """Distance to another point, or to an entity's shape (0 inside it)."""
        if isinstance(other, Entity):
            return other.distanceTo(self)
        if isinstance(other, Point):
            return math.sqrt((self.x - other.x) ** 2 + (self.y - other.y) ** 2)
        raise TypeError(f"distanceTo takes a Point or an Entity, got {type(other).__name__}")

    distance_to = distanceTo

    def isInside(self, entity: "Entity") -> bool:
        """Whether the point lies in (or on the boundary of) the entity's shape."""
        if not isinstance(entity, Entity):
            raise TypeError(f"isInside takes an Entity, got {type(entity).__name__}")
        return entity.collidesWith(self)

    is_inside = isInside


# Tk colour names CARLO scripts use, beyond those the Rust simulator knows itself.
_TK_COLORS = {
    "black": "#000000",
    "green": "#00ff00",
    "yellow": "#ffff00",
    "orange": "#ffa500",
    "cyan": "#00ffff",
    "magenta": "#ff00ff",
    "purple": "#a020f0",
    "brown": "#a52a2a",
    "pink": "#ffc0cb",
    "ghost white": "#f8f8ff",
    "ghostwhite": "#f8f8ff",
    "dark green": "#006400",
    "darkgreen": "#006400",
    "light blue": "#add8e6",
    "lightblue": "#add8e6",
    "dark blue": "#00008b",
    "darkblue": "#00008b",
    "navy": "#000080",
    "salmon": "#fa8072",
    "gold": "#ffd700",
    "silver": "#c0c0c0",
}


def _color_hex(color: str) -> str:
    """A Tk colour name or ``#rrggbb`` as something the Rust simulator parses."""
    if not isinstance(color, str):
        raise TypeError(f"a colour is a name or '#rrggbb', got {color!r}")
    key = color.strip().lower()
    if key in _TK_COLORS:
        return _TK_COLORS[key]
    for prefix in ("gray", "grey"):
        if (
            key.startswith(prefix)
            and key[len(prefix) :].isdigit()
            and key
            not in (
                "gray26",
                "gray80",
                "grey26",
                "grey80",
            )
        ):
            level = int(key[len(prefix) :])
            if 0 <= level <= 100:
                v = round(level * 255 / 100)
                return f"#{v:02x}{v:02x}{v:02x}"
    return color


def _point(p: object, name: str) -> Point:
    if isinstance(p, Point):
        return p
    try:
        x, y = cast(Any, p)
        return Point(x, y)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a Point (or an (x, y) pair), got {p!r}") from None


class Entity(_nearmiss.SimEntity):
    """Base class of everything in a :class:`World` (CARLO's ``entities.Entity``).

    Until it is added to a world an entity owns its state; afterwards the world does, so
    ``world.tick()`` moves it and its attributes read the world's values.
    """

    def _build(
        self,
        kind: str,
        center: object,
        heading: float,
        a: float = 0.0,
        b: float = 0.0,
        color: str = "gray26",
    ) -> None:
        """Builds the entity (called by each class's ``__init__``)."""
        c = _point(center, "center")
        self._init(kind, c.x, c.y, float(heading), float(a), float(b))
        self.color = color

    # -- pose and motion ---------------------------------------------------------------------
    @property
    def center(self) -> Point:
        """Centre, metres (a new Point; assign one to move the entity)."""
        return Point(*self._center())

    @center.setter
    def center(self, p: Point) -> None:
        p = _point(p, "center")
        self._set_center(p.x, p.y)

    @property
    def heading(self) -> float:
        """Heading, radians counter-clockwise from +x, in [0, 2π)."""
        return self._heading()

    @heading.setter
    def heading(self, h: float) -> None:
        self._set_heading(float(h))

    @property
    def velocity(self) -> Point:
        """Velocity, m/s (a new Point); assigning one sets the speed to its norm, as in CARLO."""
        return Point(*self._velocity())

    @velocity.setter
    def velocity(self, v: Point) -> None:
        v = _point(v, "velocity")
        self._set_velocity(v.x, v.y)

    @property
    def speed(self) -> float:
        """Speed, m/s (0 for static entities); assigning sets it along the heading."""
        return self._speed()

    @speed.setter
    def speed(self, s: float) -> None:
        self._set_speed(float(s))

    def _motion_field(self, i: int, name: str) -> float:
        m = self._motion()
        if m is None:
            raise AttributeError(f"a {type(self).__name__} does not move: it has no {name}")
        return m[i]

    @property
    def min_speed(self) -> float:
        """Lower speed clip, m/s (0 by default: cars never reverse)."""
        return self._motion_field(0, "min_speed")

    @min_speed.setter
    def min_speed(self, v: float) -> None:
        self._set_speed_limits(float(v), self.max_speed)

    @property
    def max_speed(self) -> float:
        """Upper speed clip, m/s (infinite by default)."""
        return self._motion_field(1, "max_speed")

    @max_speed.setter
    def max_speed(self, v: float) -> None:
        self._set_speed_limits(self.min_speed, float(v))

    @property
    def friction(self) -> float:
        """Friction, m/s² (bicycle model) or 1/s (point-mass model)."""
        return self._motion_field(2, "friction")

    @friction.setter
    def friction(self, v: float) -> None:
        self._set_friction(float(v))

    @property
    def inputSteering(self) -> float:
        """The held steering input, radians."""
        return self._motion_field(3, "inputSteering")

    @inputSteering.setter
    def inputSteering(self, v: float) -> None:
        self.set_control(float(v), self.inputAcceleration)

    @property
    def inputAcceleration(self) -> float:
        """The held acceleration input, m/s²."""
        return self._motion_field(4, "inputAcceleration")

    @inputAcceleration.setter
    def inputAcceleration(self, v: float) -> None:
        self.set_control(self.inputSteering, float(v))

    input_steering = inputSteering
    input_acceleration = inputAcceleration

    @property
    def acceleration(self) -> float:
        """The acceleration applied in the last tick (input minus friction), m/s²."""
        return self._motion_field(5, "acceleration")

    @property
    def rear_dist(self) -> float:
        """Centre-of-mass to rear axle distance l_r, metres (half the long side)."""
        return self._motion_field(6, "rear_dist")

    @property
    def model(self) -> str | None:
        """``"bicycle"`` (CARLO's kinematic bicycle, the default) or ``"point-mass"``;
        ``None`` for static entities."""
        return self._model()

    @model.setter
    def model(self, m: str) -> None:
        self._set_model(m)

    @property
    def movable(self) -> bool:
        """Whether the entity moves when the world ticks."""
        return self._motion() is not None

    @property
    def collidable(self) -> bool:
        """Whether collision checks consider it (paintings: no)."""
        return self._collidable()

    @collidable.setter
    def collidable(self, v: bool) -> None:
        self._set_collidable(bool(v))

    @property
    def blocks_view(self) -> bool:
        """Whether it blocks lines of sight (buildings and vehicles do)."""
        return self._blocks_view()

    @blocks_view.setter
    def blocks_view(self, v: bool) -> None:
        self._set_blocks_view(bool(v))

    @property
    def color(self) -> str:
        """Fill colour: the name given (CARLO's Tk names) or ``#rrggbb``."""
        return self.__dict__.get("_color_name", self._color())

    @color.setter
    def color(self, c: str) -> None:
        self._set_color(_color_hex(c))
        self.__dict__["_color_name"] = c

    # -- shape -------------------------------------------------------------------------------
    @property
    def size(self) -> Point:
        """(length along the heading, width), metres, of a rectangular entity."""
        kind, a, b = self._body()
        if kind != "rectangle":
            raise AttributeError(f"a {type(self).__name__} is not a rectangle: it has no size")
        return Point(a, b)

    @property
    def radius(self) -> float:
        """Radius of a round entity, metres."""
        kind, a, _ = self._body()
        if kind != "circle":
            raise AttributeError(f"a {type(self).__name__} is not a disc: it has no radius")
        return a

    @property
    def inner_radius(self) -> float:
        """Inner radius of a ring, metres."""
        kind, a, _ = self._body()
        if kind != "ring":
            raise AttributeError(f"a {type(self).__name__} is not a ring")
        return a

    @property
    def outer_radius(self) -> float:
        """Outer radius of a ring, metres."""
        kind, _, b = self._body()
        if kind != "ring":
            raise AttributeError(f"a {type(self).__name__} is not a ring")
        return b

    @property
    def corners(self) -> list[Point]:
        """The four corners of a rectangular entity."""
        c = self._corners()
        if c is None:
            raise AttributeError(f"a {type(self).__name__} is not a rectangle: no corners")
        return [Point(x, y) for x, y in c]

    @property
    def edge_centers(self) -> np.ndarray:
        """Midpoints of the front, left, rear and right edges, ``(4, 2)`` (CARLO's order)."""
        c, h, s = self.center, self.heading, self.size
        ch, sh = math.cos(h), math.sin(h)
        half_len, half_wid = s.x / 2.0, s.y / 2.0
        return np.array(
            [
                [c.x + half_len * ch, c.y + half_len * sh],
                [c.x - half_wid * sh, c.y + half_wid * ch],
                [c.x - half_len * ch, c.y - half_len * sh],
                [c.x + half_wid * sh, c.y - half_wid * ch],
            ],
            dtype=np.float64,
        )

    @property
    def x(self) -> float:
        """Centre x, metres."""
        return self._center()[0]

    @property
    def y(self) -> float:
        """Centre y, metres."""
        return self._center()[1]

    @property
    def xp(self) -> float:
        """Velocity x, m/s."""
        return self._velocity()[0]

    @property
    def yp(self) -> float:
        """Velocity y, m/s."""
        return self._velocity()[1]

    # -- queries -----------------------------------------------------------------------------
    def collidesWith(self, other: Union["Entity", Point]) -> bool:
        """Whether the shapes overlap (touching counts), or the point lies in the shape."""
        if isinstance(other, Entity):
            return self._collides_with(other)
        if isinstance(other, Point):
            return self._contains_point(other.x, other.y)
        raise TypeError(f"collidesWith takes an Entity or a Point, got {type(other).__name__}")

    def distanceTo(self, other: Union["Entity", Point]) -> float:
        """Distance between the shapes (or to a point), metres; 0 when they overlap."""
        if isinstance(other, Entity):
            return self._distance_to(other)
        if isinstance(other, Point):
            return self._distance_to_point(other.x, other.y)
        raise TypeError(f"distanceTo takes an Entity or a Point, got {type(other).__name__}")

    collides_with = collidesWith
    distance_to = distanceTo

    def buildGeometry(self) -> None:
        """Kept for CARLO scripts: shapes are always current here, so this does nothing."""

    build_geometry = buildGeometry

    def copy(self) -> "Entity":
        """A detached copy with the same state (CARLO's ``copy``)."""
        new = type(self).__new__(type(self))
        new._assign(self)
        new.__dict__.update(self.__dict__)
        return new

    def __deepcopy__(self, memo: dict) -> "Entity":
        return self.copy()

    def __repr__(self) -> str:
        c = self.center
        return f"{type(self).__name__}(center=({c.x:.3f}, {c.y:.3f}), heading={self.heading:.4f})"


class Car(Entity):
    """A 4 m × 2 m car with friction 0.06 (CARLO's ``agents.Car``)."""

    def __init__(self, center: Point, heading: float, color: str = "red") -> None:
        self._build("car", center, heading, color=color)


class Truck(Entity):
    """A long vehicle (nearmiss's addition): ``size`` = (length, width), friction 0.06."""

    def __init__(
        self, center: Point, heading: float, size: Point = Point(10.0, 3.0), color: str = "truck"
    ) -> None:
        s = _point(size, "size")
        self._build("truck", center, heading, s.x, s.y, color=color)


class Pedestrian(Entity):
    """A disc of radius 0.5 m with friction 0.2 (CARLO's ``agents.Pedestrian``)."""

    def __init__(self, center: Point, heading: float, color: str = "LightSalmon3") -> None:
        self._build("pedestrian", center, heading, color=color)


class RectangleBuilding(Entity):
    """A static rectangle (CARLO's ``agents.RectangleBuilding``)."""

    def __init__(self, center: Point, size: Point, color: str = "gray26") -> None:
        s = _point(size, "size")
        self._build("rectangle-building", center, 0.0, s.x, s.y, color=color)


class CircleBuilding(Entity):
    """A static disc (CARLO's ``agents.CircleBuilding``)."""

    def __init__(self, center: Point, radius: float, color: str = "gray26") -> None:
        self._build("circle-building", center, 0.0, radius, color=color)


class RingBuilding(Entity):
    """A static annulus, e.g. a roundabout's outside (CARLO's ``agents.RingBuilding``)."""

    def __init__(
        self, center: Point, inner_radius: float, outer_radius: float, color: str = "gray26"
    ) -> None:
        self._build("ring-building", center, 0.0, inner_radius, outer_radius, color=color)


class Painting(Entity):
    """A rectangle that is drawn but never collides nor blocks the view: lane markings,
    sidewalks, crossings (CARLO's ``agents.Painting``)."""

    def __init__(
        self, center: Point, size: Point, color: str = "gray26", heading: float = 0.0
    ) -> None:
        s = _point(size, "size")
        self._build("painting", center, heading, s.x, s.y, color=color)


class World(_common.NotCopyable):
    """A world of ``width`` × ``height`` metres (origin at the lower-left corner, y north)
    stepping ``dt`` seconds per :meth:`tick` (CARLO's ``world.World``).

    Args:
        dt: time step, seconds.
        width, height: metres.
        ppm: pixels per metre for :meth:`render` (CARLO's default 8).
    """

    def __init__(self, dt: float, width: float, height: float, ppm: float = 8) -> None:
        self._core = _nearmiss.SimWorld(float(dt), float(width), float(height))
        self.ppm = self._check_ppm(ppm)
        #: Movable entities, in the order they were added.
        self.dynamic_agents: list[Entity] = []
        #: Static entities, in the order they were added.
        self.static_agents: list[Entity] = []

    #: Largest frame drawn, pixels (8000 × 8000).
    MAX_FRAME_PIXELS = 64_000_000

    def _check_ppm(self, ppm: object) -> float:
        """A rendering scale that gives a frame of at most :attr:`MAX_FRAME_PIXELS`."""
        if isinstance(ppm, bool) or not isinstance(ppm, (int, float, np.integer, np.floating)):
            raise ValueError(f"ppm must be a number in (0, {_common.MAX_RENDER_PPM}], got {ppm!r}")
        ppm = float(ppm)
        if not 0 < ppm <= _common.MAX_RENDER_PPM:
            raise ValueError(f"ppm must be a number in (0, {_common.MAX_RENDER_PPM}], got {ppm!r}")
        pixels = self._core.width * ppm * self._core.height * ppm
        if pixels > self.MAX_FRAME_PIXELS:
            raise ValueError(
                f"ppm {ppm} draws this {self._core.width:g} × {self._core.height:g} m world as "
                f"{pixels:.3g} pixels, more than {self.MAX_FRAME_PIXELS}; use a smaller ppm"
            )
        return ppm

    @property
    def dt(self) -> float:
        """Time step, seconds."""
        return self._core.dt

    @dt.setter
    def dt(self, v: float) -> None:
        self._core.dt = float(v)

    @property
    def t(self) -> float:
        """Simulated time, seconds."""
        return self._core.t

    @t.setter
    def t(self, v: float) -> None:
        self._core.t = float(v)

    @property
    def width(self) -> float:
        """Width, metres."""
        return self._core.width

    @property
    def height(self) -> float:
        """Height, metres."""
        return self._core.height

    @property
    def agents(self) -> list[Entity]:
        """Static then movable entities (CARLO's order)."""
        return self.static_agents + self.dynamic_agents

    def add(self, entity: Entity) -> None:
        """Adds an entity; from now on the world holds (and ticks) its state.

        Raises:
            ValueError: the entity is already in a world (add ``entity.copy()``).
        """
        if not isinstance(entity, Entity):
            raise TypeError(f"World.add takes a nearmiss.sim entity, got {type(entity).__name__}")
        self._core.add(entity)
        (self.dynamic_agents if entity.movable else self.static_agents).append(entity)

    def tick(self) -> None:
        """Advances every movable entity by ``dt`` under its held control."""
        self._core.tick()

    def _index_of(self, agent: Entity) -> int:
        if not any(a is agent for a in self.dynamic_agents) and not any(
            a is agent for a in self.static_agents
        ):
            raise ValueError(f"{agent!r} is not in this world")
        index = agent._index
        if index is None:  # in the lists but not attached: World.add was bypassed
            raise ValueError(f"{agent!r} is not in this world")
        return index

    def collision_exists(self, agent: Entity | None = None) -> bool:
        """With an agent: whether it collides with anything; without: whether any movable
        entity collides with anything (CARLO's semantics)."""
        if agent is None:
            return self._core._collision_exists(None)
        return self._core._collision_exists(self._index_of(agent))

    def colliding_pairs(self) -> list[tuple[Entity, Entity]]:
        """Every pair of entities that collide."""
        by_index = {a._index: a for a in self.agents}
        return [(by_index[i], by_index[j]) for i, j in self._core._colliding_pairs()]

    def is_visible(
        self,
        observer: Entity,
        target: Entity,
        range: float | None = None,
        half_angle: float | None = None,
    ) -> bool:
        """Whether ``target`` is visible from ``observer``'s centre: some sight point of it
        (centre and corners, or rim points) is reached by a segment that no building or
        other vehicle blocks (the scenarios' occlusion). ``range`` (metres) and
        ``half_angle`` (radians either side of the observer's heading) limit the view."""
        return self._core._is_visible(
            self._index_of(observer), self._index_of(target), range, half_angle
        )

    visible = is_visible

    def render(
        self, path: str | os.PathLike[str] | None = None, *, ppm: float | None = None
    ) -> np.ndarray:
        """The world drawn top-down (CARLO's colours and drawing order) as an
        ``(height, width, 3)`` uint8 array; with ``path`` (``.png`` or ``.svg``) also saved.
        No window is opened."""
        ppm = self.ppm if ppm is None else self._check_ppm(ppm)
        if path is not None:
            p = os.fspath(path)
            ext = os.path.splitext(p)[1].lower()
            if ext == ".png":
                data: bytes = self._core._png(ppm)
                with open(p, "wb") as f:
                    f.write(data)
            elif ext == ".svg":
                with open(p, "w", encoding="utf-8") as f:
                    f.write(self._core._svg(ppm))
            else:
                raise ValueError(f"render saves .png or .svg files, got {p!r}")
        return self._core._render(ppm)

    def record_frame(self, *, ppm: float | None = None, fps: float | None = None) -> None:
        """Adds the current picture to an animation (save it with :meth:`save_gif`)."""
        ppm = self.ppm if ppm is None else self._check_ppm(ppm)
        fps = 1.0 / self.dt if fps is None else float(fps)
        self._core._gif_push(ppm, max(1, min(65535, round(100.0 / fps))))

    def save_gif(self, path: str | os.PathLike[str]) -> int:
        """Writes the recorded frames as an animated GIF; returns the number of frames."""
        n = self._core._gif_frames
        data = self._core._gif_finish()
        with open(os.fspath(path), "wb") as f:
            f.write(data)
        return n

    def reset(self) -> None:
        """CARLO's ``reset``: removes the movable entities and sets ``t`` to 0."""
        dt, w, h = self.dt, self.width, self.height
        for a in self.agents:
            a._detach()
        self._core = _nearmiss.SimWorld(dt, w, h)
        statics, self.static_agents, self.dynamic_agents = self.static_agents, [], []
        for s in statics:
            self.add(s)

    def close(self) -> None:
        """CARLO's ``close``: removes every entity."""
        self.reset()
        for a in self.static_agents:
            a._detach()
        self.static_agents = []
        self._core = _nearmiss.SimWorld(self.dt, self.width, self.height)

    def __len__(self) -> int:
        return len(self._core)
