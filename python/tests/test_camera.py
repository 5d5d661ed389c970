"""Camera scenarios: Dict observations (state vector and images) in the single, high-level and
vector environments, scenario files with cameras, Gymnasium's checker, stable-baselines3's
MultiInputPolicy."""

from __future__ import annotations

import time
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import nearmiss

STATE = ["ego.x", "ego.y", "ego.vx", "ego.vy"]
DETECTION = {"front": (84, 84, 1)}
MERGE = {"front": (84, 84, 3), "left-front": (84, 84, 3), "left": (84, 84, 3)}


def cameras_of(name: str) -> dict[str, tuple[int, int, int]]:
    return MERGE if name == "merge-camera" else DETECTION


def test_camera_variants_are_registered() -> None:
    assert nearmiss.CAMERA_SCENARIOS == tuple(f"{s}-camera" for s in nearmiss.SCENARIOS)
    assert nearmiss.env_id("cross-traffic-camera") == "nearmiss/CrossTrafficCamera-v0"
    assert nearmiss.env_id("merge-camera", True) == "nearmiss/MergeCamera-HighLevel-v0"
    for s in nearmiss.CAMERA_SCENARIOS:
        for hl in (False, True):
            spec = gymnasium.spec(nearmiss.env_id(s, hl))
            assert spec.kwargs == {"scenario": s} and spec.vector_entry_point is not None
    with pytest.raises(ValueError, match="cross-traffic-camera"):
        nearmiss.env_id("no-such-camera")


@pytest.mark.parametrize("name", nearmiss.CAMERA_SCENARIOS)
@pytest.mark.parametrize("high_level", [False, True])
def test_observation_is_a_dict_in_camera_order(name: str, high_level: bool) -> None:
    env = gymnasium.make(nearmiss.env_id(name, high_level))
    space = env.observation_space
    cams = cameras_of(name)
    assert isinstance(space, spaces.Dict)
    assert list(space.spaces) == ["state", *cams]
    assert env.unwrapped.camera_names == list(cams)
    assert env.unwrapped.observation_names == STATE
    assert space["state"].shape == (4,) and space["state"].dtype == np.float32
    for cam, shape in cams.items():
        box = space[cam]
        assert box.shape == shape and box.dtype == np.uint8
        assert (box.low == 0).all() and (box.high == 255).all()
    assert nearmiss.Scenario(name).cameras == [
        (cam, "rgb" if name == "merge-camera" else "detection", shape, "uint8")
        for cam, shape in cams.items()
    ]
    obs, _ = env.reset(seed=0)
    assert list(obs) == list(space.spaces)
    assert obs in space
    action = 0 if high_level else np.zeros(2, np.float32)
    obs, *_ = env.step(action)
    assert list(obs) == list(space.spaces) and obs in space
    for cam, shape in cams.items():
        assert obs[cam].shape == shape and obs[cam].dtype == np.uint8
        assert obs[cam].flags.c_contiguous


def test_scenarios_without_cameras_keep_the_box_observation() -> None:
    env = nearmiss.LowLevelEnv("cross-traffic")
    assert isinstance(env.observation_space, spaces.Box) and env.camera_names == []
    obs, _ = env.reset(seed=0)
    assert isinstance(obs, np.ndarray) and obs.dtype == np.float32
    vec = nearmiss.HighLevelVectorEnv(2, "merge")
    obs, _ = vec.reset(seed=0)
    assert isinstance(obs, np.ndarray) and obs.shape == (2, len(vec.observation_names))


