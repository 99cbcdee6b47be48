# Sourced by the long-running scripts beside it, from the repository root: the code of a commit ($1, default
# HEAD; uncommitted edits are not in it) frozen in /tmp/snap-<commit> (a `git archive`) and put on PYTHONPATH, so
# that edits to the checkout do not reach a job that runs for hours. PYTHONSAFEPATH: without it `python -m` puts
# the working directory (the checkout) ahead of the snapshot. Sets $commit and $snap.
commit=$(git rev-parse --short "${1:-HEAD}")
snap=/tmp/snap-$commit
if [ ! -d "$snap" ]; then  # another job may be making it too: the first rename wins
  tmp=$snap.tmp.$$; mkdir -p "$tmp"; git archive "$commit" | tar -x -C "$tmp"; mv -T "$tmp" "$snap" 2>/dev/null || rm -rf "$tmp"
fi
export PYTHONPATH=$snap PYTHONSAFEPATH=1
