"""Helpers shared by the single and vector environments: scenarios, seeds, spaces."""

from __future__ import annotations

import inspect
import os
from collections.abc import Sequence
from typing import Any, Union

import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from . import _nearmiss

ScenarioLike = Union[str, "os.PathLike[str]", _nearmiss.Scenario]

#: The setting choices accepted by every environment.
SETTINGS = ("mixed", "difficult", "easy")

#: Default rendering scale, pixels per metre (a 120 m world is 480 px wide).
DEFAULT_RENDER_PPM = 4.0

#: Upper bounds of the numeric arguments (checked before anything is allocated: a frame at
#: 10⁶ px/m, or 10⁹ environment copies, would not fit in memory).
MAX_RENDER_PPM = 64.0
MAX_NUM_ENVS = 65_536
MAX_NUM_THREADS = 1024
MAX_DECISION_STEPS = 1_000_000


def check_int(name: str, value: Any, low: int, high: int) -> int:
    """An integer argument in ``[low, high]``, else a ValueError naming it and its range."""
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, (int, np.integer))
        or not low <= value <= high
    ):
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
    return int(value)


def check_num_threads(num_threads: Any) -> int | None:
    """``None`` (one thread per core) or an integer in [1, MAX_NUM_THREADS]."""
    if num_threads is None:
        return None
    return check_int("num_threads", num_threads, 1, MAX_NUM_THREADS)


class ConcurrentUseError(RuntimeError):
    """An environment was used from two threads at once. Environments are not thread-safe:
    make one per thread (a vector environment already steps its copies on several threads)."""


class Exclusive:
    """Stands in for a native core object and says so clearly when a second thread enters it.

    The native cores are not thread-safe: a step releases the GIL while it runs, so another
    Python thread could enter the same object, which PyO3 refuses with a bare ``RuntimeError``
    ("Already borrowed"). This turns that refusal into a :class:`ConcurrentUseError` saying
    what to do. It costs nothing on the common path (a ``try`` around the call); hot callers
    fetch their method once with :meth:`method`.
    """

    __slots__ = ("_target", "_owner", "_methods")

    def __init__(self, target: Any, owner: str) -> None:
        self._target = target
        self._owner = owner
        self._methods: dict[str, Any] = {}

    def _busy(self) -> ConcurrentUseError:
        return ConcurrentUseError(
            f"this {self._owner} is being used by another thread; environments are not "
            f"thread-safe: make one per thread (or step a vector environment, which steps its "
            f"copies on several threads itself)"
        )

    def _translate(self, e: RuntimeError) -> BaseException:
        # PyO3's borrow errors: "Already borrowed" / "Already mutably borrowed".
        if type(e) is RuntimeError and str(e).startswith("Already"):
            return self._busy()
        return e

    def method(self, name: str) -> Any:
        """The target's method ``name``, with the concurrent-use message."""
        method = self._methods.get(name)
        if method is None:
            attr = getattr(self._target, name)
            translate = self._translate

            def method(*args: Any, **kwargs: Any) -> Any:
                try:
                    return attr(*args, **kwargs)
                except RuntimeError as e:
                    t = translate(e)
                    if t is e:
                        raise
                    raise t from None

            self._methods[name] = method
        return method

    def __getattr__(self, name: str) -> Any:
        method = self._methods.get(name)
        if method is not None:
            return method
        try:
            attr = getattr(self._target, name)
        except RuntimeError as e:
            t = self._translate(e)
            if t is e:
                raise
            raise t from None
        if not callable(attr):
            return attr
        return self.method(name)


class NotCopyable:
    """Refuses pickling and copying with a message that says why and what to do instead.

    An environment's state (world, episode streams, learned networks) lives in Rust; a
    shallow copy would share it with the original and a pickle could not restore it.
    """

    def _not_copyable(self, what: str) -> TypeError:
        name = type(self).__name__
        return TypeError(
            f"nearmiss.{name} cannot be {what}: its state lives in native (Rust) memory. "
            f"Make a new {name} with the same arguments instead, and replay an episode with "
            f"reset(seed=..., options={{'episode': k}}) where the class supports it; for "
            f"subprocess vector environments pass a factory (e.g. "
            f"gymnasium.vector.AsyncVectorEnv([lambda: gymnasium.make(id)] * n)), which "
            f"builds the environment in each process"
        )

    def __reduce_ex__(self, protocol: Any) -> Any:
        raise self._not_copyable("pickled")

    def __reduce__(self) -> Any:
        raise self._not_copyable("pickled")

    def __copy__(self) -> Any:
        raise self._not_copyable("copied (copy.copy would share its state)")

    def __deepcopy__(self, memo: Any) -> Any:
        raise self._not_copyable("deep-copied")


def load_scenario(scenario: ScenarioLike) -> _nearmiss.Scenario:
    """A :class:`nearmiss.Scenario` from a built-in name, a path to a scenario file, or a
    :class:`nearmiss.Scenario` (returned as is).

    Raises:
        ValueError: unknown name, missing file or invalid file (the message names the file,
            the line and what was expected).
    """
    if isinstance(scenario, _nearmiss.Scenario):
        return scenario
    if isinstance(scenario, (str, os.PathLike)):
        return _nearmiss.Scenario(os.fspath(scenario))
    raise TypeError(
        f"scenario must be a built-in name ({', '.join(_nearmiss.builtin_names())}), a path to "
        f"a scenario file or a nearmiss.Scenario; got {type(scenario).__name__}"
    )


