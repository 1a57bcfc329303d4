#!/usr/bin/env bash
# An external env whose child crashes mid-run: the run stops with exit code 1 and an
# error naming the child, its request and its stderr; the checkpoint written before the
# crash is intact (eval loads it); and no child process is left running.
set -euo pipefail
utopia=$1 experiment=$2 server=$3 dir=$4
rm -rf "$dir"
mkdir -p "$(dirname "$dir")"
fail() { echo "FAILED: $*" >&2; exit 1; }

set +e
"$utopia" run "$experiment" --out "$dir" --quiet --set checkpoint.interval=300 \
  --set "env.command=[\"python3\", \"$server\", \"--fault\", \"crash\", \"--after\", \"700\"]" \
  > "$dir.run.txt" 2>&1
code=$?
set -e
[ "$code" = 1 ] || fail "the run exited $code, expected 1: $(cat "$dir.run.txt")"
grep -q "failed answering step" "$dir.run.txt" || fail "no request in: $(cat "$dir.run.txt")"
grep -q "faulty_server.py" "$dir.run.txt" || fail "no command in: $(cat "$dir.run.txt")"
grep -q "crashing on purpose" "$dir.run.txt" || fail "no stderr in: $(cat "$dir.run.txt")"
ls "$dir"/checkpoints/*.utck > /dev/null 2>&1 || fail "no checkpoint before the crash"
# The child of each training copy crashed after 700 steps; evaluation starts fresh ones.
"$utopia" eval "$dir" --episodes 2 > "$dir.eval.txt" 2>&1 || fail "eval of the checkpoint: $(cat "$dir.eval.txt")"
# No process left whose command line is the server's (a scan of /proc: no procps needed).
for p in /proc/[0-9]*; do
  cmd=$(tr '\0' ' ' < "$p/cmdline" 2> /dev/null || true)
  case "$cmd" in "python3 $server"*) fail "a child outlived the run: ${p#/proc/} $cmd" ;; esac
done
echo "ok: $(grep -m1 'failed answering' "$dir.run.txt")"
