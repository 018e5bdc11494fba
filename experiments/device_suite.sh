#!/usr/bin/env bash
# The GPU benchmark suite, for the device machine (one H100): installs the wheels, runs 01, 02,
# 17, 03 (when the ompl wheel is in wheels/) and 05 at GPU sizes within about 10 minutes, writes every
# JSON into $OUT and prints the targets table. Run from the repository root:
#
#   bash experiments/device_suite.sh
#
# Sizes can be changed without editing (defaults in brackets):
#   SUITE_COLLISION_MAX_BATCH [1048576]   SUITE_BATCHES ["1 1024 16384"]
#   SUITE_SETS ["tabletop20 orchard0.25 orchard0.15 orchard0.35"] (orchards share one compile; run in this order)
#   SUITE_PEERS_N [8]   SUITE_COLD_B [16]   SUITE_HOST_ASTAR_BATCHES ["256"]   SUITE_SKIP ["" or e.g. "03 05"]
# 02h re-runs 02's table-top set with the host A* backend ($OUT/host_astar), the device backend's baseline;
# 02c times the single problem with XLA command buffers for whole loops ($OUT/cmdbuf); 17 compares
# K extensions per IRRT pass (SUITE_KS ["1 16 64"]).
# Each step has its own time limit (seconds: T01 [150], T02 [240], T02H [200], T02C [90], T17 [150], T03 [60], T05 [120]), so one slow
# step cannot take the others' time; 01 and 02 write their JSON after every scene / problem set, so
# a step cut short keeps what it measured.
set -u
cd "$(dirname "$0")/.."
OUT=${OUT:-/tmp/jaxplan_device_out}
mkdir -p "$OUT"
T0=$(date +%s)

python3 -m pip install -q --no-deps --target .pk wheels/*.whl 2>&1 | grep -v "^WARNING: Target directory" | tail -3
export PYTHONPATH=$PWD/.pk:$PWD
export JAXPLAN_MBM_DIR=$PWD/wheels/mbm        # ur5_spherized.urdf + ur5.srdf (the problem tarball is not on the device)
export JAXPLAN_BENCH_CONTENDED=0              # the device machine runs this suite alone
export XLA_PYTHON_CLIENT_PREALLOCATE=false    # 05 starts several processes one after another

python3 - <<'EOF'
import jax
print("jax", jax.__version__, "devices", jax.devices())
EOF

skip() { case " ${SUITE_SKIP:-} " in *" $1 "*) return 0 ;; esac; return 1; }
step() {  # step NN SECONDS command...
  local nn=$1 lim=$2; shift 2
  if skip "$nn"; then echo "== $nn skipped (SUITE_SKIP)"; return; fi
  echo "== $nn (limit ${lim} s): $*"
  local t=$(date +%s)
  timeout --signal=INT --kill-after=10 "$lim" "$@" 2>&1 | grep -v -E "leaked (type|function|instance)|skipped remainder|nanobind" | tail -40
  local rc=${PIPESTATUS[0]}
  echo "== $nn done in $(( $(date +%s) - t )) s (exit $rc$( [ "$rc" = 124 ] && echo ': time limit, partial output kept' ))"
}

step 01 "${T01:-150}" python3 experiments/01_collision_throughput.py --out "$OUT" --max-batch "${SUITE_COLLISION_MAX_BATCH:-1048576}" \
  --chunk 1048576 --repeats 5
# shellcheck disable=SC2086
step 02 "${T02:-240}" python3 experiments/02_planning.py --out "$OUT" --batches ${SUITE_BATCHES:-1 1024 16384} \
  --sets ${SUITE_SETS:-tabletop20 orchard0.25 orchard0.15 orchard0.35} --repeats 2 --latency-n 20
# The baseline of the device A* backend (the GPU default), same machine and call: the host backend.
# shellcheck disable=SC2086
step 02h "${T02H:-200}" python3 experiments/02_planning.py --out "$OUT/host_astar" --batches ${SUITE_HOST_ASTAR_BATCHES:-256} \
  --sets tabletop20 --repeats 2 --latency-n 0 --astar-backend host
# The single-problem latency once more with XLA:GPU command buffers for loops and conditionals
# (CUDA graphs of whole while loops): a tree's pass is hundreds of small kernels, launched one by
# one by default. Outputs in $OUT/cmdbuf, apart from the default-flag results.
# shellcheck disable=SC2086
XLA_FLAGS="${XLA_FLAGS:-} --xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE" \
  step 02c "${T02C:-90}" python3 experiments/02_planning.py --out "$OUT/cmdbuf" --batches 1 --sets tabletop20 --repeats 2 --latency-n 10
# K extensions per IRRT pass, where a pass costs its launches: passes, per-pass time, plan() latency.
# shellcheck disable=SC2086
step 17 "${T17:-150}" python3 experiments/17_rrt_extensions.py --out "$OUT" --ks ${SUITE_KS:-1 16 64} --latency-n 8 --repeats 2
if ls wheels/ompl-*.whl >/dev/null 2>&1; then
  step 03 "${T03:-60}" python3 experiments/03_peers.py --out "$OUT" --tabletop "${SUITE_PEERS_N:-8}" --mbm-per-family 0 --timeout 5
else
  echo "== 03 skipped: no ompl wheel in wheels/"
fi
step 05 "${T05:-120}" python3 experiments/05_cold_warm.py --out "$OUT" --B "${SUITE_COLD_B:-16}" --cache-only

echo "== suite: $(( $(date +%s) - T0 )) s in all; outputs in $OUT:"
ls "$OUT"
python3 experiments/write_benchmarks.py --results "$OUT" --out "$OUT/BENCHMARKS.device.md" >/dev/null &&
  sed -n '/^## Targets/,/^## 01/p' "$OUT/BENCHMARKS.device.md" | grep "^|"
