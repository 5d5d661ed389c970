"""Gymnasium environments for the near-accident scenarios.

:class:`LowLevelEnv` is the low-level control problem P_l: the action is
``[steering (rad), acceleration (m/s²)]``, the observation the scenario's fixed-layout vector
(for a scenario with cameras, e.g. ``nearmiss.CAMERA_SCENARIOS``, a dict ``{"state": vector,
"<camera name>": (height, width, channels) image, …}``).
:class:`HighLevelEnv` is H-ReIL's mode-switching problem P_h: the action is a driving-mode
index, and each step lets that mode drive for ``decision_steps`` low-level steps.

Seeding. Every episode is determined by a *master seed* and an *episode index* (the Rust
convention: the generators are derived from (master seed, scenario, episode)).
``reset(seed=s)`` plays episode 0 of master seed ``s``; each later ``reset()`` without a seed
plays the next episode (1, 2, …) of the same master seed; ``reset(options={"episode": k})``
jumps to episode ``k``. A first ``reset()`` without any seed draws the master seed from
``self.np_random``. So ``reset(seed=s)`` reproduces an episode bit for bit, and
``reset(seed=s, options={"episode": i})`` replays the first episode of copy ``i`` of a vector
env reset with ``seed=s``.

Info keys (every ``reset`` and ``step``):

- ``collision``, ``destination``, ``off_map`` (bool): how the step ended the episode, if it did;
- ``setting`` (str): ``"difficult"`` (the ado car may cause a collision) or ``"easy"``;
- ``ado_visible`` (bool): whether the watched car was visible to the ego (occlusion);
- ``t`` (float): simulated seconds since the episode began;
- ``episode_index`` (int): the episode index of the master seed (not ``episode``, the key
  that episode-statistics wrappers add);
- high-level only: ``low_level_steps`` (int), steps the mode drove (fewer than
  ``decision_steps`` when the episode ended).
"""

from __future__ import annotations

import os
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _common, _nearmiss
from ._common import ScenarioLike


class _NearMissEnv(_common.NotCopyable, gymnasium.Env):
    """Shared reset/seeding/rendering logic."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 10}

    _core: Any

    def _init_common(
        self,
        scenario: ScenarioLike,
        setting: str,
        render_mode: str | None,
        render_ppm: float,
    ) -> None:
        self.scenario: _nearmiss.Scenario = _common.load_scenario(scenario)
        self.setting = _common.check_setting(setting)
        _common.check_render_mode(render_mode, render_ppm)
        self.render_mode = render_mode
        self.render_ppm = float(render_ppm)
        self.observation_space = _common.observation_space(self.scenario)
        #: Observation component names, in layout order (e.g. ``"ego.y"``, ``"ado.visible"``):
        #: the state vector's (``obs["state"]`` when the scenario has cameras).
        self.observation_names: list[str] = list(self.scenario.observation_names)
        #: The cameras' names, in order: the observation's keys after ``"state"`` (empty for a
        #: scenario without cameras, whose observation is the state vector itself).
        self.camera_names: list[str] = [c[0] for c in self.scenario.cameras]
        self._master_seed: int | None = None
        self._episode = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Starts an episode; see the module docstring for the seeding convention.

        Args:
            seed: master seed in [0, 2**64); plays its episode 0 (or ``options["episode"]``).
            options: ``{"episode": k}`` plays episode ``k`` of the current master seed.

        Returns:
            ``(observation, info)``.
        """
        if seed is not None:
            seed = _common.check_seed(seed)
        super().reset(seed=seed)
        episode = None
        if options:
            unknown = set(options) - {"episode"}
            if unknown:
                raise ValueError(
                    f"unknown reset options {sorted(unknown)}; the only option is 'episode'"
                )
            if "episode" in options:
                episode = options["episode"]
                if (
                    isinstance(episode, (bool, np.bool_))
                    or not isinstance(episode, (int, np.integer))
                    or not 0 <= int(episode) < 2**64
                ):
                    raise ValueError(
                        f"options['episode'] must be an integer in [0, 2**64), got {episode!r}"
                    )
                episode = int(episode)
        if seed is not None:
            self._master_seed = seed
            self._episode = 0
        elif self._master_seed is None:
            self._master_seed = int(self.np_random.integers(0, 2**63))
            self._episode = 0
        else:
            self._episode += 1
        if episode is not None:
            self._episode = episode
        return self._core.reset(self._master_seed, self._episode)

    def render(self) -> np.ndarray | None:
        """The current frame as an ``(height, width, 3)`` uint8 RGB array when
        ``render_mode="rgb_array"`` (``render_ppm`` pixels per metre), else ``None``."""
        if self.render_mode != "rgb_array":
            return None
        return self._core.render(self.render_ppm)

    @property
    def master_seed(self) -> int | None:
        """The master seed of the current episodes (``None`` before the first reset)."""
        return self._master_seed

    @property
    def episode(self) -> int:
        """The index of the current episode of :attr:`master_seed`."""
        return self._episode

    @property
    def ego_state(self) -> tuple[float, float, float, float]:
        """The ego's true ``(x, y, heading, speed)`` (metres, radians, m/s)."""
        return self._core.ego_state

    @property
    def episode_setting(self) -> str:
        """The current episode's setting, ``"difficult"`` or ``"easy"``."""
        return self._core.setting


