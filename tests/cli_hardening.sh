#!/usr/bin/env bash
# Failure paths that must lose nothing: one writer per run directory, a write that fails
# (a file-size limit standing in for a full disk) leaves config.json whole, NaN from an
# external env stops the run naming where it came from, and `utopia eval` stops at once
# on SIGTERM.
set -uo pipefail
utopia=$1 experiments=$2 dir=$3
rm -rf "$dir" "$dir".*
mkdir -p "$(dirname "$dir")"
fail() { echo "FAILED: $*" >&2; exit 1; }

# 1. A second process on a running run is refused (exit 2), naming the holder's PID.
"$utopia" run "$experiments/mmdp_qmix.json" --out "$dir" --quiet --set train.env_steps=5000000 \
  --set checkpoint.interval=1000 > "$dir.first.txt" 2>&1 &
first=$!
for _ in $(seq 100); do
  [ -s "$dir/.lock" ] && ls "$dir"/checkpoints/*.utck > /dev/null 2>&1 && break
  sleep 0.1
done
[ "$(cat "$dir/.lock")" = "$first" ] || fail "the lock file does not hold the run's PID"
"$utopia" resume "$dir" > "$dir.second.txt" 2>&1
code=$?
[ "$code" = 2 ] || fail "a second resume of a running run exited $code: $(cat "$dir.second.txt")"
grep -q "is in use by process $first" "$dir.second.txt" || fail "no holder PID: $(cat "$dir.second.txt")"
kill -TERM "$first"
wait "$first"
code=$?
[ "$code" = 130 ] || fail "the first run exited $code after SIGTERM"

# 2. config.json rewritten under a 1 KiB file-size limit (SIGXFSZ ignored, as on a full
# disk the write fails with an error): exit 1 naming the file and the error; the old
# config.json is untouched and the run resumes afterwards.
cp "$dir/config.json" "$dir.config.before"
(trap '' XFSZ; ulimit -f 1; exec "$utopia" resume "$dir" --env-steps 6000000 --quiet) \
  > "$dir.full.txt" 2>&1
code=$?
[ "$code" = 1 ] || fail "a resume that cannot write exited $code: $(cat "$dir.full.txt")"
grep -q "config.json.tmp\" failed: File too large" "$dir.full.txt" ||
  fail "the message does not name the file and the error: $(cat "$dir.full.txt")"
cmp -s "$dir/config.json" "$dir.config.before" || fail "config.json changed"
[ ! -e "$dir/config.json.tmp" ] || fail "a partial config.json.tmp was left"
python3 -c "import json; json.load(open('$dir/config.json'))" || fail "config.json is not valid JSON"

# 3. An external env that sends NaN: exit 1, the env, the field and the step named.
"$utopia" run "$experiments/external/mmdp_qmix.json" --out "$dir.nan" --quiet \
  --set 'env.command=["python3","-m","utopia_env","mmdp","--nan-after-steps","30"]' \
  --set train.env_steps=2000 > "$dir.nan.txt" 2>&1
code=$?
[ "$code" = 1 ] || fail "a NaN observation exited $code: $(cat "$dir.nan.txt")"
grep -q "non-finite value (nan) in obs (agent 0, feature 0) at step" "$dir.nan.txt" ||
  fail "the NaN is not located: $(cat "$dir.nan.txt")"
grep -q "stopped by an error: .*non-finite" "$dir.nan/log.txt" || fail "log.txt does not say why"

# 4. utopia eval stops on the first SIGTERM with 130 and prints no result.
"$utopia" eval "$dir" --episodes 20000000 > "$dir.eval.txt" 2>&1 &
evaluating=$!
# Signal it once utopia itself (not the shell before its exec) catches SIGTERM (signal 15,
# bit 14 of SigCgt): loading LibTorch on a busy machine can take longer than any fixed
# sleep, and until the handler is there the default action kills it.
binary=$(readlink -f "$utopia")
for _ in $(seq 1 600); do
  caught=$(awk '/^SigCgt:/ {print $2}' "/proc/$evaluating/status" 2> /dev/null || true)
  if [ "$(readlink "/proc/$evaluating/exe" 2> /dev/null)" = "$binary" ] && [ -n "$caught" ] &&
    (( (16#$caught >> 14) & 1 )); then
    break
  fi
  sleep 0.05
done
sleep 0.5  # into the episodes
kill -TERM "$evaluating"
start=$(date +%s)
wait "$evaluating"
code=$?
[ "$code" = 130 ] || fail "eval after SIGTERM exited $code: $(cat "$dir.eval.txt")"
[ $(( $(date +%s) - start )) -le 10 ] || fail "eval took more than 10 s to stop"
grep -q "stopped: evaluation stopped by a signal" "$dir.eval.txt" || fail "$(cat "$dir.eval.txt")"
grep -q "return" "$dir.eval.txt" && fail "eval printed a result after the signal"

# 5. The same file-size limit without SIGXFSZ ignored by the shell: utopia ignores it
# itself, so the write fails with a message instead of a silent kill.
(ulimit -f 1; exec "$utopia" resume "$dir" --env-steps 6000000 --quiet) > "$dir.xfsz.txt" 2>&1
code=$?
[ "$code" = 1 ] || fail "a resume under ulimit -f exited $code: $(cat "$dir.xfsz.txt")"
grep -q "failed: File too large" "$dir.xfsz.txt" || fail "no message: $(cat "$dir.xfsz.txt")"

# 6. eval refuses a checkpoint of another seed, as resume does, naming the key.
"$utopia" run "$experiments/mmdp_qmix.json" --out "$dir.seed7" --quiet --seed 7 \
  --set train.env_steps=1000 --set checkpoint.interval=1000 > "$dir.seed7.txt" 2>&1 ||
  fail "the seed-7 run failed: $(cat "$dir.seed7.txt")"
other=$(ls "$dir.seed7"/checkpoints/*.utck | tail -n 1)
"$utopia" eval "$dir" --checkpoint "$other" > "$dir.foreign.txt" 2>&1
code=$?
[ "$code" = 2 ] || fail "eval of another seed's checkpoint exited $code: $(cat "$dir.foreign.txt")"
grep -q "different experiment config (train.seed: 7 there, [0-9]* here)" "$dir.foreign.txt" ||
  fail "the differing key is not named: $(cat "$dir.foreign.txt")"
echo "ok"
