#!/usr/bin/env bash
# One lane of the study (Lift by default) on this 2-core machine: start it twice (lanes 1 and 2, ~20 s apart, from anywhere).
# It runs the frozen code of a commit (a `git archive` in /tmp/snap-<commit>, so that edits to the checkout do not
# reach running lanes) from the repository root; logs in runs/logs/. Resumable: rerun it after a kill.
# Usage: [TASK=lift|can|square] [DEADLINE=<ISO time>] [TRAIN_ORDER=bc,ibc,...] [STUDY_ARGS='train_seeds=[0]']
#        docs/results/study_lane.sh <lane> [commit, default HEAD]
#   DEADLINE: start no training job expected to end after it (a session's end on a machine that is not kept:
#             e.g. DEADLINE=$(date -Iseconds -d '+150 min')); TRAIN_ORDER: the order training jobs are taken in
#             (the `train` experiment's algorithms; the other experiments keep the study's); STUDY_ARGS: more
#             overrides for every experiment (e.g. train_seeds=[0]: a one-seed pass first).
set -euo pipefail
cd "$(dirname "$0")/../.."
lane=${1:?lane number}; commit=$(git rev-parse --short "${2:-HEAD}")
snap=/tmp/snap-$commit
if [ ! -d "$snap" ]; then  # the other lane may be making it too: the first rename wins
  tmp=$snap.tmp.$$; mkdir -p "$tmp"; git archive "$commit" | tar -x -C "$tmp"; mv -T "$tmp" "$snap" 2>/dev/null || rm -rf "$tmp"
fi
export PYTHONPATH=$snap MUJOCO_GL=egl
task=${TASK:-lift}; mkdir -p runs/logs
log=runs/logs/study_lane_$lane.log; [ "$task" = lift ] || log=runs/logs/study_${task}_lane_$lane.log
common="task=$task num_threads=1 ${STUDY_ARGS:-} report=false ${DEADLINE:+deadline=$DEADLINE}"
order=${TRAIN_ORDER:+algorithms=[$TRAIN_ORDER]}
for extra in wait=false wait=true; do
  for exps in experiment=train experiment=whitebox,transfer,eps_sweep; do
    [ "$exps" = experiment=train ] && sel=$order || sel=""
    echo "$(date -Is) START $commit $exps $extra $common $sel" >> "$log"; s=$(date +%s)
    python -m torchrl_uap.experiments.run -m $exps $common $extra $sel >> "$log" 2>&1 && rc=0 || rc=$?
    echo "$(date -Is) END rc=$rc secs=$(( $(date +%s) - s )) $extra" >> "$log"
  done
done
