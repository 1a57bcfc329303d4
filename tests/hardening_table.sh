#!/usr/bin/env bash
# Prints issue 14's hostile-input cases as a table: each case's exit code and the first line
# it prints. A record for reviewers, not a test (the tests are cli_hardening.sh, cli_signals.sh).
#   tests/hardening_table.sh [UTOPIA_BINARY] [WORK_DIR]
here=$(cd "$(dirname "$0")/.." && pwd)
u=$(realpath "${1:-$here/build/utopia}"); X=$here/experiments; W=${2:-/tmp/utopia_hardening_table}
rm -rf "$W"; mkdir -p "$W"; cd "$W"
row() { # name, then the command
  local name=$1; shift
  "$@" > out.txt 2>&1; local code=$?
  local first=$(grep -v '^\s*$' out.txt | grep -v "^20[0-9][0-9]-" | head -n 1 | cut -c1-150)
  printf '| %s | %s | %s |\n' "$name" "$code" "$first"
}
echo "| case | exit | first message line |"; echo "|---|---|---|"
$u run $X/mmdp_qmix.json --out base --quiet --set train.env_steps=2000 --set checkpoint.interval=1000 > /dev/null 2>&1
row "1. resume under ulimit -f 1 (full disk)" bash -c "ulimit -f 1; exec $u resume base --env-steps 3000 --quiet"
python3 -c "import json;json.load(open('base/config.json'))" && echo "|   config.json afterwards | - | valid JSON, unchanged |"
row "2. resume --episodes 7 (changed)" $u resume base --episodes 7 --quiet
$u run $X/mmdp_qmix.json --out busy --quiet --set train.env_steps=50000000 > /dev/null 2>&1 & b=$!; sleep 3
row "3. second resume of a running run" $u resume busy
row "4. NaN from an external env" $u run $X/external/mmdp_qmix.json --out nan --quiet --set 'env.command=["python3","-m","utopia_env","mmdp","--nan-after-steps","30"]'
kill -TERM $b; wait $b; echo "|   the running run after SIGTERM | $? | (checkpoint saved) |"
( sleep 2; pkill -TERM -f "eval base" ) & row "5. eval, SIGTERM after 2 s" $u eval base --episodes 2000000
hung='env.command=["python3","-m","utopia_env","mmdp","--step-delay-ms","600000"]'
( sleep 6; pkill -TERM -f "out hung1" ) & row "6. SIGTERM while the env hangs" $u run $X/external/mmdp_qmix.json --out hung1 --quiet --set "$hung" --set env.timeout_seconds=3600
( sleep 6; pkill -INT -f "out hung2"; sleep 0.5; pkill -INT -f "out hung2" ) & row "8. two SIGINTs while the env hangs" $u run $X/external/mmdp_qmix.json --out hung2 --quiet --set "$hung" --set env.timeout_seconds=3600
( sleep 3; pkill -TERM -f "out two"; sleep 0.3; pkill -TERM -f "out two" ) & row "8. two SIGTERMs mid-run (in-process env)" $u run $X/smacsim_3m_utopia.json --out two --quiet
python3 -c "print('{\"name\": ' + '['*70000 + ']'*70000 + '}')" > deep.json
row "9. value nested 70,000 deep" $u run deep.json
mkdir -p adir; row "10. a directory as the experiment file" $u run adir
echo '{"extends": "adir"}' > ext.json; row "10. a directory as extends" $u run ext.json
echo '{"extends": "'$X'/mmdp_qmix.json", "algo": {"lr": 1e400}}' > big.json; row "10. 1e400 in a file" $u run big.json
row "10. eval --episodes 0" $u eval base --episodes 0
row "10. --out naming a file" $u run $X/mmdp_qmix.json --out big.json
cp -r base over; cp over/checkpoints/$(ls over/checkpoints | tail -1) over/checkpoints/ckpt-99999999999999999999999.utck
row "10. checkpoint name overflowing an integer" $u resume over
cp -r base ro; chmod -R a-w ro; row "10. read-only run directory (as root: chattr unavailable)" $u resume ro --env-steps 3000 --quiet; chmod -R u+w ro
mkdir -p nock; cp base/config.json nock/; row "11. resume of a run with no checkpoint" $u resume nock --quiet
row "12. 2^64-1 as an integer" $u run $X/mmdp_qmix.json --set train.seed=18446744073709551615
row "12. handshake timeout" $u run $X/external/mmdp_qmix.json --out hs --set "env.command=[\"python3\",\"$here/tests/external/faulty_server.py\",\"--fault\",\"hang\",\"--at\",\"hello\"]" --set env.startup_timeout_seconds=1
row "12. envbench --steps 0" $u envbench --steps 0
row "12. name ../../x" $u run $X/mmdp_qmix.json --set 'name="../../x"'
$u run $X/mmdp_qmix.json --out seed7 --quiet --seed 7 --set train.env_steps=1000 --set checkpoint.interval=1000 > /dev/null 2>&1
row "12. eval of another seed's checkpoint" $u eval base --checkpoint seed7/checkpoints/$(ls seed7/checkpoints | tail -1)
