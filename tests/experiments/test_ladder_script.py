"""docs/results/ladder.sh: every trained policy's ladder run with the committed code, not edits."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from tests.conftest import REPO, commit_all


@pytest.mark.skipif(shutil.which("git") is None or shutil.which("bash") is None, reason="needs git and bash")
def test_the_ladder_script_runs_the_committed_code_not_the_checkouts_edits(tmp_path):
    repo = tmp_path / "repo"
    (repo / "docs" / "results").mkdir(parents=True)
    for script in ("ladder.sh", "frozen.sh"):
        shutil.copy(REPO / "docs" / "results" / script, repo / "docs" / "results")
    ladder = repo / "torchrl_uap" / "experiments" / "ladder.py"  # says which copy it is, and for which policy
    ladder.parent.mkdir(parents=True)
    (repo / "torchrl_uap" / "__init__.py").touch()
    (ladder.parent / "__init__.py").touch()
    body = "import os, sys\nopen(os.environ['CALLS'], 'a').write('{} ' + sys.argv[2] + '\\n')\n"
    ladder.write_text(body.format("committed"))
    commit = commit_all(repo)
    ladder.write_text(body.format("edited"))
    trained = repo / "runs" / "policies" / "cpu_v2" / "lift_bc_small_cnn_seed0"  # the one trained policy
    trained.mkdir(parents=True)
    (trained / "summary.json").write_text("{}")
    calls = tmp_path / "calls"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONSAFEPATH", "CORE", "COMMIT")}
    try:
        subprocess.run(
            ["bash", str(repo / "docs" / "results" / "ladder.sh"), "lift"],
            check=True,
            env={**env, "CALLS": str(calls)},
            timeout=120,
            capture_output=True,
        )
    finally:
        shutil.rmtree(f"/tmp/snap-{commit}", ignore_errors=True)
    # one command per pass (white-box first, then each other rung) for bc; the others are not trained
    assert calls.read_text().splitlines() == ["committed policy=bc"] * 9
