#!/usr/bin/env bash
# The project's test command (the README names it): formatting, lints, the Rust test suite,
# and the cross-check of the dynamics against CARLO's equations evaluated with numpy.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== toolchain"
cargo --version
rustup component add rustfmt clippy >/dev/null 2>&1 || true

echo "== python dependencies"
python3 -m pip install --quiet --disable-pip-version-check -r tests/requirements.txt

echo "== cargo fmt --check"
cargo fmt --all -- --check

echo "== cargo clippy"
cargo clippy --workspace --all-targets --release -- -D warnings

echo "== cargo test"
cargo test --workspace --release

echo "== CARLO cross-check (numpy reference, 1e-9)"
python3 tests/carlo_reference/carlo_reference.py --nearmiss target/release/nearmiss

echo "== CLI smoke: the README's demo"
NEARMISS_BIN=target/release/nearmiss bash scripts/demo.sh "$(mktemp -d)"

echo "== Python package (python/): venv, pip install ./python, pytest"
# A virtual environment CI may keep between runs (NEARMISS_VENV overrides where); it is rebuilt
# if it does not work. `pip install ./python` builds the extension with maturin in this
# workspace's target/, reusing what `cargo test` compiled above.
make_venv() {  # make_venv DIR VARIABLE: a working venv in DIR (rebuilt if it does not work)
    if ! "$1/bin/python" -c 'import sys; assert sys.version_info >= (3, 10)' 2>/dev/null; then
        if [ -e "$1" ] && [ ! -f "$1/pyvenv.cfg" ]; then
            echo "$1 exists and is not a virtual environment; set $2 elsewhere" >&2
            exit 1
        fi
        rm -rf "$1"
        python3 -m venv "$1"
    fi
}
venv="${NEARMISS_VENV:-$HOME/.cache/nearmiss-venv}"
make_venv "$venv" NEARMISS_VENV
pip=("$venv/bin/python" -m pip --disable-pip-version-check)
time "${pip[@]}" install --quiet -r python/requirements-test.txt
time "${pip[@]}" install --quiet --force-reinstall --no-deps ./python
NEARMISS_BIN=target/release/nearmiss "$venv/bin/pytest" -q python/tests
# The type stubs of the extension (python/nearmiss/_nearmiss.pyi) against the built module, and
# the pure-Python package against them (run outside python/ so the installed package is imported).
(cd /tmp && "$venv/bin/python" -m mypy.stubtest nearmiss._nearmiss)
"$venv/bin/python" -m mypy --check-untyped-defs --warn-unused-ignores python/nearmiss
"$venv/bin/python" python/bench.py --seconds 0.2 >/dev/null  # the benchmark script runs

echo "== RLlib and Ray: a second venv with ray[rllib] and the gymnasium it pins (older than the first venv's)"
rllib_venv="${NEARMISS_RLLIB_VENV:-$HOME/.cache/nearmiss-venv-rllib}"
make_venv "$rllib_venv" NEARMISS_RLLIB_VENV
rpip=("$rllib_venv/bin/python" -m pip --disable-pip-version-check)
time "${rpip[@]}" install --quiet -r python/requirements-rllib.txt
time "${rpip[@]}" install --quiet --force-reinstall --no-deps ./python
gym_version='import gymnasium; print(gymnasium.__version__)'
echo "gymnasium $("$rllib_venv/bin/python" -c "$gym_version") here, $("$venv/bin/python" -c "$gym_version") in the main venv"
# The RLlib example and the Ray sweep on a local Ray instance, and the rest of the suite again
# under this gymnasium (but stable-baselines3's tests: it is not installed here).
RAY_USAGE_STATS_ENABLED=0 NEARMISS_BIN=target/release/nearmiss "$rllib_venv/bin/pytest" -q \
    python/tests --ignore=python/tests/test_sb3.py

echo "== Python wheel: one abi3 wheel, installed into a fresh venv without a Rust toolchain"
NEARMISS_PYTHON="$venv/bin/python" bash python/check_wheel.sh

echo "== nearmiss serve in a real browser (Debian chromium + chromium-driver, WebDriver)"
if ! command -v chromium >/dev/null 2>&1 || ! command -v chromedriver >/dev/null 2>&1; then
    as_root=()
    [ "$(id -u)" -eq 0 ] || as_root=(sudo)
    "${as_root[@]}" apt-get update -qq
    DEBIAN_FRONTEND=noninteractive "${as_root[@]}" apt-get install -y -qq chromium chromium-driver >/dev/null
fi
"${pip[@]}" install --quiet -r tests/browser/requirements.txt
NEARMISS_BIN=target/release/nearmiss "$venv/bin/pytest" -q tests/browser
