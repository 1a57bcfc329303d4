#!/usr/bin/env bash
# utopia run, eval (one checkpoint and all), resume --env-steps (and --checkpoint-interval), and
# refusal of a corrupted checkpoint.
set -euo pipefail
utopia=$1 experiment=$2 dir=$3
rm -rf "$dir"
mkdir -p "$(dirname "$dir")"
fail() { echo "FAILED: $*" >&2; exit 1; }

"$utopia" run "$experiment" --out "$dir" --seed 3 --set train.env_steps=600 --set eval.interval=300 \
  --set checkpoint.interval=300 > "$dir.run.txt" 2>&1 || fail "run exited $?: $(cat "$dir.run.txt")"
grep -q "results: mmdp_qmix" "$dir.run.txt" || fail "no results table"
for f in config.json metrics.jsonl metrics.csv summary.json log.txt; do
  [ -s "$dir/$f" ] || fail "missing $f"
done
grep -q '"seed": 3' "$dir/config.json" || fail "--seed not in config.json"
grep -q '"eval_end_step_mean"' "$dir/summary.json" || fail "summary lacks eval_end_step_mean"

"$utopia" eval "$dir" --episodes 3 > "$dir.eval.txt" 2>&1 || fail "eval exited $?"
grep -q "episodes *3" "$dir.eval.txt" || fail "eval did not run 3 episodes: $(cat "$dir.eval.txt")"
grep -q "end step" "$dir.eval.txt" || fail "eval printed no end step"
# eval prints and logs the mean length. On mmdp the end step is defined as the mean
# length (evaluate.cpp), so this checks that both are there and agree, not the length's value.
end_step=$(awk '$1 == "end" && $2 == "step" {print $3}' "$dir.eval.txt")
length=$(awk '$1 == "length" {print $2}' "$dir.eval.txt")
[ -n "$length" ] && [ "$length" = "$end_step" ] || fail "eval length $length, end step $end_step"
python3 - "$dir" <<'PY' || fail "metrics.jsonl lacks eval/length_mean equal to eval/end_step_mean"
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1] + "/metrics.jsonl")]
evals = [r for r in rows if r.get("eval/end_step_mean") is not None]
assert evals and all(r["eval/length_mean"] == r["eval/end_step_mean"] for r in evals)
PY

# resume under a new budget and a new checkpoint schedule (saved every 300 steps, then
# every 100 from 700 to 900, keeping the newest 2 and the earliest at or past the milestone
# 300, the run's first), and config.json says so.
"$utopia" resume "$dir" --env-steps 900 --checkpoint-interval 100 --checkpoint-keep 2 \
  --checkpoint-keep-steps 300 --quiet \
  > "$dir.resume.txt" 2>&1 || fail "resume exited $?: $(cat "$dir.resume.txt")"
