"""nearmiss: near-accident driving scenarios for reinforcement learning (H-ReIL, RSS 2020).

Importing the package registers Gymnasium environments for every built-in scenario:

==========================================  ===============================================
id                                          environment
==========================================  ===============================================
``nearmiss/CrossTraffic-v0``                :class:`LowLevelEnv` (Box action [steer, accel])
``nearmiss/CrossTraffic-HighLevel-v0``      :class:`HighLevelEnv` (Discrete: driving modes)
… likewise ``HaltingCar``, ``WrongDirection``, ``UnprotectedTurn``, ``Merge``
``nearmiss/CrossTrafficCamera-v0``          the camera variant: ``Dict`` observations
``nearmiss/CrossTrafficCamera-HighLevel-v0``  its high level
… likewise ``HaltingCarCamera``, ``WrongDirectionCamera``, ``UnprotectedTurnCamera``,
``MergeCamera``
``nearmiss/Scenario-v0``                    any scenario file: ``scenario="path.toml"``
``nearmiss/Scenario-HighLevel-v0``          the same, high level
==========================================  ===============================================

The camera variants (:data:`CAMERA_SCENARIOS`) observe the ego's location and velocity plus
camera images: their observations are dicts ``{"state": float32 (4,), "front": uint8
(84, 84, 1), …}`` (a ``gymnasium.spaces.Dict``, keys in the scenario's camera order); so is
any scenario file with ``[[observation.cameras]]``. Scenarios without cameras observe a float32
vector.

Each id's ``vector_entry_point`` is the native vector env (:class:`LowLevelVectorEnv`,
:class:`HighLevelVectorEnv`), so ``gymnasium.make_vec(id, num_envs=N,
vectorization_mode="vector_entry_point")`` steps all copies in Rust threads.
Keyword arguments (``setting``, ``low_level``, ``decision_steps``, ``render_mode``,
``render_ppm``, ``num_threads``) pass through ``gymnasium.make``/``make_vec``.

``nearmiss.sim`` is a CARLO-compatible simulator API. :func:`load_run` loads a trained run
directory (its policies as functions of observations) and :func:`evaluate` compares the methods
on the same episodes, as ``nearmiss eval`` does. :func:`load_camera_model` loads a camera
model (``nearmiss train-il --camera``) and drives from the camera envs' observations.
"""

from __future__ import annotations

from typing import Any

import gymnasium

from . import _nearmiss
from ._common import ConcurrentUseError, load_scenario
from .camera import CameraModel, load_camera_model
from ._nearmiss import InternalError, ResetNeeded, Scenario
from .env import HighLevelEnv, LowLevelEnv
from .run import Policy, Run, evaluate, load_run
from .vector import HighLevelVectorEnv, LowLevelVectorEnv

__version__: str = _nearmiss.__version__

#: The built-in scenario names (``"cross-traffic"``, …).
SCENARIOS: tuple[str, ...] = tuple(_nearmiss.builtin_names())

#: The built-in camera variants (``"cross-traffic-camera"``, …): each scenario observed through
#: cameras (Dict observations).
CAMERA_SCENARIOS: tuple[str, ...] = tuple(_nearmiss.camera_variant_names())

#: Keys of every info dict (high-level infos add ``"low_level_steps"``).
INFO_KEYS: tuple[str, ...] = tuple(_nearmiss.INFO_KEYS)

__all__ = [
    "LowLevelEnv",
    "HighLevelEnv",
    "LowLevelVectorEnv",
    "HighLevelVectorEnv",
    "Scenario",
    "ResetNeeded",
    "InternalError",
    "ConcurrentUseError",
    "SCENARIOS",
    "CAMERA_SCENARIOS",
    "INFO_KEYS",
    "env_id",
    "load_scenario",
    "load_run",
    "evaluate",
    "Run",
    "Policy",
    "load_camera_model",
    "CameraModel",
]


def env_id(scenario: str, high_level: bool = False) -> str:
    """The Gymnasium id of a built-in scenario or camera variant, e.g.
    ``env_id("cross-traffic", True)`` is ``"nearmiss/CrossTraffic-HighLevel-v0"`` and
    ``env_id("merge-camera")`` is ``"nearmiss/MergeCamera-v0"``."""
    if scenario not in SCENARIOS + CAMERA_SCENARIOS:
        raise ValueError(
            f"unknown built-in scenario {scenario!r}; built-ins: "
            f"{', '.join(SCENARIOS + CAMERA_SCENARIOS)}"
        )
    camel = "".join(part.capitalize() for part in scenario.split("-"))
    return f"nearmiss/{camel}{'-HighLevel' if high_level else ''}-v0"


def _require_scenario(kwargs: dict[str, Any], id_: str) -> None:
    if "scenario" not in kwargs:
        raise TypeError(
            f"{id_} needs scenario=: a built-in name ({', '.join(SCENARIOS)}) or a path to a "
            f"scenario file (copy one with `nearmiss scenarios show NAME`)"
        )


def _scenario_env(**kwargs: Any) -> LowLevelEnv:
    _require_scenario(kwargs, "nearmiss/Scenario-v0")
    return LowLevelEnv(**kwargs)


def _scenario_vector_env(num_envs: int = 1, **kwargs: Any) -> LowLevelVectorEnv:
    _require_scenario(kwargs, "nearmiss/Scenario-v0")
    return LowLevelVectorEnv(num_envs, **kwargs)


def _scenario_high_level_env(**kwargs: Any) -> HighLevelEnv:
    _require_scenario(kwargs, "nearmiss/Scenario-HighLevel-v0")
    return HighLevelEnv(**kwargs)


def _scenario_high_level_vector_env(num_envs: int = 1, **kwargs: Any) -> HighLevelVectorEnv:
    _require_scenario(kwargs, "nearmiss/Scenario-HighLevel-v0")
    return HighLevelVectorEnv(num_envs, **kwargs)


def _register() -> None:
    for name in SCENARIOS + CAMERA_SCENARIOS:
        gymnasium.register(
            id=env_id(name),
            entry_point="nearmiss.env:LowLevelEnv",
            vector_entry_point="nearmiss.vector:LowLevelVectorEnv",
            kwargs={"scenario": name},
        )
        gymnasium.register(
            id=env_id(name, high_level=True),
            entry_point="nearmiss.env:HighLevelEnv",
            vector_entry_point="nearmiss.vector:HighLevelVectorEnv",
            kwargs={"scenario": name},
        )
    gymnasium.register(
        id="nearmiss/Scenario-v0",
        entry_point=_scenario_env,
        vector_entry_point=_scenario_vector_env,
    )
    gymnasium.register(
        id="nearmiss/Scenario-HighLevel-v0",
        entry_point=_scenario_high_level_env,
        vector_entry_point=_scenario_high_level_vector_env,
    )


_register()
