#!/usr/bin/env bash
# One candidate × scenario × seed triple.
# Usage: N=2000 NOISE=0.02|"" NOISE_N=N FLAGS="--epochs 20 ..." cand.sh CAND SCENARIO DSEED TSEED ESEED
set -euo pipefail
export RAYON_NUM_THREADS=1
bin=${NEARMISS:-target/release/nearmiss}
cand=$1; s=$2; ds=$3; ts=$4; es=$5
N=${N:-2000}; NOISE=${NOISE:-}; NOISE_N=${NOISE_N:-$N}; FLAGS=${FLAGS:-}
root=${OUT:-runs/imitation-candidates}
d=$root/runs/$cand/$s-d$ds-t$ts-e$es
rm -rf "$d"; mkdir -p "$d"
for m in aggressive timid; do
  $bin collect --scenario "$s" --mode "$m" --episodes "$N" --seed "$ds" --out "$d/$m.parquet" --quiet
done
data=(--data "$d/aggressive.parquet" --data "$d/timid.parquet")
if [ -n "$NOISE" ]; then
  for m in aggressive timid; do
    $bin collect --scenario "$s" --mode "$m" --driver "noisy:$NOISE:$m" --episodes "$NOISE_N" --seed $((ds + 100)) --out "$d/$m-dart.parquet" --quiet
    data+=(--data "$d/$m-dart.parquet")
  done
fi
/usr/bin/time -f "%e" -o "$d/coil.seconds" $bin train-il --scenario "$s" "${data[@]}" --out "$d/coil" --seed "$ts" $FLAGS --quiet > "$d/coil.log" 2>&1
rm -f "$d"/*.parquet "$d"/*.parquet.json
rm -rf "$d/coil/checkpoints"
# experts cached per (scenario, eval seed)
ex=$root/experts/$s-e$es.jsonl
if [ ! -s "$ex" ]; then
  mkdir -p $root/experts
  for p in aggressive timid; do $bin run --scenario "$s" --policy "$p" --episodes 1000 --seed "$es" --json; done > "$ex.tmp"
  mv "$ex.tmp" "$ex"
fi
for m in aggressive timid; do
  $bin run --scenario "$s" --policy "mode:$d/coil:$m" --episodes 1000 --seed "$es" --json
done > "$d/eval.jsonl"
python3 - "$cand" "$s" "$ds" "$ts" "$es" "$d" "$ex" "$N" "$NOISE" "$FLAGS" >> $root/results.jsonl <<'PY'
import json, sys, csv
cand, s, ds, ts, es, d, ex, N, noise, flags = sys.argv[1:]
exp = [json.loads(l) for l in open(ex)]
lrn = [json.loads(l) for l in open(d + "/eval.jsonl")]
secs = float(open(d + "/coil.seconds").read().split()[-1])
rows = list(csv.DictReader(open(d + "/coil/training.csv")))
mj = json.load(open(d + "/coil/model.json"))
best = None
for k in ("best_epoch", "epoch"):
    if k in mj: best = mj[k]
if best is None:
    best = mj.get("training", {}).get("best_epoch") if isinstance(mj.get("training"), dict) else None
out = dict(cand=cand, scenario=s, ds=int(ds), ts=int(ts), es=int(es), N=int(N), noise=noise, flags=flags,
           train_s=secs, epochs_run=len(rows), best_epoch=best)
ok = True
for e, l, m in zip(exp, lrn, ("aggressive", "timid")):
    dpp = 100 * (l["collision_rate"] - e["collision_rate"])
    dt = 100 * (l["completion_time_mean"] / e["completion_time_mean"] - 1)
    w = abs(dpp) <= 5 and abs(dt) <= 10
    ok &= w
    out[m] = dict(exp_coll=e["collision_rate"], exp_t=e["completion_time_mean"], exp_succ=e["success_rate"],
                  il_coll=l["collision_rate"], il_t=l["completion_time_mean"], il_succ=l["success_rate"],
                  il_easy=l["easy_collision_rate"], dpp=dpp, dt=dt, ok=w)
out["ok"] = ok
print(json.dumps(out))
PY
tail -1 $root/results.jsonl | python3 -c 'import json,sys; r=json.loads(sys.stdin.read()); print(r["cand"], r["scenario"], r["ds"], r["ts"], r["es"], "train %.0fs ep %s/%s"%(r["train_s"], r["best_epoch"], r["epochs_run"]), " | ".join("%s %.1f->%.1f (%.1fpp, %.1f%%)"%(m[:3], 100*r[m]["exp_coll"], 100*r[m]["il_coll"], r[m]["dpp"], r[m]["dt"]) for m in ("aggressive","timid")), "OK" if r["ok"] else "FAIL")'
