#!/usr/bin/env bash
# One device call (/work/.library/device) at the named configs as they stand: time to the method's quality
# cold and warm (issue 12), then a run of the gpu config for FULL_MIN minutes (default 3) with quality targets
# it cannot reach, whose checkpoint `gait-mjx eval` reads on the CPU (the README's GPU row). The device returns
# at most 8 files, so everything is packed into $OUT/call.tgz after each step (a call cut off at its limit
# still returns what it had): ttq_cold/, ttq_warm/, full/ (each gpu_run.sh's files), run_*.txt. FULL_MIN=0: no full run.
#
#   bash experiments/gpu_gains_call.sh      (carry [".whl"]; docs/training.md, "On a GPU")
set -uo pipefail
dest=${OUT:-/tmp/out}
res=/tmp/res
mkdir -p "$dest" "$res"
T0=$(date +%s)
pack() { tar czf /tmp/call.tgz -C "$res" . && mv /tmp/call.tgz "$dest/call.tgz"; }
q="--set run.eval_every_epochs=1 --set run.stop_hip_rmse_rad=0.028 --set run.stop_knee_rmse_rad=0.035"
for name in cold warm; do  # one compile cache: the first run fills it, the second reads it
  GAIT_MJX_JAX_CACHE=/tmp/cache OUT="$res/ttq_$name" bash experiments/gpu_run.sh "ttq_$name" 2 $q \
    > "$res/run_ttq_$name.txt" 2>&1
  rm -f "$res/ttq_$name"/ckpt_*.tgz  # a checkpoint at the first check: PD + feedforward with an untrained residual
  grep -E "process_wall|time_to_quality" "$res/run_ttq_$name.txt" | head -n 4
  echo "ttq_$name done at $(( $(date +%s) - T0 )) s"
  pack
done
[ "${FULL_MIN:-3}" = 0 ] && { echo "no full run (FULL_MIN=0)"; exit 0; }
GAIT_MJX_JAX_CACHE=/tmp/cache OUT="$res/full" bash experiments/gpu_run.sh full "${FULL_MIN:-3}" \
  --set run.stop_return=none --set run.stop_hip_rmse_rad=0.0012 --set run.stop_knee_rmse_rad=0.0010 \
  > "$res/run_full.txt" 2>&1
tail -n 8 "$res/run_full.txt"
echo "full done at $(( $(date +%s) - T0 )) s"
pack
