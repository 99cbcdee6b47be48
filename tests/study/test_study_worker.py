"""docs/results/study_worker.sh: the order in which a worker takes the experiments, and the code it runs."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from tests.conftest import REPO, commit_all, run_frozen_script

FAKE_PYTHON = """#!/usr/bin/env bash
# stands in for `python -m torchrl_uap.study.run`: records its arguments, answers the next "new" of the queue
echo "$*" >> "$CALLS"
n=$(head -n 1 "$QUEUE"); sed -i 1d "$QUEUE"
printf '{\\n  "experiment": "x",\\n  "new": %s,\\n  "seconds": 1.0\\n}\\n' "${n:-0}"
"""


needs_git_bash = pytest.mark.skipif(
    shutil.which("git") is None or shutil.which("bash") is None, reason="needs git and bash"
)


def _run_worker(tmp_path, queue, check=True, **env_vars):
    """Run worker 7 of a committed copy of study_worker.sh with a fake python answering ``queue``; its calls
    and log."""
    repo = tmp_path / "repo"
    (repo / "docs" / "results").mkdir(parents=True)
    for script in ("study_worker.sh", "frozen.sh"):
        shutil.copy(REPO / "docs" / "results" / script, repo / "docs" / "results")
    commit = commit_all(repo)
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python").write_text(FAKE_PYTHON)
    (bin_dir / "python").chmod(0o755)
    (tmp_path / "queue").write_text("".join(f"{n}\n" for n in queue))
    (tmp_path / "calls").touch()
    env = {
        **os.environ,
        "PATH": f"{bin_dir}:{os.environ['PATH']}",
        "CALLS": str(tmp_path / "calls"),
        "QUEUE": str(tmp_path / "queue"),
        "TASK": "can",
        "TRAIN_ORDER": "vqbet,dp",
        "STUDY_ARGS": "train_seeds=[0]",
        **env_vars,
    }
    try:
        proc = subprocess.run(
            ["bash", str(repo / "docs" / "results" / "study_worker.sh"), "7"],
            check=check,
            env=env,
            timeout=120,
            capture_output=True,
            text=True,
        )
    finally:
        shutil.rmtree(f"/tmp/snap-{commit}", ignore_errors=True)
    calls = (tmp_path / "calls").read_text().splitlines()
    order = [next(a for a in c.split() if a.startswith("experiment=")).split("=")[1] for c in calls]
    log = repo / "runs" / "logs" / "study_can_worker_7.log"
    return proc, commit, calls, order, log.read_text() if log.exists() else ""


@needs_git_bash
def test_a_worker_takes_one_new_result_at_a_time_and_starts_again_from_training(tmp_path):
    # what each command makes: a checkpoint; a white-box cell; nothing until the sweep's cell; a checkpoint
    # the
    # other worker left (so training again first); then a pass with nothing new: on to the waiting pass
    queue = [1, 0, 1, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0]
    _, commit, calls, order, log = _run_worker(tmp_path, queue)
    assert len(calls) == len(queue)
    assert order == [
        "train",
        "train",
        "whitebox",
        "train",
        "whitebox",
        "transfer",
        "eps_sweep",
        "train",
        "train",
        "whitebox",
        "transfer",
        "eps_sweep",
        "train",
        "whitebox,transfer,eps_sweep",
    ]
    assert all("wait=false max_new=1" in c for c in calls[:-2]) and all("wait=true" in c for c in calls[-2:])
    assert all("task=can" in c and "train_seeds=[0]" in c for c in calls)
    assert [("algorithms=[vqbet,dp]" in c) for c in calls] == [o == "train" for o in order]
    assert log.count(f"START {commit}") == len(queue) and log.count("END rc=0 new=1") == queue.count(1)


@needs_git_bash
def test_pass_order_puts_the_cells_of_a_trained_checkpoint_before_the_next_training(tmp_path):
    # white-box first: nothing to evaluate, a checkpoint; its white-box cell; nothing in any; the waiting pass
    queue = [0, 1, 1, 0, 0, 0, 0, 0, 0]
    _, _, calls, order, _ = _run_worker(tmp_path, queue, PASS_ORDER="whitebox,train,transfer,eps_sweep")
    assert order == [
        "whitebox",
        "train",
        "whitebox",
        "whitebox",
        "train",
        "transfer",
        "eps_sweep",
        "train",
        "whitebox,transfer,eps_sweep",
    ]
    assert [("algorithms=[vqbet,dp]" in c) for c in calls] == [o == "train" for o in order]


@needs_git_bash
def test_an_unknown_pass_order_entry_stops_the_worker_before_any_command(tmp_path):
    proc, _, calls, _, _ = _run_worker(tmp_path, [], check=False, PASS_ORDER="whitebox,sweep")
    assert proc.returncode == 2 and calls == []
    assert "PASS_ORDER: unknown experiment 'sweep'" in proc.stderr


@needs_git_bash
def test_the_worker_runs_the_committed_code_not_the_checkouts_edits(tmp_path):
    body = "import os\nopen(os.environ['CALLS'], 'a').write('{}\\n')\nprint('{{\\n  \"new\": 0\\n}}')\n"
    calls = run_frozen_script(tmp_path, "study_worker.sh", "torchrl_uap.study.run", body, ["7"])
    # one pass with nothing new (train, whitebox, transfer, eps_sweep), then the two waiting commands
    assert calls == ["committed"] * 6
