#!/usr/bin/env bash
# Builds the release wheel with maturin and checks that it is one abi3 wheel (cp310-abi3) that
# installs and works in a fresh virtual environment where no Rust toolchain is reachable: PATH
# is only the venv's bin, /usr/bin and /bin, and pip may build nothing (--only-binary :all:;
# numpy and gymnasium come from PyPI as wheels). Run by scripts/test.sh; by hand:
#   NEARMISS_PYTHON=~/.cache/nearmiss-venv/bin/python bash python/check_wheel.sh
# NEARMISS_PYTHON is an interpreter with maturin installed (python/requirements-test.txt).
set -euo pipefail
cd "$(dirname "$0")"
python="${NEARMISS_PYTHON:-python3}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

"$python" -m maturin build --release --quiet --out "$work/wheels"
shopt -s nullglob
wheels=("$work"/wheels/*.whl)
if [ "${#wheels[@]}" -ne 1 ] || [[ "$(basename "${wheels[0]}")" != nearmiss-*-cp310-abi3-*.whl ]]; then
    echo "expected one nearmiss-*-cp310-abi3-*.whl, got: ${wheels[*]:-nothing}" >&2
    exit 1
fi
wheel="${wheels[0]}"
echo "built $(basename "$wheel")"

# The fresh venv, from the base interpreter behind $python (not a venv of a venv).
base="$("$python" -c 'import sys; print(sys._base_executable)')"
"$base" -m venv "$work/venv"
bare=(env -u CARGO -u RUSTC -u CARGO_HOME -u RUSTUP_HOME PATH="$work/venv/bin:/usr/bin:/bin")
if "${bare[@]}" sh -c 'command -v cargo || command -v rustc' >/dev/null; then
    echo "cargo or rustc is still on the stripped PATH (/usr/bin:/bin): the check would not be bare" >&2
    exit 1
fi
"${bare[@]}" "$work/venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    --only-binary :all: "$wheel"
cd "$work"  # away from python/nearmiss, so that the installed package is the one imported
"${bare[@]}" "$work/venv/bin/python" - <<'PY'
import pathlib

import gymnasium
import numpy as np

import nearmiss

native = pathlib.Path(nearmiss._nearmiss.__file__)
assert native.name.endswith(".abi3.so"), native
package = native.parent
assert (package / "py.typed").exists() and (package / "_nearmiss.pyi").exists(), package
env = gymnasium.make("nearmiss/CrossTraffic-v0")
obs, info = env.reset(seed=0)
obs, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
assert obs.dtype == np.float32 and np.isfinite(reward), (obs, reward)
print(f"nearmiss {nearmiss.__version__} from {package}: one step, reward {reward:.3f}")
PY
