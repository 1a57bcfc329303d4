#!/usr/bin/env bash
# utopia fork: a fork without changes ends where its source did (same parameter digest); a
# fork with changes runs under them and resumes like any run; a fork that cannot continue
# exits 2 and writes nothing.
set -euo pipefail
utopia=$1 experiment=$2 dir=$3
rm -rf "$dir" && mkdir -p "$dir"
fail() { echo "FAILED: $*" >&2; exit 1; }

"$utopia" run "$experiment" --out "$dir/source" --seed 5 --set train.env_steps=900 \
  --set eval.interval=300 --set checkpoint.interval=300 --set checkpoint.keep=5 --quiet \
  > "$dir/source.txt" 2>&1 || fail "run exited $?: $(cat "$dir/source.txt")"
middle=$(ls "$dir"/source/checkpoints/ckpt-*.utck | sort | sed -n 2p)
[ -n "$middle" ] || fail "the source has no second checkpoint"

"$utopia" fork "$dir/source" --checkpoint "$middle" --out "$dir/same" --quiet > "$dir/same.txt" 2>&1 \
  || fail "fork exited $?: $(cat "$dir/same.txt")"
[ "$("$utopia" digest "$dir/same" | sed -n 2p)" = "$("$utopia" digest "$dir/source" | sed -n 2p)" ] \
  || fail "a fork without changes ends with other parameters than its source"
grep -q "forking mmdp_qmix at [0-9]* env steps from $middle" "$dir/same/log.txt" \
  || fail "the fork's log does not say whence: $(head -3 "$dir/same/log.txt")"
python3 - "$dir" <<'PY' || fail "fork.json or the copied metrics are wrong"
import json, sys
d = sys.argv[1]
fork = json.load(open(d + "/same/fork.json"))
assert fork["overrides"] == [] and fork["source_run"].endswith("/source"), fork
strip = lambda r: {k: v for k, v in r.items() if k not in ("wall_seconds", "charts/SPS")}
rows = lambda run: [strip(json.loads(l)) for l in open(d + "/" + run + "/metrics.jsonl")]
assert rows("same") == rows("source")
PY

# Changed: a greedier exploration schedule and a longer budget; then resumed further.
"$utopia" fork "$dir/source" --checkpoint "$middle" --out "$dir/changed" --quiet \
  --set algo.epsilon_finish=0.5 --set train.env_steps=1200 > "$dir/changed.txt" 2>&1 \
  || fail "fork with --set exited $?: $(cat "$dir/changed.txt")"
grep -q '"env_steps": 1[2-9][0-9][0-9]' "$dir/changed/summary.json" || fail "the fork did not reach its budget"
grep -q '"epsilon_finish": 0.5' "$dir/changed/config.json" || fail "config.json lacks the override"
"$utopia" resume "$dir/changed" --env-steps 1500 --quiet > "$dir/resumed.txt" 2>&1 \
  || fail "resume of a fork exited $?: $(cat "$dir/resumed.txt")"
grep -q '"env_steps": 1[5-9][0-9][0-9]' "$dir/changed/summary.json" || fail "the resumed fork did not reach 1500"

refused() {  # expected message, then the fork's arguments
  local message=$1; shift
  set +e
  "$utopia" fork "$dir/source" --out "$dir/refused" "$@" > "$dir/refused.txt" 2>&1
  local code=$?
  set -e
  [ "$code" = 2 ] || fail "fork $* exited $code, not 2: $(cat "$dir/refused.txt")"
  grep -q "$message" "$dir/refused.txt" || fail "fork $*: $(cat "$dir/refused.txt")"
  [ ! -e "$dir/refused" ] || fail "a refused fork ($*) left $dir/refused"
}
refused "a fork continues the source run's episodes" --set env.p=0.5
refused "a fork continues the source run's episodes" --set train.seed=6
refused "does not fit this algorithm's networks" --set algo.rnn_hidden=32
refused "does not exist" --checkpoint "$dir/none.utck"
echo "fork checks passed"
