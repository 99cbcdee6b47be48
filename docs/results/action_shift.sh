#!/usr/bin/env bash
# The offline transfer matrix of a task's study (torchrl_uap.study.action_shift): every ε = 16 UAP of the study
# on every finished checkpoint, one target per call, its rows appended to docs/results/<task>_action_shift_all.jsonl
# as soon as it is done. Resumable: a target whose rows are there is skipped. Run from anywhere:
#   [ORDER="bc lstm_gmm ibc dp vqbet"] [SEEDS="0 1 2"] docs/results/action_shift.sh <task>
# It shares the CPU with the study workers (about a third of it each); `echo 10 > /proc/<its pid>/autogroup` lowers it.
set -euo pipefail
cd "$(dirname "$0")/../.."
task=${1:?task (lift, can or square)}
uaps=(runs/study/cpu/$task/uaps/*_eps16)
out=docs/results/${task}_action_shift_all.jsonl; log=runs/logs/${task}_action_shift.log
mkdir -p runs/logs; touch "$out"
for s in ${SEEDS:-0 1 2}; do for a in ${ORDER:-bc lstm_gmm ibc dp vqbet}; do
  target=runs/policies/${task}_${a}_small_cnn_seed$s/best
  run=runs/policies/${task}_${a}_small_cnn_seed$s
  [ -f "$target/model.safetensors" ] && [ -f "$run/summary.json" ] || continue  # not trained (yet)
  python -c "import sys; from torchrl_uap.rundirs import training_in_progress as t; sys.exit(t('$run'))" \
    || continue  # still training: its best may change
  grep -q "\"target\": \"$target\"" "$out" && continue
  start=$(date +%s)
  MUJOCO_GL=egl python -m torchrl_uap.study.action_shift --uaps "${uaps[@]}" --targets "$target" > "$out.tmp"
  cat "$out.tmp" >> "$out"; rm -f "$out.tmp"
  echo "$(date -Is) $target $(( $(date +%s) - start )) s" >> "$log"
done; done
