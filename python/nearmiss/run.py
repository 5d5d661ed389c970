"""Trained runs: a run directory's policies as functions, and the evaluation of the methods.

A *run directory* is what ``nearmiss reproduce`` writes for one scenario (``OUT/SCENARIO``):
``models/coil`` (the branched CoIL network: one branch per driving mode, ``nearmiss
train-il``), ``models/il`` (the plain IL baseline, ``train-il --plain``) and ``models/hreil``
(the high-level PPO policy, ``train-high-level``). :func:`load_run` loads whichever exist;
:func:`evaluate` runs the compared methods on the same episodes with the Rust function behind
``nearmiss eval``, so its numbers are the CLI's.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Union

import numpy as np
import numpy.typing as npt

from . import _common, _nearmiss

if TYPE_CHECKING:
    import pandas

__all__ = ["Policy", "Run", "load_run", "evaluate", "SUMMARY_FIELDS", "EPISODE_COLUMNS"]

#: The fields of each method's summary (``results.json``'s ``scenarios.NAME.METHOD``).
SUMMARY_FIELDS: tuple[str, ...] = (
    "reward_mean",
    "reward_ci95",
    "collision_rate",
    "completion_time_mean",
    "success_rate",
    "episodes",
    "difficult_episodes",
    "easy_collision_rate",
    "mode_share",
)

#: The columns of :func:`evaluate`'s DataFrame, one row per (method, episode).
EPISODE_COLUMNS: tuple[str, ...] = (
    "method",
    "episode",
    "setting",
    "reward",
    "time",
    "steps",
    "collision",
    "destination",
    "off_map",
    "truncated",
)


class Policy:
    """One policy of a run, as a function of observations: ``policy(obs)`` for one float32
    observation vector ``(obs_dim,)`` gives ``(steering, acceleration)``; for a batch ``(n,
    obs_dim)`` an ``(n, 2)`` float32 array. These are the networks' outputs: the environment
    clips them to the scenario's action bounds.

    ``"il"`` is the plain IL network; a mode name (``"aggressive"``, ``"timid"``, …) is that
    branch of the CoIL network; ``"hreil"`` takes, for each observation, the high-level
    policy's most probable mode (:meth:`modes`) and that mode's action. (In :func:`evaluate`,
    as in the paper, H-ReIL keeps a mode for ``decision_steps`` low-level steps, and picks it
    as its model card says, sampled or greedy; a function of one observation has no such
    memory.)
    """

    def __init__(self, core: _nearmiss.RunCore, name: str) -> None:
        self._core = core
        self.name = name

    def __call__(self, obs: npt.ArrayLike) -> Any:
        batch, single = _batch(obs, self._core.scenario)
        actions = self._core.act(self.name, batch)
        if single:
            return (float(actions[0, 0]), float(actions[0, 1]))
        return actions

    def modes(self, obs: npt.ArrayLike) -> Any:
        """For ``"hreil"``: the most probable mode index of one observation (an ``int``), or
        of each row of a batch (an int64 array)."""
        if self.name != "hreil":
            raise ValueError(f"modes() is the high-level policy's; this is {self.name!r}")
        batch, single = _batch(obs, self._core.scenario)
        modes, _ = self._core.hreil_modes(batch)
        return int(modes[0]) if single else np.asarray(modes, dtype=np.int64)

    def mode_probabilities(self, obs: npt.ArrayLike) -> npt.NDArray[np.float32]:
        """For ``"hreil"``: the policy's probability of each mode, ``(modes,)`` for one
        observation or ``(n, modes)`` for a batch."""
        if self.name != "hreil":
            raise ValueError(
                f"mode_probabilities() is the high-level policy's; this is {self.name!r}"
            )
        batch, single = _batch(obs, self._core.scenario)
        _, probs = self._core.hreil_modes(batch)
        return probs[0] if single else probs

    def __repr__(self) -> str:
        return f"Policy({self.name!r})"


def _batch(obs: npt.ArrayLike, scenario: _nearmiss.Scenario) -> tuple[Any, bool]:
    if isinstance(obs, dict):
        raise TypeError(
            "a run's policies take the state vector (for a camera scenario, obs['state'] is "
            "not what the low-level networks were trained on either: use the state scenario)"
        )
    a = np.asarray(obs, dtype=np.float32)
    if a.ndim == 1:
        return np.ascontiguousarray(a.reshape(1, -1)), True
    if a.ndim == 2:
        return np.ascontiguousarray(a), False
    raise ValueError(
        f"observations must be one vector ({len(scenario.observation_names)},) or a batch "
        f"(n, {len(scenario.observation_names)}), got shape {a.shape}"
    )


class Run:
    """A run directory's loaded models (see :func:`load_run`)."""

    def __init__(self, core: _nearmiss.RunCore) -> None:
        self._core = core
        coil, il, hreil = core.loaded
        names: list[str] = []
        if hreil and coil:
            names.append("hreil")
        if il:
            names.append("il")
        if coil:
            names += core.scenario.mode_names
        #: The policies, by name: ``"hreil"``, ``"il"`` and each mode (those the run has).
        self.policies: dict[str, Policy] = {n: Policy(core, n) for n in names}

    @property
    def scenario(self) -> _nearmiss.Scenario:
        """The scenario the models were trained for."""
        return self._core.scenario

    @property
    def dir(self) -> str | None:
        """The run directory."""
        d = self._core.dir
        return None if d is None else os.fspath(d)

    @property
    def has(self) -> dict[str, bool]:
        """Which models were loaded: ``{"coil": …, "il": …, "hreil": …}``."""
        coil, il, hreil = self._core.loaded
        return {"coil": coil, "il": il, "hreil": hreil}

    @property
    def eval_seed(self) -> int:
        """The episodes' seed ``nearmiss eval --run`` uses without ``--seed``: the study's
        held-out evaluation stream (from the study's ``config.json`` beside the run), else
        the evaluation seed of master seed 0."""
        return self._core.default_seed

    @property
    def methods(self) -> list[str]:
        """The methods :func:`evaluate` can run on this run by default: ``hreil`` and ``il``
        when their models are there, every mode, and ``random``."""
        coil, il, hreil = self._core.loaded
        return (
            (["hreil"] if hreil else [])
            + (["il"] if il else [])
            + list(self._core.scenario.mode_names)
            + ["random"]
        )

    def __getitem__(self, name: str) -> Policy:
        try:
            return self.policies[name]
        except KeyError:
            raise KeyError(
                f"this run has no policy {name!r}; it has {', '.join(self.policies) or 'none'}"
            ) from None

    def __repr__(self) -> str:
        return f"Run({self.dir!r}, scenario={self.scenario.name!r}, policies={list(self.policies)})"


