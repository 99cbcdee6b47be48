#!/usr/bin/env bash
# One lane of the Lift study on this 2-core machine, as run since session 10: start it twice (lanes 1 and 2,
# ~20 s apart, from anywhere). It runs the frozen code of a commit (a `git archive` in /tmp/snap-<commit>, so that
# edits to the checkout do not reach running lanes) from the repository root; logs in runs/logs/. Resumable:
# rerun it after a kill. Usage: docs/results/study_lane.sh <lane> [commit, default HEAD]
set -euo pipefail
cd "$(dirname "$0")/../.."
lane=${1:?lane number}; commit=$(git rev-parse --short "${2:-HEAD}")
snap=/tmp/snap-$commit
if [ ! -d "$snap" ]; then  # the other lane may be making it too: the first rename wins
  tmp=$snap.tmp.$$; mkdir -p "$tmp"; git archive "$commit" | tar -x -C "$tmp"; mv -T "$tmp" "$snap" 2>/dev/null || rm -rf "$tmp"
fi
export PYTHONPATH=$snap MUJOCO_GL=egl
mkdir -p runs/logs; log=runs/logs/study_lane_$lane.log
exps=experiment=train,whitebox,transfer,eps_sweep
for extra in wait=false wait=true; do
  echo "$(date -Is) START $commit $exps $extra" >> "$log"; s=$(date +%s)
  python -m torchrl_uap.experiments.run -m $exps task=lift num_threads=1 report=false $extra >> "$log" 2>&1 \
    && rc=0 || rc=$?
  echo "$(date -Is) END rc=$rc secs=$(( $(date +%s) - s )) $extra" >> "$log"
done