grep -q '"env_steps": 9[0-9][0-9]' "$dir/summary.json" || fail "resume did not reach 900 steps"
python3 - "$dir" <<'PY' || fail "resume --checkpoint-interval 100 --checkpoint-keep 2 --checkpoint-keep-steps 300 kept the wrong checkpoints"
import json, os, sys
d = sys.argv[1]
steps = sorted(int(f[5:-5]) for f in os.listdir(d + "/checkpoints") if f.endswith(".utck"))
assert [s // 100 for s in steps] == [3, 8, 9], steps
config = json.load(open(d + "/config.json"))
assert config["checkpoint"] == {"interval": 100, "keep": 2, "keep_steps": [300]}, config["checkpoint"]
PY
code=0
"$utopia" resume "$dir" --checkpoint-keep-steps 300,x > "$dir.badsteps.txt" 2>&1 || code=$?
[ "$code" = 2 ] && grep -q '"x" is not a positive number of env steps' "$dir.badsteps.txt" ||
  fail "a bad --checkpoint-keep-steps exited $code: $(cat "$dir.badsteps.txt")"

# resume --episodes N with a changed N (an episode budget is not part of what a checkpoint
# must match): the run continues to N episodes and config.json holds the new budget.
episodes_now=$(python3 -c "import json; print(json.load(open('$dir/summary.json'))['episodes'])")
"$utopia" resume "$dir" --episodes $((episodes_now + 5)) --env-steps 100000 --quiet \
  > "$dir.resume_episodes.txt" 2>&1 || fail "resume --episodes exited $?: $(cat "$dir.resume_episodes.txt")"
python3 - "$dir" "$((episodes_now + 5))" <<'PY' || fail "resume --episodes did not run to the new budget"
import json, sys
d, n = sys.argv[1], int(sys.argv[2])
assert json.load(open(d + "/summary.json"))["episodes"] == n
assert json.load(open(d + "/config.json"))["train"]["episodes"] == n
PY
# eval --checkpoint all: one row per checkpoint, oldest first, each what eval of that file
# prints; the CSV holds the same rows. --csv needs "all" and a writable directory (exit 2).
"$utopia" eval "$dir" --checkpoint all --episodes 2 --csv "$dir.sweep.csv" > "$dir.sweep.txt" 2>&1 \
  || fail "eval --checkpoint all exited $?: $(cat "$dir.sweep.txt")"
for f in "$dir"/checkpoints/ckpt-*.utck; do
  "$utopia" eval "$dir" --checkpoint "$f" --episodes 2 > "$dir.one.txt" 2>&1 || fail "eval $f exited $?"
  awk '$1 == "return" {print $2}' "$dir.one.txt"
done > "$dir.single_returns.txt"
python3 - "$dir" <<'PY' || fail "eval --checkpoint all disagrees with single evaluations"
import csv, os, sys
d = sys.argv[1]
files = sorted(f for f in os.listdir(d + "/checkpoints") if f.startswith("ckpt-") and f.endswith(".utck"))
rows = list(csv.DictReader(open(d + ".sweep.csv")))
assert [r["checkpoint"] for r in rows] == files, (rows, files)
assert [int(r["env_steps"]) for r in rows] == [int(f[5:-5]) for f in files]
single = [float(x) for x in open(d + ".single_returns.txt").read().split()]
assert [round(float(r["return_mean"]), 3) for r in rows] == single, (rows, single)
assert all(r["episodes"] == "2" and r["win_rate"] == "" and r["end_step_mean"] != "" for r in rows)
printed = [l.split() for l in open(d + ".sweep.txt") if l.split() and l.split()[0].isdigit()]
assert [int(p[0]) for p in printed] == [int(r["env_steps"]) for r in rows], printed
PY
# eval --actions: one row per agent per step of every episode, the episodes' lengths and
# returns what the summary prints; not with --checkpoint all, not into a missing directory.
"$utopia" eval "$dir" --episodes 3 --actions "$dir.actions.csv" > "$dir.actions.txt" 2>&1 \
  || fail "eval --actions exited $?: $(cat "$dir.actions.txt")"
python3 - "$dir" <<'PY' || fail "eval --actions: the CSV disagrees with the summary"
import csv, sys
d = sys.argv[1]
rows = list(csv.DictReader(open(d + ".actions.csv")))
printed = {l.split()[0]: l.split()[1] for l in open(d + ".actions.txt") if len(l.split()) >= 2}
episodes = sorted({int(r["episode"]) for r in rows})
assert episodes == [0, 1, 2], episodes
agents = {int(r["agent"]) for r in rows}
lengths = {e: int(next(r["length"] for r in rows if int(r["episode"]) == e)) for e in episodes}
for e in episodes:
    steps = [int(r["step"]) for r in rows if int(r["episode"]) == e]
    assert sorted(steps) == sorted(list(range(lengths[e])) * len(agents)), (e, steps)
returns = {e: float(next(r["return"] for r in rows if int(r["episode"]) == e)) for e in episodes}
assert abs(sum(lengths.values()) / 3 - float(printed["length"])) < 0.01, (lengths, printed)
assert abs(sum(returns.values()) / 3 - float(printed["return"])) < 0.001, (returns, printed)
PY
set +e
"$utopia" eval "$dir" --checkpoint all --actions "$dir.all.csv" > "$dir.actions_all.txt" 2>&1
code_actions_all=$?
"$utopia" eval "$dir" --actions "$dir.missing/actions.csv" > "$dir.actions_missing.txt" 2>&1
code_actions_missing=$?
"$utopia" eval "$dir" --csv "$dir.one.csv" > "$dir.csv_one.txt" 2>&1
code=$?
"$utopia" eval "$dir" --checkpoint all --csv "$dir.missing/table.csv" > "$dir.csv_missing.txt" 2>&1
code_missing=$?
set -e
[ "$code" = 2 ] && grep -q "needs --checkpoint all" "$dir.csv_one.txt" || fail "--csv without all: exit $code"
[ "$code_actions_all" = 2 ] && grep -q "not with --checkpoint all" "$dir.actions_all.txt" \
  || fail "--actions with all: exit $code_actions_all"
[ "$code_actions_missing" = 2 ] && grep -q "does not exist or is not writable" "$dir.actions_missing.txt" \
  || fail "--actions into a missing directory: exit $code_actions_missing"
[ "$code_missing" = 2 ] && grep -q "does not exist or is not writable" "$dir.csv_missing.txt" \
  || fail "--csv into a missing directory: exit $code_missing: $(cat "$dir.csv_missing.txt")"

# A refused resume changes nothing on disk: config.json keeps its bytes.
cp "$dir/config.json" "$dir.config.before"

# Corrupt the newest checkpoint: eval and resume refuse it with exit code 2, naming the file.
latest=$(ls "$dir"/checkpoints/*.utck | sort | tail -n 1)
printf 'garbage' | dd of="$latest" bs=1 seek=100 conv=notrunc status=none
set +e
"$utopia" eval "$dir" > "$dir.bad.txt" 2>&1
code=$?
set -e
[ "$code" = 2 ] || fail "eval of a corrupted checkpoint exited $code"
grep -q "corrupted" "$dir.bad.txt" || fail "no corruption message: $(cat "$dir.bad.txt")"
grep -q "$(basename "$latest")" "$dir.bad.txt" || fail "message does not name the file"
set +e
"$utopia" resume "$dir" --env-steps 1200 > "$dir.bad2.txt" 2>&1
code=$?
set -e
[ "$code" = 2 ] || fail "resume from a corrupted checkpoint exited $code"
cmp -s "$dir/config.json" "$dir.config.before" || fail "a refused resume rewrote config.json"
echo "ok"
