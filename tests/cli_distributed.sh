#!/usr/bin/env bash
# Data parallel runs (`--nproc 2`, two local ranks on c10d/Gloo): shards and their
# digests, exact resume on 2 ranks, a resume on another number of ranks refused, a rank
# killed with SIGKILL, and ranks started with different configs.
set -euo pipefail
utopia=$1 experiments=$2 dir=$3
rm -rf "$dir"
mkdir -p "$dir"
fail() { echo "FAILED: $*" >&2; exit 1; }
python=python3
[ -x /usr/bin/python3 ] && python=/usr/bin/python3

# UTOPIA on mmdp, a few episodes of a light schedule: two env copies, one per rank; a
# row and an evaluation after every batch, so a run cut short has the rows of a whole one.
small=(--set train.num_envs=2 --set algo.prefill_steps=20 --set algo.model_updates_per_step=1
       --set algo.behaviour_updates_per_step=0.25 --set algo.behaviour.starts=32
       --set eval.interval=1 --set log.interval=1 --set eval.episodes=2 --set checkpoint.interval=20
       --quiet)
exp="$experiments/mmdp_utopia.json"

# Metrics rows without the timing columns (wall_seconds, charts/SPS, time/*).
rows() { "$python" "$(dirname "$0")/rows_without_timing.py" "$1"; }

# 1. A whole run on 2 ranks; every update checks that the ranks hold the same parameters.
"$utopia" run "$exp" "${small[@]}" --set train.episodes=10 --nproc 2 --check-every 1 \
  --out "$dir/whole" > "$dir/whole.txt" 2>&1 || fail "the 2-rank run exited $?: $(cat "$dir/whole.txt")"
grep -q "eval end step" "$dir/whole.txt" || fail "rank 0 printed no results"
[ -s "$dir/whole/log.txt" ] && [ -s "$dir/whole/log.rank1.txt" ] || fail "a rank's log is missing"
last=$(ls "$dir"/whole/checkpoints/ckpt-*.utck | grep -v rank | sort | tail -n 1)
shard="${last%.utck}.rank1.utck"
[ -f "$shard" ] || fail "no shard of rank 1 beside $last"
d0=$("$utopia" digest "$dir/whole" --checkpoint "$last" | grep fnv1a64)
d1=$("$utopia" digest "$dir/whole" --checkpoint "$shard" | grep fnv1a64)
[ "$d0" = "$d1" ] || fail "rank 0 and rank 1 hold different parameters: $d0 / $d1"
for f in "$dir"/whole/checkpoints/ckpt-*.rank1.utck; do
  [ -f "${f%.rank1.utck}.utck" ] || fail "the shard $f has no checkpoint of rank 0"
done

# 2. The same run to 5 episodes, then resumed on 2 ranks to 10: the same rows.
"$utopia" run "$exp" "${small[@]}" --set train.episodes=5 --nproc 2 --out "$dir/parts" \
  > "$dir/parts.txt" 2>&1 || fail "the first part exited $?: $(cat "$dir/parts.txt")"
"$utopia" resume "$dir/parts" --episodes 10 --nproc 2 --quiet > "$dir/resume.txt" 2>&1 ||
  fail "the 2-rank resume exited $?: $(cat "$dir/resume.txt")"
diff <(rows "$dir/whole/metrics.jsonl") <(rows "$dir/parts/metrics.jsonl") > "$dir/rows.diff" ||
  fail "the resumed run's rows differ from the whole run's: $(head -c 2000 "$dir/rows.diff")"

# 2b. SIGTERM to the launcher: both ranks stop at the same batch with a whole checkpoint
#     (exit 130).
"$utopia" run "$exp" "${small[@]}" --set train.episodes=100000 --nproc 2 --out "$dir/term" \
  > "$dir/term.txt" 2>&1 &
launcher=$!
for _ in $(seq 1 600); do
  [ -s "$dir/term/metrics.jsonl" ] && break
  sleep 0.1
done
kill -TERM "$launcher"
set +e
wait "$launcher"
code=$?
set -e
[ "$code" = 130 ] || fail "a 2-rank run stopped by SIGTERM exited $code: $(cat "$dir/term.txt")"
grep -q '"finished": false' "$dir/term/summary.json" || fail "the stopped run's summary says finished"
newest=$(ls "$dir"/term/checkpoints/ckpt-*.utck | grep -v rank | sort | tail -n 1)
[ -f "${newest%.utck}.rank1.utck" ] || fail "the stop's checkpoint $newest has no shard of rank 1"

# 3. A 2-rank checkpoint on 1 rank: refused, naming the ranks it needs.
set +e
"$utopia" resume "$dir/parts" --episodes 12 --quiet > "$dir/one.txt" 2>&1
code=$?
set -e
[ "$code" = 2 ] || fail "a 2-rank checkpoint resumed on 1 rank exited $code: $(cat "$dir/one.txt")"
grep -q "was written by a run on 2 rank(s); resume it on as many" "$dir/one.txt" ||
  fail "unexpected message: $(cat "$dir/one.txt")"

# 4. Rank 1 killed with SIGKILL mid-run: rank 0 stops within the timeout with an error
#    naming rank 1; every checkpoint left is whole.
"$utopia" run "$exp" "${small[@]}" --set train.episodes=100000 --nproc 2 --dist-timeout 20 \
  --out "$dir/killed" > "$dir/killed.txt" 2>&1 &
