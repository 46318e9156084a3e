#!/usr/bin/env bash
# The paper's Tables 1-3 with this project's seeds (ensembles of 5), then one report per table; prints
# each sweep's wall time. Each table is four sweeps into one folder: the paper's protocol (the paper's
# critic trained at τ = 2; the classical comparators), the delay-window critic trained at τ = 2, and both
# critics trained at each delay (Table 3: the paper's protocol and the window critic at each ρ), and the
# paper's critic with algo.uncertainty=expected,worst_case,ensemble (docs/uncertainty.md).
#   bash experiments/tables.sh            (all three)    bash experiments/tables.sh table2   (one)
set -euo pipefail
cd "$(dirname "$0")/.."
for table in ${@:-table1 table2 table3}; do
  dir="outputs/multirun/$table/$(date +%Y-%m-%d_%H-%M-%S)"
  mkdir -p "$dir"
  sweeps="$table ${table}_window"
  [ -f "configs/experiment/${table}_each.yaml" ] && sweeps="$sweeps ${table}_each"
  sweeps="$sweeps ${table}_uncertainty"
  for sweep in $sweeps; do
    start=$(date +%s)
    python -m dhp_torch.train -m "experiment=$sweep" "hydra.sweep.dir=$dir/$sweep" > "$dir/$sweep.log" 2>&1
    echo "$sweep: $(( $(date +%s) - start )) s wall"
  done
  python -m dhp_torch.report "$dir"
done
