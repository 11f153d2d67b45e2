#!/usr/bin/env bash
# The GPU queue, run by benchmarks/device/lease.sh under setsid: jobs from pinned code in
# /tmp/lease/snap/CODE (benchmarks/device/pin_code.sh), writing into /tmp/lease/runs/<results
# path> (unpack $OUT/runs.tgz here over results/ with
# `tar xzf runs.tgz --strip-components=1 -C results`). A job that fails does not stop the
# queue. This lease: the MJX FetchReach run (10 seeds, 11 methods, issue 41) resumed from its
# checkpoint (iteration 30 of 50 on 2026-12-22) on the GPU with 4 CPU cores for its host work,
# and beside it, on the other cores with the GPU unused, the C-MuJoCo FetchReach GP-BO rows
# under the paper's 400-point protocol (issue 42) from their checkpoint. Once the MJX run is
# done (so that nothing else uses the GPU), the Warp benchmark (benchmarks/mjx_warp.py, main's
# code pinned as $bench) at the sweep's batches, if warp-lang's parts have come: carry
# .wp-stage's zstandard wheel and one part a call in .wp/ (benchmarks/device/warp_parts.sh),
# and an empty file .wp/ALL with the last. Each sweep checkpoints every iteration
# (pre-collection: every few rows), so a lease that ends loses at most what was in flight.
set -u
lease=/tmp/lease runs=/tmp/lease/runs
mjx=06d7e7af1b66 c_gp=dc53f1535744 bench=${BENCH_CODE:-d0aca82fea5f}
export PYTHONUNBUFFERED=1 JAX_CACHE_DIR=$lease/jax_cache
cores=$(nproc)
job() {  # job NAME CODE COMMAND...
  local name=$1 code=$lease/snap/$2; shift 2
  echo "== $name start $(date -u +%T)"
  (cd "$code" && PYTHONPATH=$code:/tmp/site:$lease/robotics "$@")
  echo "== $name rc=$? $(date -u +%T)"
}
c_gp() {  # c_gp SYSTEM: the C-MuJoCo GP-BO rows of one system, on cores 4..
  JAX_PLATFORMS=cpu job "c_gp $1" $c_gp taskset -c 4-$((cores - 1)) python -m experiments.sweep \
    --systems "$1" --methods gp-homo,gp-hetero --seeds 3 --iterations 50 --chunk-iterations 1 \
    --system-option "$1.impl=c" --no-progress --out $runs/paper/${1}_c_gp \
    > $lease/c_gp_$1.log 2>&1
}
mkdir -p $runs/paper
for folder in fetch_reach fetch_reach_c_gp; do
  [ -d $lease/results_in/paper/$folder ] && cp -rn $lease/results_in/paper/$folder $runs/paper/
done
c_gp fetch_reach &
job "mjx fetch_reach" $mjx taskset -c 0-3 python -m experiments.sweep --no-progress --seeds 10 \
  --iterations 50 --systems fetch_reach --methods all --chunk-iterations 1 \
  --out $runs/paper/fetch_reach
for _ in $(seq 120); do [ -f $lease/wp/ALL ] && break; sleep 10; done
if [ -f $lease/wp/ALL ] && mkdir -p /tmp/wp && cp $lease/wp/* /tmp/wp/ && source benchmarks/device/warp_install.sh; then
  for spec in half_cheetah:12100 fetch_reach:3600; do
    job "warp ${spec%%:*}" $bench python -m benchmarks.mjx_warp --systems ${spec%%:*} \
      --batch ${spec##*:} --steps 100 --repeats 5 --out $runs/mjx_warp_${spec%%:*}_gpu.md
  done
else
  echo "== warp benchmark not run: warp-lang's parts did not all come"
fi
wait
tail -n 3 $lease/c_gp_*.log
echo "queue done $(date -u +%T)"
