#!/bin/bash
# Step 1 of changing stage code without rerunning every run (docs/reproducibility.md): in a fresh clone of
# this checkout's HEAD, rerun a stage of each kind and compare its outputs with what dvc.lock records.
#
#   scripts/prove-neutral.sh BASE        BASE: the commit before the edit (its code materialises the profiles)
#
# Checks: every profile materialises to the same params as at BASE; quick's demos (Hammer), a training and
# its evaluation (3D Dense, seed 0), the aggregate and Table 1's notebook; the aggregates of every committed
# CPU profile and Table 1 of `cpu`; the latency stage runs (`--smoke`: timings, never compared). Prints
# SAME or DIFF per output; minutes on 2 cores. Quick's demo store must be in data/quick here (`make repro`).
set -euo pipefail
BASE=${1:?usage: scripts/prove-neutral.sh BASE}
HERE=$(git rev-parse --show-toplevel); WORK=$(mktemp -d); trap 'git -C "$HERE" worktree remove --force "$WORK/base" 2>/dev/null; rm -rf "$WORK"' EXIT
git clone -q "$HERE" "$WORK/new"; git -C "$HERE" worktree add -q --detach "$WORK/base" "$BASE"
cd "$WORK/new"; ln -s "$HERE/.venv" .venv; mkdir -p data; cp -r "$HERE/data/quick" data/quick
export PYTHONPATH=$WORK/new/src PY=$HERE/.venv/bin/python
git log --oneline -1 | cut -c1-100
materialise() {  # the base's code or this one's: `densepolicy.params` since 5f7e7f8, `densepolicy.paramsfile` before
  $PY -c "import sys; from pathlib import Path
try: from densepolicy.params.files import materialise
except ImportError: from densepolicy.paramsfile import materialise
sys.stdout.write(materialise(sys.argv[1])[0])" "$1"; }
check() { $PY - "$1" "$2" <<'PYTHON'
import sys
from pathlib import Path
from densepolicy.recorded import Lock, file_md5, folder_md5, listing
stage, path = sys.argv[1], Path(sys.argv[2])
locked, here = Lock.of(Path(".")).hash_of(stage, path), folder_md5(listing(path)) if path.is_dir() else file_md5(path)
print(f"{'SAME' if locked == here else 'DIFF'} {stage} {path} {here}" + ("" if locked == here else f" (lock: {locked})"))
PYTHON
}
echo "== every profile materialised as at $BASE"
for f in params.yaml params-*.yaml; do
  a=$(cd "$WORK/base" && PYTHONPATH=$WORK/base/src materialise "$f" | md5sum); b=$(materialise "$f" | md5sum)
  [ "$a" = "$b" ] && echo "SAME $f" || echo "DIFF $f"
done
echo "== quick: a stage of each kind"
$PY -m densepolicy.demos --task hammer-v3 > /dev/null 2>&1
check demos@quick-hammer-v3 data/quick/demos/hammer-v3.zarr
$PY -m densepolicy.train --variant dense-pointcloud --task hammer-v3 --seed 0 > /dev/null 2>&1
run=dense-pointcloud/hammer-v3/seed0 stage=quick-dense-pointcloud-hammer-v3-0
check "train_extra@$stage" "results/quick/runs/$run/train_log.jsonl"; check "train_extra@$stage" "runs/quick/$run/checkpoints"
$PY -m densepolicy.evaluate --variant dense-pointcloud --task hammer-v3 --seed 0 > /dev/null 2>&1
check "evaluate_extra@$stage" "results/quick/runs/$run/eval.json"
$PY -m densepolicy.cost.latency --smoke --out "$WORK/latency" > /dev/null 2>&1 && echo "RAN latency --smoke (timings: not compared)"
echo "== the aggregates of every committed CPU profile"
for p in quick cpu cpu-plateau cpu-ourobs cpu-pilot; do
  f=params-$p.yaml; [ $p = quick ] && f=params.yaml
  materialise "$f" > "$WORK/params.yaml"; cp "$WORK/params.yaml" params.yaml
  $PY -m densepolicy.aggregate > /dev/null
  for out in table_sim.csv curves.csv comparison.csv; do check "aggregate@$p" "results/$p/$out"; done
  if [ $p = quick ] || [ $p = cpu ]; then
    $PY -m densepolicy.render table_sim > /dev/null 2>&1; check "notebooks@$p-table_sim" "results/$p/figures/table_sim"
  fi
  git checkout -q params.yaml
done
git status --short results/ | grep -v timings/ || echo "git: no committed result changed (timings aside)"
