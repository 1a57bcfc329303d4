#!/usr/bin/env bash
# utopia bench end to end on tiny cells: a suite stopped by SIGTERM mid-way and resumed
# reruns no finished cell and reports exactly what an uninterrupted suite reports; a
# failing cell is recorded and the others finish; a changed suite under an existing
# directory and bad suite files are refused with exit code 2.
set -uo pipefail
utopia=$1 source=$2 dir=$3
suite=$source/tests/bench/tiny_suite.json
rm -rf "$dir" "$dir".*
mkdir -p "$dir"
fail() { echo "FAILED: $*" >&2; exit 1; }
# results.csv without the timing columns (wall_seconds, sps).
values() { cut -d, -f1-9,12- "$1/results.csv"; }

# 1. Uninterrupted.
"$utopia" bench "$suite" --preset full --jobs 2 --out "$dir/whole" --quiet > "$dir.whole.txt" 2>&1 ||
  fail "the suite failed: $(cat "$dir.whole.txt")"
[ "$(grep -c '"state": "done"' "$dir/whole/status.json")" = 12 ] || fail "not 12 cells done"
[ "$(wc -l < "$dir/whole/results.csv")" = 25 ] || fail "results.csv does not hold 12 x 2 rows"
grep -q "^| QMIX |" "$dir/whole/results.md" || fail "results.md has no QMIX row"
# The value at a budget is the first evaluation at or past it (a batch boundary).
[ "$(awk -F, '$5 == 300 && $6 >= 300 && $6 < 400' "$dir/whole/results.csv" | wc -l)" = 12 ] ||
  fail "budget 300 rows are not the evaluations just past 300: $(grep ',300,' "$dir/whole/results.csv")"

# utopia plot on single runs (where the plotting Python has matplotlib).
if /usr/bin/python3 -c "import matplotlib" 2> /dev/null; then
  "$utopia" plot "$dir/whole/runs/QMIX/reward=20/seed1" "$dir/whole/runs/VDN/reward=20/seed1" \
    --out "$dir/plot" > "$dir.plot.txt" 2>&1 || fail "utopia plot failed: $(cat "$dir.plot.txt")"
  [ "$(head -c 4 "$dir/plot/curves.png" | od -An -c | tr -d ' ')" = "211PNG" ] ||
    fail "curves.png is not a PNG"
  grep -q "<svg" "$dir/plot/curves.svg" || fail "curves.svg is not SVG"
fi
"$utopia" plot "$dir/nowhere" > "$dir.noplot.txt" 2>&1
[ $? = 2 ] || fail "utopia plot of a missing run did not exit 2"

# 2. Stopped by SIGTERM once two cells are done, then resumed with the same command.
"$utopia" bench "$suite" --preset full --jobs 2 --out "$dir/parts" --quiet > "$dir.parts.txt" 2>&1 &
bench=$!
for _ in $(seq 600); do
  n=$(grep -c '"state": "done"' "$dir/parts/status.json" 2> /dev/null)
  [ "${n:-0}" -ge 2 ] && break
  sleep 0.05
done
kill -TERM "$bench"
wait "$bench"
code=$?
[ "$code" = 130 ] || fail "a suite stopped by SIGTERM exited $code: $(cat "$dir.parts.txt")"
done_before=$(grep -c '"state": "done"' "$dir/parts/status.json")
[ "$done_before" -ge 2 ] && [ "$done_before" -lt 12 ] || fail "$done_before cells done at the stop"
find "$dir/parts/runs" -name summary.json -exec grep -l '"finished": true' {} + | sort > "$dir.finished"
before=$(for f in $(cat "$dir.finished"); do stat -c '%n %.9Y' "$f"; done)
"$utopia" bench "$suite" --preset full --jobs 2 --out "$dir/parts" --quiet > "$dir.resume.txt" 2>&1 ||
  fail "the resumed suite failed: $(cat "$dir.resume.txt")"
after=$(for f in $(cat "$dir.finished"); do stat -c '%n %.9Y' "$f"; done)
[ "$before" = "$after" ] || fail "a finished cell was rerun"
diff <(values "$dir/whole") <(values "$dir/parts") > "$dir.diff" ||
  fail "the resumed suite's results differ: $(head "$dir.diff")"
