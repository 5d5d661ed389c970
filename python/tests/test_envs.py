"""The single Gymnasium environments: registration, API conformance, seeding, errors."""

from __future__ import annotations

import pathlib
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import nearmiss

ALL_IDS = [nearmiss.env_id(s, hl) for s in nearmiss.SCENARIOS for hl in (False, True)]


def test_every_builtin_is_registered() -> None:
    for s in nearmiss.SCENARIOS:
        for hl in (False, True):
            spec = gymnasium.spec(nearmiss.env_id(s, hl))
            assert spec.vector_entry_point is not None
    assert nearmiss.env_id("cross-traffic") == "nearmiss/CrossTraffic-v0"
    assert nearmiss.env_id("unprotected-turn", True) == "nearmiss/UnprotectedTurn-HighLevel-v0"
    gymnasium.spec("nearmiss/Scenario-v0")
    gymnasium.spec("nearmiss/Scenario-HighLevel-v0")


NORMALIZE_HINT = "symmetric and normalized space"


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_check_env_passes_without_warnings(env_id: str) -> None:
    """check_env passes; its one remark on the low-level envs is the stable-baselines3 advice to
    normalise Box actions, which the physical [steering, acceleration] bounds cannot follow —
    and with ``normalize_actions=True`` (actions in [-1, 1]²) there is no warning at all."""
    high_level = "HighLevel" in env_id
    variants = [{}] if high_level else [{}, {"normalize_actions": True}]
    for kwargs in variants:
        env = gymnasium.make(env_id, render_mode="rgb_array", **kwargs)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        messages = [str(w.message) for w in caught]
        if high_level or kwargs:
            assert messages == []
        else:
            assert len(messages) == 1 and NORMALIZE_HINT in messages[0], messages
        env.close()


def test_normalized_actions_map_onto_the_bounds() -> None:
    env = nearmiss.LowLevelEnv("halting-car", normalize_actions=True)
    assert env.action_space == gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
    for a, applied in (
        ([-1.0, -1.0], (-0.5, -3.5)),
        ([1.0, 1.0], (0.5, 2.0)),
        ([0.0, 0.0], (0.0, -0.75)),
    ):
        env.reset(seed=0)
        env.step(a)
        assert env.applied_action == pytest.approx(applied)


