#!/usr/bin/env bash
# The closed-loop imitation table: for each scenario, collect EPISODES demonstrations per mode,
# train the branched network and the plain IL baseline, and run 1,000 mixed-setting episodes of
# every expert, every learned mode and IL on the same seeds.
# With DAGGER_ROUNDS=N (default 0), the branched network then goes through N DAgger rounds: each
# learned mode drives EPISODES episodes (seed 1 + round) while its expert labels them
# (`collect --driver`), and the network is retrained on all the data so far (the plain IL
# baseline stays the paper's: trained once on the expert demonstrations).
# With DART_NOISE=SD, the branched network is also trained on EPISODES more episodes per mode
# in which the mode's expert drives with steering errors of standard deviation SD radians while
# the clean expert labels every state (`collect --driver noisy:SD:MODE`, seed 11: noise
# injection, Laskey et al. 2017), so that the demonstrations show how the expert corrects the
# small lateral errors a learned mode makes (the plain IL baseline stays the paper's).
# Usage: [DAGGER_ROUNDS=N] [DART_NOISE=SD] scripts/imitation_study.sh OUT_DIR [EPISODES] [SCENARIO ...]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: imitation_study.sh OUT_DIR [EPISODES] [SCENARIO ...]}
episodes=${2:-10000}
shift $(( $# >= 2 ? 2 : 1 ))
scenarios=${*:-cross-traffic halting-car wrong-direction unprotected-turn merge}
bin=${NEARMISS:-target/release/nearmiss}
mkdir -p "$out"
for s in $scenarios; do
  d="$out/$s-$episodes"
  mkdir -p "$d"
  for m in aggressive timid; do
    $bin collect --scenario "$s" --mode "$m" --episodes "$episodes" --seed 1 --out "$d/$m.parquet" --quiet
  done
  data=(--data "$d/aggressive.parquet" --data "$d/timid.parquet")
  if [ -n "${DART_NOISE:-}" ]; then
    for m in aggressive timid; do
      $bin collect --scenario "$s" --mode "$m" --driver "noisy:$DART_NOISE:$m" --episodes "$episodes" --seed 11 --out "$d/$m-dart.parquet" --quiet
      data+=(--data "$d/$m-dart.parquet")
    done
  fi
  /usr/bin/time -f "%e" -o "$d/coil.seconds" $bin train-il --scenario "$s" "${data[@]}" --out "$d/coil" --quiet > "$d/coil.log"
  for r in $(seq 1 "${DAGGER_ROUNDS:-0}"); do
    prev="$d/coil"; [ "$r" -gt 1 ] && prev="$d/coil-dagger$((r - 1))"
    for m in aggressive timid; do
      $bin collect --scenario "$s" --mode "$m" --driver "mode:$prev:$m" --episodes "$episodes" --seed $((1 + r)) --out "$d/$m-dagger$r.parquet" --quiet
      data+=(--data "$d/$m-dagger$r.parquet")
    done
    /usr/bin/time -f "%e" -o "$d/coil-dagger$r.seconds" $bin train-il --scenario "$s" "${data[@]}" --out "$d/coil-dagger$r" --quiet > "$d/coil-dagger$r.log"
  done
  coil="$d/coil"; [ "${DAGGER_ROUNDS:-0}" -gt 0 ] && coil="$d/coil-dagger${DAGGER_ROUNDS}"
  /usr/bin/time -f "%e" -o "$d/il.seconds" $bin train-il --scenario "$s" --data "$d/aggressive.parquet" --data "$d/timid.parquet" --out "$d/il" --plain --quiet > "$d/il.log"
  for p in aggressive timid "mode:$coil:aggressive" "mode:$coil:timid" "il:$d/il"; do
    $bin run --scenario "$s" --policy "$p" --episodes 1000 --seed 0 --json
  done > "$d/eval.jsonl"
  rm -f "$d"/*.parquet
  echo "$s: done"
done
