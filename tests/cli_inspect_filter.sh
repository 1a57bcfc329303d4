#!/usr/bin/env bash
# utopia inspect-filter on a small UTOPIA run of mmdp with distractors: the group table,
# the per-feature table and the drop test in text, the same numbers in --json, an earlier
# checkpoint by name; a model-free run, a d* outside 1..D and a purity power below 1 are
# refused with exit code 2.
set -euo pipefail
utopia=$1 experiments=$2 dir=$3
rm -rf "$dir" && mkdir -p "$dir"
fail() { echo "FAILED: $*" >&2; exit 1; }

"$utopia" run "$experiments/quickstart.json" --out "$dir/utopia" --set train.episodes=10 \
  --set checkpoint.interval=50 --set checkpoint.keep=10 --set eval.interval=100000 \
  --set eval.episodes=1 --quiet > "$dir/run.txt" 2>&1 ||
  fail "run exited $?: $(cat "$dir/run.txt")"
"$utopia" inspect-filter "$dir/utopia" --purify-from 2 --purify-from 5 --scale 0 --scale 10 \
  > "$dir/text.txt" 2>&1 || fail "inspect-filter exited $?: $(cat "$dir/text.txt")"
text=$(cat "$dir/text.txt")
grep -q "purify_from  scale    power          task   distractor" <<< "$text" ||
  fail "no group table: $text"
[ "$(grep -Ec '^  (2|5) +(0|10) +1 +[0-9]+\.[0-9]{3} +[0-9]+\.[0-9]{3}$' <<< "$text")" -eq 4 ] ||
  fail "expected 4 sweep rows: $text"
grep -q "by feature: sensitivity at purify_from 2, scale 0, power 1; learned split of agent 0" <<< "$text" ||
  fail "no per-feature table: $text"
# mmdp's 11 features and the 4 distractors, in the observation's order, with the split.
rows=$(grep -E '^  [a-z_A-Z0-9]+ +([0-9]+\.[0-9]{3}|-)  [0-9]\.[0-9]{3} [0-9]\.[0-9]{3} [0-9]\.[0-9]{3}$' <<< "$text")
[ "$(wc -l <<< "$rows")" -eq 15 ] || fail "expected 15 feature rows: $text"
[ "$(head -n 1 <<< "$rows" | awk '{print $1}')" = own_at_I ] || fail "first row: $rows"
[ "$(tail -n 1 <<< "$rows" | awk '{print $1}')" = distractor3 ] || fail "last row: $rows"

"$utopia" inspect-filter "$dir/utopia" --purify-from 2 --scale 0 --json > "$dir/report.json" 2>&1 ||
  fail "--json exited $?"
python3 - "$dir/report.json" "$dir/text.txt" <<'PY' || fail "the JSON report does not match the text"
import json, sys
report = json.load(open(sys.argv[1]))
text = open(sys.argv[2]).read().splitlines()
entry = report["sweep"][0]
assert entry["purify_from"] == 2 and entry["scale"] == 0 and entry["purity_power"] == 1, entry
assert len(report["features"]) == 15 and report["features"][-1] == "distractor3"
# the text's first sweep row and its per-feature column are the same figures, rounded
row = next(l.split() for l in text if l.startswith("  2 ") and l.split()[1] == "0")
assert abs(float(row[3]) - entry["sensitivity"]["task"]) < 6e-4, (row, entry["sensitivity"])
assert abs(float(row[4]) - entry["sensitivity"]["distractor"]) < 6e-4
for line in text:
    parts = line.split()
    if len(parts) == 5 and parts[0] in entry["feature_sensitivity"]:
        value = entry["feature_sensitivity"][parts[0]]
        assert (parts[1] == "-") == (value is None), (parts, value)
        if value is not None:
            assert abs(float(parts[1]) - value) < 6e-4, (parts, value)
        assert abs(float(parts[2]) - report["split"][parts[0]][0]) < 6e-4
# the drop test: mmdp's groups, its three kinds of task entity and the split's parts, each
# with how many features it drops; the text's rows are the JSON's figures
drop = report["drop_test"]
assert drop["split_test"] == "divergence", drop["split_test"]
names = [s["dropped"] for s in drop["sets"]]
assert names == ["nothing", "everything", "task", "distractor", "task: own", "task: mate",
                 "task: time", "split: y", "split: z"], names
