#!/usr/bin/env bash
# The README's demo: the simulator (render, replay) and the scenarios (run, render, collect).
# Usage: scripts/demo.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/demo}
mkdir -p "$out"
# NEARMISS_BIN: an already built binary (the test script passes the one `cargo test` built).
bin=${NEARMISS_BIN:-}
if [ -z "$bin" ]; then
  cargo build --release --quiet -p nearmiss-cli
  bin=target/release/nearmiss
fi

# The simulator: the demo intersection as PNG and SVG, and a replayed left turn.
$bin render --out "$out/intersection.png"
$bin render --out "$out/intersection.svg"
{ echo "steer,accel"; for _ in $(seq 30); do echo "0.2,0.06"; done; } > "$out/left-turn.csv"
$bin replay --init 20,20,1.5707963267948966,8 --controls "$out/left-turn.csv" > "$out/left-turn.out.csv"
echo "replayed $(($(wc -l < "$out/left-turn.out.csv") - 2)) ticks; final state: $(tail -n 1 "$out/left-turn.out.csv")"

# The scenarios: list them, compare the experts, draw an episode, collect demonstrations.
$bin scenarios
for policy in aggressive timid hand-switch; do
  $bin run --scenario unprotected-turn --policy "$policy" --episodes 1000 --seed 0
done
$bin render --scenario unprotected-turn --setting difficult --policy timid --steps 400 --ppm 4 --out "$out/unprotected-turn.gif"
$bin collect --scenario halting-car --mode aggressive --episodes 1000 --seed 0 --out "$out/halting-car-aggressive.parquet"
ls -l "$out"
