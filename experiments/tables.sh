#!/usr/bin/env bash
# The paper's Tables 1-3 with this project's seeds, then their reports; prints each table's wall time.
#   bash experiments/tables.sh            (all three)    bash experiments/tables.sh table2   (one)
set -euo pipefail
cd "$(dirname "$0")/.."
for t in "${@:-table1 table2 table3}"; do
  for table in $t; do
    dir="outputs/multirun/$table/$(date +%Y-%m-%d_%H-%M-%S)"
    start=$(date +%s)
    mkdir -p "$(dirname "$dir")"
    python -m dhp_torch.train -m "experiment=$table" "hydra.sweep.dir=$dir" > "$dir.log" 2>&1
    echo "$table: $(( $(date +%s) - start )) s wall"
    python -m dhp_torch.report "$dir"
  done
done