diff <(cut -d, -f1-12 "$dir/whole/summary.csv") <(cut -d, -f1-12 "$dir/parts/summary.csv") \
  > /dev/null || fail "summary.csv differs"

# 2b. A cell resumed for a raised budget takes the suite's checkpoint settings as they are now
# (they change no number): the newest one kept, and the earliest at or past 200.
cat > "$dir.raised.json" << JSON
{"entries": [
  {"label": "QMIX", "experiment": "$source/experiments/mmdp_qmix.json",
   "set": {"eval.interval": 100, "eval.episodes": 2, "checkpoint.interval": 100}}],
 "seeds": [1],
 "presets": {"short": {"set": {"train.env_steps": 300}},
             "long": {"set": {"train.env_steps": 600, "checkpoint.keep": 1,
                              "checkpoint.keep_steps": [200]}}}}
JSON
for preset in short long; do
  "$utopia" bench "$dir.raised.json" --preset $preset --out "$dir/raised" --quiet \
    > "$dir.raised.$preset.txt" 2>&1 || fail "the $preset suite failed: $(cat "$dir.raised.$preset.txt")"
  ls "$dir"/raised/runs/QMIX/seed1/checkpoints > "$dir.raised.$preset.ckpts"
done
[ "$(wc -l < "$dir.raised.short.ckpts")" = 3 ] || fail "short: $(cat "$dir.raised.short.ckpts")"
[ "$(cut -c6-17 "$dir.raised.long.ckpts" | sed 's/^0*//' | cut -c1 | tr -d '\n')" = 26 ] ||
  fail "the resumed cell kept $(cat "$dir.raised.long.ckpts"), not the 2xx and the 6xx ones"

# 3. A cell that fails: recorded with its exit code and error; the others finish.
cat > "$dir.failing.json" << JSON
{"entries": [
  {"label": "good", "experiment": "$source/experiments/mmdp_qmix.json",
   "set": {"train.env_steps": 200, "eval.interval": 100, "eval.episodes": 2}},
  {"label": "broken", "experiment": "$source/experiments/external/mmdp_qmix.json",
   "set": {"env.command": ["false"], "train.env_steps": 200}}],
 "presets": {"quick": {}}}
JSON
"$utopia" bench "$dir.failing.json" --preset quick --out "$dir/failing" --quiet > "$dir.failing.txt" 2>&1
code=$?
[ "$code" = 1 ] || fail "a suite with a failing cell exited $code: $(cat "$dir.failing.txt")"
grep -q '"state": "failed"' "$dir/failing/status.json" || fail "the failure is not recorded"
grep -q '"exit_code": 1' "$dir/failing/status.json" || fail "no exit code recorded"
grep -q '"error": "error: the external env `false`' "$dir/failing/status.json" ||
  fail "no error recorded: $(cat "$dir/failing/status.json")"
grep -q '"state": "done"' "$dir/failing/status.json" || fail "the good cell did not finish"

# 4. A changed suite under the same directory: refused unless it only adds or raises.
"$utopia" bench "$suite" --preset quick --out "$dir/whole" --quiet > "$dir.lower.txt" 2>&1
code=$?
[ "$code" = 2 ] || fail "lowered budgets exited $code"
grep -q "budgets can only be raised" "$dir.lower.txt" || fail "$(cat "$dir.lower.txt")"
"$utopia" bench "$suite" --preset full --out "$dir/whole" --quiet \
  --set 'entries.0.set={"algo.lr": 0.01}' > "$dir.changed.txt" 2>&1
code=$?
[ "$code" = 2 ] || fail "a changed cell exited $code"
grep -q "with a different experiment config (algo.lr changed)" "$dir.changed.txt" ||
  fail "$(cat "$dir.changed.txt")"

# 5. Bad suite files: one line, exit 2.
echo '{"entriez": []}' > "$dir.bad.json"
"$utopia" bench "$dir.bad.json" > "$dir.bad.txt" 2>&1
code=$?
[ "$code" = 2 ] || fail "a bad suite exited $code"
[ "$(wc -l < "$dir.bad.txt")" = 1 ] || fail "not one line: $(cat "$dir.bad.txt")"
grep -q 'error: unknown config key "entriez"' "$dir.bad.txt" || fail "$(cat "$dir.bad.txt")"
echo "ok"
