#!/usr/bin/env bash
# The closed-loop imitation table: for each scenario, collect EPISODES demonstrations per mode,
# train the branched network and the plain IL baseline, and run 1,000 mixed-setting episodes of
# every expert, every learned mode and IL on the same seeds.
# Usage: scripts/imitation_study.sh OUT_DIR [EPISODES] [SCENARIO ...]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: imitation_study.sh OUT_DIR [EPISODES] [SCENARIO ...]}
episodes=${2:-10000}
shift $(( $# >= 2 ? 2 : 1 ))
scenarios=${*:-cross-traffic halting-car wrong-direction unprotected-turn merge}
bin=target/release/nearmiss
mkdir -p "$out"
for s in $scenarios; do
  d="$out/$s-$episodes"
  mkdir -p "$d"
  for m in aggressive timid; do
    $bin collect --scenario "$s" --mode "$m" --episodes "$episodes" --seed 1 --out "$d/$m.parquet" --quiet
  done
  /usr/bin/time -f "%e" -o "$d/coil.seconds" $bin train-il --scenario "$s" --data "$d/aggressive.parquet" --data "$d/timid.parquet" --out "$d/coil" --quiet > "$d/coil.log"
  /usr/bin/time -f "%e" -o "$d/il.seconds" $bin train-il --scenario "$s" --data "$d/aggressive.parquet" --data "$d/timid.parquet" --out "$d/il" --plain --quiet > "$d/il.log"
  for p in aggressive timid "mode:$d/coil:aggressive" "mode:$d/coil:timid" "il:$d/il"; do
    $bin run --scenario "$s" --policy "$p" --episodes 1000 --seed 0 --json
  done > "$d/eval.jsonl"
  rm -f "$d"/*.parquet
  echo "$s: done"
done
