"""Hostile use of the Python package (issue 16): environments shared between threads, copied or
pickled, numeric arguments out of range, non-finite controls, and whose fault a NaN is."""

from __future__ import annotations

import copy
import hashlib
import json
import pathlib
import pickle
import subprocess
import threading

import gymnasium
import numpy as np
import pytest

import nearmiss
from nearmiss import sim


def _envs() -> list[object]:
    return [
        nearmiss.LowLevelEnv("halting-car"),
        nearmiss.HighLevelEnv("halting-car"),
        nearmiss.LowLevelVectorEnv(2, "halting-car"),
        nearmiss.HighLevelVectorEnv(2, "halting-car"),
        sim.World(0.1, 120, 120),
    ]


def test_a_vector_env_stepped_from_four_threads_says_it_is_not_thread_safe() -> None:
    env = nearmiss.LowLevelVectorEnv(512, "halting-car", num_threads=1)
    env.reset(seed=0)
    actions = np.zeros((512, 2), dtype=np.float32)
    errors: list[BaseException] = []
    start = threading.Barrier(4)

    def work() -> None:
        start.wait()
        for _ in range(100):
            try:
                env.step(actions)
            except BaseException as e:  # noqa: BLE001 - every error is inspected below
                errors.append(e)

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors, "four threads on one env never overlapped"
    for e in errors:
        assert isinstance(e, nearmiss.ConcurrentUseError), repr(e)
        assert isinstance(e, RuntimeError)
        assert "another thread" in str(e) and "one per thread" in str(e), str(e)
    # The env was never entered twice: it still steps.
    obs, *_ = env.step(actions)
    assert obs.shape == (512, 5)


