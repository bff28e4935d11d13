#!/usr/bin/env bash
# One device call (/work/.library/device) for issue 12: cold and warm time to quality, then the compile options
# (no autotuning, a 10 s check) and their profiles. The device returns at most 8 files, so results collect in /tmp/res and
# are packed into $OUT/setup_call.tgz after every step (a call cut off at its limit still returns what it had):
#   profile_<variant>.json   experiments/setup_profile.py --placeholder per compile setting (fresh process, no cache)
#   *_<name>.*               experiments/gpu_run.sh of each training run (cold: its own empty compile cache)
#
#   bash experiments/gpu_setup_call.sh [LIMIT_S]
set -uo pipefail
limit=${1:-560}
T0=$(date +%s)
dest=${OUT:-/tmp/out}
out=/tmp/res
mkdir -p "$dest" "$out"
pack() { tar czf /tmp/setup_call.tgz -C "$out" . && mv /tmp/setup_call.tgz "$dest/setup_call.tgz"; }
left() { echo $(( limit - ($(date +%s) - T0) )); }
[ -d /tmp/site/mujoco ] || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site "${WHEELS:-.whl}"/*.whl || exit 1
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
nproc > "$out/nproc.txt"
echo "installed at $(( $(date +%s) - T0 )) s"

declare -A FLAGS LOAD
FLAGS[default]=""; LOAD[default]=""
FLAGS[noautotune]="--xla_gpu_autotune_level=0"; LOAD[noautotune]=""
# an unknown XLA flag aborts the process: try a setting on a tiny program first (name, env assignments...)
setting_ok() {
  local name=$1; shift
  env "$@" timeout 60 python3 -c "import jax, jax.numpy as jnp; jax.jit(lambda x: x + 1)(jnp.ones(3)).block_until_ready()" \
    > "$out/try_$name.txt" 2>&1 || { echo "setting $name refused (try_$name.txt)"; return 1; }
}
profile() {  # variant
  local v=$1
  setting=(XLA_FLAGS="${FLAGS[$v]}"); [ -n "${LOAD[$v]}" ] && setting+=(CUDA_MODULE_LOADING="${LOAD[$v]}")
  setting_ok "$v" "${setting[@]}" || return
  [ "$(left)" -lt "${2:-300}" ] && { echo "skip profile $v: $(left) s left"; return; }
  local extra=(); [ "$v" = default ] && extra=(--start-states)  # once: the start states on the CPU and the GPU
  env "${setting[@]}" timeout 170 python3 experiments/setup_profile.py --placeholder --epoch-only "${extra[@]}" \
    --out "$out/profile_$v.json" > "$out/profile_$v.log" 2>&1
  tail -n 3 "$out/profile_$v.log"
  echo "profile $v done at $(( $(date +%s) - T0 )) s"
  pack
}
q="--set run.eval_every_epochs=1 --set run.stop_hip_rmse_rad=0.028 --set run.stop_knee_rmse_rad=0.035"
run() {  # name, cache dir, XLA_FLAGS, CUDA_MODULE_LOADING, extra args...
  local name=$1 cache=$2 flags=$3 load=$4; shift 4
  [ "$(left)" -lt "${RUN_MIN_S:-110}" ] && { echo "skip $name: $(left) s left"; return; }
  local setting=(XLA_FLAGS="$flags" GAIT_MJX_JAX_CACHE="$cache" OUT="/tmp/o_$name"); [ -n "$load" ] && setting+=(CUDA_MODULE_LOADING="$load")
  env "${setting[@]}" bash experiments/gpu_run.sh "$name" 2 $q "$@" > "$out/run_$name.txt" 2>&1
  cp /tmp/o_$name/train_$name.log /tmp/o_$name/time_to_quality_$name.json /tmp/o_$name/process_wall_$name.txt \
     /tmp/o_$name/metrics_$name.jsonl "$out/" 2>/dev/null
  grep -E "setup|compiled while|finished|stopped|feedforward:" "$out/train_$name.log" | head -n 12
  echo "$name done at $(( $(date +%s) - T0 )) s"
  pack
}
# The most telling runs first (a call may be cut short by the session's device time): cold and warm time to
# quality as shipped, then cold with a 10 s MJX check, then with no autotuning too, then (PROFILE=1, the default)
# the compile profiles, then that setting warm. Only the first run is cold for the OS's file cache as well.
noat="--xla_gpu_autotune_level=0"
setting_ok noautotune XLA_FLAGS="$noat" || noat=""
run cold_default /tmp/cache_a "" ""
run warm_default /tmp/cache_a "" ""
run cold_check10 /tmp/cache_c "" "" --set env.control.feedforward_check_s=10
run cold_noautotune_check10 /tmp/cache_b "$noat" "" --set env.control.feedforward_check_s=10
[ "${PROFILE:-1}" = 1 ] && profile default 200
[ "${PROFILE:-1}" = 1 ] && profile noautotune 150
run warm_noautotune_check10 /tmp/cache_b "$noat" "" --set env.control.feedforward_check_s=10
echo "all done at $(( $(date +%s) - T0 )) s"
