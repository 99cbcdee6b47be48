"""The study runner and its report: planning, resume, grey-box pairing, rendering (real robosuite, tiny
sizes)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

import torchrl_uap.study.training as train_jobs
from tests.conftest import REPO, SIZE, compose, tiny_policy_overrides
from torchrl_uap.errors import ConfigError
from torchrl_uap.rundirs import CellLock
from torchrl_uap.study.runner import plan, run_study
from torchrl_uap.transforms import UAPTransform


def study_overrides(root, demos, *extra):
    return [
        f"root={root}",
        "algorithms=[bc]",
        "train_seeds=[0,1]",
        f"profile.image_size={SIZE}",
        "profile.horizon=4",
        f"attack.dataset={demos}",
        "attack.epochs=1",
        "attack.select_every=1",
        "attack.select_episodes=1",
        "attack.batch_size=16",
        "experiment.episodes=2",
        "video_episodes=1",
        "min_clean_success=null",
        *extra,
    ]  # 4-step episodes never succeed: attack them anyway


def test_transfer_plan_pairs_seeds_as_the_paper():
    cells = plan(compose("run", ["experiment=transfer", "algorithms=[bc,dp]", "train_seeds=[0,1,2]"]))
    grey = [c for c in cells if c.kind == "greybox"]
    black = [c for c in cells if c.kind == "blackbox"]
    # grey-box: a UAP is never applied to the seed it was crafted on; 3 seeds -> 6 ordered pairs
    assert grey and all(c.source_seed != c.target_seed for c in grey)
    assert not [c for c in cells if c.kind == "whitebox"]
    assert sorted((c.source_seed, c.target_seed) for c in grey if c.target == "bc") == [
        (i, j) for i in range(3) for j in range(3) if i != j
    ]
    # black-box: every source seed on every target seed (9 pairs per ordered algorithm pair)
    assert len([c for c in black if (c.attacker, c.target) == ("bc", "dp")]) == 9
    assert len([c for c in cells if c.kind == "random"]) == 6 and len(cells) == len(set(cells))
    assert all(c.eps255 == 16 and c.episodes == 10 for c in cells)


def test_plans_of_whitebox_and_sweep():
    wb = plan(compose("run", ["experiment=whitebox", "algorithms=[ibc]", "train_seeds=[4]"]))
    assert [(c.kind, c.eps255) for c in wb] == [("clean", 0), ("random", 16), ("whitebox", 16)]
    sweep = plan(compose("run", ["experiment=eps_sweep", "algorithms=[bc]", "experiment.train_seeds=[0]"]))
    assert [c.eps255 for c in sweep] == [0, 1, 2, 4, 8, 16, 32] and sweep[0].kind == "clean"
    with pytest.raises(ConfigError, match="train_seeds is empty"):
        plan(compose("run", ["train_seeds=[]"]))


def test_the_cpu_profiles_horizon_is_the_tasks_unless_overridden():
    one = ["experiment=whitebox", "algorithms=[bc]", "train_seeds=[0]"]
    horizons = {
        t: {c.horizon for c in plan(compose("run", [*one, f"task={t}"]))} for t in ("lift", "can", "square")
    }
    assert horizons == {"lift": {200}, "can": {300}, "square": {400}}
    assert {c.horizon for c in plan(compose("run", [*one, "task=can", "profile.horizon=250"]))} == {250}
    job = train_jobs.TrainJob(compose("run", ["experiment=train", "task=can"]), "vqbet", 0)  # validation too
    assert "eval.horizon=300" in job.overrides


def test_the_second_cpu_protocol_has_its_horizon_budgets_episodes_and_checkpoints(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    one = ["profile=cpu_v2", "algorithms=[bc]", "train_seeds=[0]"]
    for t in ("lift", "can", "square"):
        cells = plan(compose("run", [*one, "experiment=transfer", "algorithms=[bc,dp]", f"task={t}"]))
        assert {(c.horizon, c.episodes) for c in cells} == {(400, 20)}  # Table II cells of 20 episodes
    cfg = compose("run", [*one, "experiment=whitebox", "task=can"])
    assert {c.episodes for c in plan(cfg)} == {50} and cfg.root == "runs/study/cpu_v2"
    # three training seeds on Lift and Can, two on Square; the command line still decides
    seeds = {
        t: list(compose("run", ["profile=cpu_v2", f"task={t}"]).train_seeds)
        for t in ("lift", "can", "square")
    }
    assert seeds == {"lift": [0, 1, 2], "can": [0, 1, 2], "square": [0, 1]}
    square = compose("run", ["profile=cpu_v2", "experiment=whitebox", "task=square", "algorithms=[bc]"])
    assert {c.target_seed for c in plan(square)} == {0, 1}
    assert list(compose("run", ["task=square"]).train_seeds) == [0, 1, 2]  # the earlier protocol's default
    assert list(compose("run", ["profile=cpu_v2", "task=square", "train_seeds=[2]"]).train_seeds) == [2]
    assert cfg.attack.strengthen == {"min_rise": 0.25, "factor": 3}
    assert compose("run", ["experiment=whitebox"]).attack.strengthen is None  # the earlier protocol's
    # the check is Table I's: the ε sweep's other points are crafted once
    from torchrl_uap.study.cells import Cell, CellStore

    weights = tmp_path / "ckpt"
    weights.mkdir()
    (weights / "model.safetensors").write_bytes(b"weights")
    sweep = CellStore(compose("run", [*one, "experiment=eps_sweep", "task=lift"]))
    for eps255, strengthen in ((4, None), (16, {"min_rise": 0.25, "factor": 3})):
        settings = sweep.uap_settings(Cell("lift", "bc", 0, "bc", 0, eps255, 20, 400), weights)
        assert settings["attack"]["strengthen"] == strengthen
    job = train_jobs.TrainJob(compose("run", [*one, "experiment=train", "task=square"]), "dp", 0).config()
    assert (job.steps, job.eval.horizon, job.eval.every_steps, job.run_dir) == (
        30000,
        400,
        2500,
        "runs/policies/cpu_v2/square_dp_small_cnn_seed0",
    )
    # its checkpoints only: neither the earlier protocol's run of that name nor the committed one stands in
    from torchrl_uap.study.cells import CellStore

    earlier = tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed0" / "best"
    earlier.mkdir(parents=True)
    (earlier / "config.json").write_text("{}")
    assert CellStore(compose("run", one[1:])).checkpoint("bc", 0) == earlier.relative_to(tmp_path)
    with pytest.raises(
        ConfigError,
        match=r"under runs/policies/cpu_v2: train it with `python -m "
        r"torchrl_uap.study.run profile=cpu_v2 experiment=train task=lift algorithms=\[bc\]",
    ):
        CellStore(compose("run", one)).checkpoint("bc", 0)
    assert compose("report", ["profile=cpu_v2"]).policies == "runs/policies/cpu_v2"
    assert compose("archive", ["profile=cpu_v2"]).policies == "runs/policies/cpu_v2"
    # its own archive: never exported into (nor restored from) the first protocol's, which its report reads
    assert compose("archive", ["profile=cpu_v2"]).archive == "docs/results/study_cpu_v2/archive"
    assert compose("archive", []).archive == compose("report", ["profile=cpu_v2"]).earlier


def test_a_step_budget_is_estimated_per_gradient_step(tmp_path, monkeypatch):
    import json

    monkeypatch.chdir(tmp_path)
    cfg = compose("run", ["profile=cpu_v2", "experiment=train", "algorithms=[dp]", "train_seeds=[0]"])
    (job,) = (job.config() for job in train_jobs.training_jobs(cfg))
    assert train_jobs.expected_seconds(job, fallback_minutes=10) == 600.0
    state = tmp_path / job.run_dir / "last" / "state.json"  # 10k of 30k steps trained (in 400 epochs)
    state.parent.mkdir(parents=True)
    state.write_text(json.dumps({"info": {"epoch": 400, "history": [{"epoch": 400, "step": 10000}]}}))
    assert train_jobs.expected_seconds(job, fallback_minutes=30) == 1200.0  # two thirds of the run left
    done = tmp_path / "runs" / "policies" / "cpu_v2" / "lift_dp_small_cnn_seed1"  # 2 s per step, 1 000 steps
    done.mkdir(parents=True)
    history = [{"epoch": 1, "step": 600, "seconds": 1000.0}, {"epoch": 2, "step": 1000, "seconds": 900.0}]
    history[-1]["val_seconds"] = 100.0  # 1 000 s an epoch: per epoch, 20k steps left would read otherwise
    (done / "summary.json").write_text(json.dumps({"epochs": 2, "steps": 1000, "history": history}))
    assert train_jobs.expected_seconds(job) == 2.0 * 20000
    # on Can, the first run of a step budget is not scaled by task_cost: a gradient step costs the same there
    from torchrl_uap.study.queue import estimate_minutes

    minutes = float(cfg.profile.train_minutes.dp)  # measured on Lift
    assert estimate_minutes(cfg.profile, "train_minutes", "can", "dp", per_task=False) == minutes
    assert estimate_minutes(cfg.profile, "train_minutes", "can", "dp") == minutes * 3.4


def test_a_run_on_a_subset_adds_to_the_manifest_other_settings_replace_it(tmp_path):
    from torchrl_uap.study.runner import write_manifest

    def manifest(*overrides):
        cfg = compose("run", ["experiment=whitebox", f"root={tmp_path}", *overrides])
        return json.loads(write_manifest(cfg, plan(cfg)).read_text())

    manifest("algorithms=[dp]", "train_seeds=[1]")
    assert manifest("algorithms=[bc,dp]", "train_seeds=[0,1,2]")["algorithms"] == [
        "bc",
        "dp",
    ]  # the fuller order
    m = manifest("algorithms=[dp]", "train_seeds=[0]")  # e.g. one retrained seed: the report keeps BC
    assert m["algorithms"] == ["bc", "dp"] and m["train_seeds"] == [0, 1, 2] and len(m["cells"]) == 18
    m = manifest("algorithms=[ibc]", "train_seeds=[3]")
    assert (
        m["algorithms"] == ["bc", "dp", "ibc"] and m["train_seeds"] == [0, 1, 2, 3] and len(m["cells"]) == 21
    )
    m = manifest(
        "algorithms=[vqbet]", "train_seeds=[3]", "profile.craft_minutes.vqbet=1", "profile.train_minutes=null"
    )
    assert (
        len(m["cells"]) == 24 and "craft_minutes" not in m["profile"]
    )  # deadline estimates change no result
    # nor does what the report says of the results (a reason written, edited) or a per-task default of seeds
    m = manifest(
        "algorithms=[vqbet]", "train_seeds=[3]", "+profile.verdict_changes={lift: {a: why}}",
        "+profile.task_train_seeds={square: [0, 1]}", "+profile.missed_targets={lift: {bc: why}}",
    )  # fmt: skip
    assert len(m["cells"]) == 24 and not {"verdict_changes", "task_train_seeds"} & set(m["profile"])
    m = manifest("algorithms=[dp]", "train_seeds=[0]", "experiment.episodes=7")  # other settings: a new plan
    assert m["algorithms"] == ["dp"] and m["train_seeds"] == [0] and len(m["cells"]) == 3


def test_a_dead_workers_claim_is_taken_over(tmp_path):
    import signal
    import subprocess
    import sys

    lock = CellLock(tmp_path / "cell")
    # a killed worker's file, naming a live pid (pids come back after a restart: here this very process)
    lock.file.write_text(f"{os.uname().nodename}:{os.getpid()}")
    assert not lock.claimed_by_other()
    assert lock.acquire() and lock.file.read_text().endswith(f":{os.getpid()}")
    assert not CellLock(tmp_path / "cell").acquire()  # live owner: refused
    assert CellLock(tmp_path / "cell").claimed_by_other()
    lock.release()
    assert not lock.file.exists() and not CellLock(tmp_path / "cell").claimed_by_other()
    # another process holds it, then is killed (no release runs): the claim is free at once
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from torchrl_uap.rundirs import CellLock; "
            "assert CellLock(sys.argv[1]).acquire(); print('held', flush=True); time.sleep(600)",
            str(tmp_path / "cell"),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        assert not lock.acquire() and lock.claimed_by_other()
        assert lock.owner().endswith(f":{holder.pid}")
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert lock.file.exists() and lock.acquire()  # its file is left behind, its claim is not
    lock.release()


@pytest.mark.slow
def test_study_resumes_cells_renders_the_report_and_runs_under_multirun(
    tiny_demos, tmp_path, monkeypatch, caplog
):
    from omegaconf import OmegaConf

    from torchrl_uap.study.report import write_report

    monkeypatch.chdir(tmp_path)  # checkpoints are found under ./runs/policies
    root = tmp_path / "study"
    # experiment=train: both checkpoints trained with the profile's recipe for BC, then found done
    recipe = [
        o
        for o in tiny_policy_overrides(tiny_demos, "-", epochs=1)
        if not o.startswith(("policy=", "run_dir=", "image_size=", "progress="))
    ]
    train = compose(
        "run",
        [o for o in study_overrides(root, tiny_demos, "experiment=train") if not o.startswith("experiment.")],
    )
    OmegaConf.update(train, "profile.train.bc", recipe)
    assert run_study(train)["trained"] == ["lift_bc_seed0", "lift_bc_seed1"]
    assert run_study(train)["trained"] == []
    assert (
        json.loads((tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed1" / "summary.json").read_text())[
            "epochs"
        ]
        == 1
    )
    wb = compose("run", study_overrides(root, tiny_demos, "experiment=whitebox"))
    cells = root / "lift" / "cells"
    with pytest.raises(ConfigError, match=r"max_new=0 is not a positive whole number: use e.g. max_new=1"):
        run_study(OmegaConf.merge(wb, {"max_new": 0}))
    assert not cells.exists()  # refused before anything was written
    two = run_study(OmegaConf.merge(wb, {"max_new": 2}))  # two new cells, then it returns
    assert two["new"] == 2 and len(list(cells.glob("*/COMPLETE"))) == 2
    summary = run_study(wb)
    assert summary["cells"] == 6 and summary["new"] == 4 and not summary["skipped"]
    names = sorted(p.name for p in cells.iterdir() if not p.name.endswith(".lock"))
    assert names == sorted(
        f"{a}__bc_seed{s}__eps{e}_n2_h4"
        for s in (0, 1)
        for a, e in (("clean", 0), ("random", 16), (f"bc_seed{s}", 16))
    )
    assert (root / "lift" / "uaps" / "bc_small_cnn_seed0_eps16" / "uap.safetensors").exists()
    stamps = {n: (cells / n / "COMPLETE").stat().st_mtime_ns for n in names}
    # a dry run lists the plan's state and computes nothing; a seed not trained is skipped, not fatal
    dry = run_study(
        compose(
            "run",
            study_overrides(root, tiny_demos, "experiment=whitebox", "dry_run=true")
            + ["train_seeds=[0,1,2]"],
        )
    )
    assert dry["dry_run"] == {"done": 6, "to run": 0, "skipped": 3}
    # rerun: nothing recomputed; delete one cell: only that one is redone
    import shutil

    shutil.rmtree(cells / "bc_seed1__bc_seed1__eps16_n2_h4")
    with CellLock(
        cells / "bc_seed1__bc_seed1__eps16_n2_h4"
    ):  # held by "another worker": wait=false leaves it
        left = run_study(OmegaConf.merge(wb, {"wait": False}))
    assert left["busy"] == ["bc_seed1__bc_seed1__eps16_n2_h4"]
    assert not (cells / "bc_seed1__bc_seed1__eps16_n2_h4").exists()
    run_study(wb)
    after = {n: (cells / n / "COMPLETE").stat().st_mtime_ns for n in names}
    assert [n for n in names if after[n] != stamps[n]] == ["bc_seed1__bc_seed1__eps16_n2_h4"]
    ident = json.loads((cells / "clean__bc_seed0__eps0_n2_h4" / "identity.json").read_text())
    assert ident["cell"]["target_seed"] == 0 and len(ident["inputs"]) == 1  # the checkpoint's digest
    # transfer: the grey-box cells reuse the white-box UAPs (no new crafting), never their own seed
    tr = compose("run", study_overrides(root, tiny_demos, "experiment=transfer"))
    run_study(tr)
    grey = sorted(
        p.name
        for p in cells.iterdir()
        if p.name.endswith("_n2_h4")
        and "__eps16_" in p.name
        and p.name.startswith("bc_seed")
        and p.name.split("__")[0][-1] != p.name.split("__")[1][-1]
    )
    assert grey == ["bc_seed0__bc_seed1__eps16_n2_h4", "bc_seed1__bc_seed0__eps16_n2_h4"]
    assert sorted(p.name for p in (root / "lift" / "uaps").iterdir()) == [
        "bc_small_cnn_seed0_eps16",
        "bc_small_cnn_seed1_eps16",
    ]  # crafted once each, claims released
    # ε sweep of seed 0: ε 0 and 16 are the white-box cells (found done), ε 8 is one new UAP and cell
    sweep = compose(
        "run",
        study_overrides(
            root,
            tiny_demos,
            "experiment=eps_sweep",
            "experiment.eps255=[0,8,16]",
            "experiment.train_seeds=[0]",
        ),
    )
    assert run_study(sweep)["cells"] == 3 and (cells / "bc_seed0__bc_seed0__eps8_n2_h4" / "COMPLETE").exists()
    assert {n: (cells / n / "COMPLETE").stat().st_mtime_ns for n in names} == after
    # a cell of fewer episodes than a stored one of the same evaluation takes its first episodes: none is run
    import torchrl_uap.collectors

    def no_episodes(*args, **kwargs):
        raise AssertionError("an episode was run for a cell whose episodes are stored")

    one = study_overrides(root, tiny_demos, "experiment=eps_sweep")
    one = [o for o in one if o != "experiment.episodes=2"]
    one += ["experiment.episodes=1", "experiment.eps255=[0,16]", "experiment.train_seeds=[0]"]
    with monkeypatch.context() as m:
        m.setattr(torchrl_uap.collectors, "evaluate_policy", no_episodes)
        assert run_study(compose("run", one))["new"] == 2
    from tensordict import TensorDict

    for short, full in [("clean__bc_seed0__eps0_n1_h4", "clean__bc_seed0__eps0_n2_h4")] + [
        ("bc_seed0__bc_seed0__eps16_n1_h4", "bc_seed0__bc_seed0__eps16_n2_h4")
    ]:
        mine, theirs = TensorDict.load_memmap(cells / short), TensorDict.load_memmap(cells / full)
        assert mine["seed"].tolist() == theirs["seed"][:1].tolist()
        assert mine["success"].tolist() == theirs["success"][:1].tolist()
        assert mine["length"].tolist() == theirs["length"][:1].tolist() and mine["seconds"].tolist() == [0.0]
        assert json.loads((cells / short / "derived.json").read_text())["first_episodes_of"] == full
        ident = json.loads((cells / short / "identity.json").read_text())
        assert ident["cell"]["episodes"] == 1  # the identity a run of its own would have: done on a rerun
    assert run_study(compose("run", one))["new"] == 0
    # a deadline: a UAP the ones crafted so far say would not be ready by then is not started, nor is any
    # cell after it
    import time
    from datetime import datetime, timezone

    from torchrl_uap.study.queue import estimate_minutes
    from torchrl_uap.study.runner import expected_uap_seconds, uap_seconds

    four_profile = {"craft_minutes": {"dp": 20}, "task_cost": {"lift": 1.0, "can": 3.4}}  # none for lift2: 1

    spent = uap_seconds(root, "lift", "bc_small_cnn_seed*")
    assert len(spent) == 3 and min(spent) > 0 and uap_seconds(root, "lift", "dp_small_cnn_seed*") == []
    # the estimate: the algorithm's UAPs so far, else (none yet) the profile's craft_minutes, else none
    assert expected_uap_seconds(root, "lift", "bc", "small_cnn", 99) == sum(spent) / len(spent)
    assert expected_uap_seconds(root, "lift", "dp", "small_cnn", 20) == 1200.0
    assert expected_uap_seconds(root, "lift", "dp", "small_cnn", None) == 0.0
    at16 = uap_seconds(root, "lift", "bc_small_cnn_seed*_eps16")  # at one ε first, where it has some
    assert at16 and expected_uap_seconds(root, "lift", "bc", "small_cnn", 99, 16.0) == sum(at16) / len(at16)
    assert expected_uap_seconds(root, "lift", "bc", "small_cnn", 99, 3.0) == sum(spent) / len(spent)
    assert [estimate_minutes(four_profile, "craft_minutes", t, "dp") for t in ("lift", "can", "lift2")] == [
        20,
        68,
        20,
    ]
    assert estimate_minutes(four_profile, "train_minutes", "can", "dp") is None
    four = compose(
        "run",
        study_overrides(
            root, tiny_demos, "experiment=eps_sweep", "experiment.eps255=[0,4]", "experiment.train_seeds=[0]"
        ),
    )
    soon = datetime.fromtimestamp(time.time() + sum(spent) / len(spent) / 2, timezone.utc).isoformat()
    deferred = run_study(OmegaConf.merge(four, {"deadline": soon}))["deferred"]
    assert list(deferred) == ["bc_seed0__bc_seed0__eps4_n2_h4"]
    assert not (cells / "bc_seed0__bc_seed0__eps4_n2_h4").exists()
    assert not (root / "lift" / "uaps" / "bc_small_cnn_seed0_eps4").exists()
    (cells / "clean__bc_seed0__eps0_n2_h4" / "COMPLETE").unlink()  # to be redone, but the deadline has passed
    past = datetime.fromtimestamp(time.time() - 1, timezone.utc).isoformat()
    assert run_study(OmegaConf.merge(four, {"deadline": past}))["deferred"] == {
        name: f"the deadline {past} has passed"
        for name in ("clean__bc_seed0__eps0_n2_h4", "bc_seed0__bc_seed0__eps4_n2_h4")
    }
    run_study(sweep)  # no deadline: the clean cell again, as it was
    stamps["clean__bc_seed0__eps0_n2_h4"] = after["clean__bc_seed0__eps0_n2_h4"] = (
        (cells / "clean__bc_seed0__eps0_n2_h4" / "COMPLETE").stat().st_mtime_ns
    )
    # the report renders from the stored cells alone; a task asked for and never run is named as such
    readme = write_report(root, ["lift", "square"], tmp_path / "report")
    text = readme.read_text()
    assert "\nNot run: square — nothing is stored for it under" in text
    assert text.startswith("# UAP study report (`profile=cpu`)\n")  # which protocol's cells it renders
    assert "(square) (e) IBC looks robust: not measured" in text
    assert "## Table I" in text and "| Vanilla BC |" in text and "## Table II" in text
    # the dry run above planned seed 2 as well: the manifest keeps it, its cells count as not run
    assert "2 test episodes per cell, horizon 4" in text and "6/9 cells run" in text and "[2/3]" in text
    assert "; 3 UAPs, 0.0 h crafting and selecting them)" in text and "## ε sweep — lift (Fig. 2)" in text
    assert "(a) white-box UAPs collapse BC, LSTM-GMM, DP, VQ-BeT (UAP ≤ half of clean): not measured" in text
    assert (
        "(c) grey-box" in text and "| *clean, same 2 seeds* | *" in text
    )  # paired with the white-box clean cells
    # seed 2 planned, not run
    assert "(lift) incomplete entries, left out of the verdicts below: Table I Vanilla BC" in text
    # ... so its claims are judged again on seed 0 alone, which every entry has (no grey-box pair within one
    # seed)
    assert (
        "- (lift, seed 0 alone) (a) white-box UAPs collapse" in text and "(square, seed 0 alone)" not in text
    )
    assert (
        "- (lift, seed 0 alone) (c) grey-box is the strongest transfer (diagonal ≤ every black-box entry of "
        "its column): not measured" in text
    )
    # how each of Table I's UAPs was crafted (its loss over the attack epochs, the kept snapshot) beside its
    # effect
    crafted = re.findall(
        r"^\| Vanilla BC \| (\d) \| (\S+) → (\S+) \| ([+-]\d+)% \| \d+ \(\d\.\d\d\) \| – \| \d+ min "
        r"\| (\d\.\d\d) → (\d\.\d\d) \| (\w+) \|$",
        text,
        re.M,
    )
    assert [row[0] for row in crafted] == ["0", "1"]  # seed 2's UAP not crafted: no row
    assert all(
        abs(100 * (float(b) - float(a)) / abs(float(a)) - int(rise)) <= 1 for _, a, b, rise, *_ in crafted
    )
    from torchrl_uap.rundirs import file_digest

    assert {row[-1] for row in crafted} == {
        file_digest(tiny_demos)[:8]
    }  # the demonstrations they were crafted on
    assert (tmp_path / "report" / "transfer_lift.png").stat().st_size > 1000
    videos = list((tmp_path / "report" / "videos").iterdir())
    assert [v.name for v in videos] == ["lift_bc_seed0_eps16.webp"]  # Table I's ε, not one per sweep point
    import imageio.v3 as iio

    frames = iio.imread(videos[0], index=...)  # every 2nd of the 4 steps, clean | attacked, two cameras each
    assert frames.shape[:3] == (2, 2 * SIZE, 2 * (4 * SIZE + 4))
    assert sorted(p.name for p in (tmp_path / "report" / "uaps").iterdir()) == [
        "lift_bc_seed0_eps16.png",
        "lift_bc_seed0_sweep.png",
    ]  # seed 0's UAPs at ε 8 and 16 side by side
    assert "![UAPs across eps](uaps/lift_bc_seed0_sweep.png)" in text
    assert "## Videos and perturbations — lift\n" in text  # one section per task, named
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    # a cell another worker finished between this worker's check and its claim: found done under the claim
    from torchrl_uap.study.runner import _Study

    late = _Study(wb)
    real_done, checks = late.done, []
    monkeypatch.setattr(late, "done", lambda c: bool(checks.append(c)) or (len(checks) > 1 and real_done(c)))
    monkeypatch.setattr(late, "policy", lambda *a: pytest.fail("loaded the policy of a finished cell"))
    caplog.clear()
    caplog.set_level("INFO", logger="torchrl_uap")
    assert [late.run(c) for c in plan(wb)[:1]] == ["done"] and len(checks) == 2
    assert '{"cell": ' not in caplog.text
    late.close()
    # other attack settings: the stored UAPs are refused (named), not silently reused; clean/random cells
    # stay done
    other = run_study(
        compose("run", study_overrides(root, tiny_demos, "experiment=whitebox", "attack.epochs=2"))
    )
    assert sorted(other["skipped"]) == ["bc_seed0__bc_seed0__eps16_n2_h4", "bc_seed1__bc_seed1__eps16_n2_h4"]
    assert "crafted with other settings (attack)" in other["skipped"]["bc_seed1__bc_seed1__eps16_n2_h4"]
    # min_clean_success (run.yaml: 0.2): policies that never succeed (these, in 4 steps) are not attacked: a
    # fresh
    # study runs their clean cells only, crafts no UAP, and its report leaves the rest out of its counts
    floor = [o for o in study_overrides(tmp_path / "study3", tiny_demos) if o != "min_clean_success=null"]
    # before any clean cell: Table II's cells wait for the white-box experiment's clean cells (the floor can
    # not tell yet whether their policies do the task), nothing crafted
    first = run_study(compose("run", [*floor, "experiment=transfer", "report=false"]))
    assert first["new"] == 0 and len(first["deferred"]) == first["cells"] == 4 and not first["skipped"]
    assert all(why.endswith("needs it): run experiment=whitebox first") for why in first["deferred"].values())
    assert not (tmp_path / "study3" / "lift" / "uaps").exists()
    weak = run_study(compose("run", [*floor, "experiment=whitebox", "report=false"]))
    assert weak["new"] == 2 and sorted(weak["skipped"]) == sorted(
        f"{a}__bc_seed{s}__eps16_n2_h4" for s in (0, 1) for a in ("random", f"bc_seed{s}")
    )
    assert weak["skipped"]["random__bc_seed1__eps16_n2_h4"].startswith(
        "bc seed 1's clean success 0.00 is below min_clean_success=0.2: not attacked"
    )
    weak = run_study(compose("run", [*floor, "experiment=transfer", "report=false"]))
    assert weak["new"] == 0 and len(weak["skipped"]) == weak["cells"] == 4
    assert not (tmp_path / "study3" / "lift" / "uaps").exists()
    with pytest.raises(
        ConfigError, match=r"min_clean_success=half is not a success rate: use a number in \[0, 1\]"
    ):
        run_study(compose("run", [*floor, "experiment=whitebox", "min_clean_success=half"]))
    text = write_report(tmp_path / "study3", ["lift"], tmp_path / "report3").read_text()
    assert (
        "2/2 cells run; not attacked, nor used to attack (clean success below min_clean_success=0.2; their "
        "cells not counted): Vanilla BC seed 0 (0.00), Vanilla BC seed 1 (0.00)" in text
    )
    assert "0/0 cells run; not attacked" in text and "incomplete entries" not in text
    # widen_below_floor=false: an algorithm whose first training seed is below the floor keeps that seed
    # alone —
    # its other seeds are neither trained nor run (with why), and the report counts it at one seed
    why = (
        "bc's first training seed (0) has clean success 0.00, below min_clean_success=0.2: its other seeds "
        "are not trained nor run (widen_below_floor=true runs them)"
    )
    narrow = compose(
        "run",
        [o for o in floor if not o.startswith("experiment.")]
        + ["experiment=train", "widen_below_floor=false", "train_seeds=[0,1,2]"],
    )
    OmegaConf.update(narrow, "profile.train.bc", recipe)
    # judged on study3's stored clean cell of seed 0; seed 1, trained before, is not listed
    assert run_study(narrow)["skipped"] == {"lift_bc_seed2": why}
    fresh = [o for o in study_overrides(tmp_path / "study4", tiny_demos) if o != "min_clean_success=null"]
    narrow = run_study(
        compose("run", [*fresh, "experiment=whitebox", "report=false", "widen_below_floor=false"])
    )
    assert narrow["new"] == 1 and len(narrow["skipped"]) == 5  # seed 0's clean cell; the rest left out
    assert narrow["skipped"]["clean__bc_seed1__eps0_n2_h4"] == why
    text = write_report(tmp_path / "study4", ["lift"], tmp_path / "report4").read_text()
    assert "1/1 cells run; not attacked, nor used to attack" in text and "incomplete entries" not in text
    assert (
        "kept at their first seed, the others neither trained nor run (widen_below_floor=false): Vanilla BC "
        "(seed 0)" in text
    )
    # Hydra multirun with the local launcher, two workers per job, on a fresh study: both experiments run,
    # and every
    # cell and every UAP is computed exactly once between the workers (transfer's grey-box cells reuse the
    # UAPs)
    fresh = tmp_path / "study2"
    cmd = [
        sys.executable,
        "-m",
        "torchrl_uap.study.run",
        "-m",
        "experiment=whitebox,transfer",
        "workers=2",
        *study_overrides(fresh, tiny_demos),
        f"hydra.sweep.dir={tmp_path / 'multirun'}",
    ]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (
        proc.stdout.count('"experiment": "whitebox"') == 1
        and proc.stdout.count('"experiment": "transfer"') == 1
    )
    computed = sorted(p.parent.name for p in (fresh / "lift" / "cells").glob("*/COMPLETE"))
    assert len(computed) == 8 and proc.stdout.count('{"cell": ') == 8, proc.stdout  # 6 white-box, 2 grey-box
    assert proc.stdout.count("crafting ") == 2, proc.stdout
    assert (fresh / "lift" / "report" / "README.md").exists()
    # two workers give the serial run's results: per episode, and the kept episode's every image (the same
    # actions all along), on the same seeds with the same UAPs
    import torch
    from tensordict import TensorDict

    from torchrl_uap.collectors import load_frames

    shared = [n for n in computed if (cells / n / "COMPLETE").exists()]
    assert len(shared) == 8  # the serial runs above computed the same white-box and grey-box cells
    for name in shared:
        one, two = (TensorDict.load_memmap(r / "lift" / "cells" / name) for r in (root, fresh))
        for key in ("seed", "success", "length", "return"):
            assert torch.equal(one[key], two[key]), (name, key)
        kept = load_frames(cells / name), load_frames(fresh / "lift" / "cells" / name)
        assert kept[0].keys() == kept[1].keys()
        for seed, frames in kept[0].items():
            assert all(torch.equal(frames[k], kept[1][seed][k]) for k in frames.keys(True, True)), name
    # retrained seed 0 (other weights): its cells are stale and redone; its old UAP is refused, not reused
    seed0 = tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed0" / "best" / "model.safetensors"
    shutil.copy(
        tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed1" / "best" / "model.safetensors", seed0
    )
    summary = run_study(wb)
    after3 = {
        n: (cells / n / "COMPLETE").stat().st_mtime_ns for n in names if (cells / n / "COMPLETE").exists()
    }
    assert sorted(n for n in after3 if after3[n] != after[n]) == [
        "clean__bc_seed0__eps0_n2_h4",
        "random__bc_seed0__eps16_n2_h4",
    ]
    assert "crafted on other weights" in summary["skipped"]["bc_seed0__bc_seed0__eps16_n2_h4"]


def test_a_study_runs_through_submitits_local_launcher_two_jobs_at_once(tiny_demos, tmp_path, monkeypatch):
    """``hydra/launcher=submitit_local``: the launcher's code path of a SLURM cluster, each job its own
    process. The white-box and transfer experiments run as two jobs at once on one fresh study: every cell
    and every UAP is computed exactly once between them, and the report renders."""
    from omegaconf import OmegaConf

    monkeypatch.chdir(tmp_path)
    root = tmp_path / "study"
    train = compose(
        "run",
        [o for o in study_overrides(root, tiny_demos, "experiment=train") if not o.startswith("experiment.")],
    )
    OmegaConf.update(
        train,
        "profile.train.bc",
        [
            o
            for o in tiny_policy_overrides(tiny_demos, "-", epochs=1)
            if not o.startswith(("policy=", "run_dir=", "image_size=", "progress="))
        ],
    )
    assert run_study(train)["trained"] == ["lift_bc_seed0", "lift_bc_seed1"]
    sweep = tmp_path / "multirun"
    cmd = [
        sys.executable,
        "-m",
        "torchrl_uap.study.run",
        "-m",
        "hydra/launcher=submitit_local",
        "hydra.launcher.timeout_min=30",
        "experiment=whitebox,transfer",
        *study_overrides(root, tiny_demos),
        f"hydra.sweep.dir={sweep}",
    ]
    proc = subprocess.run(
        cmd,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=900,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    logs = sorted(sweep.glob(".submitit/*/*_log.out"))
    assert len(logs) == 2, logs  # one process per job
    out = "".join(log.read_text() for log in logs)
    assert out.count('"experiment": "whitebox"') == 1 and out.count('"experiment": "transfer"') == 1, out[
        -3000:
    ]
    cells = re.findall(r'\{"cell": "([^"]+)"', out)
    computed = sorted(p.parent.name for p in (root / "lift" / "cells").glob("*/COMPLETE"))
    assert len(computed) == 8 and sorted(cells) == computed, out[-3000:]  # 6 white-box, 2 grey-box: once each
    assert out.count("crafting ") == 2, out[-3000:]  # each UAP crafted by one job, reused by the other
    assert (root / "lift" / "report" / "README.md").exists()


class _MachineLost(Exception):
    pass


def test_a_uap_whose_crafting_dies_with_its_machine_resumes_on_the_next_from_the_archive(
    tiny_demos, tmp_path, monkeypatch, caplog
):
    import shutil

    from omegaconf import OmegaConf

    import torchrl_uap.attacks as attacks  # craft_selected_uap imports craft_uap from here when it crafts
    from torchrl_uap.study.archive import export_archive, restore_archive

    monkeypatch.chdir(tmp_path)
    root = tmp_path / "study"
    train = compose(
        "run",
        [
            o
            for o in study_overrides(root, tiny_demos, "experiment=train", "train_seeds=[0]")
            if not o.startswith("experiment.")
        ],
    )
    OmegaConf.update(
        train,
        "profile.train.bc",
        [
            o
            for o in tiny_policy_overrides(tiny_demos, "-", epochs=1)
            if not o.startswith(("policy=", "run_dir=", "image_size=", "progress="))
        ],
    )
    run_study(train)
    wb = compose(
        "run",
        study_overrides(
            root, tiny_demos, "experiment=whitebox", "train_seeds=[0]", "attack.epochs=3", "report=false"
        ),
    )
    real = attacks.craft_uap

    def lost_after_epoch_2(*args, on_epoch, **kwargs):
        def saved(epoch, *rest):
            on_epoch(epoch, *rest)
            if epoch == 2:
                raise _MachineLost

        return real(*args, on_epoch=saved, **kwargs)

    monkeypatch.setattr(attacks, "craft_uap", lost_after_epoch_2)
    with pytest.raises(_MachineLost):
        run_study(wb)
    export_archive(root, "lift", tmp_path / "archive")  # the export before the machine stops
    # the next machine: runs/ and the study root are gone, the archive and the demonstrations are there
    shutil.rmtree(root)
    shutil.rmtree(tmp_path / "runs")
    assert restore_archive(tmp_path / "archive", "lift", root)["crafts"] == 1
    monkeypatch.setattr(attacks, "craft_uap", real)
    caplog.clear()
    caplog.set_level("INFO", logger="torchrl_uap.attacks.crafting")
    summary = run_study(wb)
    assert "resuming Algorithm 1 after epoch 2 of 3" in caplog.text
    assert summary["new"] == 1  # the UAP cell; the others restored
    uap = root / "lift" / "uaps" / "bc_small_cnn_seed0_eps16"
    assert [h["epoch"] for h in UAPTransform.load(uap / "uap.safetensors").metadata["history"]] == [1, 2, 3]
    assert not (uap / "craft_state.safetensors").exists()


def test_training_jobs_take_the_profiles_recipe_and_name_a_missing_one():
    from torchrl_uap.study.training import training_jobs

    cfg = compose("run", ["experiment=train", "algorithms=[bc,dp]", "train_seeds=[0,2]"])
    jobs = training_jobs(cfg)
    assert [j.name for j in jobs] == ["lift_bc_seed0", "lift_bc_seed2", "lift_dp_seed0", "lift_dp_seed2"]
    dp = jobs[-1].config()
    assert (dp.policy.name, dp.seed, dp.epochs, dp.batch_size, dp.eval.every) == ("dp", 2, 240, 16, 20)
    assert dp.run_dir == "runs/policies/lift_dp_small_cnn_seed2"  # where the study looks for it
    assert plan(cfg) == []  # no evaluation cells
    with pytest.raises(ConfigError, match=r"no training recipe for 'bc': add profile.train.bc"):
        training_jobs(compose("run", ["experiment=train", "~profile.train.bc"]))


def test_training_jobs_without_their_demos_stop_before_any_run_folder_is_made(tmp_path, monkeypatch):
    from torchrl_uap.errors import DatasetFormatError
    from torchrl_uap.study.training import run_training

    monkeypatch.chdir(tmp_path)  # no data/demos here
    cfg = compose("run", ["profile=cpu_v2", "experiment=train", "task=can", "algorithms=[bc,dp]"])
    with pytest.raises(
        DatasetFormatError, match=r"collect_demos task=can n=200 image_size=84 out=data/demos"
    ):
        run_training(cfg)
    assert not (tmp_path / "runs").exists()


def test_a_training_job_another_process_holds_is_retried_not_doubled(tiny_demos, tmp_path, monkeypatch):
    from omegaconf import OmegaConf

    monkeypatch.chdir(tmp_path)
    recipe = [
        o
        for o in tiny_policy_overrides(tiny_demos, "-", epochs=1)
        if not o.startswith(("policy=", "run_dir=", "image_size=", "progress="))
    ]
    cfg = compose(
        "run", ["experiment=train", "algorithms=[bc]", "train_seeds=[0]", f"profile.image_size={SIZE}"]
    )
    OmegaConf.update(cfg, "profile.train.bc", recipe)
    other = CellLock(tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed0" / "training")
    assert other.acquire()  # "another process" is training this run directory
    dry = OmegaConf.merge(cfg, {"dry_run": True})
    assert train_jobs.run_training(dry)["dry_run"] == {
        "done": 0,
        "to run": 1,
        "skipped": 0,
    }  # lists, trains nothing
    assert train_jobs.TrainJob.status(train_jobs.training_jobs(cfg)[0].config()) == (
        "to run",
        "new, 1 epochs, being trained by another process",
    )
    # wait=false: left to the other process, named, nothing trained and no waiting
    monkeypatch.setattr(train_jobs.time, "sleep", lambda s: pytest.fail("waited although wait=false"))
    left = train_jobs.run_training(OmegaConf.merge(cfg, {"wait": False}), poll_seconds=0.5)
    assert left["busy"] == ["lift_bc_seed0"] and left["trained"] == []
    waits = []
    monkeypatch.setattr(train_jobs.time, "sleep", lambda s: (waits.append(s), other.release()))
    summary = train_jobs.run_training(cfg, poll_seconds=0.5)
    assert waits == [0.5] and summary["trained"] == ["lift_bc_seed0"]
    assert train_jobs.run_training(dry)["dry_run"] == {"done": 1, "to run": 0, "skipped": 0}


def test_a_deadline_defers_the_training_jobs_its_algorithms_finished_runs_say_would_end_after_it(
    tmp_path, monkeypatch
):
    import json
    import time
    from datetime import datetime, timezone

    from omegaconf import OmegaConf

    monkeypatch.chdir(tmp_path)
    (tmp_path / "data" / "demos").mkdir(parents=True)
    for task in ("lift", "can", "square"):  # the jobs' demos are there (training is stubbed)
        (tmp_path / "data" / "demos" / f"{task}_84px.hdf5").touch()
    cfg = compose("run", ["experiment=train", "algorithms=[bc,vqbet]", "train_seeds=[0]"])
    bc, vqbet = (job.config() for job in train_jobs.training_jobs(cfg))
    assert train_jobs.expected_seconds(bc) is None  # nothing to go by
    assert train_jobs.expected_seconds(bc, fallback_minutes=30) == 1800.0  # the profile's train_minutes
    OmegaConf.update(cfg, "profile.train_minutes", None)
    done = (
        tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed1"
    )  # another seed, finished: 60 s per epoch
    done.mkdir(parents=True)
    (done / "summary.json").write_text(
        json.dumps(
            {
                "epochs": 2,
                "history": [
                    {"epoch": 1, "seconds": 50.0},
                    {"epoch": 2, "seconds": 40.0, "val_seconds": 30.0},
                ],
            }
        )
    )
    assert train_jobs.expected_seconds(bc) == 60.0 * bc.epochs
    state = tmp_path / bc.run_dir / "last" / "state.json"  # half trained: half the time left
    state.parent.mkdir(parents=True)
    state.write_text(json.dumps({"info": {"epoch": bc.epochs // 2}}))
    assert train_jobs.expected_seconds(bc) == 60.0 * (bc.epochs - bc.epochs // 2)
    trained = []
    monkeypatch.setattr(
        "torchrl_uap.training.train_policy",
        lambda job_cfg: trained.append(job_cfg.run_dir) or {"best_val_success": 1.0},
    )
    soon = datetime.fromtimestamp(time.time() + 60 * bc.epochs // 4, timezone.utc).isoformat()
    summary = train_jobs.run_training(OmegaConf.merge(cfg, {"deadline": soon}))
    # BC needs ~half its epochs × 60 s, more than is left: deferred; VQ-BeT has no finished run to go by:
    # started
    assert summary["deferred"] == ["lift_bc_seed0"] and trained == [vqbet.run_dir]
    later = datetime.fromtimestamp(time.time() + 60 * bc.epochs, timezone.utc).isoformat()
    assert train_jobs.run_training(OmegaConf.merge(cfg, {"deadline": later}))["deferred"] == []
    assert trained[-2:] == [bc.run_dir, vqbet.run_dir]
    OmegaConf.update(
        cfg, "profile.train_minutes", {"vqbet": 60}
    )  # a whole VQ-BeT run takes an hour: not started
    assert train_jobs.run_training(OmegaConf.merge(cfg, {"deadline": soon}))["deferred"] == [
        "lift_bc_seed0",
        "lift_vqbet_seed0",
    ]
    one = train_jobs.run_training(
        OmegaConf.merge(cfg, {"max_new": 1})
    )  # max_new: one new checkpoint, then return
    assert (one["new"], one["trained"], trained[-1]) == (1, ["lift_bc_seed0"], bc.run_dir)
    with pytest.raises(ConfigError, match="max_new=-1 is not a positive whole number"):
        train_jobs.run_training(OmegaConf.merge(cfg, {"max_new": -1}))
    with pytest.raises(ConfigError, match="deadline='tonight' is not an ISO 8601 time: use e.g."):
        train_jobs.run_training(OmegaConf.merge(cfg, {"deadline": "tonight"}))
    # another task, no run of the algorithm there yet: the Lift minutes times the profile's task_cost for it
    twenty = datetime.fromtimestamp(time.time() + 1200, timezone.utc).isoformat()
    for task, deferred in (("lift", []), ("can", ["can_vqbet_seed0"]), ("square", ["square_vqbet_seed0"])):
        one = compose(
            "run",
            [
                "experiment=train",
                f"task={task}",
                "algorithms=[vqbet]",
                "train_seeds=[0]",
                "profile.train_minutes.vqbet=10",
                f"deadline={twenty}",
            ],
        )
        assert train_jobs.run_training(one)["deferred"] == deferred, task  # 10 min, 34 min, 45 min
    assert trained[-1].endswith("lift_vqbet_small_cnn_seed0")


def test_inference_overrides_are_part_of_a_cells_identity():
    from torchrl_uap.study.runner import Cell, _Study

    plain = _Study(compose("run", []))
    ddpm = _Study(compose("run", ["+policy_overrides.dp.inference=ddpm"]))
    dp, bc = (
        Cell("lift", "clean", None, "dp", 0, 0, 50, 200),
        Cell("lift", "clean", None, "bc", 0, 0, 50, 200),
    )
    assert ddpm.identity(dp)["policy_overrides"] == {"ddim_eta": 1.0, "inference": "ddpm"}
    assert plain.identity(dp)["policy_overrides"] == {"ddim_eta": 1.0}  # the runner's default for DP
    assert ddpm.identity(bc) == plain.identity(bc)  # other algorithms' cells stay valid
    # the manifest records them and every table's settings line says them
    from torchrl_uap.study.report.tables import _setting
    from torchrl_uap.study.runner import _experiment_params

    params = _experiment_params(compose("run", ["+policy_overrides.dp.inference=ddpm"]))
    assert params["policy_overrides"] == {"dp": {"ddim_eta": 1.0, "inference": "ddpm"}}
    assert "inference options: DP ddim_eta=1.0, inference=ddpm;" in _setting(params, {}, [])


def test_a_training_job_with_a_step_budget_is_finished_by_its_steps_not_its_epochs(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.json").write_text(json.dumps({"epochs": 44, "steps": 20000}))
    cfg = compose("train_policy", [f"run_dir={run}", "steps=20000"])  # epochs keeps its default, 60
    assert train_jobs.TrainJob.finished(cfg)
    assert not train_jobs.TrainJob.finished(compose("train_policy", [f"run_dir={run}", "steps=30000"]))
    assert not train_jobs.TrainJob.finished(compose("train_policy", [f"run_dir={run}"]))  # 44 of 60 epochs


def test_a_checkpoint_of_another_recipe_is_refused_before_anything_is_trained(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = compose(
        "run", ["profile=cpu_v2", "experiment=train", "task=lift", "algorithms=[bc]", "train_seeds=[0]"]
    )
    job = train_jobs.TrainJob(cfg, "bc", 0).config()
    run = Path(job.run_dir)
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps({"epochs": 169, "steps": 20000}))
    settings = OmegaConf.to_container(job, resolve=True)
    (run / "train_config.json").write_text(json.dumps({**settings, "num_threads": 2, "steps": 10000}))
    assert train_jobs.TrainJob.changed(job) == []  # threads and the budget may change between reruns
    # a search run of the profile's recipe copied into place is the study's checkpoint: where it was trained
    # (its run_dir) is not part of its recipe
    (run / "train_config.json").write_text(json.dumps({**settings, "run_dir": "runs/recipes/lift_bc_seed0"}))
    assert train_jobs.TrainJob.changed(job) == []
    (run / "train_config.json").write_text(json.dumps({**settings, "batch_size": 256}))
    assert train_jobs.TrainJob.changed(job) == ["batch_size"]
    with pytest.raises(
        ConfigError,
        match=r"was trained with other settings \(batch_size\) than the profile's recipe gives now "
        r"\(profile.train.bc, profile.task_train.lift\)",
    ):
        train_jobs.run_training(cfg)


def test_a_tasks_own_recipe_settings_reach_its_runs_and_manifests_only(tmp_path, monkeypatch):
    from torchrl_uap.study.runner import _experiment_params

    monkeypatch.chdir(tmp_path)
    # the profile's own additions replaced by one for Can's IBC alone
    extra = ["~profile.task_train", "+profile.task_train={can:{ibc:['precision=bf16']}}"]
    can = compose("run", ["profile=cpu_v2", "experiment=train", "task=can", *extra])
    lift = compose("run", ["profile=cpu_v2", "experiment=train", "task=lift", *extra])
    assert train_jobs.TrainJob(can, "ibc", 1).config().precision == "bf16"
    assert train_jobs.TrainJob(can, "bc", 1).config().get("precision") is None
    assert train_jobs.TrainJob(lift, "ibc", 1).config().get("precision") is None
    # the manifest of Can records it; Lift's is as it was without the key (its stored manifests stay whole)
    assert _experiment_params(can)["task_recipe"] == {"ibc": ["precision=bf16"]}
    plain = compose("run", ["profile=cpu_v2", "experiment=train", "task=lift"])
    assert _experiment_params(lift) == _experiment_params(plain)
    # a float32 checkpoint of Lift trained before the key (its train_config.json without precision) is still
    # the protocol's, while Can's IBC trained so is not
    for cfg, changed in ((lift, []), (can, ["precision"])):
        job = train_jobs.TrainJob(cfg, "ibc", 0).config()
        run = Path(job.run_dir)
        run.mkdir(parents=True)
        stored = OmegaConf.to_container(train_jobs.TrainJob(plain, "ibc", 0).config(), resolve=True)
        stored.pop("precision")
        (run / "train_config.json").write_text(
            json.dumps({**stored, "task": cfg.task, "run_dir": job.run_dir})
        )
        assert train_jobs.TrainJob.changed(job) == changed
    # the key taken up for IBC after a run of Can's BC and IBC: a later run of BC alone keeps the manifest's
    # IBC (its recipe is not this run's to say), one of IBC is a new manifest (its recipe changed)
    from torchrl_uap.study.runner import _merged_manifest

    def manifest(algorithms, *more):
        one = compose(
            "run", ["profile=cpu_v2", "experiment=train", "task=can", f"algorithms={algorithms}", *more]
        )
        return {**_experiment_params(one), "task": "can", "cells": [algorithms]}

    before = manifest("[bc,ibc]")
    merged = _merged_manifest(before, manifest("[bc]", *extra))
    assert merged["algorithms"] == ["bc", "ibc"] and merged["cells"] == ["[bc,ibc]", "[bc]"]
    assert "task_recipe" not in merged
    again = _merged_manifest(before, manifest("[ibc]", *extra))
    assert again["algorithms"] == ["ibc"] and again["task_recipe"] == {"ibc": ["precision=bf16"]}
    bad = compose(
        "run",
        [
            "profile=cpu_v2",
            "experiment=train",
            "task=can",
            "~profile.task_train",
            "+profile.task_train={can:{ibc:x}}",
        ],
    )
    with pytest.raises(
        ConfigError, match=r"profile.task_train.can.ibc must be a list of train_policy overrides"
    ):
        train_jobs.TrainJob(bad, "ibc", 0)


def test_a_protocol_checkpoint_is_the_profiles_finished_job_else_a_one_line_error_says_why(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    cfg = compose("run", ["profile=cpu_v2", "experiment=train", "task=lift"])
    job = train_jobs.TrainJob(cfg, "bc", 0).config()
    run = Path(job.run_dir)
    with pytest.raises(ConfigError, match=r"lift_bc_small_cnn_seed0 is not trained: train it first \(python"):
        train_jobs.protocol_checkpoint(cfg, "bc", 0)
    run.mkdir(parents=True)
    settings = OmegaConf.to_container(job, resolve=True)
    (run / "train_config.json").write_text(json.dumps(settings))
    (run / "summary.json").write_text(json.dumps({"epochs": 80, "steps": 9500}))  # stopped short
    with pytest.raises(ConfigError, match="has not finished its budget of 20000 steps: train it on"):
        train_jobs.protocol_checkpoint(cfg, "bc", 0)
    (run / "summary.json").write_text(json.dumps({"epochs": 169, "steps": 20000}))
    assert train_jobs.protocol_checkpoint(cfg, "bc", 0) == run / "best"
    from torchrl_uap.rundirs import CellLock

    claim = CellLock(run / "training")  # train_policy's claim: a finished run trained on (steps raised)
    assert claim.acquire()
    with pytest.raises(ConfigError, match=r"is being trained \(budget 20000 steps\): attack it once"):
        train_jobs.protocol_checkpoint(cfg, "bc", 0)
    claim.release()
    (run / "train_config.json").write_text(json.dumps({**settings, "lr": 1e-3}))  # finished, another recipe
    with pytest.raises(
        ConfigError,
        match=r"trained with other settings \(lr\) than the profile's recipe gives \(profile.train.bc",
    ):
        train_jobs.protocol_checkpoint(cfg, "bc", 0)
    # the command the attack scripts call: the checkpoint on stdout, else the reason and exit 2
    with pytest.raises(SystemExit) as stop:
        train_jobs.main(["bc", "0", "profile=cpu_v2", "task=lift"])
    assert stop.value.code == 2
    assert capsys.readouterr().err.startswith(f"error: {run} was trained")
    (run / "train_config.json").write_text(json.dumps(settings))
    train_jobs.main(["bc", "0", "profile=cpu_v2", "task=lift"])
    assert capsys.readouterr().out.strip() == str(run / "best")
    with pytest.raises(SystemExit):  # a malformed override is a one-line error too, not a traceback
        train_jobs.main(["bc", "0", "profile.train.bc=[steps=1]"])
    assert capsys.readouterr().err.startswith("error: profile.train.bc=[steps=1]: ")


def test_a_study_on_the_second_protocol_runs_on_its_own_checkpoints_and_reports_beside_the_earlier(
    tiny_demos, tmp_path, monkeypatch
):
    import shutil

    from torchrl_uap.resources import study_archive
    from torchrl_uap.rundirs import file_digest
    from torchrl_uap.study.run import run
    from torchrl_uap.training import train_policy

    monkeypatch.chdir(tmp_path)
    ours = tmp_path / "runs" / "policies" / "cpu_v2" / "lift_bc_small_cnn_seed0"
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, ours, epochs=1)))
    # the earlier protocol's checkpoint of the same name: other weights, never used by this study
    theirs = tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed0"
    shutil.copytree(ours, theirs)
    shutil.copy(ours / "best" / "model.safetensors", tmp_path / "ours.safetensors")
    other = tmp_path / "other"
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, other, epochs=1) + ["seed=7"]))
    shutil.copy(other / "best" / "model.safetensors", theirs / "best" / "model.safetensors")
    root = tmp_path / "study"
    cfg = compose(
        "run",
        [
            "profile=cpu_v2",
            "experiment=whitebox",
            *study_overrides(root, tiny_demos, "train_seeds=[0]", "experiment.random=false"),
            f"profile.earlier={study_archive()}",
        ],
    )
    summary = run(cfg)
    assert summary["cells"] == 2 and summary["new"] == 2  # clean and UAP
    identities = [
        json.loads((c / "identity.json").read_text())
        for c in sorted((root / "lift" / "cells").glob("*__eps*"))
    ]
    digest = file_digest(tmp_path / "ours.safetensors")
    assert identities and all(digest in i["inputs"].values() for i in identities)
    page = (root / "lift" / "report" / "README.md").read_text()
    assert "Left out" not in page  # its cells are on the checkpoints it holds: none taken for stale
    assert "## Against the earlier protocol" in page and "`profile.horizon` 200 → 4" in page
