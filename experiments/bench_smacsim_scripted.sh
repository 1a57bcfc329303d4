#!/usr/bin/env bash
# Benchmark (on demand): the focus-fire heuristic and the uniform-random policy against
# smacsim's built-in AI, EPISODES (default 200) greedy episodes per map.
#   experiments/bench_smacsim_scripted.sh [UTOPIA_BINARY] [OUT_DIR]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
utopia=${1:-$here/../build/utopia}
out=${2:-runs/bench_smacsim_scripted}
maps=${MAPS:-3m 8m 2s3z 3s5z MMM2 5m_vs_6m corridor 27m_vs_30m}
episodes=${EPISODES:-200}
rm -rf "$out"
printf '%-12s %-10s %-9s %-14s\n' map policy win_rate return_mean
for map in $maps; do
  for policy in heuristic random; do
    dir=$out/$map/$policy
    "$utopia" run "$here/smacsim_$policy.json" --set env.map="$map" --set eval.episodes="$episodes" \
      --out "$dir" --quiet > /dev/null
    summary=$(tr -d '\n ' < "$dir/summary.json")
    field() { echo "$summary" | sed -E "s/.*\"$1\":([^,}]*).*/\1/"; }
    printf '%-12s %-10s %-9.3f %-14.2f\n' "$map" "$policy" "$(field eval_win_rate)" "$(field eval_return_mean)"
  done
done
