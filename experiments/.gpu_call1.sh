#!/usr/bin/env bash
# device call: cold and warm-cache time to quality, then a 3-minute gpu-config run for issue 11's eval
O=$OUT; export OUT=/tmp/o; mkdir -p $OUT
T0=$(date +%s)
nproc > $OUT/nproc.txt
bash experiments/gpu_run.sh q2 3 --set run.eval_every_epochs=1 --set run.stop_hip_rmse_rad=0.028 --set run.stop_knee_rmse_rad=0.035
tar czf $O/res1.tgz -C /tmp o
[ $(( $(date +%s) - T0 )) -lt $(( ${LIMIT:-560} - 330 )) ] && bash experiments/gpu_run.sh q2w 3 --set run.eval_every_epochs=1 --set run.stop_hip_rmse_rad=0.028 --set run.stop_knee_rmse_rad=0.035
tar czf $O/res2.tgz -C /tmp o && rm -f $O/res1.tgz
left=$(( ${LIMIT:-560} - $(date +%s) + T0 ))
mins=$(python3 -c "print(max(0.5, min(3.0, ($left - 75) / 60)))")
echo "left $left s: final run of $mins min"
bash experiments/gpu_run.sh final $mins --set run.stop_hip_rmse_rad=none --set run.stop_knee_rmse_rad=none --set ddpg.discount=0.95
tar czf $O/res3.tgz -C /tmp o && rm -f $O/res2.tgz
