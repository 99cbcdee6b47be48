#!/usr/bin/env bash
# The defences of docs/results/defences.{json,md}: Vanilla BC and Diffusion Policy on Lift and Can, training seed 0
# of the second study protocol (runs/policies/cpu_v2), 50 test episodes per cell at horizon 400. First the undefended
# policy and every purification, each against the UAP crafted on the undefended policy and against the adaptive one
# crafted through it; then the two training-time defences, each with the protocol's own recipe for the algorithm
# (configs/profile/cpu_v2.yaml): universal adversarial training (adversarial={kind:uap}) and its control, uniform
# noise of the same eps (adversarial={kind:noise}), and their cells (a UAT step adds a forward and backward pass
# for the UAP's ascent to the policy's; the noise control adds none). Training runs resume from runs/, or without it
# where their state is small enough for git: they are carried in docs/results/defences_train/ (finished
# checkpoints, and unfinished runs' training state up to 24 MB: Vanilla BC's ~5 MB is; Diffusion Policy's, ~108 MB
# with its moving average and AdamW's moments, is not, so its runs resume from runs/ only, or start again),
# restored from there at the start and exported after each run; to carry the unfinished ones into git:
#   python -m torchrl_uap.study.archive profile=cpu_v2 tasks=[lift,can] policies=runs/defences/train \
#     root=runs/defences/carry archive=docs/results/defences_train carry_mb=24
# Each record lands in docs/results/defences.json as its cell completes, a recorded cell is not measured again (the
# records go on where runs/ is gone) and the undefended UAP is kept in docs/results/defences_uaps/: rerun to go on.
# The undefended row (clean, random, white-box UAP, PGD, and a stochastic policy's EOT UAP and EOT PGD) is the
# attack ladder's (docs/results/attack_ladder.json): each policy's rungs of it are climbed on the ladder first
# (skipped where recorded alike, as by docs/results/ladder.sh), so that nothing is measured twice.
# A policy that is not the protocol's finished checkpoint (not trained, still training, short of its budget or of
# another recipe: frozen.sh's protocol_ready) is skipped with the reason. It runs the frozen code of a commit
# (COMMIT, default HEAD: docs/results/frozen.sh), so that edits to the checkout do not reach it.
# Usage: [CORE=0] [COMMIT=<commit>] docs/results/defences.sh [tasks, default: lift can]
set -uo pipefail
cd "$(dirname "$0")/../.."
. docs/results/frozen.sh "${COMMIT:-HEAD}"
export MUJOCO_GL=egl
if [ $# -gt 0 ]; then tasks=("$@"); else tasks=(lift can); fi
pin=(); [ -n "${CORE:-}" ] && pin=(taskset -c "$CORE")
mkdir -p runs/logs
log=runs/logs/defences.log
recipe() {  # the protocol's train_policy overrides for task $1, algorithm $2 (its run_dir left out)
  python -c "
import sys
from torchrl_uap.cli import compose
from torchrl_uap.study.training import TrainJob
job = TrainJob(compose('run', ['profile=cpu_v2', 'experiment=train', 'task=$1']), '$2', 0)
print(' '.join(o for o in job.overrides if not o.startswith('run_dir=')))"
}
carry() {  # the training runs of task $1 in docs/results/defences_train: restore or export them ("$@" after $1)
  python -m torchrl_uap.study.archive profile=cpu_v2 tasks="[$1]" policies=runs/defences/train \
    root=runs/defences/carry archive=docs/results/defences_train "${@:2}" >> "$log" 2>&1
}
finished() {  # whether the training run $1 has its checkpoint, no epoch left of the budget it last ran with, and
  # that budget is the recipe's (overrides $2: its steps=N); a run of a smaller budget is trained on to the recipe's
  [ -f "$1/summary.json" ] && python -c '
import json, re, sys
from torchrl_uap.study.queue import training_in_progress
steps = re.search(r"(?:^| )steps=([0-9]+)", sys.argv[2])
done = json.load(open(sys.argv[1] + "/summary.json")).get("steps")
short = steps is not None and (done is None or int(done) < int(steps.group(1)))
sys.exit(training_in_progress(sys.argv[1]) or short)' "$1" "$2"
}
measure() {  # the defences command for checkpoint $task / $algo, with extra overrides "$@"
  echo "$(date -Is) START defences $task $algo $*" >> "$log"
  "${pin[@]}" python -m torchrl_uap.experiments.defences task="$task" policy="$algo" seed=0 \
    policies=runs/policies/cpu_v2 records=docs/results/defences.json num_threads=1 progress=false \
    skip_recorded=true keep_uaps=docs/results/defences_uaps ladder=docs/results/attack_ladder.json \
    ladder_uaps=docs/results/attack_ladder_uaps "$@" >> "$log" 2>&1
  rc=$?; echo "$(date -Is) END rc=$rc defences $task $algo $*" >> "$log"
}
undefended() {  # the undefended rungs the defences take over, climbed on the attack ladder first (its records)
  echo "$(date -Is) START ladder $task $algo (undefended rungs)" >> "$log"
  "${pin[@]}" python -m torchrl_uap.experiments.ladder task="$task" policy="$algo" seed=0 \
    rungs="[random,whitebox_uap,pgd,eot_uap,eot_pgd]" policies=runs/policies/cpu_v2 \
    records=docs/results/attack_ladder.json num_threads=1 progress=false skip_recorded=true \
    keep_uaps=docs/results/attack_ladder_uaps >> "$log" 2>&1
  rc=$?; echo "$(date -Is) END rc=$rc ladder $task $algo" >> "$log"
}
for task in "${tasks[@]}"; do
  [ -d "docs/results/defences_train/$task" ] && carry "$task" action=restore
  for algo in bc dp; do
    protocol_ready "$task" "$algo" "$log" || continue  # the protocol's own finished checkpoint only
    undefended  # recorded rungs are not climbed again; EOT rungs only for a stochastic policy
    measure
    # a failed recipe would train on train_policy's plain defaults: nothing trains without it
    if ! overrides=$(recipe "$task" "$algo" 2>> "$log") || [ -z "$overrides" ]; then
      echo "$(date -Is) SKIP train $task $algo: the protocol's recipe could not be read (its error above)" >> "$log"
      continue
    fi
    trained=()  # the training-time defences whose run has finished: only those are measured
    for kind in uat noise; do
      adv=uap; [ "$kind" = noise ] && adv=noise
      run=runs/defences/train/${task}_${algo}_${kind}_seed0
      if finished "$run" "$overrides"; then
        echo "$(date -Is) DONE train $task $algo $kind: $run" >> "$log"
      else
        echo "$(date -Is) START train $task $algo $kind" >> "$log"
        # shellcheck disable=SC2086
        "${pin[@]}" python "$snap/train_policy.py" $overrides "adversarial={kind:$adv,eps:0.0627}" run_dir="$run" >> "$log" 2>&1
        rc=$?; echo "$(date -Is) END rc=$rc train $task $algo $kind" >> "$log"
        carry "$task" carry_mb=24
      fi
      if finished "$run" "$overrides"; then trained+=("trained.$kind=$run/best")
      else echo "$(date -Is) SKIP defence $task $algo $kind: $run has not finished training" >> "$log"; fi
    done
    [ ${#trained[@]} -gt 0 ] && measure "${trained[@]}"
  done
  [ -n "$(ls -d runs/defences/train/"${task}"_* 2>/dev/null)" ] && carry "$task" carry_mb=24  # runs finished earlier too
done
