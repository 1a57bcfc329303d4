#!/usr/bin/env bash
# Benchmark (on demand, not in the test suite): the paper's toy protocol (Fig. 3b).
# UTOPIA, Dreamer-MA and QMIX on mmdp with 4 distractors per agent, goal reward 20
# and 1, seeds 1..5: the greedy end step after 50 training episodes (optimum 5).
#   experiments/bench_mmdp_model_based.sh [UTOPIA_BINARY] [OUT_DIR]
# Environment: SEEDS (default "1 2 3 4 5"), REWARDS (default "20 1"),
# ALGOS (default "utopia dreamer_ma qmix"), JOBS (parallel runs, default 1).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
utopia=${1:-$here/../build/utopia}
out=${2:-runs/bench_mmdp_model_based}
seeds=${SEEDS:-1 2 3 4 5}
rewards=${REWARDS:-20 1}
algos=${ALGOS:-utopia dreamer_ma qmix}
jobs=${JOBS:-1}
rm -rf "$out"
runs=()
for algo in $algos; do for reward in $rewards; do for seed in $seeds; do
  runs+=("$algo $reward $seed")
done; done; done
printf '%s\n' "${runs[@]}" | xargs -P "$jobs" -L 1 bash -c '
  dir='"$out"'/$0/r$1/seed$2
  '"$utopia"' run '"$here"'/$(case $0 in qmix) echo mmdp_qmix_50_episodes.json ;; *) echo mmdp_$0.json ;; esac) \
    --seed "$2" --set env.goal_reward="$1" --out "$dir" --quiet > /dev/null'
printf '%-11s %-7s %-5s %-9s %-10s %-8s\n' algo reward seed end_step env_steps wall_s
for run in "${runs[@]}"; do
  set -- $run
  summary=$(tr -d '\n ' < "$out/$1/r$2/seed$3/summary.json")
  field() { echo "$summary" | sed -E "s/.*\"$1\":([^,}]*).*/\1/"; }
  printf '%-11s %-7s %-5s %-9s %-10s %-8.0f\n' "$1" "$2" "$3" "$(field eval_end_step_mean)" \
    "$(field env_steps)" "$(field wall_seconds)"
done
