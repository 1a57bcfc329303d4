#!/usr/bin/env bash
# Benchmark (on demand, not in the test suite): QMIX, VDN and IQL on mmdp (-1, 20)
# over seeds 1..5. Prints, per run, the final greedy end step and the first env step
# at which an evaluation reached the optimal end step 5.
#   experiments/bench_mmdp_value_based.sh [UTOPIA_BINARY] [OUT_DIR]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
utopia=${1:-$here/../build/utopia}
out=${2:-runs/bench_mmdp_value_based}
seeds=${SEEDS:-1 2 3 4 5}
rm -rf "$out"
printf '%-6s %-5s %-14s %-18s %-8s %-10s\n' algo seed final_end_step first_step_at_5 SPS wall_s
for algo in qmix vdn iql; do
  for seed in $seeds; do
    dir=$out/$algo/seed$seed
    "$utopia" run "$here/mmdp_$algo.json" --seed "$seed" --out "$dir" --quiet > /dev/null
    first=$(awk -F, 'NR==1 {for (i=1;i<=NF;i++) if ($i=="eval/end_step_mean") c=i; next}
                     c && $c != "" && $c+0 <= 5 {print $1; exit}' "$dir/metrics.csv")
    summary=$(tr -d '\n ' < "$dir/summary.json")
    field() { echo "$summary" | sed -E "s/.*\"$1\":([^,}]*).*/\1/"; }
    printf '%-6s %-5s %-14s %-18s %-8.0f %-10.1f\n' "$algo" "$seed" "$(field eval_end_step_mean)" \
      "${first:-never}" "$(field sps)" "$(field wall_seconds)"
  done
done