RunLike = Union[str, "os.PathLike[str]", Run, _nearmiss.Scenario]


def load_run(
    run: str | os.PathLike[str],
    scenario: _common.ScenarioLike | None = None,
    experts: bool = False,
) -> Run:
    """Loads a run directory (``OUT/SCENARIO`` as ``nearmiss reproduce`` writes it): each of
    ``models/coil``, ``models/il`` and ``models/hreil`` that exists, checked against the
    scenario (and the high-level model against the modes it was trained over).

    Args:
        run: the run directory.
        scenario: a built-in name, a scenario file or a :class:`nearmiss.Scenario`; default:
            the directory's name (``OUT/halting-car`` is ``halting-car``).
        experts: the modes are the scenario's rule-based experts, not ``models/coil`` (for a
            high-level policy trained with ``nearmiss train-high-level --experts``).

    Raises:
        OSError: the directory or a model file cannot be read.
        ValueError: a model is corrupt or does not fit the scenario.
    """
    path = os.fspath(run)
    if not os.path.isdir(path):
        raise OSError(
            f"{path}: not a run directory (expected models/coil, models/il, models/hreil "
            "inside, as `nearmiss reproduce` writes them)"
        )
    if scenario is None:
        name = os.path.basename(os.path.normpath(path))
        if name not in _nearmiss.builtin_names() + _nearmiss.camera_variant_names():
            raise ValueError(
                f"{path}: the directory's name {name!r} is not a built-in scenario; pass "
                "scenario= (a built-in name or the scenario file the run was trained on)"
            )
        scenario = name
    return Run(_nearmiss.RunCore(_common.load_scenario(scenario), path, experts))


