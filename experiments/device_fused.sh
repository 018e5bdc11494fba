#!/bin/sh
# The fused collision kernel on a GPU (device tool): 01's collision rows for both checks, then the
# planner with collision="fused" against "xla" (18, one process, warm calls alternated).
# Run from the repository root with PYTHONPATH and JAXPLAN_MBM_DIR set; results under $OUT.
set -u
timeout 200 python3 experiments/01_collision_throughput.py --checks is_free is_fused --obstacles 20 --out "$OUT/01" 2>&1 | grep -v -i warn | tail -40
timeout 300 python3 experiments/18_config_ab.py --B 4096 --repeats 2 --variants "xla:" "fused:collision=fused" --out "$OUT/18" 2>&1 | grep -v -i warn | tail -12
