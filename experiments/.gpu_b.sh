set -u
O=$OUT; export OUT=/tmp/o; mkdir -p /tmp/o
bash experiments/gpu_run.sh final 4 --set run.stop_hip_rmse_rad=none --set run.stop_knee_rmse_rad=none > /tmp/o/final.txt 2>&1
grep -E "process_wall|feedforward:|compiled while|compiling the|finished|stopped|train exit" /tmp/o/final.txt /tmp/o/train_final.log | cut -c1-400
python3 - <<'PY'
import json
for l in open("/tmp/o/metrics_final.jsonl"):
    r = json.loads(l)
    if "quality/hip_rmse_rad" in r:
        print(r["epoch"], r.get("wall_s"), round(r["quality/hip_rmse_rad"], 5), round(r["quality/knee_rmse_rad"], 5), r.get("env_steps_per_s"))
PY
tar czf $O/res.tgz -C /tmp o; ls -la $O
