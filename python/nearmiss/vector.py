"""Native vector environments: N copies stepped as one call in Rust, across threads.

They are Gymnasium ``VectorEnv`` s with same-step auto-reset
(``metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP``): when copy ``i``
ends an episode, the step returns the first observation of its next episode in ``obs[i]``,
and ``infos["final_obs"][i]`` / ``infos["final_info"]`` hold the final observation and info
(with the masks ``infos["_final_obs"]``, ``infos["final_info"]["_collision"]``, …) — exactly
what ``gymnasium.vector.SyncVectorEnv(..., autoreset_mode=AutoresetMode.SAME_STEP)`` returns.
The top-level infos of a copy that was reset are those of its new episode, as in Gymnasium.

Zero copy. The arrays a step returns — observations, rewards, terminations, truncations, and
every info column with its ``_key`` mask — are made once, when the vector env is made, and the
Rust threads that step the copies write into them in place: each ``step`` returns the same
arrays again, refilled (in a new infos dict, so that wrappers can add their keys). They are
valid until the next ``step`` or ``reset``; keep a copy (``obs.copy()``) of what you need
longer, or make the env with ``copy=True`` to receive fresh arrays from every step (as
Gymnasium's ``SyncVectorEnv`` does by default). ``reset`` always returns fresh arrays. The
actions are read in place. Only the final observations of the copies whose episode ended are
new objects. Each of these arrays starts on a 64-byte cache line (it is a view into a slightly
larger array), so that the threads, which fill chunks of 64 copies, never write the same line.

Scenarios with cameras. Observations are dicts of batches, ``{"state": (N, n) float32,
"<camera>": (N, height, width, channels) uint8, …}``, filled in place the same way;
``final_obs[i]`` is then copy ``i``'s final observation as the single environment gives it (a
dict of unbatched arrays).

Seeding. ``reset(seed=s)``: copy ``i`` plays episodes ``i, i + N, i + 2N, …`` of master seed
``s`` (so ``LowLevelEnv.reset(seed=s, options={"episode": i})`` replays copy ``i``'s first
episode). A ``reset()`` without a seed starts the copies afresh on a master seed drawn from
``self.np_random``. Results do not depend on the number of threads.

``gymnasium.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")`` returns these
for every ``nearmiss/…`` id.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _common, _nearmiss
from ._common import ScenarioLike


def _check_autoreset(mode: Any) -> AutoresetMode:
    if mode is None:
        return AutoresetMode.SAME_STEP
    try:
        mode = AutoresetMode(mode)
    except ValueError:
        raise ValueError(f"unknown autoreset_mode {mode!r}") from None
    if mode != AutoresetMode.SAME_STEP:
        raise ValueError(
            f"nearmiss's native vector environments reset finished copies in the same step "
            f"(AutoresetMode.SAME_STEP); {mode} is not supported. Use "
            f"gymnasium.make_vec(id, num_envs, vectorization_mode='sync', "
            f"vector_kwargs={{'autoreset_mode': {mode}}}) for other modes."
        )
    return mode


class _NearMissVectorEnv(_common.NotCopyable, VectorEnv):
    """Shared logic of the native vector environments."""

    _core: Any

    def _init_common(
        self,
        num_envs: int,
        scenario: ScenarioLike,
        setting: str,
        render_mode: str | None,
        render_ppm: float,
        autoreset_mode: Any,
        decision_steps: int = 1,
    ) -> None:
        self.num_envs = _common.check_int("num_envs", num_envs, 1, _common.MAX_NUM_ENVS)
        self.scenario: _nearmiss.Scenario = _common.load_scenario(scenario)
        self.setting = _common.check_setting(setting)
        _common.check_render_mode(render_mode, render_ppm)
        self.render_mode = render_mode
        self.render_ppm = float(render_ppm)
        mode = _check_autoreset(autoreset_mode)
        self.metadata = {
            **_common.metadata(self.scenario, decision_steps),
            "autoreset_mode": mode,
        }
        self.single_observation_space = _common.observation_space(self.scenario)
        self.observation_space = _common.batch_observation_space(
            self.single_observation_space, self.num_envs
        )
        #: Observation component names, in layout order (of ``obs["state"]`` with cameras).
        self.observation_names: list[str] = list(self.scenario.observation_names)
        #: The cameras' names: the observation's keys after ``"state"`` (empty without cameras).
        self.camera_names: list[str] = [c[0] for c in self.scenario.cameras]
        self._master_seed: int | None = None

    def reset(
        self,
        *,
        seed: int | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Any, dict[str, Any]]:
        """Resets every copy: copy ``i`` starts episode ``i`` of the master seed.

        Args:
            seed: one master seed in [0, 2**64) for all copies (not a list: the copies' episodes
                are derived from it); ``None`` draws one from ``self.np_random``.
            options: none are supported.

        Returns:
            ``(observations, infos)``: observations of shape ``(num_envs, obs_dim)`` (for a
            scenario with cameras a dict of batches, ``{"state": (num_envs, obs_dim),
            "<camera>": (num_envs, height, width, channels), …}``), infos as Gymnasium's vector
            infos (arrays with ``_key`` masks).
        """
        if isinstance(seed, (list, tuple)):
            raise ValueError(
                "nearmiss vector envs take one integer seed (copy i then plays episodes "
                "i, i + num_envs, … of it), not a list of seeds"
            )
        if options:
            raise ValueError(f"nearmiss vector envs take no reset options, got {options!r}")
        if seed is not None:
            seed = _common.check_seed(seed)
        super().reset(seed=seed)
        if seed is not None:
            self._master_seed = seed
        else:
            self._master_seed = int(self.np_random.integers(0, 2**63))
        return self._core.reset(self._master_seed)

    def render(self) -> tuple[np.ndarray, ...] | None:
        """Every copy's frame (``(height, width, 3)`` uint8) when ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array":
            return None
        return tuple(self._core.render(i, self.render_ppm) for i in range(self.num_envs))

    def episode(self, i: int) -> int:
        """The episode index (of :attr:`master_seed`) that copy ``i`` is playing."""
        return self._core.episode(_common.check_int("i", i, 0, self.num_envs - 1))

    @property
    def master_seed(self) -> int | None:
        """The master seed given to (or drawn at) the last reset."""
        return self._master_seed

    @property
    def num_threads(self) -> int:
        """Threads that step the copies."""
        return self._core.num_threads