@pytest.mark.parametrize(
    "env_id",
    [
        "nearmiss/CrossTrafficCamera-v0",
        "nearmiss/MergeCamera-v0",
        "nearmiss/CrossTrafficCamera-HighLevel-v0",
        "nearmiss/MergeCamera-HighLevel-v0",
    ],
)
def test_gymnasium_check_env_passes(env_id: str) -> None:
    kwargs = {} if "HighLevel" in env_id else {"normalize_actions": True}
    env = gymnasium.make(env_id, render_mode="rgb_array", **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def rollout(env: gymnasium.Env, seed: int, steps: int) -> list[dict[str, np.ndarray]]:
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        if isinstance(env.action_space, spaces.Discrete):
            a = int(rng.integers(env.action_space.n))
        else:  # straight on, at random throttle: far enough to see the other cars
            a = np.array([0.0, rng.uniform(0.0, 1.0)], np.float32)
        obs, _, term, trunc, _ = env.step(a)
        out.append(obs)
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("name", ["cross-traffic-camera", "merge-camera"])
def test_same_seed_same_images_and_images_change(name: str) -> None:
    a = rollout(nearmiss.LowLevelEnv(name, setting="difficult"), 4, 150)
    b = rollout(nearmiss.LowLevelEnv(name, setting="difficult"), 4, 150)
    assert len(a) == len(b) > 40
    for x, y in zip(a, b):
        assert list(x) == list(y)
        for k in x:
            assert x[k].tobytes() == y[k].tobytes(), k
    for cam in cameras_of(name):
        frames = np.stack([o[cam] for o in a])
        assert frames.any(), f"{cam}: something is seen during the episode"
        distinct = {f.tobytes() for f in frames}
        assert len(distinct) > 1, f"{cam}: the image changes as the episode runs"
    other = rollout(nearmiss.LowLevelEnv(name, setting="difficult"), 5, 150)
    assert any(
        x[c].tobytes() != y[c].tobytes() for x, y in zip(a, other) for c in cameras_of(name)
    )


def test_high_level_observation_is_the_low_level_one_after_the_mode() -> None:
    """A high-level step returns the low-level observation after the mode's last low-level
    step, images included: the ego has moved and the cameras see it."""
    hl = nearmiss.HighLevelEnv("merge-camera")
    obs, _ = hl.reset(seed=2)
    obs2, _, _, _, info = hl.step(1)
    assert info["low_level_steps"] == hl.decision_steps
    assert obs2["state"][1] != obs["state"][1]  # the ego moved
    assert any(obs2[c].tobytes() != obs[c].tobytes() for c in MERGE)


@pytest.mark.parametrize("high_level", [False, True])
def test_vector_env_matches_single_envs_images_included(high_level: bool) -> None:
    """Copy i of the vector env plays what a single env plays with (seed, episode i): same
    states and image bytes at every step, and the final observations of auto-reset episodes
    are the single env's last observations (dicts)."""
    name, n, seed = "halting-car-camera", 3, 7
    steps = 60 if high_level else 250
    vec = (nearmiss.HighLevelVectorEnv if high_level else nearmiss.LowLevelVectorEnv)(n, name)
    singles = [
        nearmiss.HighLevelEnv(name) if high_level else nearmiss.LowLevelEnv(name)
        for _ in range(n)
    ]
    episodes = list(range(n))
    vobs, _ = vec.reset(seed=seed)
    keys = ["state", *DETECTION]
    for i, env in enumerate(singles):
        obs, _ = env.reset(seed=seed, options={"episode": i})
        for k in keys:
            np.testing.assert_array_equal(vobs[k][i], obs[k])
    rng = np.random.default_rng(1)
    finished = 0
    for _ in range(steps):
        if high_level:
            actions = rng.integers(0, vec.single_action_space.n, size=n)
        else:
            sp = vec.single_action_space
            actions = rng.uniform(sp.low, sp.high, (n, 2)).astype(np.float32)
        vobs, vrew, vterm, vtrunc, vinfo = vec.step(actions)
        assert list(vobs) == keys
        for i, env in enumerate(singles):
            obs, rew, term, trunc, _ = env.step(actions[i])
            assert (vrew[i], vterm[i], vtrunc[i]) == (rew, term, trunc)
            if term or trunc:
                finished += 1
                final = vinfo["final_obs"][i]
                assert vinfo["_final_obs"][i] and isinstance(final, dict)
                assert list(final) == keys
                for k in keys:
                    assert final[k].dtype == obs[k].dtype
                    np.testing.assert_array_equal(final[k], obs[k])
                episodes[i] += n
                obs, _ = env.reset(options={"episode": episodes[i]})
            for k in keys:
                np.testing.assert_array_equal(vobs[k][i], obs[k])
    assert finished >= 1, "an episode ended and auto-reset during the test"


def vector_run(high_level: bool, threads: int, steps: int = 60, n: int = 8) -> list[np.ndarray]:
    cls = nearmiss.HighLevelVectorEnv if high_level else nearmiss.LowLevelVectorEnv
    vec = cls(n, "cross-traffic-camera", num_threads=threads)
    obs, _ = vec.reset(seed=11)
    out = [obs["state"], obs["front"]]
    vec.action_space.seed(3)
    for _ in range(steps // 4 if high_level else steps):
        obs, r, te, tr, info = vec.step(vec.action_space.sample())
        out += [obs["state"].copy(), obs["front"].copy(), r.copy(), te.copy(), tr.copy()]
        if "final_obs" in info:
            out += [f["front"] for f in info["final_obs"] if f is not None]
    return out


def test_vector_env_batches_images() -> None:
    n = 6
    vec = nearmiss.LowLevelVectorEnv(n, "merge-camera")
    assert isinstance(vec.single_observation_space, spaces.Dict)
    assert list(vec.observation_space.spaces) == ["state", *MERGE]
    obs, _ = vec.reset(seed=0)
    assert obs in vec.observation_space
    prev = None
    seen = []
    for _ in range(20):
        obs, *_ = vec.step(np.tile(np.array([0.0, 1.0], np.float32), (n, 1)))
        assert list(obs) == ["state", *MERGE]
        assert obs["state"].shape == (n, 4) and obs["state"].dtype == np.float32
        for cam, shape in MERGE.items():
            a = obs[cam]
            assert a.shape == (n, *shape) and a.dtype == np.uint8
            assert a.flags.c_contiguous and a.flags.owndata and a.flags.writeable
            if prev is not None:
                assert a is prev[cam], "the env's own buffers, refilled in place"
        prev = obs
        seen.append(obs["front"][0].copy())
    assert obs in vec.observation_space
    assert len({s.tobytes() for s in seen}) > 1, "the images change as the episode runs"
    # The copies play different episodes: their images differ.
    assert obs["front"][0].tobytes() != obs["front"][1].tobytes()


@pytest.mark.parametrize("high_level", [False, True])
def test_vector_images_are_deterministic_across_runs_and_thread_counts(high_level: bool) -> None:
    one = vector_run(high_level, 1)
    again, two = vector_run(high_level, 1), vector_run(high_level, 2)
    assert len(one) == len(again) == len(two)
    for a, b, c in zip(one, again, two):
        assert a.dtype == b.dtype == c.dtype
        assert a.tobytes() == b.tobytes() == c.tobytes()
    assert any(x.any() for x in one if x.dtype == np.uint8 and x.ndim == 4), "boxes were seen"


def test_vector_same_step_layout_matches_sync_vector_env() -> None:
    """With camera observations too, an auto-reset step's infos and observations have the
    layout Gymnasium's SyncVectorEnv (SAME_STEP) gives."""
    n = 3

    def make() -> gymnasium.Env:
        return nearmiss.HighLevelEnv("halting-car-camera", setting="easy")

    sync = gymnasium.vector.SyncVectorEnv([make] * n, autoreset_mode=AutoresetMode.SAME_STEP)
    native = nearmiss.HighLevelVectorEnv(n, "halting-car-camera", setting="easy")
    assert native.single_observation_space == sync.single_observation_space
    assert native.observation_space == sync.observation_space

    def until_done(envs):
        envs.reset(seed=0)
        for _ in range(200):
            out = envs.step(np.zeros(n, np.int64))
            if out[2].any() or out[3].any():
                return out
        raise AssertionError("no episode ended")

    s_obs, _, _, _, s_info = until_done(sync)
    v_obs, _, _, _, v_info = until_done(native)
    assert {k: (v.shape, v.dtype) for k, v in v_obs.items()} == {
        k: (v.shape, v.dtype) for k, v in s_obs.items()
    }
    assert set(v_info) == set(s_info)
    assert v_info["final_obs"].dtype == s_info["final_obs"].dtype == object
    # The two may end different copies first (their copies play different episodes): compare
    # the layout of a finished copy of each.
    vi = int(np.flatnonzero(v_info["_final_obs"])[0])
    si = int(np.flatnonzero(s_info["_final_obs"])[0])
    vf, sf = v_info["final_obs"][vi], s_info["final_obs"][si]
    assert {k: (v.shape, v.dtype) for k, v in vf.items()} == {
        k: (v.shape, v.dtype) for k, v in sf.items()
    }


CAMERA_FILE = """
base = "cross-traffic"
name = "cross-traffic-depth"

[observation]
components = ["ego.x", "ego.y", "ego.speed", "ado.visible"]

[[observation.cameras]]
name = "depth"
kind = "depth"
size = [32, 24]

[[observation.cameras]]
name = "rgb"
kind = "rgb"
fov_deg = 60.0
size = [40, 30]
"""


def test_a_scenario_file_with_cameras(tmp_path) -> None:
    path = tmp_path / "depth.toml"
    path.write_text(CAMERA_FILE)
    assert nearmiss.Scenario(str(path)).cameras == [
        ("depth", "depth", (24, 32, 1), "float32"),
        ("rgb", "rgb", (30, 40, 3), "uint8"),
    ]
    env = gymnasium.make("nearmiss/Scenario-v0", scenario=str(path), normalize_actions=True)
    space = env.observation_space
    assert list(space.spaces) == ["state", "depth", "rgb"]
    assert space["depth"] == spaces.Box(0.0, 1000.0, (24, 32, 1), np.float32)
    assert space["rgb"] == spaces.Box(0, 255, (30, 40, 3), np.uint8)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []
    obs, _ = env.reset(seed=0)
    assert obs in space and obs["depth"].dtype == np.float32
    assert 0 < obs["depth"].min() and obs["depth"].max() <= 1000.0
    hl = gymnasium.make("nearmiss/Scenario-HighLevel-v0", scenario=str(path))
    assert hl.observation_space == space
    obs, _ = hl.reset(seed=0)
    assert obs in space
    obs, *_ = hl.step(0)
    assert obs in space
    vec = gymnasium.make_vec(
        "nearmiss/Scenario-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        scenario=str(path),
        num_threads=1,
    )
    vobs, _ = vec.reset(seed=0)
    assert vobs["depth"].shape == (2, 24, 32, 1) and vobs["depth"].dtype == np.float32
    np.testing.assert_array_equal(vobs["depth"][0], env.reset(seed=0)[0]["depth"])
    vobs, *_ = vec.step(np.zeros((2, 2), np.float32))
    assert vobs in vec.observation_space


def test_camera_env_errors() -> None:
    env = nearmiss.LowLevelEnv("merge-camera")
    with pytest.raises(nearmiss.ResetNeeded):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape \\(2,\\)"):
        env.step(np.zeros(3, np.float32))
    env.step(np.zeros(2, np.float32))  # still usable
    vec = nearmiss.LowLevelVectorEnv(2, "cross-traffic-camera")
    with pytest.raises(nearmiss.ResetNeeded):
        vec.step(np.zeros((2, 2), np.float32))
    vec.reset(seed=0)
    for bad, msg in (
        (np.zeros((3, 2), np.float32), "shape \\(2, 2\\)"),
        (np.array([[0.0, np.nan], [0.0, 0.0]]), "environment 0.*NaN"),
    ):
        with pytest.raises(ValueError, match=msg):
            vec.step(bad)
    obs, *_ = vec.step(np.zeros((2, 2), np.float32))
    assert obs["front"].shape == (2, 84, 84, 1)
    hl = nearmiss.HighLevelVectorEnv(2, "merge-camera")
    hl.reset(seed=0)
    with pytest.raises(ValueError, match="environment 1 got mode 5"):
        hl.step(np.array([0, 5]))
    obs, *_ = hl.step(np.array([0, 1]))
    assert obs["left"].shape == (2, 84, 84, 3)


def test_vector_camera_throughput_is_printed() -> None:
    """Not a timed assertion: prints steps/s of the camera vector env (pytest -s shows it)."""
    n = 64
    vec = gymnasium.make_vec(
        "nearmiss/CrossTrafficCamera-v0", num_envs=n, vectorization_mode="vector_entry_point"
    )
    vec.reset(seed=0)
    vec.action_space.seed(0)
    batches = [vec.action_space.sample() for _ in range(7)]
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < 0.5:
        vec.step(batches[steps % 7])
        steps += 1
    rate = steps * n / (time.perf_counter() - t0)
    threads = vec.unwrapped.num_threads
    print(f"\nCrossTrafficCamera-v0, {n} copies, {threads} threads: {rate:,.0f} env steps/s")
    assert steps > 0


def test_sb3_multi_input_policy_learns_on_a_camera_env() -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    torch = pytest.importorskip("torch")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    torch.set_num_threads(1)
    env = nearmiss.LowLevelEnv("cross-traffic-camera", normalize_actions=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(env, warn=True)
    model = sb3.PPO(
        "MultiInputPolicy", env, n_steps=64, batch_size=64, n_epochs=2, seed=0, device="cpu"
    )
    assert "front" in model.policy.features_extractor.extractors
    model.learn(total_timesteps=256)
    assert model.num_timesteps >= 256
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)
