#!/usr/bin/env bash
# Data-parallel cost on this machine: one experiment run on 1 rank and on 2 local ranks
# (--nproc 2) with the same global batch (train.num_envs copies in all), one LibTorch
# thread per rank. Prints env steps/s and updates/s of each, and for 2 ranks the share
# of wall time rank 0 spends in gradient allreduces and the bytes per allreduce.
#   bash tools/distributed_bench.sh EXPERIMENT.json WORK_DIR [--set KEY=VALUE ...]
# Figures from summary.json ("distributed" holds rank 0's collective counters).
set -euo pipefail
if [ $# -lt 2 ]; then
  echo "usage: bash tools/distributed_bench.sh EXPERIMENT.json WORK_DIR [--set KEY=VALUE ...]" >&2
  exit 2
fi
experiment=$1 work=$2
shift 2
cd "$(dirname "$0")/.."
utopia=build/utopia
python=python3
[ -x /usr/bin/python3 ] && python=/usr/bin/python3
rm -rf "$work"
mkdir -p "$work"
"$utopia" run "$experiment" "$@" --quiet --out "$work/ranks1" > "$work/ranks1.txt" 2>&1
"$utopia" run "$experiment" "$@" --quiet --nproc 2 --check-every 0 --out "$work/ranks2" \
  > "$work/ranks2.txt" 2>&1
"$python" - "$work" <<'EOF'
import json, sys
work = sys.argv[1]
print(f"{'ranks':>5} {'env steps':>9} {'updates':>7} {'wall s':>7} {'steps/s':>8} {'updates/s':>9} "
      f"{'allreduce share':>15} {'allreduces':>10} {'KiB each':>8}")
for n in (1, 2):
    s = json.load(open(f"{work}/ranks{n}/summary.json"))
    wall = s["wall_seconds"]
    line = (f"{n:>5} {s['env_steps']:>9} {s['updates']:>7} {wall:>7.1f} {s['env_steps'] / wall:>8.1f} "
            f"{s['updates'] / wall:>9.2f}")
    d = s.get("distributed")
    if d:
        g = d["gradient_allreduce"]
        line += (f" {g['seconds'] / d['seconds_here']:>15.1%} {g['calls']:>10} "
                 f"{g['bytes'] / max(1, g['calls']) / 1024:>8.1f}")
    print(line)
EOF
