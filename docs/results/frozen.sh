# Sourced by the long-running scripts beside it, from the repository root: the code of a commit ($1, default
# HEAD; uncommitted edits are not in it) frozen in /tmp/snap-<commit> (a `git archive`) and put on PYTHONPATH, so
# that edits to the checkout do not reach a job that runs for hours. PYTHONSAFEPATH: without it `python -m` puts
# the working directory (the checkout) ahead of the snapshot. Sets $commit and $snap; defines protocol_ready.
commit=$(git rev-parse --short "${1:-HEAD}")
snap=/tmp/snap-$commit
if [ ! -d "$snap" ]; then  # another job may be making it too: the first rename wins
  tmp=$snap.tmp.$$; mkdir -p "$tmp"; git archive "$commit" | tar -x -C "$tmp"; mv -T "$tmp" "$snap" 2>/dev/null || rm -rf "$tmp"
fi
export PYTHONPATH=$snap PYTHONSAFEPATH=1
# protocol_ready <task> <algorithm> <log>: whether training seed 0 of the algorithm is the second protocol's own
# finished checkpoint (`python -m torchrl_uap.study.training <algorithm> 0 profile=cpu_v2 task=<task>`, the
# snapshot's code: its recipe, its whole budget, not being trained); if not, a SKIP line with the reason goes to
# <log>. A policy that passed is not asked again.
declare -gA protocol_passed=()
protocol_ready() {
  [ -n "${protocol_passed[$1.$2]:-}" ] && return 0
  local out why err; err=$(mktemp)
  out=$(python -m torchrl_uap.study.training "$2" 0 profile=cpu_v2 task="$1" 2> "$err")
  why=$(tail -n 1 "$err"); why=${why#error: }; rm -f "$err"
  if [ -n "$out" ] && [ -d "$out" ]; then protocol_passed[$1.$2]=1; return 0; fi
  echo "$(date -Is) SKIP $1 $2: ${why:-the code of $commit has no protocol check (torchrl_uap.study.training)}" >> "$3"
  return 1
}