def test_a_single_env_from_two_threads_says_so_too() -> None:
    env = nearmiss.HighLevelEnv("halting-car")
    errors: list[BaseException] = []

    def work() -> None:
        for _ in range(300):
            try:
                env.reset(seed=1)
                env.step(0)
            except BaseException as e:  # noqa: BLE001
                errors.append(e)

    threads = [threading.Thread(target=work) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(isinstance(e, nearmiss.ConcurrentUseError) for e in errors), errors[:3]


@pytest.mark.parametrize("index", range(5))
def test_pickling_and_copying_are_refused_with_a_reason(index: int) -> None:
    obj = _envs()[index]
    name = type(obj).__name__
    for what, do in [
        ("pickled", lambda: pickle.dumps(obj)),
        ("copied", lambda: copy.copy(obj)),
        ("deep-copied", lambda: copy.deepcopy(obj)),
    ]:
        with pytest.raises(TypeError, match=f"{name} cannot be {what}") as e:
            do()
        assert "state lives in native" in str(e.value) and "Make a new" in str(e.value)


def test_a_gymnasium_made_env_cannot_be_deep_copied_either() -> None:
    env = gymnasium.make(nearmiss.env_id("halting-car"))
    with pytest.raises(TypeError, match="cannot be deep-copied"):
        copy.deepcopy(env)


@pytest.mark.parametrize(
    "make, argument, range_text",
    [
        (lambda: nearmiss.HighLevelEnv("halting-car", decision_steps=10**12), "decision_steps",
         "[1, 1000000]"),
        (lambda: nearmiss.HighLevelEnv("halting-car", decision_steps=0), "decision_steps",
         "[1, 1000000]"),
        (lambda: nearmiss.HighLevelVectorEnv(2, "halting-car", decision_steps=10**12),
         "decision_steps", "[1, 1000000]"),
        (lambda: nearmiss.LowLevelVectorEnv(2, "halting-car", num_threads=-1), "num_threads",
         "[1, 1024]"),
        (lambda: nearmiss.LowLevelVectorEnv(2, "halting-car", num_threads=10**30),
         "num_threads", "[1, 1024]"),
        (lambda: nearmiss.HighLevelVectorEnv(2, "halting-car", num_threads=-1), "num_threads",
         "[1, 1024]"),
        (lambda: nearmiss.LowLevelVectorEnv(10**12, "halting-car"), "num_envs",
         "[1, 65536]"),
        (lambda: nearmiss.HighLevelVectorEnv(-3, "halting-car"), "num_envs", "[1, 65536]"),
        (lambda: nearmiss.LowLevelEnv("halting-car", render_ppm=1e9), "render_ppm",
         "(0, 64.0]"),
        (lambda: nearmiss.LowLevelVectorEnv(2, "halting-car", render_ppm=-1), "render_ppm",
         "(0, 64.0]"),
        (lambda: nearmiss.LowLevelVectorEnv(2, "halting-car").episode(-1), "i", "[0, 1]"),
        (lambda: nearmiss.LowLevelVectorEnv(2, "halting-car").episode(10**30), "i", "[0, 1]"),
        (lambda: sim.World(0.1, 120, 120, ppm=1e9), "ppm", "(0, 64.0]"),
        (lambda: sim.World(0.1, 120, 120).render(ppm=1e6), "ppm", "(0, 64.0]"),
        (lambda: sim.World(0.1, 10_000, 10_000, ppm=8), "ppm 8.0 draws", "pixels"),
    ],
)
def test_numeric_arguments_out_of_range_are_value_errors(
    make: object, argument: str, range_text: str
) -> None:
    with pytest.raises(ValueError) as e:
        make()  # type: ignore[operator]
    assert argument in str(e.value) and range_text in str(e.value), str(e.value)


@pytest.mark.parametrize("control", [(np.inf, 0.0), (0.0, -np.inf), (np.nan, 0.0)])
def test_non_finite_controls_are_refused_and_leave_the_state_finite(
    control: tuple[float, float],
) -> None:
    w = sim.World(0.1, 120, 120)
    car = sim.Car(sim.Point(20, 20), 0.0)
    w.add(car)
    with pytest.raises(ValueError, match="finite"):
        car.set_control(*control)
    w.tick()
    assert np.isfinite([car.center.x, car.center.y, car.heading, car.speed]).all()


def _poison_weights(model: pathlib.Path) -> None:
    """Rewrites a low-level model's weights so that every branch outputs NaN from finite
    weights (1e30 hidden activations times ±3e38 output weights give inf − inf): weights the
    loader cannot refuse as non-finite, so that the NaN is the mode's own."""
    path = model / "model.safetensors"
    raw = bytearray(path.read_bytes())
    n = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8 : 8 + n])
    for name, t in header.items():
        if name == "__metadata__":
            continue
        lo, hi = (8 + n + o for o in t["data_offsets"])
        values = np.frombuffer(bytes(raw[lo:hi]), dtype="<f4").reshape(t["shape"]).copy()
        if name == "trunk.bias":
            values[:] = 1e30
        elif name == "trunk.weight" or name.endswith("hidden.bias") or name.endswith(
            "output.bias"
        ):
            values[:] = 0.0
        elif name.endswith("hidden.weight"):
            values[:] = 1.0
        elif name.endswith("output.weight"):
            values[:] = 3e38
            values[1::2] = -3e38
        raw[lo:hi] = values.astype("<f4").tobytes()
    path.write_bytes(bytes(raw))
    # The card names its weights' SHA-256: name the poisoned ones.
    card_path = model / "model.json"
    card = json.loads(card_path.read_text())
    card["weights_sha256"] = hashlib.sha256(bytes(raw)).hexdigest()
    card_path.write_text(json.dumps(card))


def test_a_modes_own_nan_is_not_blamed_on_the_callers_action(
    nearmiss_bin: str, tmp_path: pathlib.Path
) -> None:
    for mode in ("aggressive", "timid"):
        subprocess.run(
            [nearmiss_bin, "collect", "--scenario", "halting-car", "--mode", mode,
             "--episodes", "12", "--out", str(tmp_path / f"{mode}.parquet"), "--quiet"],
            check=True,
        )
    model = tmp_path / "coil"
    subprocess.run(
        [nearmiss_bin, "train-il", "--scenario", "halting-car",
         "--data", str(tmp_path / "aggressive.parquet"),
         "--data", str(tmp_path / "timid.parquet"), "--out", str(model), "--epochs", "1",
         "--samples-per-epoch", "256", "--trunk-hidden", "8", "--branch-hidden", "8",
         "--quiet"],
        check=True,
    )
    _poison_weights(model)
    env = nearmiss.HighLevelEnv("halting-car", low_level=model)
    env.reset(seed=0)
    with pytest.raises(nearmiss.InternalError) as e:
        env.step(0)
    assert not isinstance(e.value, ValueError)
    assert "not of your action" in str(e.value), str(e.value)
    # The env asks for a reset instead of stepping on from a broken state.
    with pytest.raises(nearmiss.ResetNeeded):
        env.step(0)
    venv = nearmiss.HighLevelVectorEnv(2, "halting-car", low_level=model)
    venv.reset(seed=0)
    with pytest.raises(nearmiss.InternalError, match="not of your action"):
        venv.step(np.array([0, 1]))