class LowLevelVectorEnv(_NearMissVectorEnv):
    """``num_envs`` copies of :class:`nearmiss.LowLevelEnv` stepped in Rust.

    Args:
        num_envs: number of copies.
        scenario, setting, render_mode, render_ppm: as for :class:`nearmiss.LowLevelEnv`.
        num_threads: threads to step with (at most one per copy); ``None`` for one per core.
            The calling thread steps a share of the copies itself, beside ``num_threads - 1``
            helper threads that stay awake between steps (they spin about 50 µs, then yield,
            then sleep), so that a step does not wait for a sleeping thread to wake.
        autoreset_mode: only ``AutoresetMode.SAME_STEP`` (the default).
        normalize_actions: actions in ``[-1, 1]²``, as for :class:`nearmiss.LowLevelEnv`.
        copy: return fresh arrays from every ``step`` instead of the env's own buffers (which
            are valid until the next call; see the module's documentation).

    ``step(actions)`` takes a float array of shape ``(num_envs, 2)``.
    """

    def __init__(
        self,
        num_envs: int = 1,
        scenario: ScenarioLike = "cross-traffic",
        *,
        setting: str = "mixed",
        render_mode: str | None = None,
        render_ppm: float = _common.DEFAULT_RENDER_PPM,
        num_threads: int | None = None,
        autoreset_mode: Any = None,
        normalize_actions: bool = False,
        copy: bool = False,
    ) -> None:
        self._init_common(num_envs, scenario, setting, render_mode, render_ppm, autoreset_mode)
        self.normalize_actions = bool(normalize_actions)
        self.copy = bool(copy)
        self._core = _common.Exclusive(
            _nearmiss.VecCore(
                self.scenario,
                self.setting,
                self.num_envs,
                _common.check_num_threads(num_threads),
                self.normalize_actions,
                self.copy,
            ),
            "vector environment",
        )
        self._step = self._core.method("step")
        self.single_action_space = _common.action_space(self.scenario, self.normalize_actions)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def step(
        self, actions: Any
    ) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Steps every copy with its row of ``actions`` (shape ``(num_envs, 2)``).

        Raises:
            ValueError: wrong shape or dtype, or a NaN.
            nearmiss.ResetNeeded: ``reset`` was never called.
        """
        if not isinstance(actions, np.ndarray):
            try:
                actions = np.asarray(actions, dtype=np.float64)
            except (TypeError, ValueError):
                actions = np.asarray(actions, dtype=object)  # rejected below, with the shape
        return self._step(actions)


class HighLevelVectorEnv(_NearMissVectorEnv):
    """``num_envs`` copies of :class:`nearmiss.HighLevelEnv` stepped in Rust.

    Args:
        num_envs: number of copies.
        scenario, setting, low_level, decision_steps, render_mode, render_ppm: as for
            :class:`nearmiss.HighLevelEnv`.
        num_threads: threads to step with (at most one per copy); ``None`` for one per core.
            The calling thread steps a share of the copies itself, beside ``num_threads - 1``
            helper threads that stay awake between steps (they spin about 50 µs, then yield,
            then sleep), so that a step does not wait for a sleeping thread to wake.
        autoreset_mode: only ``AutoresetMode.SAME_STEP`` (the default).
        copy: fresh arrays from every call instead of the env's own buffers, as for
            :class:`LowLevelVectorEnv`.

    ``step(actions)`` takes an integer array of shape ``(num_envs,)`` of mode indices. The
    infos carry ``low_level_steps`` besides the low-level keys.
    """

    def __init__(
        self,
        num_envs: int = 1,
        scenario: ScenarioLike = "cross-traffic",
        *,
        setting: str = "mixed",
        low_level: str | os.PathLike[str] | None = None,
        decision_steps: int | None = None,
        render_mode: str | None = None,
        render_ppm: float = _common.DEFAULT_RENDER_PPM,
        num_threads: int | None = None,
        autoreset_mode: Any = None,
        copy: bool = False,
    ) -> None:
        scenario = _common.load_scenario(scenario)
        ts = _common.check_decision_steps(decision_steps, scenario)
        self._init_common(num_envs, scenario, setting, render_mode, render_ppm, autoreset_mode, ts)
        self._core = _common.Exclusive(
            _nearmiss.HighLevelVecCore(
                self.scenario,
                self.setting,
                self.num_envs,
                None if low_level is None else os.fspath(low_level),
                ts,
                _common.check_num_threads(num_threads),
                bool(copy),
            ),
            "vector environment",
        )
        self._step = self._core.method("step")
        self.low_level = None if low_level is None else os.fspath(low_level)
        self.decision_steps = ts
        self.copy = bool(copy)
        #: Mode names, in action order.
        self.mode_names: list[str] = list(self.scenario.mode_names)
        self.single_action_space = spaces.Discrete(self._core.mode_count)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def step(
        self, actions: Any
    ) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Lets copy ``i`` drive with mode ``actions[i]`` for up to ``decision_steps`` steps.

        Raises:
            ValueError: not an integer array of shape ``(num_envs,)`` in range.
            nearmiss.ResetNeeded: ``reset`` was never called.
        """
        if not isinstance(actions, np.ndarray):
            actions = np.asarray(actions)
        return self._step(actions)
