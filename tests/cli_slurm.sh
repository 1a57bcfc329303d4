#!/usr/bin/env bash
# `utopia bench --launcher slurm` on a one-node Slurm cluster started here (slurmctld and
# slurmd on this machine, munge for authentication): a tiny suite runs as a job array,
# `utopia report` aggregates it, and a second submission finds nothing left to run.
# Needs root and Debian's Slurm: apt-get install slurmctld slurmd slurm-client munge.
# Without them it is skipped (exit 77); ctest -L slurm runs it alone.
set -euo pipefail
utopia=$(realpath "$1") source=$2 dir=$3
fail() { echo "FAILED: $*" >&2; exit 1; }
for tool in sbatch squeue slurmctld slurmd munged; do
  command -v "$tool" > /dev/null || { echo "skipped: $tool is not installed"; exit 77; }
done
[ "$(id -u)" = 0 ] || { echo "skipped: starting slurmctld and slurmd needs root"; exit 77; }
rm -rf "$dir"
mkdir -p "$dir"/{state,spool,log}
host=$(hostname)
export SLURM_CONF="$dir/slurm.conf"
cat > "$SLURM_CONF" <<EOF
ClusterName=utopiatest
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
SlurmctldPort=16817
SlurmdPort=16818
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
NodeName=$host CPUs=$(nproc) State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
if ! munge -n > /dev/null 2>&1; then
  mkdir -p /run/munge && chown munge:munge /run/munge
  runuser -u munge -- /usr/sbin/munged
  sleep 1
fi
stop_cluster() {  # and wait until both daemons are gone (their ports free again)
  for f in "$dir/slurmd.pid" "$dir/slurmctld.pid"; do
    [ -f "$f" ] && kill "$(cat "$f")" 2> /dev/null || true
  done
  for _ in $(seq 1 100); do
    [ -f "$dir/slurmd.pid" ] || [ -f "$dir/slurmctld.pid" ] || break
    sleep 0.1
  done
}
trap stop_cluster EXIT
slurmctld -c -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 1 100); do
  sinfo -h -o %t 2> /dev/null | grep -q idle && break
  sleep 0.2
done
sinfo -h -o %t | grep -q idle || fail "the one-node cluster did not come up: $(tail -n 5 "$dir"/log/*.log)"

suite="$source/tests/bench/tiny_suite.json"
out="$dir/suite"
"$utopia" bench "$suite" --preset quick --launcher slurm --out "$out" > "$dir/submit.txt" 2>&1 ||
  fail "submission exited $?: $(cat "$dir/submit.txt")"
grep -q "8 cells submitted as Slurm job array" "$dir/submit.txt" || fail "$(cat "$dir/submit.txt")"
job=$(sed -nE 's/.*job array ([0-9]+).*/\1/p' "$dir/submit.txt")
for _ in $(seq 1 600); do
  [ -z "$(squeue -h -j "$job" 2> /dev/null)" ] && break
  sleep 0.5
done
[ -z "$(squeue -h -j "$job")" ] || fail "the job array $job did not finish in 300 s"
"$utopia" report "$out" > "$dir/report.txt" 2>&1 || fail "report exited $?: $(cat "$dir/report.txt")"
rows=$(($(wc -l < "$out/results.csv") - 1))
[ "$rows" = 8 ] || fail "results.csv has $rows rows, not 8 (one per cell)"
! grep -q ",false," "$out/results.csv" || fail "a cell did not finish: $(cat "$out/results.csv")"
"$utopia" bench "$suite" --preset quick --launcher slurm --out "$out" > "$dir/again.txt" 2>&1
grep -q "every cell is done; nothing to submit" "$dir/again.txt" || fail "$(cat "$dir/again.txt")"
# One run over 2 ranks started by srun, as Slurm users start PyTorch: the ranks come from
# SLURM_PROCID and SLURM_NTASKS, the rendezvous from MASTER_ADDR and MASTER_PORT.
MASTER_ADDR=127.0.0.1 MASTER_PORT=$(( 20000 + RANDOM % 20000 )) \
  srun --ntasks=2 --cpus-per-task=1 "$utopia" run "$source/experiments/mmdp_qmix.json" \
  --set train.env_steps=600 --set train.num_envs=2 --set eval.interval=300 --check-every 1 \
  --quiet --out "$dir/srun" > "$dir/srun.txt" 2>&1 || fail "srun of 2 ranks exited $?: $(cat "$dir/srun.txt")"
grep -q '"finished": true' "$dir/srun/summary.json" || fail "the srun run did not finish"
grep -q '"ranks": 2' "$dir/srun/summary.json" || fail "the srun run was not on 2 ranks"
ls "$dir"/srun/checkpoints/ckpt-*.rank1.utck > /dev/null || fail "no shard of rank 1"
echo "ok (job array $job, and a 2-rank run under srun)"
