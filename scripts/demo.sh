#!/usr/bin/env bash
# The README's demo: render a scene and replay a trajectory. Usage: scripts/demo.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/demo}
mkdir -p "$out"
cargo build --release --quiet -p nearmiss-cli
bin=target/release/nearmiss

$bin render --out "$out/cross-traffic.png"
$bin render --out "$out/cross-traffic.svg"
$bin render --out "$out/cross-traffic.gif" --steps 60

# A left turn at 8 m/s: 3 s of steering 0.2 rad while holding speed (u = friction).
{ echo "steer,accel"; for _ in $(seq 30); do echo "0.2,0.06"; done; } > "$out/left-turn.csv"
$bin replay --init 20,20,1.5707963267948966,8 --controls "$out/left-turn.csv" > "$out/left-turn.out.csv"
echo "replayed $(($(wc -l < "$out/left-turn.out.csv") - 1)) rows; final state: $(tail -n 1 "$out/left-turn.out.csv")"
ls -l "$out"
