#!/usr/bin/env bash
# utopia render of a run directory whose env is wrapped (noisy 3m), at its latest and at
# a chosen checkpoint; a missing checkpoint and a checkpoint without a run are refused.
set -euo pipefail
utopia=$1 experiment=$2 dir=$3
rm -rf "$dir" "$dir".*.txt
mkdir -p "$(dirname "$dir")"
fail() { echo "FAILED: $*" >&2; exit 1; }

"$utopia" run "$experiment" --out "$dir" --seed 1 --set train.env_steps=400 \
  --set checkpoint.interval=200 --set eval.interval=400 --set eval.episodes=1 --quiet > "$dir.run.txt" 2>&1 ||
  fail "run exited $?: $(cat "$dir.run.txt")"
first=$(ls "$dir"/checkpoints/*.utck | sort | head -n 1)
[ "$first" != "$(ls "$dir"/checkpoints/*.utck | sort | tail -n 1)" ] || fail "one checkpoint only"

"$utopia" render --policy "$dir" --out "$dir.latest.svg" > "$dir.latest.txt" 2>&1 ||
  fail "render exited $?: $(cat "$dir.latest.txt")"
grep -Eq "wrote .*latest.svg: [0-9]+ steps, return" "$dir.latest.txt" || fail "$(cat "$dir.latest.txt")"
"$utopia" render --policy "$dir" --checkpoint "$first" --out "$dir.first.svg" --seed 2 \
  > "$dir.first.txt" 2>&1 || fail "render --checkpoint exited $?: $(cat "$dir.first.txt")"
grep -Eq "wrote .*first.svg: [0-9]+ steps, return" "$dir.first.txt" || fail "$(cat "$dir.first.txt")"
# The picture holds the smacsim units under the wrappers: 3 marines a side.
[ "$(grep -o '<circle' "$dir.first.svg" | wc -l)" -eq 6 ] || fail "expected 6 units in the SVG"

set +e
"$utopia" render --policy "$dir" --checkpoint "$dir/checkpoints/nowhere.utck" \
  --out "$dir.x.svg" > "$dir.missing.txt" 2>&1
code=$?
"$utopia" render --policy heuristic --checkpoint "$first" --out "$dir.x.svg" \
  > "$dir.heuristic.txt" 2>&1
code_heuristic=$?
set -e
[ $code -eq 2 ] || fail "a missing checkpoint exited $code: $(cat "$dir.missing.txt")"
grep -q "nowhere.utck" "$dir.missing.txt" || fail "the error does not name the file: $(cat "$dir.missing.txt")"
[ $code_heuristic -eq 2 ] || fail "--checkpoint with --policy heuristic exited $code_heuristic"
grep -q "a checkpoint belongs to a run directory" "$dir.heuristic.txt" ||
  fail "$(cat "$dir.heuristic.txt")"
[ ! -e "$dir.x.svg" ] || fail "a refused render wrote its file"
echo "render of a wrapped run: ok"
