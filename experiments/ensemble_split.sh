#!/bin/bash
# How far a 16-seed ensemble could get by using both cores: one seed, E = 16 in one process, and the same
# 16 members as two concurrent processes of 8 (seeds 0-7 and 8-15), three rounds, wall seconds each; then
# whether the members' J are those of the one-process ensemble to the last digit.
#   bash experiments/ensemble_split.sh [OUT]   (OUT: a scratch folder, default outputs/ensemble_split)
set -e
OUT=${1:-outputs/ensemble_split}
export OMP_NUM_THREADS=1
T="python -m dhp_torch.train plant=example2 threads=1 eval.figures=false logger.enabled=false"
for r in 1 2 3; do
  s=$(date +%s.%N); $T seed=0 hydra.run.dir=$OUT/r$r/e1 >/dev/null 2>&1; e=$(date +%s.%N); one=$(python -c "print(f'{$e - $s:.2f}')")
  s=$(date +%s.%N); $T ensemble=16 hydra.run.dir=$OUT/r$r/e16 >/dev/null 2>&1; e=$(date +%s.%N); six=$(python -c "print(f'{$e - $s:.2f}')")
  s=$(date +%s.%N)
  $T ensemble=8 seed=0 hydra.run.dir=$OUT/r$r/a >/dev/null 2>&1 &
  $T ensemble=8 seed=8 hydra.run.dir=$OUT/r$r/b >/dev/null 2>&1
  wait
  e=$(date +%s.%N); two=$(python -c "print(f'{$e - $s:.2f}')")
  echo "round $r: one seed $one s, E=16 in one process $six s ($(python -c "print(f'{$six / $one:.2f}')")x), two processes of 8 at once $two s ($(python -c "print(f'{$two / $one:.2f}')")x)"
done
python - "$OUT/r1" <<'PY'
import json, sys
root = sys.argv[1]
one = json.load(open(f"{root}/e16/metrics.json"))["members"]
split = json.load(open(f"{root}/a/metrics.json"))["members"] + json.load(open(f"{root}/b/metrics.json"))["members"]
same = sum(x["seed"] == y["seed"] and x["cost"] == y["cost"] for x, y in zip(one, split, strict=True))
print(f"members with the same J to the last digit: {same}/{len(one)}")
PY