features = {s["dropped"]: s["features"] for s in drop["sets"]}
assert (features["nothing"], features["everything"], features["task"]) == (0, 15, 11), features
assert (features["distractor"], features["task: own"], features["task: time"]) == (4, 5, 1)
assert 0 < features["split: y"] < 15 and 0 < features["split: z"] < 15, features
rows = {s["dropped"]: s for s in drop["sets"]}
assert all(s["rows"] == rows["nothing"]["rows"] > 0 for s in drop["sets"])
assert rows["everything"]["value"] != rows["nothing"]["value"]
header = next(i for i, l in enumerate(text) if l.startswith("the split's test on sets of features"))
assert text[header + 1].split() == ["dropped", "features", "transition", "reward", "value"]
for line in text[header + 2:header + 2 + len(names)]:
    name, values = line[:26].strip(), [float(v) for v in line[26:].split()]
    s = rows[name]
    assert abs(values[0] - s["features"]) < 0.051, (line, s)
    for v, key in zip(values[1:], ["transition", "reward", "value"]):
        assert abs(v - s[key]) <= 5e-4 * abs(s[key]) + 1e-12, (line, key, s[key])
PY

# --checkpoint: an earlier checkpoint is read instead of the latest, and named in the header.
first=$(ls "$dir"/utopia/checkpoints/*.utck | sort | head -n 1)
latest=$(ls "$dir"/utopia/checkpoints/*.utck | sort | tail -n 1)
[ "$first" != "$latest" ] || fail "expected two checkpoints or more: $(ls "$dir"/utopia/checkpoints)"
"$utopia" inspect-filter "$dir/utopia" --checkpoint "$first" --purify-from 2 --scale 0 \
  > "$dir/first.txt" 2>&1 || fail "inspect-filter --checkpoint exited $?: $(cat "$dir/first.txt")"
grep -q "checkpoint $first\$" "$dir/first.txt" || fail "header: $(head -n 1 "$dir/first.txt")"
"$utopia" inspect-filter "$dir/utopia" --checkpoint "$latest" --purify-from 2 --scale 0 \
  > "$dir/latest.txt" 2>&1 || fail "inspect-filter --checkpoint latest file exited $?"
# the latest file by name gives the default's figures; the earlier one a different split
diff <(tail -n +2 "$dir/latest.txt") <(tail -n +2 "$dir/text.txt" | grep -v '^  5 ' | grep -v '^  2  *10 ') \
  > /dev/null || fail "the latest checkpoint by name differs from the default"
! diff -q <(tail -n +2 "$dir/first.txt") <(tail -n +2 "$dir/latest.txt") > /dev/null ||
  fail "the first checkpoint gave the latest's report"

"$utopia" run "$experiments/mmdp_qmix.json" --out "$dir/qmix" --set train.env_steps=100 \
  --set eval.interval=100000 --set eval.episodes=1 --quiet > "$dir/qmix.txt" 2>&1 ||
  fail "qmix run exited $?: $(cat "$dir/qmix.txt")"
set +e
"$utopia" inspect-filter "$dir/qmix" > "$dir/qmix_inspect.txt" 2>&1
code_qmix=$?
"$utopia" inspect-filter "$dir/utopia" --purify-from 21 > "$dir/range.txt" 2>&1
code_range=$?
"$utopia" inspect-filter "$dir/utopia" --purity-power 0.5 > "$dir/power.txt" 2>&1
code_power=$?
set -e
[ $code_qmix -eq 2 ] || fail "a QMIX run exited $code_qmix: $(cat "$dir/qmix_inspect.txt")"
grep -q "inspect-filter needs a model-based run" "$dir/qmix_inspect.txt" ||
  fail "$(cat "$dir/qmix_inspect.txt")"
[ $code_range -eq 2 ] || fail "--purify-from 21 exited $code_range: $(cat "$dir/range.txt")"
grep -q "purify-from must be in 1..20, got 21" "$dir/range.txt" || fail "$(cat "$dir/range.txt")"
[ $code_power -eq 2 ] || fail "--purity-power 0.5 exited $code_power: $(cat "$dir/power.txt")"
grep -q "purity-power must be in 1..64, got 0.5" "$dir/power.txt" || fail "$(cat "$dir/power.txt")"
echo "inspect-filter: ok"
