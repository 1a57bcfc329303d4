#!/usr/bin/env bash
# Signals while an external env hangs, and what an env starts: a SIGTERM ends the wait
# within seconds (exit 130, saying which checkpoint resume continues from), a second
# signal stops at once (exit 3), and after either, or a kill -9 of utopia, neither the
# env's server nor the process it started (a `sleep` standing in for StarCraft II) is
# left running.
set -uo pipefail
utopia=$1 experiments=$2 dir=$3
rm -rf "$dir" "$dir".*
mkdir -p "$(dirname "$dir")"
fail() { echo "FAILED: $*" >&2; exit 1; }

# Starts a run on the Python mmdp whose every step takes 10 minutes; sets `run` (the
# utopia PID), `server` and `grandchild` once the server has started its sleeper.
start_hung_run() {
  local out=$1
  "$utopia" run "$experiments/external/mmdp_qmix.json" --out "$out" --quiet \
    --set "env.command=[\"python3\",\"-m\",\"utopia_env\",\"mmdp\",\"--step-delay-ms\",\"600000\",\"--spawn-grandchild\",\"$out.pid\"]" \
    --set env.timeout_seconds=3600 > "$out.txt" 2>&1 &
  run=$!
  # The first server answers only the spec query and goes; the run's own one is started
  # before the trainer logs "starting", and the run is in its first step soon after.
  for _ in $(seq 600); do
    grep -q "starting" "$out/log.txt" 2> /dev/null && break
    sleep 0.05
  done
  sleep 1
  for _ in $(seq 200); do
    grandchild=$(cat "$out.pid" 2> /dev/null)
    server=$(awk '{print $4}' "/proc/$grandchild/stat" 2> /dev/null)
    [ -n "$server" ] && [ "$server" != 1 ] && break
    sleep 0.05
  done
  [ -n "$server" ] && [ "$server" != 1 ] ||
    fail "the server did not start its sleeper: $(cat "$out.txt")"
}

# Gone, or a zombie left for whoever reaps orphans, within 5 s.
ended() {
  for _ in $(seq 100); do
    local state
    state=$(awk '{print $3}' "/proc/$1/stat" 2> /dev/null) || return 0
    [ -z "$state" ] || [ "$state" = Z ] && return 0
    sleep 0.05
  done
  return 1
}

# 1. SIGTERM while the env hangs: exit 130 within 10 s; server and sleeper ended.
start_hung_run "$dir.term"
kill -TERM "$run"
start=$(date +%s)
wait "$run"
code=$?
[ "$code" = 130 ] || fail "SIGTERM during a hung step exited $code: $(cat "$dir.term.txt")"
[ $(( $(date +%s) - start )) -le 10 ] || fail "the hung wait took more than 10 s to end"
grep -q "a stop signal arrived while waiting for the external env" "$dir.term.txt" ||
  fail "no reason given: $(cat "$dir.term.txt")"
grep -q "it has no checkpoint yet, so resume starts it from the beginning" "$dir.term.txt" ||
  fail "the message does not say what resume does: $(cat "$dir.term.txt")"
grep -q "stopped by a signal" "$dir.term/log.txt" || fail "log.txt does not say why"
ended "$server" || fail "the env server outlived the run"
ended "$grandchild" || fail "the process the env started outlived the run"

# 2. Two SIGTERMs: the second stops at once with exit 3, and says so.
start_hung_run "$dir.twice"
kill -TERM "$run"
sleep 0.5
kill -TERM "$run"
wait "$run"
code=$?
[ "$code" = 3 ] || fail "a second SIGTERM exited $code: $(cat "$dir.twice.txt")"
grep -q "second signal: stopped at once, nothing saved since the last complete checkpoint" \
  "$dir.twice.txt" || fail "the second signal is not explained: $(cat "$dir.twice.txt")"
ended "$server" || fail "the env server outlived a second signal"
ended "$grandchild" || fail "the process the env started outlived a second signal"

# 3. kill -9 of utopia itself: the server gets SIGTERM from the kernel and ends its group.
start_hung_run "$dir.kill"
kill -KILL "$run"
wait "$run" 2> /dev/null
ended "$server" || fail "the env server outlived a kill -9 of utopia"
ended "$grandchild" || fail "the process the env started outlived a kill -9 of utopia"
echo "ok"