class LowLevelEnv(_NearMissEnv):
    """The low-level environment P_l of a scenario.

    Args:
        scenario: a built-in name (``nearmiss.SCENARIOS``), a path to a scenario TOML file, or a
            :class:`nearmiss.Scenario`.
        setting: ``"mixed"`` (difficult with the scenario's probability, ½ by default),
            ``"difficult"`` or ``"easy"``.
        render_mode: ``None`` or ``"rgb_array"``.
        render_ppm: rendering scale, pixels per metre.
        normalize_actions: take actions in ``[-1, 1]²`` (mapped linearly onto the bounds), as
            stable-baselines3 recommends, instead of physical units.

    Spaces: the action is a float32 ``Box`` ``[steering, acceleration]`` with the scenario's
    bounds (out-of-bounds actions are clipped to them; NaN raises ``ValueError``); the
    observation a float32 ``Box`` laid out as :attr:`observation_names`, bounded by what the
    scenario can produce. For a scenario with cameras the observation space is a ``Dict``:
    ``"state"`` (that ``Box``) then one ``Box`` per camera of :attr:`camera_names`, uint8 in
    [0, 255] of shape ``(height, width, channels)`` (float32 metres for depth cameras).
    Episodes terminate on a collision, at the destination or off the map, and are truncated at
    the scenario's horizon.
    """

    def __init__(
        self,
        scenario: ScenarioLike = "cross-traffic",
        *,
        setting: str = "mixed",
        render_mode: str | None = None,
        render_ppm: float = _common.DEFAULT_RENDER_PPM,
        normalize_actions: bool = False,
    ) -> None:
        self._init_common(scenario, setting, render_mode, render_ppm)
        self.normalize_actions = bool(normalize_actions)
        core = _nearmiss.LowLevelCore(self.scenario, self.setting, self.normalize_actions)
        self._core = _common.Exclusive(core, "environment")
        # `step` is the native method itself, bound to this instance: a Python frame around it
        # cost a fifth of a step. It raises ConcurrentUseError itself. Not where a subclass
        # overrides `step` (its method must win).
        if type(self).step is LowLevelEnv.step:
            self.step = core.step  # type: ignore[method-assign]
        self.action_space = _common.action_space(self.scenario, self.normalize_actions)
        self.metadata = _common.metadata(self.scenario)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """One low-level step (``scenario.dt`` seconds) under ``[steering, acceleration]``.

        Raises:
            ValueError: the action is not two numbers (wrong shape or dtype) or has a NaN.
            nearmiss.ResetNeeded: the episode has ended; call ``reset``.
        """
        # Shadowed per instance by the native method (see ``__init__``); this runs for
        # subclasses that override ``step`` and call ``super().step``.
        return self._core.step(action)

    @property
    def applied_action(self) -> tuple[float, float]:
        """The last action as applied, in physical units after clipping to the bounds."""
        return self._core.applied_action


class HighLevelEnv(_NearMissEnv):
    """H-ReIL's high-level (mode-switching) environment P_h of a scenario.

    Args:
        scenario: as for :class:`LowLevelEnv`.
        setting: as for :class:`LowLevelEnv`.
        low_level: ``None`` for the scenario's rule-based experts as the modes, or a directory
            of a low-level model trained with ``nearmiss train-il`` (its branches are the modes).
        decision_steps: low-level steps per high-level step (t_s); the scenario's value by
            default.
        render_mode, render_ppm: as for :class:`LowLevelEnv`.

    The action space is ``Discrete(n)`` over :attr:`mode_names`; a step's reward is the sum of
    the low-level rewards. The observation is the low-level one (images included, for a
    scenario with cameras) after the mode's last low-level step.
    """

    def __init__(
        self,
        scenario: ScenarioLike = "cross-traffic",
        *,
        setting: str = "mixed",
        low_level: str | os.PathLike[str] | None = None,
        decision_steps: int | None = None,
        render_mode: str | None = None,
        render_ppm: float = _common.DEFAULT_RENDER_PPM,
    ) -> None:
        self._init_common(scenario, setting, render_mode, render_ppm)
        ts = _common.check_decision_steps(decision_steps, self.scenario)
        self._core = _common.Exclusive(
            _nearmiss.HighLevelCore(
                self.scenario,
                self.setting,
                None if low_level is None else os.fspath(low_level),
                ts,
            ),
            "environment",
        )
        self._step = self._core.method("step")
        self.low_level = None if low_level is None else os.fspath(low_level)
        #: Mode names, in action order.
        self.mode_names: list[str] = list(self.scenario.mode_names)
        self.decision_steps: int = self._core.decision_steps
        self.action_space = spaces.Discrete(self._core.mode_count)
        self.metadata = _common.metadata(self.scenario, self.decision_steps)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Lets mode ``action`` drive for up to :attr:`decision_steps` low-level steps.

        Raises:
            ValueError: the action is not an integer mode index in range.
            nearmiss.ResetNeeded: the episode has ended; call ``reset``.
        """
        return self._step(action)
