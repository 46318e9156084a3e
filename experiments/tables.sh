#!/usr/bin/env bash
# The paper's Tables 1-3 with this project's seeds (ensembles of 5), then one report per table; prints
# each sweep's wall time. Each table is several sweeps into one folder: the paper's protocol (the paper's
# critic trained at τ = 2; the classical comparators), the delay-window critic trained at τ = 2, and both
# critics trained at each delay (Table 3: the paper's protocol and the window critic at each ρ), and the
# paper's critic with algo.uncertainty=expected,worst_case,ensemble (docs/uncertainty.md); Table 1 also the
# window critic with ensemble at each delay and one controller for τ = 1…4 (table1_range; table1_range_delayed
# with the action reading x(k−τ(k)); table1_range_switching, the same trained under Rand[1,5]); Table 1 the
# phase-aware window controller at each delay (table1_phase: algo.phase=3) and, scheduled on the measured τ(k),
# one phase-aware controller for τ = 1…4 (table1_range_scheduled); Table 2 the phase-aware paper's critic at
# each delay (table2_phase: algo=dhp algo.phase=1) and the window critic with its tanh layer on
# [x(k), x(k−τ(k))] at each delay (table2_window_delayed), and the same window critic learning ∂V/∂x(k)
# alone (table2_window_current: algo.costate=current). Tables 1-2 also
# get the clairvoyant bound J* (algo=clairvoyant: the report's gap J/J* − 1) and, beside the uncertainty
# sweep, the multiplicative-noise LQR under both laws of F (algo=stochastic_lqr): both on the table's own
# sweep file, whose algo list the command line's algo= replaces (its evaluation delays stay).
#   bash experiments/tables.sh            (all three)    bash experiments/tables.sh table2   (one)
set -euo pipefail
cd "$(dirname "$0")/.."

sweep() {  # sweep NAME OVERRIDE…: one multirun into $dir/NAME, its log beside it
  local name=$1 start
  shift
  start=$(date +%s)
  python -m dhp_torch.train -m "$@" "hydra.sweep.dir=$dir/$name" > "$dir/$name.log" 2>&1
  echo "$name: $(( $(date +%s) - start )) s wall"
}

for table in ${@:-table1 table2 table3}; do
  dir="outputs/multirun/$table/$(date +%Y-%m-%d_%H-%M-%S)"
  mkdir -p "$dir"
  sweeps="$table ${table}_window"
  [ -f "configs/experiment/${table}_each.yaml" ] && sweeps="$sweeps ${table}_each"
  [ -f "configs/experiment/${table}_each_ensemble.yaml" ] && sweeps="$sweeps ${table}_each_ensemble"
  [ -f "configs/experiment/${table}_range.yaml" ] && sweeps="$sweeps ${table}_range"
  [ -f "configs/experiment/${table}_range_delayed.yaml" ] && sweeps="$sweeps ${table}_range_delayed"
  [ -f "configs/experiment/${table}_range_switching.yaml" ] && sweeps="$sweeps ${table}_range_switching"
  [ -f "configs/experiment/${table}_phase.yaml" ] && sweeps="$sweeps ${table}_phase"
  [ -f "configs/experiment/${table}_range_scheduled.yaml" ] && sweeps="$sweeps ${table}_range_scheduled"
  [ -f "configs/experiment/${table}_dual_mode.yaml" ] && sweeps="$sweeps ${table}_dual_mode"
  [ -f "configs/experiment/${table}_window_delayed.yaml" ] && sweeps="$sweeps ${table}_window_delayed"
  [ -f "configs/experiment/${table}_window_current.yaml" ] && sweeps="$sweeps ${table}_window_current"
  sweeps="$sweeps ${table}_uncertainty"
  for name in $sweeps; do
    sweep "$name" "experiment=$name"
  done
  if [ "$table" != table3 ]; then  # the reactor has no uncertainty structure H, E for the stochastic LQR
    sweep "${table}_bound" "experiment=$table" algo=clairvoyant
    sweep "${table}_stochastic_lqr" "experiment=$table" algo=stochastic_lqr algo.distribution=uniform,arcsine
  fi
  python -m dhp_torch.report "$dir"
done
