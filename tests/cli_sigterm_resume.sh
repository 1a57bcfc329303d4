#!/usr/bin/env bash
# SIGTERM mid-run: the run saves a checkpoint and exits 130; resume finishes the budget.
set -euo pipefail
utopia=$1 experiment=$2 dir=$3
rm -rf "$dir"
mkdir -p "$(dirname "$dir")"
fail() { echo "FAILED: $*" >&2; exit 1; }

"$utopia" run "$experiment" --out "$dir" --set train.env_steps=1000000 --set checkpoint.interval=1000000 \
  --quiet > "$dir.run.txt" 2>&1 &
pid=$!
# Wait until training has begun (the first metrics row), then stop it.
for _ in $(seq 1 300); do
  [ -s "$dir/metrics.jsonl" ] && break
  sleep 0.1
done
[ -s "$dir/metrics.jsonl" ] || fail "the run wrote no metrics"
kill -TERM "$pid"
set +e
wait "$pid"
code=$?
set -e
[ "$code" = 130 ] || fail "a run stopped by SIGTERM exited $code: $(cat "$dir.run.txt")"
ls "$dir"/checkpoints/*.utck > /dev/null 2>&1 || fail "no checkpoint after SIGTERM"
grep -q '"finished": false' "$dir/summary.json" || fail "summary does not say the run is unfinished"
steps=$(sed -nE 's/.*"env_steps": ([0-9]+).*/\1/p' "$dir/summary.json" | head -n 1)
target=$((steps + 500))
"$utopia" resume "$dir" --env-steps "$target" --quiet > "$dir.resume.txt" 2>&1 || fail "resume exited $?"
grep -q '"finished": true' "$dir/summary.json" || fail "resumed run did not finish"
echo "ok (stopped at $steps, resumed to $target)"
