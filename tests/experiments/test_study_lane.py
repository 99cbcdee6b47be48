"""docs/results/study_lane.sh: the order in which one lane takes the study's experiments."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from tests.experiments.conftest import REPO

FAKE_PYTHON = """#!/usr/bin/env bash
# stands in for `python -m torchrl_uap.experiments.run`: records its arguments, answers the next "new" of the queue
echo "$*" >> "$CALLS"
n=$(head -n 1 "$QUEUE"); sed -i 1d "$QUEUE"
printf '{\\n  "experiment": "x",\\n  "new": %s,\\n  "seconds": 1.0\\n}\\n' "${n:-0}"
"""


@pytest.mark.skipif(shutil.which("git") is None or shutil.which("bash") is None, reason="needs git and bash")
def test_a_lane_takes_one_new_result_at_a_time_and_starts_again_from_training(tmp_path):
    repo = tmp_path / "repo"
    (repo / "docs" / "results").mkdir(parents=True)
    shutil.copy(REPO / "docs" / "results" / "study_lane.sh", repo / "docs" / "results")
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    subprocess.run(git + ["add", "-A"], check=True)
    subprocess.run(git + ["commit", "-qm", "lane"], check=True)
    commit = subprocess.run(git + ["rev-parse", "--short", "HEAD"], check=True, capture_output=True,
                            text=True).stdout.strip()
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python").write_text(FAKE_PYTHON)
    (bin_dir / "python").chmod(0o755)
    # what each command makes: a checkpoint; a white-box cell; nothing until the sweep's cell; a checkpoint the
    # other lane left (so training again first); then a pass with nothing new: on to the waiting pass
    queue = [1, 0, 1, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0]
    (tmp_path / "queue").write_text("".join(f"{n}\n" for n in queue))
    env = {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "CALLS": str(tmp_path / "calls"),
           "QUEUE": str(tmp_path / "queue"), "TASK": "can", "TRAIN_ORDER": "vqbet,dp", "STUDY_ARGS": "train_seeds=[0]"}
    try:
        subprocess.run(["bash", str(repo / "docs" / "results" / "study_lane.sh"), "7"], check=True, env=env,
                       timeout=120)
    finally:
        shutil.rmtree(f"/tmp/snap-{commit}", ignore_errors=True)
    calls = (tmp_path / "calls").read_text().splitlines()
    assert len(calls) == len(queue)
    order = [next(a for a in c.split() if a.startswith("experiment=")).split("=")[1] for c in calls]
    assert order == ["train", "train", "whitebox", "train", "whitebox", "transfer", "eps_sweep", "train",
                     "train", "whitebox", "transfer", "eps_sweep", "train", "whitebox,transfer,eps_sweep"]
    assert all("wait=false max_new=1" in c for c in calls[:-2]) and all("wait=true" in c for c in calls[-2:])
    assert all("task=can" in c and "train_seeds=[0]" in c for c in calls)
    assert [("algorithms=[vqbet,dp]" in c) for c in calls] == [o == "train" for o in order]
    log = (repo / "runs" / "logs" / "study_can_lane_7.log").read_text()
    assert log.count(f"START {commit}") == len(queue) and log.count("END rc=0 new=1") == queue.count(1)