def check_setting(setting: str) -> str:
    """Validates a setting name."""
    if setting not in SETTINGS:
        raise ValueError(f"setting must be one of {SETTINGS}, got {setting!r}")
    return setting


def check_render_mode(render_mode: str | None, ppm: float) -> None:
    """Validates the rendering arguments."""
    if render_mode not in (None, "rgb_array"):
        raise ValueError(
            f"render_mode must be None or 'rgb_array' (nearmiss draws frames as arrays; save "
            f"them or show them with any image library), got {render_mode!r}"
        )
    if (
        isinstance(ppm, (bool, np.bool_))
        or not isinstance(ppm, (int, float, np.integer, np.floating))
        or not 0 < ppm <= MAX_RENDER_PPM
    ):
        raise ValueError(
            f"render_ppm must be a number in (0, {MAX_RENDER_PPM}] (pixels per metre), "
            f"got {ppm!r}"
        )


def check_seed(seed: Any) -> int:
    """A master seed: an integer in [0, 2**64)."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an integer in [0, 2**64) or None, got {seed!r}")
    seed = int(seed)
    if not 0 <= seed < 2**64:
        raise ValueError(f"seed must be an integer in [0, 2**64), got {seed}")
    return seed


def check_decision_steps(decision_steps: Any, scenario: _nearmiss.Scenario) -> int:
    """Low-level steps per high-level step: the scenario's value by default, else an integer
    of at least 1."""
    if decision_steps is None:
        return int(scenario.decision_steps)
    if isinstance(decision_steps, (bool, np.bool_)) or not isinstance(
        decision_steps, (int, np.integer)
    ):
        raise TypeError(f"decision_steps must be an integer, got {decision_steps!r}")
    return check_int("decision_steps", decision_steps, 1, MAX_DECISION_STEPS)


def action_space(scenario: _nearmiss.Scenario, normalized: bool = False) -> spaces.Box:
    """``Box([steer_lo, accel_lo], [steer_hi, accel_hi])``, float32, from the scenario file;
    ``Box(-1, 1, (2,))`` when ``normalized`` (mapped linearly onto those bounds)."""
    if normalized:
        return spaces.Box(low=-1.0, high=1.0, shape=(2,), dtype=np.float32)
    (s_lo, s_hi), (a_lo, a_hi) = scenario.steering_bounds, scenario.acceleration_bounds
    return spaces.Box(
        low=np.array([s_lo, a_lo], dtype=np.float32),
        high=np.array([s_hi, a_hi], dtype=np.float32),
        dtype=np.float32,
    )


#: Upper bound of depth images, metres (the depth of the sky).
MAX_DEPTH = 1000.0


def state_space(scenario: _nearmiss.Scenario) -> spaces.Box:
    """A float32 ``Box`` with one entry per state-vector component, bounded by what the
    scenario can produce (see ``nearmiss.Scenario.observation_bounds``)."""
    lo, hi = scenario.observation_bounds()
    return spaces.Box(
        low=np.array(lo, dtype=np.float32), high=np.array(hi, dtype=np.float32), dtype=np.float32
    )


def image_space(kind: str, shape: tuple[int, int, int], dtype: str) -> spaces.Box:
    """A camera's ``Box``: uint8 in [0, 255] of shape ``(height, width, channels)``, or for a
    depth camera float32 metres in [0, :data:`MAX_DEPTH`]."""
    if dtype == "float32":
        return spaces.Box(low=0.0, high=MAX_DEPTH, shape=tuple(shape), dtype=np.float32)
    return spaces.Box(low=0, high=255, shape=tuple(shape), dtype=np.uint8)


# Gymnasium 1.4 added ``Dict(..., sort_keys=...)``; before, ``Dict(spaces, seed, **kwargs)``
# takes an unknown keyword as one more space (and keeps a sequence of pairs in its order).
_DICT_SORTS_KEYS = "sort_keys" in inspect.signature(spaces.Dict.__init__).parameters


def ordered_dict_space(items: Sequence[tuple[str, spaces.Space]]) -> spaces.Dict:
    """A ``Dict`` space with its keys in the given order (Gymnasium sorts a mapping's keys
    unless told not to; a sequence of pairs keeps its order)."""
    if _DICT_SORTS_KEYS:
        return spaces.Dict(items, sort_keys=False)
    return spaces.Dict(items)


def observation_space(scenario: _nearmiss.Scenario) -> spaces.Box | spaces.Dict:
    """The observation space: the state vector's ``Box`` (:func:`state_space`) for a scenario
    without cameras; for a scenario with cameras a ``Dict`` with ``"state"`` (that ``Box``)
    then one :func:`image_space` per camera under its name, in the scenario's camera order."""
    state = state_space(scenario)
    cameras = scenario.cameras
    if not cameras:
        return state
    items: list[tuple[str, spaces.Space]] = [("state", state)]
    items += [(name, image_space(kind, shape, dtype)) for name, kind, shape, dtype in cameras]
    return ordered_dict_space(items)


def batch_observation_space(single: spaces.Space, n: int) -> spaces.Space:
    """``gymnasium.vector.utils.batch_space``, keeping a ``Dict``'s key order."""
    if isinstance(single, spaces.Dict):
        return ordered_dict_space([(k, batch_space(s, n)) for k, s in single.spaces.items()])
    return batch_space(single, n)


def metadata(scenario: _nearmiss.Scenario, decision_steps: int = 1) -> dict[str, Any]:
    """Gymnasium metadata: render modes and frames per second of simulated time."""
    return {
        "render_modes": ["rgb_array"],
        "render_fps": 1.0 / (scenario.dt * decision_steps),
    }
