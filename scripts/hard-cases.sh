#!/usr/bin/env bash
# Hard-case training, before and after (docs/stress.md): for each scenario, train an H-ReIL
# high-level policy over a study's learned modes, stress it, train again on its failure proposal, and
# measure both (P(failure) under the base distribution, reward over 2,000 episodes).
#   scripts/hard-cases.sh RUN PPO_SEED OUT     e.g. scripts/hard-cases.sh runs/quick/seed-1009 1 out/hc
set -euo pipefail
run=$1; seed=$2; out=$3
B=${NEARMISS_BIN:-target/release/nearmiss}
for s in cross-traffic halting-car wrong-direction unprotected-turn merge; do
  T=200000; [ "$s" = merge ] && T=1000000   # the quick preset's PPO steps
  d=$out/seed$seed/$s
  rm -rf "$d"; mkdir -p "$d/before/models" "$d/after/models"
  ln -s "$(realpath "$run/$s/models/coil")" "$d/before/models/coil"
  ln -s "$(realpath "$run/$s/models/coil")" "$d/after/models/coil"
  $B train-high-level --scenario $s --low-level "$run/$s/models/coil" --out "$d/before/models/hreil" --seed "$seed" --timesteps $T --quiet
  $B stress --scenario $s --policy "hreil:$d/before" --budget 100000 --seed 0 --cases "$d/cases" > "$d/search.txt"
  $B train-high-level --scenario $s --low-level "$run/$s/models/coil" --out "$d/after/models/hreil" --seed "$seed" --timesteps $T \
    --stress "$d/cases/proposal.json" --stress-share 0.5 --quiet
  for w in before after; do
    $B stress --scenario $s --policy "hreil:$d/$w" --budget 100000 --seed 7 --json > "$d/stress-$w.json"
    $B run --scenario $s --policy "hreil:$d/$w" --episodes 2000 --seed 7 --json > "$d/run-$w.json"
  done
done
