#!/usr/bin/env bash
# One GPU call of the lent device (/work/.library/device): train a named config with the in-training
# quality check, then write the time-to-quality JSON and bring back the run's log, metrics, config and
# last checkpoint (for `gait-mjx eval` on the CPU).
#
#   bash experiments/gpu_run.sh NAME MINUTES [--config gpu] [--set KEY=VALUE ...]
#
# Needs the wheels the device lacks in .whl/ (docs/training.md, "On a GPU"), carried with the call. Files
# land in $OUT: train_NAME.log, metrics_NAME.jsonl, config_NAME.json, time_to_quality_NAME.json,
# ckpt_NAME.tgz (the newest checkpoint folder, policy + state), nvidia_smi.txt.
set -uo pipefail
name=$1
minutes=$2
shift 2
out=${OUT:-/tmp/out}
mkdir -p "$out"
[ -d /tmp/site/mujoco ] || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site "${WHEELS:-.whl}"/*.whl || exit 1
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader > "$out/nvidia_smi.txt" 2>&1
cat "$out/nvidia_smi.txt"
run=runs/$name
config=gpu
args=()
while [ $# -gt 0 ]; do
  case $1 in
    --config) config=$2; shift 2 ;;
    *) args+=("$1"); shift ;;
  esac
done
t_start=$(date +%s.%N)
python3 -m gait_mjx.cli train --config "$config" --run-dir "$run" --minutes "$minutes" --no-progress "${args[@]}" \
  > "$out/train_$name.log" 2>&1
rc=$?
t_end=$(date +%s.%N)
# the whole process, interpreter start and the final checkpoint included (an upper bound of time to quality)
python3 -c "print(f'process_wall_s {$t_end - $t_start:.1f}')" | tee "$out/process_wall_$name.txt"
echo "train exit $rc"
tail -n 25 "$out/train_$name.log"
python3 experiments/time_to_quality.py "$run" --out "$out/time_to_quality_$name.json" 2>&1 | tail -n 5
cp "$run/metrics.jsonl" "$out/metrics_$name.jsonl"
cp "$run/config.json" "$out/config_$name.json"
last=$(ls -1 "$run/checkpoints" | grep -E '^[0-9]+$' | sort -n | tail -n 1)
if [ -n "$last" ]; then
  tar czf "$out/ckpt_$name.tgz" -C "$run" checkpoints/"$last" config.json reference.json 2>/dev/null \
    || tar czf "$out/ckpt_$name.tgz" -C "$run" checkpoints/"$last" config.json
fi
ls -la "$out"
