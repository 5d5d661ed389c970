"""The native vector environments: Gymnasium's vector API, same-step auto-reset, and the same
trajectories as N single environments."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import nearmiss

N = 5


@pytest.mark.parametrize("high_level", [False, True])
def test_make_vec_returns_the_native_vector_env(scenario_name: str, high_level: bool) -> None:
    env_id = nearmiss.env_id(scenario_name, high_level)
    envs = gymnasium.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point")
    cls = nearmiss.HighLevelVectorEnv if high_level else nearmiss.LowLevelVectorEnv
    assert isinstance(envs.unwrapped, cls)
    assert envs.num_envs == N
    assert envs.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    single = gymnasium.make(env_id)
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    obs, infos = envs.reset(seed=0)
    assert obs.shape == (N,) + single.observation_space.shape
    assert obs in envs.observation_space
    envs.action_space.seed(0)
    obs, rewards, terms, truncs, infos = envs.step(envs.action_space.sample())
    assert obs.dtype == np.float32 and rewards.dtype == np.float64
    assert terms.dtype == np.bool_ and truncs.dtype == np.bool_
    assert set(nearmiss.INFO_KEYS) <= set(infos)
    assert all(infos[f"_{k}"].all() for k in nearmiss.INFO_KEYS)
    envs.close()
    # The default vectorization mode for these ids is the native one too.
    assert isinstance(gymnasium.make_vec(env_id, num_envs=2).unwrapped, cls)


def test_make_vec_with_a_scenario_file_and_kwargs(tmp_path) -> None:
    path = tmp_path / "m.toml"
    path.write_text(nearmiss.Scenario("merge").source)
    envs = gymnasium.make_vec(
        "nearmiss/Scenario-HighLevel-v0",
        num_envs=3,
        vectorization_mode="vector_entry_point",
        scenario=str(path),
        setting="difficult",
        num_threads=1,
        decision_steps=2,
    )
    assert envs.unwrapped.decision_steps == 2 and envs.unwrapped.num_threads == 1
    _, infos = envs.reset(seed=1)
    assert list(infos["setting"]) == ["difficult"] * 3


def single_env(high_level: bool, scenario: str) -> gymnasium.Env:
    return nearmiss.HighLevelEnv(scenario) if high_level else nearmiss.LowLevelEnv(scenario)


def vector_env(high_level: bool, scenario: str, n: int, **kw) -> gymnasium.vector.VectorEnv:
    cls = nearmiss.HighLevelVectorEnv if high_level else nearmiss.LowLevelVectorEnv
    return cls(n, scenario, **kw)


@pytest.mark.parametrize("high_level", [False, True])
def test_vector_env_matches_n_single_envs(scenario_name: str, high_level: bool) -> None:
    """Copy i of a vector env reset with seed s plays episodes i, i + N, … of s: exactly what
    N single envs reset with (seed=s, episode=i) and then episode += N produce."""
    seed, steps = 17, 250 if high_level else 600
    vec = vector_env(high_level, scenario_name, N)
    singles = [single_env(high_level, scenario_name) for _ in range(N)]
    episodes = list(range(N))
    vobs, vinfo = vec.reset(seed=seed)
    for i, env in enumerate(singles):
        obs, info = env.reset(seed=seed, options={"episode": i})
        np.testing.assert_array_equal(vobs[i], obs)
        for k in nearmiss.INFO_KEYS:
            assert vinfo[k][i] == info[k], k
    rng = np.random.default_rng(0)
    finished = 0
    for _ in range(steps):
        if high_level:
            actions = rng.integers(0, vec.single_action_space.n, size=N)
        else:
            actions = rng.uniform(vec.single_action_space.low, vec.single_action_space.high, (N, 2))
        vobs, vrew, vterm, vtrunc, vinfo = vec.step(actions)
        for i, env in enumerate(singles):
            obs, rew, term, trunc, info = env.step(actions[i])
            assert (vrew[i], vterm[i], vtrunc[i]) == (rew, term, trunc)
            if term or trunc:
                finished += 1
                assert vinfo["_final_obs"][i] and vinfo["_final_info"][i]
                np.testing.assert_array_equal(vinfo["final_obs"][i], obs)
                final = vinfo["final_info"]
                for k in info:
                    assert final[f"_{k}"][i] and final[k][i] == info[k], k
                episodes[i] += N
                obs, info = env.reset(options={"episode": episodes[i]})
                assert vec.episode(i) == episodes[i]
            else:
                assert "final_obs" not in vinfo or not vinfo["_final_obs"][i]
                assert "final_info" not in vinfo or not vinfo["final_info"]["_collision"][i]
            np.testing.assert_array_equal(vobs[i], obs)
            for k in info:
                assert vinfo[k][i] == info[k], k
    assert finished >= N, "episodes ended and auto-reset during the test"


@pytest.mark.parametrize("high_level", [False, True])
def test_results_do_not_depend_on_the_thread_count(high_level: bool) -> None:
    def run(threads: int) -> list[np.ndarray]:
        vec = vector_env(high_level, "unprotected-turn", 64, num_threads=threads)
        out = [vec.reset(seed=3)[0].copy()]
        vec.action_space.seed(5)
        for _ in range(100):
            o, r, te, tr, _ = vec.step(vec.action_space.sample())
            out += [o.copy(), r.copy(), te.copy(), tr.copy()]
        return out

    for a, b in zip(run(1), run(2)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("high_level", [False, True])
def test_no_more_threads_than_copies(high_level: bool) -> None:
    """A helper thread without a copy to step would only spin: the env keeps one per copy."""
    many = vector_env(high_level, "halting-car", 2, num_threads=4)
    assert many.num_threads == 2
    one = vector_env(high_level, "halting-car", 2, num_threads=1)
    assert one.num_threads == 1
    for vec in (many, one):
        vec.reset(seed=4)
        vec.action_space.seed(2)
    for _ in range(50):
        a = many.action_space.sample()
        for x, y in zip(many.step(a)[:4], one.step(a)[:4]):
            np.testing.assert_array_equal(x, y)


def test_actions_in_any_memory_layout_step_the_same() -> None:
    """C-contiguous actions are read as pairs; strided, Fortran-ordered and float64 ones take
    the general path: the same trajectories."""
    rng = np.random.default_rng(1)
    low = nearmiss.LowLevelEnv("cross-traffic").action_space
    batches = [rng.uniform(low.low, low.high, (N, 2)).astype(np.float32) for _ in range(60)]
    layouts = {
        "contiguous": lambda a: a,
        "fortran": np.asfortranarray,
        "strided": lambda a: np.repeat(a, 2, axis=0)[::2],
        "float64": lambda a: a.astype(np.float64),
        "columns of a wider array": lambda a: np.concatenate([a, a], axis=1)[:, :2],
    }
    runs = {}
    for name, layout in layouts.items():
        vec = nearmiss.LowLevelVectorEnv(N, "cross-traffic")
        out = [vec.reset(seed=8)[0].copy()]
        for b in batches:
            a = layout(b)
            assert name == "contiguous" or name == "float64" or not a.flags.c_contiguous
            o, r, *_ = vec.step(a)
            out += [o.copy(), r.copy()]
        runs[name] = out
    for name, out in runs.items():
        for a, b in zip(runs["contiguous"], out):
            np.testing.assert_array_equal(a, b, err_msg=name)


def test_same_step_layout_matches_gymnasiums_sync_vector_env() -> None:
    """The infos of an auto-reset step have the keys, masks and kinds that Gymnasium's own
    SyncVectorEnv in SAME_STEP mode produces from the single env."""
    n = 4
    sync = gymnasium.vector.SyncVectorEnv(
        [lambda: nearmiss.LowLevelEnv("halting-car", setting="easy") for _ in range(n)],
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    native = nearmiss.LowLevelVectorEnv(n, "halting-car", setting="easy")

    def until_done(envs):
        envs.reset(seed=0)
        while True:
            out = envs.step(np.tile(np.array([0.0, 2.0], np.float32), (n, 1)))
            if out[2].any() or out[3].any():
                return out

    s_obs, s_rew, _, _, s_info = until_done(sync)
    v_obs, v_rew, _, _, v_info = until_done(native)

    def layout(d: dict) -> dict:
        return {
            k: (
                layout(v)
                if isinstance(v, dict)
                else (type(v).__name__, getattr(v, "dtype", None).kind, v.shape)
            )
            for k, v in d.items()
        }

    assert layout(v_info) == layout(s_info)
    assert v_obs.shape == s_obs.shape and v_obs.dtype == s_obs.dtype
    assert v_rew.dtype == s_rew.dtype


def _flatten(v, prefix=""):
    """An info dict (or array) as a flat {key: copied value} dict, for comparing steps."""
    if isinstance(v, dict):
        out = {}
        for k, x in v.items():
            out.update(_flatten(x, f"{prefix}/{k}"))
        return out
    if isinstance(v, np.ndarray) and v.dtype == object:
        return {
            f"{prefix}[{i}]": (None if x is None else np.array(x, copy=True))
            for i, x in enumerate(v)
        }
    return {prefix: np.array(v, copy=True)}


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if a[k] is None or b[k] is None:
            assert a[k] is None and b[k] is None, k
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.parametrize("high_level", [False, True])
def test_zero_copy_buffers_are_reused_and_hold_what_copy_true_returns(high_level: bool) -> None:
    """By default a step returns the env's own arrays, refilled in place (the same objects at
    every step); with copy=True it returns fresh arrays. Both give the same numbers. A reset
    returns fresh arrays either way."""
    n = 16
    shared = vector_env(high_level, "halting-car", n)
    fresh = vector_env(high_level, "halting-car", n, copy=True)
    a_obs, a_info = shared.reset(seed=8)
    b_obs, b_info = fresh.reset(seed=8)
    np.testing.assert_array_equal(a_obs, b_obs)
    assert shared.reset(seed=8)[0] is not a_obs
    _assert_same(_flatten(a_info), _flatten(b_info))
    shared.action_space.seed(1)
    ends = 0
    first = None
    for _ in range(120 if high_level else 300):
        actions = shared.action_space.sample()
        a = shared.step(actions)
        b = fresh.step(actions)
        if first is None:
            first = a
        # The same arrays every step (in a new infos dict), fresh ones with copy=True.
        for x, y in zip(a[:4], first[:4]):
            assert x is y
        assert (a[4] is not first[4]) == (a is not first)
        assert a[4]["collision"] is first[4]["collision"]
        assert b[0] is not a[0] and b[0].base is None
        for x, y in zip(a[:4], b[:4]):
            np.testing.assert_array_equal(x, y)
        _assert_same(_flatten(a[4]), _flatten(b[4]))
        if "final_obs" in a[4]:
            ends += int(a[4]["_final_obs"].sum())
        else:
            assert "final_info" not in a[4] and "_final_obs" not in a[4]
    assert ends > n, "episodes ended (and the final keys came and went) during the test"


def test_a_zero_copy_step_allocates_no_arrays() -> None:
    """tracemalloc sees numpy's data allocations: a step that ends no episode allocates
    nothing of the size of the outputs with the default buffers, and a copy with copy=True."""
    import tracemalloc

    n = 512

    def peak_growth(env) -> int:
        env.reset(seed=0)
        actions = np.zeros((n, 2), np.float32)
        env.step(actions)
        tracemalloc.start()
        try:
            base = tracemalloc.get_traced_memory()[0]
            tracemalloc.reset_peak()
            for _ in range(5):  # the first steps of an episode: nothing ends
                out = env.step(actions)
                assert not (out[2].any() or out[3].any())
                del out
            return tracemalloc.get_traced_memory()[1] - base
        finally:
            tracemalloc.stop()

    obs_bytes = n * nearmiss.LowLevelVectorEnv(1, "merge").single_observation_space.shape[0] * 4
    assert peak_growth(nearmiss.LowLevelVectorEnv(n, "merge")) < obs_bytes // 4
    assert peak_growth(nearmiss.LowLevelVectorEnv(n, "merge", copy=True)) >= obs_bytes


@pytest.mark.parametrize("high_level", [False, True])
def test_the_buffers_that_threads_fill_start_on_a_cache_line(high_level: bool) -> None:
    """Each stepping thread writes its own chunk of 64 copies: with every per-copy output
    starting on a 64-byte line, no line is written by two threads."""
    n = 1000
    env = (
        nearmiss.HighLevelVectorEnv(n, "halting-car")
        if high_level
        else nearmiss.LowLevelVectorEnv(n, "halting-car")
    )
    env.reset(seed=0)
    space = env.action_space
    obs, rewards, terms, truncs, infos = env.step(np.zeros(space.shape, space.dtype))
    keys = ("collision", "destination", "off_map", "ado_visible", "t", "episode_index")
    arrays = [obs, rewards, terms, truncs] + [infos[k] for k in keys]
    for a in arrays:
        assert a.shape[0] == n and a.flags.c_contiguous and a.flags.writeable
        assert a.ctypes.data % 64 == 0, a.dtype


def test_record_episode_statistics_wrapper_works() -> None:
    envs = gymnasium.wrappers.vector.RecordEpisodeStatistics(
        nearmiss.HighLevelVectorEnv(8, "halting-car")
    )
    envs.reset(seed=0)
    returns = []
    for _ in range(100):
        _, _, _, _, infos = envs.step(np.ones(8, np.int64))
        if "episode" in infos and isinstance(infos["episode"], dict):
            returns += list(infos["episode"]["r"][infos["_episode"]])
    assert returns and all(np.isfinite(returns))


def test_vector_errors() -> None:
    vec = nearmiss.LowLevelVectorEnv(3, "merge")
    with pytest.raises(nearmiss.ResetNeeded):
        vec.step(np.zeros((3, 2), np.float32))
    vec.reset(seed=0)
    for bad, msg in (
        (np.zeros((2, 2), np.float32), "shape \\(3, 2\\)"),
        (np.zeros((3,), np.float32), "shape \\(3, 2\\)"),
        (np.zeros((3, 2), np.int64), "float"),
        (np.array([[0.0, 0.0], [np.nan, 0.0], [0.0, 0.0]]), "environment 1.*NaN"),
        ("abc", "shape \\(3, 2\\)"),
    ):
        with pytest.raises(ValueError, match=msg):
            vec.step(bad)
    vec.step(np.zeros((3, 2), np.float32))  # still usable
    vec.step([[0.0, 0.0]] * 3)  # lists are accepted
    hl = nearmiss.HighLevelVectorEnv(3, "merge")
    hl.reset(seed=0)
    for bad, msg in (
        (np.array([0, 1, 2]), "environment 2 got mode 2"),
        (np.array([0, -1, 0]), "mode -1"),
        (np.zeros(3, np.float32), "integer array"),
        (np.zeros(4, np.int64), "shape \\(3,\\)"),
    ):
        with pytest.raises(ValueError, match=msg):
            hl.step(bad)
    hl.step(np.array([0, 1, 1], np.int32))
    with pytest.raises(ValueError, match="one integer seed"):
        vec.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="num_envs"):
        nearmiss.LowLevelVectorEnv(0, "merge")
    with pytest.raises(ValueError, match="SAME_STEP"):
        nearmiss.LowLevelVectorEnv(2, "merge", autoreset_mode=AutoresetMode.NEXT_STEP)
    with pytest.raises(ValueError, match="num_threads"):
        nearmiss.LowLevelVectorEnv(2, "merge", num_threads=0)


def test_seedless_reset_draws_a_new_master_seed() -> None:
    vec = nearmiss.LowLevelVectorEnv(4, "cross-traffic")
    a, _ = vec.reset(seed=2)
    m = vec.master_seed
    b, _ = vec.reset()
    assert vec.master_seed != m
    again = nearmiss.LowLevelVectorEnv(4, "cross-traffic")
    again.reset(seed=2)
    c, _ = again.reset()
    np.testing.assert_array_equal(b, c)
    assert not np.array_equal(a, b)


def test_vector_render() -> None:
    vec = nearmiss.LowLevelVectorEnv(2, "merge", render_mode="rgb_array", render_ppm=2)
    vec.reset(seed=0)
    frames = vec.render()
    assert len(frames) == 2 and frames[0].shape == (400, 80, 3) and frames[0].dtype == np.uint8
    assert nearmiss.LowLevelVectorEnv(2, "merge").render() is None


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="needs os.fork")
def test_a_vector_env_still_steps_in_a_forked_child() -> None:
    # The helper threads that step part of the copies are not copied by fork; the child must
    # step on its own thread rather than wait for them.
    import os
    import time

    env = nearmiss.LowLevelVectorEnv(64, "halting-car", num_threads=2)
    env.reset(seed=0)
    actions = np.zeros((64, 2), np.float32)
    parent_obs, *_ = env.step(actions)
    parent_obs = parent_obs.copy()
    pid = os.fork()
    if pid == 0:  # the child: step, compare with a fresh env on one thread, report by exit code
        try:
            obs, *_ = env.step(actions)
            ref = nearmiss.LowLevelVectorEnv(64, "halting-car", num_threads=1)
            ref.reset(seed=0)
            ref.step(actions)
            want, *_ = ref.step(actions)
            os._exit(0 if np.array_equal(obs, want) else 3)
        except BaseException:  # noqa: BLE001
            os._exit(4)
    deadline = time.monotonic() + 60
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > deadline:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            pytest.fail("the forked child hung stepping the vector env")
        time.sleep(0.05)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, status
    # The parent's env is unaffected.
    obs, *_ = env.step(actions)
    assert obs.shape == parent_obs.shape
