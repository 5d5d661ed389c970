"""Camera models: the paper's CARLA networks (``nearmiss train-il --camera``) on the camera
envs' ``Dict`` observations.

>>> model = nearmiss.load_camera_model("coil", "cross-traffic-camera")  # doctest: +SKIP
>>> env = gymnasium.make("nearmiss/CrossTrafficCamera-v0")  # doctest: +SKIP
>>> obs, _ = env.reset(seed=0)  # doctest: +SKIP
>>> obs, reward, terminated, truncated, info = env.step(model.act(obs, "timid"))  # doctest: +SKIP
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from . import _common, _nearmiss


class CameraModel:
    """A loaded camera model (see :func:`load_camera_model`)."""

    def __init__(self, core: _nearmiss.CameraModelCore) -> None:
        self._core = core
        #: Branch names: the scenario's modes (or ``["il"]`` for the plain network).
        self.branches: list[str] = core.branches
        #: Camera names, as the observation dict's keys.
        self.cameras: list[str] = core.cameras
        #: Length of :meth:`features`.
        self.feature_count: int = core.feature_count

    @property
    def card(self) -> dict[str, Any]:
        """The model card (``model.json``): cameras, shapes, training, data."""
        card: dict[str, Any] = json.loads(self._core.card_json)
        return card

    def _parts(self, obs: Mapping[str, Any]) -> tuple[Any, list[Any]]:
        if not isinstance(obs, Mapping) or "state" not in obs:
            raise TypeError(
                "expected a camera env's observation: a dict with 'state' and "
                + ", ".join(repr(c) for c in self.cameras)
            )
        missing = [c for c in self.cameras if c not in obs]
        if missing:
            raise ValueError(f"the observation has no image of camera(s) {missing}")
        state = np.ascontiguousarray(obs["state"], dtype=np.float32)
        images = [np.ascontiguousarray(obs[c], dtype=np.uint8) for c in self.cameras]
        return state, images

    def features(self, obs: Mapping[str, Any]) -> npt.NDArray[np.float32]:
        """The features of one observation (what the branches, and the high level, see)."""
        state, images = self._parts(obs)
        return self._core.features(state, images)

    def act(self, obs: Mapping[str, Any], mode: str) -> npt.NDArray[np.float32]:
        """Branch ``mode``'s action ``[steering, acceleration]`` (float32) on one observation;
        the env clips it to the action bounds."""
        state, images = self._parts(obs)
        return self._core.act(state, images, mode)


def load_camera_model(
    directory: str | os.PathLike[str], scenario: _common.ScenarioLike
) -> CameraModel:
    """Loads a camera model directory (``nearmiss train-il --camera``) for ``scenario`` (a
    built-in camera variant, a scenario file or a :class:`nearmiss.Scenario`).

    Raises:
        OSError: a model file cannot be read.
        ValueError: the model is corrupt, torn, or was trained on other cameras or another
            scenario (the message names what differs).
    """
    core = _nearmiss.CameraModelCore(_common.load_scenario(scenario), os.fspath(directory))
    return CameraModel(core)
