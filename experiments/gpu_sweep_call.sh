#!/usr/bin/env bash
# One device call (/work/.library/device): a `gait-mjx train --sweep/--seeds` of the gpu config, every program's
# in-training quality check and smoothness count per member (gait_mjx/training/sweep.py). Everything comes back
# packed in $OUT/call.tgz, re-packed after the sweep and at the end (a call cut off at its limit still returns what
# the sweep had written; gait-mjx writes the sweep's tables after every program): train.log, sweep.md / sweep.json /
# sweep_quality.png, program_<i>/{metrics.jsonl, config.json, members.json}, nvidia_smi.txt. The training is cut at TRAIN_TIMEOUT_S (default 520 s) so the packing fits a 600 s call,
# and everything is packed every PACK_EVERY_S (default 45 s) while it trains: a call cut off sooner (the device's limit
# falls to the session's remaining device time, which the machine's start also spends) still returns what was written.
#
#   bash experiments/gpu_sweep_call.sh NAME MINUTES_PER_PROGRAM [gait-mjx train arguments ...]
#   (carry [".whl"]; docs/training.md, "On a GPU")
set -uo pipefail
name=$1
minutes=$2
shift 2
dest=${OUT:-/tmp/out}
res=/tmp/res_$name
run=runs/$name
mkdir -p "$dest" "$res"
T0=$(date +%s)
pack() {
  for p in "$run"/program_*; do
    [ -d "$p" ] || continue
    mkdir -p "$res/$(basename "$p")"
    cp "$p/metrics.jsonl" "$p/config.json" "$p/members.json" "$res/$(basename "$p")/" 2>/dev/null
  done
  cp "$run"/sweep.* "$run"/sweep_quality.png "$res/" 2>/dev/null
  local tmp=/tmp/call_$name.$BASHPID.tgz  # one per packer: the periodic one and the last may overlap
  tar czf "$tmp" -C "$res" . && mv "$tmp" "$dest/call.tgz"
}
[ -d /tmp/site/mujoco ] || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site "${WHEELS:-.whl}"/*.whl || exit 1
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader > "$res/nvidia_smi.txt" 2>&1
cat "$res/nvidia_smi.txt"
( while sleep "${PACK_EVERY_S:-45}"; do pack; done ) &
packer=$!
timeout "${TRAIN_TIMEOUT_S:-520}" python3 -m gait_mjx.cli train --config gpu --run-dir "$run" --minutes "$minutes" --no-progress "$@" > "$res/train.log" 2>&1
echo "train exit $? at $(( $(date +%s) - T0 )) s"
kill "$packer" 2>/dev/null
wait "$packer" 2>/dev/null
grep -E "^program|stopped|finished|setup: the loop" "$res/train.log" | head -n 20
pack
cat "$run/sweep.md" 2>/dev/null