def test_observations_stay_within_the_bounds(scenario_name: str) -> None:
    env = nearmiss.HighLevelEnv(scenario_name)
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        assert env.observation_space.contains(obs)
        term = trunc = False
        while not (term or trunc):
            obs, _, term, trunc, _ = env.step(seed % 2)
            assert env.observation_space.contains(obs), (seed, obs)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_passive_checker_is_quiet_through_make(env_id: str) -> None:
    """gymnasium.make wraps the env in its passive checker: a few steps raise no warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gymnasium.make(env_id)
        env.reset(seed=0)
        env.action_space.seed(0)
        for _ in range(5):
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                env.reset()
        env.close()


def test_scenario_file_by_path(tmp_path: pathlib.Path) -> None:
    src = nearmiss.Scenario("halting-car").source.replace(
        'name = "halting-car"', 'name = "my-halting-car"'
    )
    path = tmp_path / "mine.toml"
    path.write_text(src)
    env = gymnasium.make("nearmiss/Scenario-v0", scenario=str(path))
    assert env.unwrapped.scenario.name == "my-halting-car"
    obs, _ = env.reset(seed=1)
    assert obs.shape == (len(env.unwrapped.observation_names),)
    hl = gymnasium.make("nearmiss/Scenario-HighLevel-v0", scenario=path)
    check_env(hl.unwrapped)
    with pytest.raises(TypeError, match="needs scenario="):
        gymnasium.make("nearmiss/Scenario-v0")


def test_bad_scenario_files_raise_value_errors(tmp_path: pathlib.Path) -> None:
    with pytest.raises(ValueError, match="no such built-in scenario or file"):
        nearmiss.LowLevelEnv("no-such-scenario")
    bad = tmp_path / "bad.toml"
    bad.write_text(nearmiss.Scenario("merge").source.replace("dt = 0.1", "dt = -0.1"))
    with pytest.raises(ValueError, match="bad.toml"):
        nearmiss.LowLevelEnv(bad)


def test_spaces_follow_the_scenario(scenario_name: str) -> None:
    env = nearmiss.LowLevelEnv(scenario_name)
    s = env.scenario
    assert env.action_space.dtype == np.float32
    np.testing.assert_array_equal(
        env.action_space.low, [s.steering_bounds[0], s.acceleration_bounds[0]]
    )
    np.testing.assert_array_equal(
        env.action_space.high, [s.steering_bounds[1], s.acceleration_bounds[1]]
    )
    assert env.observation_space.shape == (len(s.observation_names),)
    assert env.observation_names == s.observation_names
    hl = nearmiss.HighLevelEnv(scenario_name)
    assert hl.action_space == gymnasium.spaces.Discrete(len(s.mode_names))
    assert hl.mode_names == s.mode_names
    assert hl.decision_steps == s.decision_steps
    assert hl.metadata["render_fps"] == pytest.approx(1.0 / (s.dt * s.decision_steps))


def rollout(env: gymnasium.Env, seed: int | None, steps: int, options=None):
    obs, info = env.reset(seed=seed, options=options)
    env.action_space.seed(123)
    out = [(obs.copy(), info)]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        out.append((obs.copy(), r, term, trunc, info))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs.copy(), info))
    return out


def same(a, b) -> bool:
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if len(x) != len(y):
            return False
        for u, v in zip(x, y):
            if isinstance(u, np.ndarray):
                if not np.array_equal(u, v):
                    return False
            elif u != v:
                return False
    return True


@pytest.mark.parametrize("high_level", [False, True])
def test_reset_seed_reproduces_episodes_bit_for_bit(scenario_name: str, high_level: bool) -> None:
    make = nearmiss.HighLevelEnv if high_level else nearmiss.LowLevelEnv
    a, b = make(scenario_name), make(scenario_name)
    ra = rollout(a, 7, 150)
    rb = rollout(b, 7, 150)
    assert same(ra, rb)
    # The same env, re-seeded after other episodes, replays them too.
    rollout(a, 8, 30)
    assert same(rollout(a, 7, 150), ra)
    assert not same(rollout(b, 9, 150), ra)


def test_seeding_convention() -> None:
    env = nearmiss.LowLevelEnv("cross-traffic")
    _, info = env.reset(seed=5)
    assert (env.master_seed, env.episode, info["episode_index"]) == (5, 0, 0)
    _, info = env.reset()
    assert (env.master_seed, env.episode, info["episode_index"]) == (5, 1, 1)
    obs2, _ = env.reset()
    assert env.episode == 2
    other = nearmiss.LowLevelEnv("cross-traffic")
    obs2b, info = other.reset(seed=5, options={"episode": 2})
    assert info["episode_index"] == 2
    np.testing.assert_array_equal(obs2, obs2b)
    # Unseeded first reset: the master seed comes from np_random.
    fresh = nearmiss.LowLevelEnv("cross-traffic")
    fresh.reset()
    assert fresh.master_seed is not None
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"episodes": 3})
    with pytest.raises(ValueError, match="options\\['episode'\\]"):
        env.reset(options={"episode": -1})
    with pytest.raises(ValueError, match="seed must be"):
        env.reset(seed=-3)


def test_settings_are_respected() -> None:
    for setting in ("difficult", "easy"):
        env = nearmiss.LowLevelEnv("halting-car", setting=setting)
        for ep in range(5):
            _, info = env.reset(seed=ep)
            assert info["setting"] == setting
            assert env.episode_setting == setting
    seen = set()
    env = nearmiss.LowLevelEnv("halting-car")
    for ep in range(20):
        _, info = env.reset(seed=ep)
        seen.add(info["setting"])
    assert seen == {"difficult", "easy"}
    with pytest.raises(ValueError, match="setting must be"):
        nearmiss.LowLevelEnv("merge", setting="hard")


def test_info_keys_and_types() -> None:
    env = nearmiss.LowLevelEnv("cross-traffic")
    _, info = env.reset(seed=0)
    assert tuple(info) == nearmiss.INFO_KEYS
    _, _, _, _, info = env.step(np.zeros(2, np.float32))
    assert tuple(info) == nearmiss.INFO_KEYS
    assert all(
        isinstance(info[k], bool) for k in ("collision", "destination", "off_map", "ado_visible")
    )
    assert info["setting"] in ("difficult", "easy")
    assert info["t"] == pytest.approx(0.1)
    hl = nearmiss.HighLevelEnv("cross-traffic")
    _, info = hl.reset(seed=0)
    assert info["low_level_steps"] == 0
    _, _, _, _, info = hl.step(0)
    assert info["low_level_steps"] == hl.decision_steps
    assert info["t"] == pytest.approx(0.1 * hl.decision_steps)


def test_step_infos_are_fresh_dicts_that_match_the_vector_env() -> None:
    # The single env builds a step's info from a copy of the episode's first one; the vector
    # env builds its info arrays on its own. Step by step, over whole episodes (collisions,
    # arrivals, the crossing car coming into view and leaving it), they must agree.
    env = nearmiss.LowLevelEnv("cross-traffic")
    vec = nearmiss.LowLevelVectorEnv(1, "cross-traffic", num_threads=1, copy=True)
    rng = np.random.default_rng(3)
    _, info = env.reset(seed=11)
    vec.reset(seed=11)
    seen: dict[str, set] = {k: set() for k in nearmiss.INFO_KEYS}
    previous = None
    for _ in range(3000):
        action = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-1, 3)], np.float32)
        _, r, term, trunc, info = env.step(action)
        _, vr, vterm, vtrunc, vinfo = vec.step(action[None, :])
        assert (r, term, trunc) == (vr[0], vterm[0], vtrunc[0])
        assert tuple(info) == nearmiss.INFO_KEYS
        key = "final_info" if (term or trunc) else None
        want = vinfo[key] if key else vinfo
        for k in nearmiss.INFO_KEYS:
            got = want[k][0]
            assert info[k] == got, (k, info[k], got)
            seen[k].add(info[k])
        assert info is not previous
        info["collision"] = "mutated"  # a caller's change must not reach the next step
        previous = info
        if term or trunc:
            env.reset()
    for k in ("collision", "destination", "ado_visible", "setting"):
        assert len(seen[k]) == 2, (k, seen[k])


def test_a_subclass_overriding_step_is_called() -> None:
    calls = []

    class Counting(nearmiss.LowLevelEnv):
        def step(self, action):  # type: ignore[no-untyped-def]
            calls.append(action)
            return super().step(action)

    env = Counting("halting-car")
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    assert len(calls) == 1


def drive(env: gymnasium.Env, policy, seed: int):
    obs, info = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))
        total += r
        steps += 1
        if term or trunc:
            return total, steps, term, trunc, info


def test_termination_and_truncation_are_separate() -> None:
    # Standing still never reaches the destination: the horizon truncates the episode.
    env = nearmiss.LowLevelEnv("halting-car", setting="easy")
    total, steps, term, trunc, info = drive(env, lambda o: np.array([0.0, -3.5], np.float32), 0)
    assert trunc and not term
    assert steps == env.scenario.max_steps
    assert total == pytest.approx(steps * -0.1)
    assert not (info["collision"] or info["destination"] or info["off_map"])
    # Flooring it into Wrong Direction's oncoming car ends in a collision, or at the
    # destination: terminated, not truncated.
    env = nearmiss.LowLevelEnv("wrong-direction", setting="difficult")
    outcomes = set()
    for seed in range(10):
        _, _, term, trunc, info = drive(env, lambda o: np.array([0.0, 2.0], np.float32), seed)
        assert term and not trunc
        assert info["collision"] != info["destination"]
        outcomes.add("collision" if info["collision"] else "destination")
    assert outcomes == {"collision", "destination"}
    # Unprotected Turn's ego goes straight off the map without steering.
    env = nearmiss.LowLevelEnv("unprotected-turn")
    _, _, term, trunc, info = drive(env, lambda o: np.array([0.0, 2.0], np.float32), 0)
    assert term and info["off_map"] and not (info["collision"] or info["destination"])


def test_high_level_modes_differ_and_sum_rewards() -> None:
    env = nearmiss.HighLevelEnv("halting-car", setting="easy")
    lengths = []
    for mode in range(env.action_space.n):
        total, steps, term, trunc, info = drive(env, lambda o, m=mode: m, 3)
        assert info["destination"]
        lengths.append(steps)
    assert lengths[0] != lengths[1], "aggressive and timid take different times"


def test_render_rgb_array(scenario_name: str) -> None:
    env = nearmiss.LowLevelEnv(scenario_name, render_mode="rgb_array", render_ppm=2.0)
    env.reset(seed=0)
    frame = env.render()
    w, h = env.scenario.world_size
    assert frame.dtype == np.uint8
    assert frame.shape == (int(np.ceil(h * 2)), int(np.ceil(w * 2)), 3)
    # The ego is drawn in red somewhere.
    red = (frame[..., 0] > 200) & (frame[..., 1] < 60) & (frame[..., 2] < 60)
    assert red.any()
    assert nearmiss.LowLevelEnv(scenario_name).render() is None
    hl = nearmiss.HighLevelEnv(scenario_name, render_mode="rgb_array")
    hl.reset(seed=0)
    assert hl.render().shape[2] == 3
    with pytest.raises(ValueError, match="render_mode"):
        nearmiss.LowLevelEnv(scenario_name, render_mode="human")


@pytest.mark.parametrize(
    "action, message",
    [
        (np.zeros(3, np.float32), "shape \\(2,\\)"),
        (np.zeros((1, 2), np.float32), "shape \\(2,\\)"),
        (np.zeros(2, np.int64), "dtype"),
        (np.array(["a", "b"]), "dtype"),
        ([0.0], "shape \\(2,\\)"),
        (["a", 1.0], "shape \\(2,\\)"),
        (0.5, "shape \\(2,\\)"),
        (None, "shape \\(2,\\)"),
        (np.array([np.nan, 0.0], np.float32), "NaN"),
        ([0.0, float("nan")], "NaN"),
    ],
)
def test_bad_low_level_actions_raise_value_error(action, message: str) -> None:
    env = nearmiss.LowLevelEnv("merge")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)
    # Still usable: the failed call changed nothing.
    obs, *_ = env.step(np.zeros(2, np.float32))
    assert obs.shape == env.observation_space.shape


def test_accepted_low_level_action_forms() -> None:
    env = nearmiss.LowLevelEnv("merge")
    outs = []
    for action in (
        np.array([0.1, 1.0], np.float32),
        np.array([0.1, 1.0], np.float64),
        np.array([0.1, 1.0], np.float16),
        [0.1, 1.0],
        (0.1, 1.0),
        np.array([0.1, 1.0, 9.9], np.float64)[:2],  # a view
        np.array([[0.1, 0.0], [1.0, 0.0]], np.float64)[:, 0],  # strided
    ):
        env.reset(seed=0)
        outs.append(env.step(action)[0])
    for o in outs[1:]:
        np.testing.assert_allclose(o, outs[0], atol=1e-3)
    np.testing.assert_array_equal(outs[1], outs[3])
    np.testing.assert_array_equal(outs[1], outs[5])
    np.testing.assert_array_equal(outs[1], outs[6])


def test_out_of_bounds_actions_are_clipped() -> None:
    env = nearmiss.LowLevelEnv("halting-car")
    env.reset(seed=0)
    env.step([10.0, -100.0])
    assert env.applied_action == (0.5, -3.5)


@pytest.mark.parametrize("action", [2, -1, 1.0, "0", np.array([0, 1]), np.float32(0), None, [0]])
def test_bad_high_level_actions_raise_value_error(action) -> None:
    env = nearmiss.HighLevelEnv("merge")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="mode index"):
        env.step(action)
    env.step(0)


def test_accepted_high_level_action_forms() -> None:
    env = nearmiss.HighLevelEnv("merge")
    for action in (1, np.int64(1), np.int32(1), np.uint8(1), np.array(1), np.array([1]), True):
        env.reset(seed=0)
        env.step(action)


def test_step_after_the_end_needs_reset() -> None:
    env = nearmiss.LowLevelEnv("halting-car", setting="easy")
    drive(env, lambda o: np.array([0.0, 2.0], np.float32), 0)
    with pytest.raises(nearmiss.ResetNeeded, match="reset"):
        env.step([0.0, 0.0])
    env.reset()
    env.step([0.0, 0.0])
    fresh = nearmiss.HighLevelEnv("halting-car")
    with pytest.raises(nearmiss.ResetNeeded):
        fresh.step(0)
    assert issubclass(nearmiss.ResetNeeded, RuntimeError)


def test_rust_panics_become_python_exceptions() -> None:
    with pytest.raises(nearmiss.InternalError, match="deliberate panic"):
        nearmiss._nearmiss._panic_for_tests()
    assert issubclass(nearmiss.InternalError, RuntimeError)
    # The interpreter and the package keep working.
    env = nearmiss.LowLevelEnv("merge")
    env.reset(seed=0)
    env.step([0.0, 0.0])


def test_observation_is_a_fresh_float32_array() -> None:
    env = nearmiss.LowLevelEnv("cross-traffic")
    o1, _ = env.reset(seed=0)
    o2, *_ = env.step([0.0, 1.0])
    assert o1.dtype == np.float32 and o1.flags.c_contiguous and o1.flags.writeable
    assert not np.shares_memory(o1, o2)
    assert env.observation_space.contains(o1)


@pytest.fixture(scope="module")
def learned_modes(tmp_path_factory: pytest.TempPathFactory, nearmiss_bin: str) -> pathlib.Path:
    """A (briefly) trained branched low-level model for Halting Car, from `nearmiss train-il`."""
    import subprocess

    d = tmp_path_factory.mktemp("learned")
    for mode, seed in (("aggressive", 1), ("timid", 2)):
        subprocess.run(
            [
                nearmiss_bin,
                "collect",
                "--scenario",
                "halting-car",
                "--mode",
                mode,
                "--episodes",
                "40",
                "--seed",
                str(seed),
                "--out",
                str(d / f"{mode}.parquet"),
                "--quiet",
            ],
            check=True,
        )
    subprocess.run(
        [
            nearmiss_bin,
            "train-il",
            "--scenario",
            "halting-car",
            "--data",
            str(d / "aggressive.parquet"),
            "--data",
            str(d / "timid.parquet"),
            "--out",
            str(d / "model"),
            "--epochs",
            "2",
        ],
        check=True,
        capture_output=True,
    )
    return d / "model"


def test_high_level_env_with_learned_modes(learned_modes: pathlib.Path) -> None:
    env = gymnasium.make("nearmiss/HaltingCar-HighLevel-v0", low_level=str(learned_modes))
    check_env(env.unwrapped)
    a = rollout(env, 4, 40)
    assert same(a, rollout(env, 4, 40))
    experts = nearmiss.HighLevelEnv("halting-car")
    assert not same(a, rollout(experts, 4, 40)), "the learned modes drive differently"
    vec = gymnasium.make_vec(
        "nearmiss/HaltingCar-HighLevel-v0",
        num_envs=3,
        vectorization_mode="vector_entry_point",
        low_level=learned_modes,
    )
    vec.reset(seed=0)
    vec.step(np.array([0, 1, 0]))
    with pytest.raises(ValueError, match="model.json|no such|cannot"):
        nearmiss.HighLevelEnv("halting-car", low_level=learned_modes.parent / "missing")
    with pytest.raises(ValueError):
        nearmiss.HighLevelEnv("merge", low_level=learned_modes)  # trained for another scenario


def test_relative_components_have_bounds_too(tmp_path: pathlib.Path) -> None:
    src = nearmiss.Scenario("cross-traffic").source
    start = src.index("components = [")
    end = src.index("]", start) + 1
    components = [
        "ego.x",
        "ego.y",
        "ado.visible",
        "ado.dx",
        "ado.dy",
        "ado.dvx",
        "ado.dvy",
        "t",
        "ego.progress",
    ]
    src = src[:start] + "components = " + str(components).replace("'", '"') + src[end:]
    path = tmp_path / "relative.toml"
    path.write_text(src)
    env = gymnasium.make("nearmiss/Scenario-HighLevel-v0", scenario=path, render_mode="rgb_array")
    env = env.unwrapped
    assert env.observation_names[3:7] == ["ado.dx", "ado.dy", "ado.dvx", "ado.dvy"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        term = trunc = False
        while not (term or trunc):
            assert env.observation_space.contains(obs), obs
            obs, _, term, trunc, _ = env.step(seed % 2)
