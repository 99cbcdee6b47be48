#!/usr/bin/env bash
# One worker of the study (Lift by default) on a 2-core machine: start it twice (workers 1 and 2, ~20 s apart, from
# anywhere). Each command makes at most one new checkpoint or cell (max_new=1), and the worker starts its pass (PASS_ORDER, from
# training by default) again after it. It runs the frozen code of a commit (a `git archive` in /tmp/snap-<commit>, so
# that edits to the checkout do not reach running workers) from the repository root; logs in runs/logs/. Resumable:
# rerun it after a kill.
# Usage: [TASK=lift|can|square] [DEADLINE=<ISO time>] [TRAIN_ORDER=bc,ibc,...] [STUDY_ARGS='train_seeds=[0]']
#        [PASS_ORDER=whitebox,train,transfer,eps_sweep] docs/results/study_worker.sh <worker> [commit, default HEAD]
#   DEADLINE: start no training job expected to end after it (when a machine that is not kept stops:
#             e.g. DEADLINE=$(date -Iseconds -d '+150 min')); TRAIN_ORDER: the order training jobs are taken in
#             (the `train` experiment's algorithms; the other experiments keep the study's); STUDY_ARGS: more
#             overrides for every experiment (e.g. train_seeds=[0]: a one-seed pass first); PASS_ORDER: the
#             order of the experiments in each pass (default train,whitebox,transfer,eps_sweep; whitebox first
#             gives a checkpoint just trained its Table I cells before the next training job starts).
set -euo pipefail
cd "$(dirname "$0")/../.."
passes=${PASS_ORDER:-train,whitebox,transfer,eps_sweep}
for exp in ${passes//,/ }; do
  case $exp in train|whitebox|transfer|eps_sweep) ;; *) echo "PASS_ORDER: unknown experiment '$exp' (use train, whitebox, transfer, eps_sweep)" >&2; exit 2;; esac
done
worker=${1:?worker number}
. docs/results/frozen.sh "${2:-HEAD}"  # $commit, $snap
export MUJOCO_GL=egl
task=${TASK:-lift}; mkdir -p runs/logs
log=runs/logs/study_worker_$worker.log; [ "$task" = lift ] || log=runs/logs/study_${task}_worker_$worker.log
common="task=$task num_threads=1 ${STUDY_ARGS:-} report=false ${DEADLINE:+deadline=$DEADLINE}"
order=${TRAIN_ORDER:+algorithms=[$TRAIN_ORDER]}
out=$(mktemp "/tmp/study-worker-$worker.XXXXXX"); trap 'rm -f "$out"' EXIT
new=0
run() {  # run.py on <experiments> <extra> [<selection>], output to the log; sets new (1 if it made a cell/checkpoint)
  echo "$(date -Is) START $commit $1 $2 $common ${3:-}" >> "$log"; local s rc; s=$(date +%s)
  python -m torchrl_uap.study.run -m $1 $common $2 ${3:-} 2>&1 | tee "$out" >> "$log" && rc=0 || rc=$?
  new=$(grep -c '^  "new": [1-9]' "$out" || true)
  echo "$(date -Is) END rc=$rc new=$new secs=$(( $(date +%s) - s )) $2" >> "$log"
}
# wait=false: one new checkpoint or cell at a time, in PASS_ORDER (the study's: training, white-box, transfer, sweep),
# starting the pass again after each, so the cells of a checkpoint trained meanwhile come before the sweep's
while :; do
  for exp in ${passes//,/ }; do
    [ "$exp" = train ] && sel=$order || sel=""
    run experiment=$exp "wait=false max_new=1" "$sel"
    [ "$new" -gt 0 ] && break
  done
  [ "$new" -gt 0 ] || break
done
# then what the other worker still holds: wait for it, and finish
run experiment=train wait=true "$order"
run experiment=whitebox,transfer,eps_sweep wait=true
