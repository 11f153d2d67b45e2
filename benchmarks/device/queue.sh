#!/usr/bin/env bash
# The GPU queue, run by benchmarks/device/lease.sh under setsid: jobs from pinned code in
# /tmp/lease/snap/CODE (benchmarks/device/pin_code.sh), writing into /tmp/lease/runs/<results
# path> (unpack $OUT/runs.tgz here and copy runs/paper/* over results/paper/). A job that
# fails does not stop the queue. Written 2026-12-22 after both MJX 10-seed runs finished.
# On the GPU, one job at a time (main's code at c27b022 pinned as $main): each finished MJX
# system's final choices on 100 fresh episodes (issue 41; the paper's seven methods' best
# observed points: 7,000 episodes, about 6 sweep iterations' work), then the Panda under STORM's
# reacher cost (issue 16, part 6; code 65b6568, as the Panda's run) into its own folder,
# checkpointed every 5 iterations. On the CPU cores 4.. beside it (the GPU unused), the C-MuJoCo
# runs of the paper's five non-GP methods extended from 3 to 10 seeds (issue 42; seeds 0-2
# stay as they are, code 8b0371c as theirs): the cheetah's from the 2-core VM's checkpoint,
# then FetchReach's; then the paper's GP-BO rows from 3 to 10 seeds (code dc53f15, as theirs;
# each new seed's 400-point pre-collection first), the cheetah's, then FetchReach's. Each
# sweep checkpoints every iteration, so a lease that ends loses at most what was in flight;
# a final choice is one process (lost if the lease ends within it).
set -u
lease=/tmp/lease runs=/tmp/lease/runs
main=c27b02273649 c_runs=8b0371cf792d c_gp=dc53f1535744 storm=65b6568bf16b
export PYTHONUNBUFFERED=1 JAX_CACHE_DIR=$lease/jax_cache
cores=$(nproc)
job() {  # job NAME CODE COMMAND...
  local name=$1 code=$lease/snap/$2; shift 2
  echo "== $name start $(date -u +%T)"
  (cd "$code" && PYTHONPATH=$code:/tmp/site:$lease/robotics "$@")
  echo "== $name rc=$? $(date -u +%T)"
}
c_seeds() {  # c_seeds SYSTEM: the five non-GP methods on C MuJoCo, seeds 3-9 added, cores 4..
  JAX_PLATFORMS=cpu job "c 10 seeds $1" $c_runs taskset -c 4-$((cores - 1)) python -m \
    experiments.sweep --systems "$1" --methods random,bore-mlp,bore-rf,tpe,cmaes --seeds 10 \
    --iterations 50 --chunk-iterations 1 --system-option "$1.impl=c" --no-progress \
    --out $runs/paper/${1}_c > $lease/c_$1.log 2>&1
}
mkdir -p $runs/paper
for folder in half_cheetah fetch_reach half_cheetah_c fetch_reach_c half_cheetah_c_gp \
  fetch_reach_c_gp panda_reach_storm; do
  [ -d $lease/results_in/paper/$folder ] && cp -rn $lease/results_in/paper/$folder $runs/paper/
done
rm -f $runs/paper/*/.lock
c_gp_seeds() {  # c_gp_seeds SYSTEM: the paper's GP-BO (400 pre-collected points) seeds 3-9 added
  JAX_PLATFORMS=cpu job "c gp 10 seeds $1" $c_gp taskset -c 4-$((cores - 1)) python -m \
    experiments.sweep --systems "$1" --methods gp-homo,gp-hetero --seeds 10 --iterations 50 \
    --chunk-iterations 1 --system-option "$1.impl=c" --no-progress \
    --out $runs/paper/${1}_c_gp > $lease/c_gp_$1.log 2>&1
}
(c_seeds half_cheetah; c_seeds fetch_reach; c_gp_seeds half_cheetah; c_gp_seeds fetch_reach) &
for system in half_cheetah fetch_reach; do  # the paper's seven, best observed: 7,000 episodes
  job "final choices $system" $main taskset -c 0-3 python -m experiments.final_choice \
    $runs/paper/$system --episodes 100 --choices best_observed \
    --methods random,bore-mlp,bore-rf,gp-homo,gp-hetero,tpe,cmaes
done
job "panda storm" $storm taskset -c 0-3 python -m experiments.sweep --systems panda_reach \
  --methods all --seeds 10 --iterations 50 --no-progress --chunk-iterations 5 \
  --system-option panda_reach.cost=storm --out $runs/paper/panda_reach_storm
wait
tail -n 3 $lease/c_*.log $lease/c_gp_*.log 2>/dev/null
echo "queue done $(date -u +%T)"