def evaluate(
    run: RunLike,
    methods: Sequence[str] | None = None,
    episodes: int = 1000,
    seed: int | None = None,
    setting: str = "mixed",
    decision: str | None = None,
    allow_training_episodes: bool = False,
) -> tuple[pandas.DataFrame, dict[str, dict[str, Any]]]:
    """Runs the compared methods on the same episodes, as ``nearmiss eval`` does (the same
    Rust function, so the same numbers).

    Args:
        run: a :class:`Run`, a run directory (loaded with :func:`load_run`), or a scenario (a
            built-in name, a scenario file or a :class:`nearmiss.Scenario`): then the modes
            are its rule-based experts and the methods are mode names and ``random``.
        methods: ``hreil``, ``il``, ``random`` and mode names; default :attr:`Run.methods`.
        episodes: episodes per method (episodes ``0..episodes`` of ``seed``).
        seed: the episodes' master seed; default ``nearmiss eval --run``'s: the study's
            held-out evaluation stream (:attr:`Run.eval_seed`).
        setting: ``"mixed"``, ``"difficult"`` or ``"easy"``.
        decision: how H-ReIL picks its mode at each decision: ``"sampled"`` (from its policy,
            as PPO trained it), ``"greedy"`` (its most probable mode), or ``None``: as its
            model card says (a study records there which drove better on its selection
            episodes), as ``nearmiss eval`` does without ``--sampled``/``--greedy``.
        allow_training_episodes: allow a ``seed`` whose episodes the study trained on (refused
            otherwise, as by the CLI).

    Returns:
        ``(episodes, summary)``: a pandas DataFrame with one row per (method, episode) and the
        columns :data:`EPISODE_COLUMNS`; and per method the summary ``results.json`` and
        ``nearmiss eval --json`` give (:data:`SUMMARY_FIELDS`), with NaN where they have
        ``null`` (no episode reached the destination, or none was difficult).
    """
    try:
        import pandas as pd
    except ImportError:  # pragma: no cover - pandas is an optional dependency
        raise ImportError(
            "nearmiss.evaluate returns a pandas DataFrame: pip install pandas"
        ) from None
    if isinstance(run, Run):
        loaded = run
    elif isinstance(run, (str, os.PathLike)) and os.path.isdir(os.fspath(run)):
        loaded = load_run(run)
    else:
        loaded = Run(_nearmiss.RunCore(_common.load_scenario(run)))
    core = loaded._core
    if isinstance(methods, str):
        raise TypeError("methods must be a list of names, e.g. ['hreil', 'timid']")
    names = list(loaded.methods if methods is None else methods)
    if setting not in _common.SETTINGS:
        raise ValueError(f"setting must be one of {', '.join(_common.SETTINGS)}, got {setting!r}")
    if seed is None:
        seed = core.default_seed
    else:
        seed = _common.check_seed(seed)
        purpose = core.training_purpose_of(seed)
        if purpose is not None and not allow_training_episodes:
            raise ValueError(
                f"seed {seed} is the study's {purpose} stream: it trained on those episodes. "
                "Leave seed=None for its held-out evaluation episodes, or pass "
                "allow_training_episodes=True"
            )
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)):
        raise TypeError(f"episodes must be an int, got {episodes!r}")
    if decision not in (None, "sampled", "greedy"):
        raise ValueError(f"decision must be 'sampled', 'greedy' or None, got {decision!r}")
    results = core.evaluate(names, int(episodes), int(seed), setting, decision)
    frames = []
    summary: dict[str, dict[str, Any]] = {}
    for name, summary_json, columns in results:
        s = json.loads(summary_json)
        summary[name] = {k: (math.nan if v is None else v) for k, v in s.items()}
        frame = pd.DataFrame(columns)
        frame.insert(0, "method", name)
        frames.append(frame)
    table = pd.concat(frames, ignore_index=True)[list(EPISODE_COLUMNS)]
    return table, summary
