#!/usr/bin/env bash
# Benchmark (on demand): scripted policies against smacsim's built-in AI, EPISODES
# (default 200) greedy episodes per map: heuristic (SMAC's heuristic_ai: the env's
# scripted agents, SC2 attack orders), heuristic_obs (the heuristic algorithm reading
# observations and acting through SMAC's actions), random.
#   experiments/bench_smacsim_scripted.sh [UTOPIA_BINARY] [OUT_DIR]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
utopia=${1:-$here/../build/utopia}
out=${2:-runs/bench_smacsim_scripted}
maps=${MAPS:-3m 8m 2s3z 3s5z MMM2 5m_vs_6m corridor 27m_vs_30m}
episodes=${EPISODES:-200}
extra=()  # SETS="env.target_switch_delay_loops=2 ..." adds --set overrides
for kv in ${SETS:-}; do extra+=(--set "$kv"); done
rm -rf "$out"
printf '%-12s %-13s %-9s %-14s\n' map policy win_rate return_mean
for map in $maps; do
  for policy in heuristic heuristic_obs random; do
    dir=$out/$map/$policy
    "$utopia" run "$here/smacsim_$policy.json" --set env.map="$map" --set eval.episodes="$episodes" \
      ${extra[@]+"${extra[@]}"} --out "$dir" --quiet > /dev/null
    summary=$(tr -d '\n ' < "$dir/summary.json")
    field() { echo "$summary" | sed -E "s/.*\"$1\":([^,}]*).*/\1/"; }
    printf '%-12s %-13s %-9.3f %-14.2f\n' "$map" "$policy" "$(field eval_win_rate)" "$(field eval_return_mean)"
  done
done
