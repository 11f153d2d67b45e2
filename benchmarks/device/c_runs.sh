#!/usr/bin/env bash
# The C-MuJoCo runs (results/paper/*_c, issue 42) continued on a lent machine's CPU cores,
# the GPU left unused (JAX_PLATFORMS=cpu), so that the run stays one computation on one
# kind of device: its chunks are the same program as here, on 16 cores instead of 2.
#   CODE=COMMIT [METHODS=a,b] [FOLDER=_c] bash benchmarks/device/c_runs.sh SECONDS SYSTEM [SYSTEM ...]
# (defaults: the five methods without GP-BO into results/paper/SYSTEM_c; the GP-BO rows:
#  METHODS=gp-homo,gp-hetero FOLDER=_c_gp)
# Carry .whl, .snap/CODE and .robotics (FetchReach's XML). Each system's sweep resumes
# from its committed checkpoint, checkpoints every iteration (--chunk-iterations 1) and is
# stopped by `timeout` at SECONDS (SIGTERM, then SIGKILL 20 s later: a sweep that stops at its
# next checkpoint in time exits 143, one that does not loses the iteration in flight); the folders
# come back as $OUT/c_runs.tgz, to unpack here with `tar xzf` and commit.
# Expects benchmarks/device/device_setup.sh to have been sourced.
set -u
limit=$1
shift
repo=$PWD
code=$repo/.snap/${CODE:?CODE=commit of the run}
[ -d "$code/amppi" ] || { echo "no pinned code at .snap/$CODE"; exit 2; }
export JAX_PLATFORMS=cpu
nproc; date -u
for system in "$@"; do
  (cd "$code" && PYTHONPATH=$code:${PYTHONPATH:-} timeout -k 20 "$limit" python -m experiments.sweep \
    --systems "$system" --methods "${METHODS:-random,bore-mlp,bore-rf,tpe,cmaes}" --seeds 3 --iterations 50 \
    --chunk-iterations 1 --system-option "$system.impl=c" --no-progress \
    --out "$repo/results/paper/${system}${FOLDER:-_c}" > "$OUT/$system.log" 2>&1
   echo "$system: rc=$? $(date -u)" >> "$OUT/$system.log") &
done
wait
tail -n 5 "$OUT"/*.log
tar czf "$OUT/c_runs.tgz" results/paper/*"${FOLDER:-_c}"