launcher=$!
for _ in $(seq 1 600); do
  ls "$dir"/killed/checkpoints/ckpt-*.rank1.utck > /dev/null 2>&1 && break
  sleep 0.1
done
rank_pid() {  # the launcher's child with RANK=$2 in its environment
  for p in $(pgrep -P "$1"); do
    if tr '\0' '\n' < "/proc/$p/environ" | grep -qx "RANK=$2"; then echo "$p"; fi
  done
}
rank1=$(rank_pid "$launcher" 1)
[ -n "$rank1" ] || fail "rank 1 of the launcher $launcher was not found"
kill -KILL "$rank1"
start=$(date +%s)
set +e
wait "$launcher"
code=$?
set -e
took=$(( $(date +%s) - start ))
[ "$code" = 1 ] || fail "the launcher exited $code after rank 1 was killed: $(cat "$dir/killed.txt")"
[ "$took" -le 30 ] || fail "rank 0 took ${took}s to stop (timeout 20 s)"
grep -q "rank 1 was ended by signal 9" "$dir/killed.txt" || fail "no word of rank 1: $(cat "$dir/killed.txt")"
grep -q "Stopped answering: rank 1 on" "$dir/killed.txt" ||
  fail "rank 0's error does not name rank 1: $(cat "$dir/killed.txt")"
for f in "$dir"/killed/checkpoints/ckpt-*.utck; do
  case "$f" in *.rank1.utck) continue ;; esac
  [ -f "${f%.utck}.rank1.utck" ] || fail "the checkpoint $f has no shard of rank 1"
  "$utopia" digest "$dir/killed" --checkpoint "$f" > /dev/null || fail "the checkpoint $f does not load"
done
# ... and the run resumes from its last whole checkpoint, on 2 ranks, to a budget a few
# episodes on.
episodes=$("$python" -c "import json, sys; print(int(json.loads(open(sys.argv[1]).readlines()[-1])['episodes']))" \
  "$dir/killed/metrics.jsonl")
"$utopia" resume "$dir/killed" --nproc 2 --episodes $((episodes + 4)) --quiet \
  > "$dir/killed_resume.txt" 2>&1 || fail "the resume after SIGKILL exited $?: $(cat "$dir/killed_resume.txt")"
grep -q '"finished": true' "$dir/killed/summary.json" || fail "the resumed run did not finish"

# 5. Rank 1 stopped with SIGSTOP (a hang): rank 0 gives up after the timeout, naming it.
"$utopia" run "$exp" "${small[@]}" --set train.episodes=100000 --nproc 2 --dist-timeout 4 \
  --out "$dir/hung" > "$dir/hung.txt" 2>&1 &
launcher=$!
for _ in $(seq 1 600); do
  [ -s "$dir/hung/metrics.jsonl" ] && break
  sleep 0.1
done
rank1=$(rank_pid "$launcher" 1)
rank0=$(rank_pid "$launcher" 0)
[ -n "$rank0" ] && [ -n "$rank1" ] || fail "the ranks of the launcher $launcher were not found"
kill -STOP "$rank1"
start=$(date +%s)
while kill -0 "$rank0" 2> /dev/null; do
  [ $(( $(date +%s) - start )) -le 30 ] || { kill -KILL "$rank0" "$rank1"; fail "rank 0 still waits after 30 s"; }
  sleep 0.2
done
kill -KILL "$rank1"
set +e
wait "$launcher"
set -e
grep -q "Stopped answering: rank 1 on" "$dir/hung.txt" ||
  fail "rank 0's error does not name the hung rank 1: $(cat "$dir/hung.txt")"

# 6. Ranks started by hand (as torchrun would) with different configs: refused at start.
port=$(( 20000 + RANDOM % 20000 ))
set +e
RANK=0 WORLD_SIZE=2 MASTER_ADDR=127.0.0.1 MASTER_PORT=$port "$utopia" run "$exp" "${small[@]}" \
  --set train.episodes=4 --out "$dir/mismatch" > "$dir/mismatch0.txt" 2>&1 &
first=$!
RANK=1 WORLD_SIZE=2 MASTER_ADDR=127.0.0.1 MASTER_PORT=$port "$utopia" run "$exp" "${small[@]}" \
  --set train.episodes=4 --set algo.behaviour.lr=0.01 --out "$dir/mismatch" > "$dir/mismatch1.txt" 2>&1
code1=$?
wait "$first"
code0=$?
set -e
[ "$code0" = 2 ] && [ "$code1" = 2 ] || fail "mismatched ranks exited $code0 and $code1"
grep -q "rank 1 does not run what rank 0 runs: its config differs at algo.behaviour.lr" \
  "$dir/mismatch0.txt" || fail "unexpected message: $(cat "$dir/mismatch0.txt")"

# 7. QMIX and MAPPO on 2 ranks, checked every update.
for algo in mmdp_qmix mmdp_mappo; do
  "$utopia" run "$experiments/$algo.json" --set train.env_steps=600 --set train.num_envs=2 \
    --set eval.interval=300 --nproc 2 --check-every 1 --quiet --out "$dir/$algo" \
    > "$dir/$algo.txt" 2>&1 || fail "$algo on 2 ranks exited $?: $(cat "$dir/$algo.txt")"
done
echo "ok"
