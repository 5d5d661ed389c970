"""Helpers shared by the single and vector environments: scenarios, seeds, spaces."""

from __future__ import annotations

import os
from typing import Any, Union

import numpy as np
from gymnasium import spaces

from . import _nearmiss

ScenarioLike = Union[str, "os.PathLike[str]", _nearmiss.Scenario]

#: The setting choices accepted by every environment.
SETTINGS = ("mixed", "difficult", "easy")

#: Default rendering scale, pixels per metre (a 120 m world is 480 px wide).
DEFAULT_RENDER_PPM = 4.0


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
    if not (isinstance(ppm, (int, float)) and np.isfinite(ppm) and ppm > 0):
        raise ValueError(f"render_ppm must be a positive number, got {ppm!r}")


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
    if decision_steps < 1:
        raise ValueError(f"decision_steps must be at least 1, got {decision_steps}")
    return int(decision_steps)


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


def observation_space(scenario: _nearmiss.Scenario) -> spaces.Box:
    """A float32 ``Box`` with one entry per observation component, bounded by what the
    scenario can produce (see ``nearmiss.Scenario.observation_bounds``)."""
    lo, hi = scenario.observation_bounds()
    return spaces.Box(
        low=np.array(lo, dtype=np.float32), high=np.array(hi, dtype=np.float32), dtype=np.float32
    )


def metadata(scenario: _nearmiss.Scenario, decision_steps: int = 1) -> dict[str, Any]:
    """Gymnasium metadata: render modes and frames per second of simulated time."""
    return {
        "render_modes": ["rgb_array"],
        "render_fps": 1.0 / (scenario.dt * decision_steps),
    }
