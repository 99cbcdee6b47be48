#!/usr/bin/env bash
# The recipe search of docs/results/recipes.md: train_policy runs with a budget in gradient steps, validated on
# validation seeds only (never the test seeds) at the paper's horizon, one after another on one core.
# Each line of a plan file is `<name> <train_policy overrides...>`; a run lives in runs/recipes/<name> and resumes
# after a kill (train_policy's own resume), a finished one is skipped — unless the line's budget (steps=N) is
# larger than the steps it finished at: a later line of the same name then takes the run on to N (its state in
# runs/recipes/<name>/last). The code is a frozen `git archive` of a commit
# (edits to the checkout do not reach a running search). Logs: runs/logs/recipe_search_<plan>.log.
# Usage: [CORE=1] docs/results/recipe_search.sh <plan file> [commit, default HEAD]
#   then: python docs/results/recipe_curves.py   (curves into docs/results/recipes/, the page's tables and plot)
set -euo pipefail
cd "$(dirname "$0")/../.."
plan=${1:?plan file (docs/results/recipes/*.plan)}
[ -f "$plan" ] || { echo "no plan file $plan" >&2; exit 2; }
. docs/results/frozen.sh "${2:-HEAD}"  # $commit, $snap
export MUJOCO_GL=egl
mkdir -p runs/logs runs/recipes
log=runs/logs/recipe_search_$(basename "$plan" .plan).log
pin=(); [ -n "${CORE:-}" ] && pin=(taskset -c "$CORE")
grep -v '^\s*\(#\|$\)' "$plan" | while read -r name overrides; do
  dir=runs/recipes/$name
  if [ -f "$dir/summary.json" ]; then
    want=$(sed -n 's/.*\bsteps=\([0-9]*\).*/\1/p' <<< "$overrides")
    have=$(python -c 'import json, sys; print(json.load(open(sys.argv[1])).get("steps") or 0)' "$dir/summary.json")
    if [ -z "$want" ] || [ "$have" -ge "$want" ]; then echo "$(date -Is) DONE $name" >> "$log"; continue; fi
    echo "$(date -Is) ON $name: finished at $have steps, taken on to $want" >> "$log"
  fi
  echo "$(date -Is) START $commit $name $overrides" >> "$log"
  s=$(date +%s)
  "${pin[@]}" python "$snap/train_policy.py" $overrides run_dir="$dir" num_threads=1 progress=false >> "$log" 2>&1 \
    && rc=0 || rc=$?
  echo "$(date -Is) END rc=$rc secs=$(( $(date +%s) - s )) $name" >> "$log"
  [ "$rc" -eq 0 ] || { echo "$(date -Is) STOP: $name failed (rc=$rc), see above" >> "$log"; exit "$rc"; }
done
