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
