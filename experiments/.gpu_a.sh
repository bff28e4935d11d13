set -u
O=$OUT; export OUT=/tmp/o; mkdir -p /tmp/o
T="--set run.eval_every_epochs=1 --set run.stop_hip_rmse_rad=0.028 --set run.stop_knee_rmse_rad=0.035"
bash experiments/gpu_run.sh q2 3 $T > /tmp/o/q2.txt 2>&1
grep -E "process_wall|feedforward:|compiled while|compiling the|quality target|time_to_quality" /tmp/o/q2.txt /tmp/o/train_q2.log | cut -c1-400
bash experiments/gpu_run.sh q3 3 $T > /tmp/o/q3.txt 2>&1
grep -E "process_wall|feedforward:|compiled while|compiling the|quality target|time_to_quality" /tmp/o/q3.txt /tmp/o/train_q3.log | cut -c1-400
export PYTHONPATH=/tmp/site:$PWD
timeout 170 python3 experiments/bench_env.py --batch-sizes 4096,16384 --steps 100 --repeats 2 --mass-scales 0.95,1,1.05 --c-seconds 0.5 --out /tmp/o control.feedforward_iterations=0 > /tmp/o/bench.log 2>&1; echo bench rc $?; grep -iE "env steps/s|4096|16384" /tmp/o/bench.log | tail -6
rm -f /tmp/o/ckpt_q*.tgz; tar czf $O/res.tgz -C /tmp o; ls -la $O
