#!/usr/bin/env bash
# The GPU queue, run by benchmarks/device/lease.sh under setsid: one job after another,
# each from pinned code in /tmp/lease/snap/CODE (benchmarks/device/pin_code.sh), writing
# into /tmp/lease/runs/<results path> (unpack $OUT/runs.tgz here over results/ with
# `tar xzf runs.tgz --strip-components=1 -C results`). A job that fails does not stop the
# queue. Order: issue 30's short runs, then the Warp benchmark (once every part of
# benchmarks/device/warp_parts.sh has come), then the Half-Cheetah checkpoint, resumed.
set -u
lease=/tmp/lease runs=/tmp/lease/runs
head=3ad57decda84 mjx=06d7e7af1b66
export PYTHONUNBUFFERED=1 JAX_CACHE_DIR=$lease/jax_cache
job() {  # job NAME CODE COMMAND...
  local name=$1 code=$lease/snap/$2; shift 2
  echo "== $name start $(date -u +%T)"
  (cd "$code" && PYTHONPATH=$code:/tmp/site:$lease/robotics "$@")
  echo "== $name rc=$? $(date -u +%T)"
}
sweep() { job "$1" "$2" python -m experiments.sweep --no-progress --seeds 10 --iterations 50 "${@:3}"; }

sweep panda_wide $head --systems panda_reach --system-option panda_reach.ranges=wide \
  --methods random,bore-mlp,bore-rf,gp-homo,gp-hetero,tpe,cmaes --chunk-iterations 5 \
  --out $runs/panda_wide/gpu_full
job "final_choice panda_wide/gpu_full" $head python -m experiments.final_choice \
  $runs/panda_wide/gpu_full --episodes 100
# the pre-fitted GP-BO's model-ranked choices evaluate its 400 points again (slow on a CPU)
for run in paper/pendulum_gp_pretrained paper/pendulum_lambda_log_gp; do
  job "final_choice $run" $head python -m experiments.final_choice $lease/results_in/$run \
    --episodes 100 --out $runs/$run
done

# the Warp benchmark, once the parts are here (waits up to 5 minutes for the last one)
for _ in $(seq 60); do ls $lease/wp/zstandard-*.whl >/dev/null 2>&1 && break; sleep 5; done
if ls $lease/wp/zstandard-*.whl >/dev/null 2>&1; then
  (rm -rf /tmp/wp; ln -s $lease/wp /tmp/wp; export PYTHONPATH=/tmp/site
   source $lease/snap/$head/benchmarks/device/warp_install.sh)
  for spec in "fetch_reach 3600" "half_cheetah 12100"; do
    set -- $spec
    job "mjx_warp $1" $head timeout 300 python -m benchmarks.mjx_warp --systems $1 --batch $2 \
      --steps 100 --repeats 5 --out $runs/mjx_warp_$1_gpu.md
  done
fi

mkdir -p $runs/paper; cp -rn $lease/results_in/paper/half_cheetah $runs/paper/
sweep half_cheetah $mjx --systems half_cheetah --methods all --chunk-iterations 1 \
  --out $runs/paper/half_cheetah
echo "queue done $(date -u +%T)"
