#!/usr/bin/env bash
# The attack ladder of docs/results/attack_ladder.{json,md}: every rung on Lift and Can for the five algorithms,
# training seed 0 of the second study protocol (runs/policies/cpu_v2, profile=cpu_v2), 50 test episodes per cell at
# horizon 400. First every policy's white-box UAP (the black-box rung takes the strongest of another algorithm's),
# then the whole ladder. Every cell is stored as it completes and a rerun skips it; a rung already in the records
# for the same checkpoint weights is not climbed again (the records go on where runs/ is gone), and every white-box
# UAP is kept in docs/results/attack_ladder_uaps/ for the black-box rungs; a policy that is not the protocol's
# finished checkpoint (not trained, still training, short of its budget or of another recipe: frozen.sh's
# protocol_ready) is skipped with the reason. It runs the frozen code of a commit (COMMIT, default HEAD:
# docs/results/frozen.sh), so that edits to the checkout do not reach it.
# Usage: [CORE=0] [COMMIT=<commit>] [PASSES=fgsm,pgd] docs/results/ladder.sh [tasks, default: lift can]
#   PASSES: the passes to run, in the script's order (default all: whitebox blackbox_uap closed_loop_uap
#   targeted_uap patch_uap fgsm pgd eot_uap eot_pgd; whitebox is clean, random and the white-box UAP)
set -uo pipefail
cd "$(dirname "$0")/../.."
. docs/results/frozen.sh "${COMMIT:-HEAD}"
export MUJOCO_GL=egl
if [ $# -gt 0 ]; then tasks=("$@"); else tasks=(lift can); fi
pin=(); [ -n "${CORE:-}" ] && pin=(taskset -c "$CORE")
mkdir -p runs/logs
log=runs/logs/ladder.log
# First pass: clean, random and the white-box UAP of every policy; second: the other rungs, one call each, so that
# each rung's record is in the records as soon as it is measured.
all=(whitebox blackbox_uap closed_loop_uap targeted_uap patch_uap fgsm pgd eot_uap eot_pgd)
PASSES=${PASSES:-}
for p in ${PASSES//,/ }; do
  [[ " ${all[*]} " == *" $p "* ]] || { echo "PASSES: unknown pass '$p' (use ${all[*]})" >&2; exit 2; }
done
for pass in "${all[@]}"; do
  [ -n "$PASSES" ] && [[ ",$PASSES," != *",$pass,"* ]] && continue
  for task in "${tasks[@]}"; do
    for algo in bc lstm_gmm ibc dp vqbet; do
      protocol_ready "$task" "$algo" "$log" || continue  # the protocol's own finished checkpoint only
      rungs="[$pass]"; [ "$pass" = whitebox ] && rungs="[random,whitebox_uap]"
      echo "$(date -Is) START $pass $task $algo" >> "$log"
      "${pin[@]}" python -m torchrl_uap.experiments.ladder task="$task" policy="$algo" seed=0 rungs="$rungs" \
        policies=runs/policies/cpu_v2 records=docs/results/attack_ladder.json num_threads=1 progress=false \
        skip_recorded=true keep_uaps=docs/results/attack_ladder_uaps >> "$log" 2>&1
      rc=$?; echo "$(date -Is) END rc=$rc $pass $task $algo" >> "$log"
    done
  done
done
