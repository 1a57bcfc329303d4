"""Prints a metrics.jsonl's rows without the columns that measure time (wall_seconds,
charts/SPS, time/*), keys sorted: two runs with the same numbers print the same lines.
    python3 tests/rows_without_timing.py RUN_DIR/metrics.jsonl"""
import json
import sys

for line in open(sys.argv[1]):
    row = json.loads(line)
    print(json.dumps({k: v for k, v in row.items()
                      if k not in ("wall_seconds", "charts/SPS") and not k.startswith("time/")},
                     sort_keys=True))
