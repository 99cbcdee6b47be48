"""The study archive: results that survive the machine (export, render from it, restore where inputs
match)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from tests.conftest import compose
from tests.study.conftest import fake_study


def _said(caplog) -> str:
    """The log records since the last call (what the archive said about what it left out or kept), then
    cleared."""
    text = caplog.text
    caplog.clear()
    return text


def _tables(readme):
    """The report without its header (which names the directory it was rendered from)."""
    return readme.read_text().split("## Table I", 1)[1]


def test_an_archive_renders_the_same_tables_and_restores_the_cells_losslessly(tmp_path, monkeypatch):
    from tensordict import TensorDict

    from torchrl_uap.study.archive import read_archive, restore_archive
    from torchrl_uap.study.report import write_report

    cfg, study, cells = fake_study(tmp_path, monkeypatch)
    readme = write_report("study", ["lift"], "report", archive="report/archive")
    archive = tmp_path / "report" / "archive" / "lift"
    assert sorted(p.name for p in archive.iterdir()) == ["cells.jsonl", "manifests", "policies", "uaps"]
    records = read_archive(tmp_path / "report" / "archive", "lift")
    assert [r["name"] for r in records] == sorted(c.name for c in cells)
    assert (archive / "uaps" / "bc_small_cnn_seed0_eps16" / "uap.safetensors").exists()
    assert (
        json.loads((archive / "policies" / "lift_bc_small_cnn_seed0" / "summary.json").read_text())["epochs"]
        == 60
    )
    from torchrl_uap.rundirs import file_digest

    digests = (archive / "policies" / "lift_bc_small_cnn_seed0" / "digest").read_text().splitlines()
    assert digests == [
        f"{file_digest(study.checkpoint('bc', 0) / 'model.safetensors')}  "
        "runs/policies/lift_bc_small_cnn_seed0/best/model.safetensors",
        f"{file_digest(study.checkpoint('bc', 0).parent / 'train_config.json')}  train_config.json",
        f"{file_digest('demos.hdf5')}  demos.hdf5",
    ]  # weights, the recipe they were trained with, and the demos they were trained on
    assert "Its results (every cell's episodes" in readme.read_text() and "](archive)" in readme.read_text()
    # the report renders from the archive alone, with the same tables
    from_archive = write_report("report/archive", ["lift"], "report2")
    assert _tables(from_archive) == _tables(readme)
    # its cells have no episode images: a video an earlier render made there is still linked, not dropped
    assert "## Videos and perturbations" not in from_archive.read_text()
    (tmp_path / "report2" / "videos" / "lift_bc_seed0_eps16.webp").parent.mkdir(parents=True)
    (tmp_path / "report2" / "videos" / "lift_bc_seed0_eps16.webp").write_bytes(b"an earlier render")
    relinked = write_report("report/archive", ["lift"], "report2").read_text()
    assert "- Vanilla BC seed 0: clean (left) vs white-box UAP ε = 16/255 (right), both cameras" in relinked
    assert "![clean vs attacked](videos/lift_bc_seed0_eps16.webp)" in relinked
    assert "| Vanilla BC | 0.67 | 0.33 | 0.33 |" in _tables(readme)  # one seed: no std
    assert "supported — Vanilla BC 0.67→0.33 (LSTM-GMM, DP, VQ-BeT not measured yet)" in readme.read_text()
    assert "Computed on: CPU A (2 cells); CPU B (1 cell)." in readme.read_text()
    assert "- trained on: CPU A (1 checkpoint)" in _tables(readme)
    assert "## Checkpoints — lift" in _tables(readme)
    # the protocol's targets, set against the clean success with the kept checkpoint's validation
    targeted = write_report("report/archive", ["lift"], "report3", targets={"lift": {"bc": 0.9}}).read_text()
    assert "| lift | Vanilla BC | ≥ 0.90 | 0.67 | 1.00 | **missed** |" in targeted
    assert "- lift, Vanilla BC: 0.67 against ≥ 0.90. No reason is recorded yet" in targeted
    assert "### Clean success against the protocol's targets" not in readme.read_text()  # none given
    assert (
        (
            "| Vanilla BC | 0 | 60 | 55 | 1.00 | 0.75 h "  # its demos too
            f"| ≥ 0.10 h (1 of 2 timed) | {file_digest('demos.hdf5')[:8]} | in the archive |"
        )
        in _tables(readme)
    )
    # the study's directory is lost: restore brings back every cell, byte-equal, and the runner counts them
    # done
    originals = {c.name: TensorDict.load_memmap(study.path(c)).to_dict() for c in cells}
    shutil.rmtree(tmp_path / "study")
    assert restore_archive(tmp_path / "report" / "archive", "lift", "study") == {
        "policies": 0,
        "training": 0,
        "crafts": 0,
        "cells": 3,
        "uaps": 1,
        "stale": 0,
    }
    for c in cells:
        restored = TensorDict.load_memmap(study.path(c))
        for key, value in originals[c.name].items():
            if isinstance(value, torch.Tensor):
                assert restored[key].dtype == value.dtype and torch.equal(restored[key], value), (c.name, key)
        assert restored.get_non_tensor("errors") == originals[c.name]["errors"]
        assert restored.get_non_tensor("machine") == originals[c.name]["machine"]
        assert study.done(c), c.name
    # restoring again overwrites nothing
    assert restore_archive(tmp_path / "report" / "archive", "lift", "study") == {
        "policies": 0,
        "training": 0,
        "crafts": 0,
        "cells": 0,
        "uaps": 0,
        "stale": 0,
    }


def test_restore_leaves_out_what_another_checkpoint_computed(tmp_path, monkeypatch, caplog):
    from torchrl_uap.study.archive import export_archive, restore_archive

    caplog.set_level("INFO", logger="torchrl_uap")
    cfg, study, cells = fake_study(tmp_path, monkeypatch)
    export_archive("study", "lift", "archive")
    shutil.rmtree(tmp_path / "study")
    # retrained: other weights under the same name — none of its cells or UAPs is evidence about it
    (tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed0" / "best" / "model.safetensors").write_bytes(
        b"new"
    )
    assert restore_archive("archive", "lift", "study") == {
        "policies": 0,
        "training": 0,
        "crafts": 0,
        "cells": 0,
        "uaps": 0,
        "stale": 4,
    }
    assert not any(study.done(c) for c in cells)
    assert (
        tmp_path / "study" / "lift" / "manifests" / "whitebox.json"
    ).exists()  # the plan itself comes back
    # the new study's first export keeps the old results it does not hold (nothing is deleted), and says so
    before = (tmp_path / "archive" / "lift" / "cells.jsonl").read_text()
    export_archive("study", "lift", "archive")
    assert (tmp_path / "archive" / "lift" / "cells.jsonl").read_text() == before
    assert (tmp_path / "archive" / "lift" / "uaps" / "bc_small_cnn_seed0_eps16" / "uap.safetensors").exists()
    assert (
        "kept 3 cells and 1 manifests / UAPs / training records that only the previous archive holds"
        in caplog.text
    )


def test_the_report_leaves_out_cells_of_a_retrained_checkpoint_from_a_study_root_and_from_its_archive(
    tmp_path, monkeypatch
):
    from torchrl_uap.study.report import write_report
    from torchrl_uap.transforms import UAPTransform

    fake_study(tmp_path, monkeypatch)
    assert "| Vanilla BC | 0.67 | 0.33 | 0.33 |" in _tables(write_report("study", ["lift"], "report"))
    (tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed0" / "best" / "model.safetensors").write_bytes(
        b"new"
    )
    for root in ("study", "report/archive"):  # the archive exported beside the report records the new weights
        text = write_report(
            root, ["lift"], "report", archive=None if root != "study" else "report/archive"
        ).read_text()
        assert (
            "Left out: 3 cells of lift computed on other checkpoints or UAPs than those stored now" in text
        ), root
        assert "| Vanilla BC | – | – | – |" in text, root
    # crafted again: only the cell of the UAP is out
    (tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed0" / "best" / "model.safetensors").write_bytes(
        b"weights of seed 0"
    )
    uap = tmp_path / "study" / "lift" / "uaps" / "bc_small_cnn_seed0_eps16" / "uap.safetensors"
    UAPTransform([("pixels", "agentview")], eps=16 / 255, image_shape=(3, 8, 8)).save(
        uap, craft_seconds=9.0, epoch=5
    )
    text = write_report("study", ["lift"], "report").read_text()
    assert "Left out: 1 cells of lift" in text and "| Vanilla BC | 0.67 | 0.33 | – |" in text


def test_a_new_machine_gets_the_checkpoints_back_and_with_them_every_cell(tmp_path, monkeypatch):
    from omegaconf import OmegaConf

    from torchrl_uap.errors import ConfigError
    from torchrl_uap.study.archive import export_archive, restore_archive
    from torchrl_uap.study.runner import _Study
    from torchrl_uap.study.training import TrainJob

    cfg, study, cells = fake_study(tmp_path, monkeypatch)
    run = tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed0"
    files = {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file()}
    export_archive("study", "lift", "archive")
    record = tmp_path / "archive" / "lift" / "policies" / run.name
    assert (record / "model.safetensors").read_bytes() == b"weights of seed 0"
    assert json.loads((record / "train_config.json").read_text())["batch_size"] == 64  # the recipe it had
    # a new machine: only git is left
    shutil.rmtree(tmp_path / "runs")
    shutil.rmtree(tmp_path / "study")
    assert restore_archive("archive", "lift", "study") == {
        "policies": 1,
        "training": 0,
        "crafts": 0,
        "cells": 3,
        "uaps": 1,
        "stale": 0,
    }
    assert {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file()} == files
    assert all(study.done(c) for c in cells)
    # into another study root too (the first one gone meanwhile): the cells find their UAP there, and the
    # runner
    # finds them done
    (tmp_path / "study").rename(tmp_path / "kept")
    assert restore_archive("archive", "lift", "elsewhere")["cells"] == 3
    assert all(_Study(OmegaConf.merge(cfg, {"root": "elsewhere"})).done(c) for c in cells)
    (tmp_path / "kept").rename(tmp_path / "study")
    train = compose(
        "run", ["experiment=train", "algorithms=[bc]", "train_seeds=[0]", "profile.train.bc=['epochs=60']"]
    )
    job = TrainJob(train, "bc", 0).config()
    assert job.run_dir == "runs/policies/lift_bc_small_cnn_seed0" and TrainJob.finished(job)
    # demonstrations collected again with other bytes: the archive still names those it was trained on
    trained_on = (record / "digest").read_text()
    (tmp_path / "demos.hdf5").write_bytes(b"other demonstrations")
    export_archive("study", "lift", "archive")
    assert (record / "digest").read_text() == trained_on
    # a checkpoint on disk is never replaced, and damaged archived weights are refused with the fix
    (run / "best" / "model.safetensors").write_bytes(b"retrained")
    assert restore_archive("archive", "lift", "study")["policies"] == 0
    assert (run / "best" / "model.safetensors").read_bytes() == b"retrained"
    shutil.rmtree(run)
    recipe = (record / "train_config.json").read_text()
    (record / "train_config.json").write_text(recipe.replace("64", "32"))  # its recipe edited: refused too
    with pytest.raises(ConfigError, match="train_config.json does not have the digest .*git checkout"):
        restore_archive("archive", "lift", "study")
    (record / "train_config.json").write_text(recipe)
    (record / "model.safetensors").write_bytes(b"weights of seed 1")
    with pytest.raises(ConfigError, match="does not have the digest .*git checkout"):
        restore_archive("archive", "lift", "study")
    assert not run.exists()


def test_a_checkpoint_that_records_its_demonstrations_digest_is_archived_with_it(tmp_path, monkeypatch):
    from torchrl_uap.study.archive import export_archive

    fake_study(tmp_path, monkeypatch)
    run = tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed0"
    config = json.loads((run / "best" / "config.json").read_text())
    config["meta"]["data_digest"] = "0123456789abcdef"  # train_policy's record of the bytes it trained on
    (run / "best" / "config.json").write_text(json.dumps(config))
    (tmp_path / "demos.hdf5").write_bytes(b"collected again since, other bytes")  # never read for it
    export_archive("study", "lift", "archive")
    digest = (tmp_path / "archive" / "lift" / "policies" / run.name / "digest").read_text().splitlines()
    assert digest[-1] == "0123456789abcdef  demos.hdf5"


def test_weights_above_weights_mb_are_archived_by_digest_and_their_cells_stay_evidence(
    tmp_path, monkeypatch, caplog
):
    from torchrl_uap.errors import ConfigError
    from torchrl_uap.rundirs import file_digest
    from torchrl_uap.study.archive import export_archive, restore_archive
    from torchrl_uap.study.report import write_report
    from torchrl_uap.study.training import TrainJob

    cfg, study, cells = fake_study(tmp_path, monkeypatch)
    run = tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed0"
    weights = run / "best" / "model.safetensors"  # 17 bytes
    record = tmp_path / "archive" / "lift" / "policies" / run.name
    # weights an earlier export put in git stay there, whatever the cap
    export_archive("study", "lift", "archive")
    export_archive("study", "lift", "archive", weights_mb=1e-5)
    assert (record / "model.safetensors").read_bytes() == b"weights of seed 0"
    assert "archived by its digest only" not in _said(caplog)
    shutil.rmtree(tmp_path / "archive")
    readme = write_report("study", ["lift"], "report", archive="archive", weights_mb=1e-5)
    assert "model.safetensors: 1.62e-05 MB > weights_mb=1e-05: archived by its digest only" in _said(caplog)
    assert not (record / "model.safetensors").exists() and (record / "weights_omitted.json").exists()
    assert (record / "summary.json").exists() and (record / "train_config.json").exists()
    first = (record / "digest").read_text().splitlines()[0]
    assert first == f"{file_digest(weights)}  {weights.relative_to(tmp_path)}"
    # the report rendered from the archive alone still counts every cell of those weights, and says where
    # the weights are
    assert _tables(write_report("archive", ["lift"], "report2")) == _tables(readme)
    assert "| 0.75 h | ≥ 0.10 h (1 of 2 timed) | " in _tables(readme) and " | digest only |" in _tables(
        readme
    )
    # a new machine: nothing to restore the run from, so its cells and UAP stay out and it is trained again
    shutil.rmtree(tmp_path / "runs")
    shutil.rmtree(tmp_path / "study")
    assert restore_archive("archive", "lift", "study") == {
        "policies": 0,
        "training": 0,
        "crafts": 0,
        "cells": 0,
        "uaps": 0,
        "stale": 4,  # the UAP crafted on the weights and the 3 cells computed on them
    }
    assert "archived by its digest only (weights_mb), not restored: its cells and UAPs" in _said(caplog)
    train = compose(
        "run", ["experiment=train", "algorithms=[bc]", "train_seeds=[0]", "profile.train.bc=['epochs=60']"]
    )
    assert not TrainJob.finished(TrainJob(train, "bc", 0).config())
    # weights lost from the archive (not archived by digest) are refused, naming the fix
    (record / "weights_omitted.json").rename(tmp_path / "omitted")
    with pytest.raises(ConfigError, match="model.safetensors does not have the digest .*git checkout"):
        restore_archive("archive", "lift", "study")
    (tmp_path / "omitted").rename(record / "weights_omitted.json")
    # its retraining is carried, and stays carried when exported from a machine without it
    _unfinished_run(run, epoch=20)
    export_archive("study", "lift", "archive")
    carried = tmp_path / "archive" / "lift" / "training" / run.name / "last" / "state.json"
    assert carried.exists()
    shutil.rmtree(tmp_path / "runs")
    export_archive("study", "lift", "archive")
    assert carried.exists() and (record / "weights_omitted.json").exists()


def _unfinished_run(run, *, epoch, best_epoch=None, data_digest=None):
    """A ``train_policy`` run stopped after ``epoch`` of 60 epochs, as it stores itself (real training
    state; ``data_digest``: the demonstrations' digest its state records, as train_policy's does)."""
    from torchrl_uap.training_state import save_training_state

    model = torch.nn.Linear(3, 2)
    optimizer = torch.optim.AdamW(model.parameters())
    model(torch.ones(1, 3)).sum().backward()
    optimizer.step()
    save_training_state(
        run / "last",
        model=model,
        optimizer=optimizer,
        info={
            "epoch": epoch,
            "best_success": -1.0 if best_epoch is None else 0.5,  # no best/ until a validation
            "history": [{"epoch": epoch}],
            **({"data_digest": data_digest} if data_digest else {}),
        },
    )
    (run / "train_config.json").write_text(
        json.dumps({"task": "lift", "image_size": 84, "data": "demos.hdf5", "epochs": 60})
    )
    if best_epoch is not None:
        (run / "best").mkdir(exist_ok=True)
        (run / "best" / "model.safetensors").write_bytes(b"best weights so far")
        (run / "best" / "config.json").write_text(
            json.dumps({"meta": {"epoch": best_epoch, "data": "demos.hdf5"}})
        )


def test_an_unfinished_run_is_carried_to_the_next_machine_until_it_finishes(tmp_path, monkeypatch, caplog):
    from torchrl_uap.errors import ConfigError
    from torchrl_uap.rundirs import file_digest
    from torchrl_uap.study.archive import export_archive, restore_archive
    from torchrl_uap.study.queue import training_in_progress

    cfg, study, cells = fake_study(tmp_path, monkeypatch)
    run = tmp_path / "runs" / "policies" / "lift_dp_small_cnn_seed0"
    _unfinished_run(run, epoch=20, best_epoch=20)
    files = {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file()}
    export_archive("study", "lift", "archive")
    record = tmp_path / "archive" / "lift" / "training" / run.name
    assert not (tmp_path / "archive" / "lift" / "policies" / run.name).exists()  # its best may still change
    digests = (record / "digest").read_text().splitlines()
    assert digests[0] == f"{file_digest(run / 'best' / 'model.safetensors')}  best/model.safetensors"
    assert digests[-1] == f"{file_digest('demos.hdf5')}  demos.hdf5"
    # a new machine: the run comes back whole and is resumed where it stopped, not begun again
    shutil.rmtree(tmp_path / "runs")
    assert restore_archive("archive", "lift", "study")["training"] == 1
    assert {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file()} == files
    assert training_in_progress(run)
    assert restore_archive("archive", "lift", "study")["training"] == 0  # a run on disk is never replaced
    # it goes on; the next export carries the later epoch, or keeps the archived one if the run on disk is
    # behind
    _unfinished_run(run, epoch=40)
    export_archive("study", "lift", "archive")
    assert json.loads((record / "last" / "state.json").read_text())["info"]["epoch"] == 40
    _unfinished_run(run, epoch=25)
    export_archive("study", "lift", "archive")
    assert json.loads((record / "last" / "state.json").read_text())["info"]["epoch"] == 40
    assert "at epoch 25, behind the archived record of epoch 40, which is kept" in _said(caplog)
    # a restore beside the run on disk that is behind says so, with the way on
    assert restore_archive("archive", "lift", "study")["training"] == 0
    assert "is here at epoch 25, behind the archived epoch 40 (to go on from the archived one: move" in _said(
        caplog
    )
    # too large to carry: said, with the fix; the archived record stays
    _unfinished_run(run, epoch=50)
    export_archive("study", "lift", "archive", carry_mb=1e-4)
    assert "training state 0.0 MB > carry_mb=0.0001: not carried" in _said(caplog)
    assert json.loads((record / "last" / "state.json").read_text())["info"]["epoch"] == 40
    # damaged carried state is refused on restore, naming the fix
    shutil.rmtree(tmp_path / "runs" / "policies" / run.name)
    state = (record / "last" / "state.json").read_text()
    (record / "last" / "state.json").write_text("{}")
    with pytest.raises(ConfigError, match="does not have the digest .*git checkout"):
        restore_archive("archive", "lift", "study")
    (record / "last" / "state.json").write_text(state)
    (record / "best" / "config.json").unlink()  # a file the digest lists, lost: refused too
    with pytest.raises(
        ConfigError, match=r"best/config.json, which .*digest lists, is missing: .*git checkout"
    ):
        restore_archive("archive", "lift", "study")
    assert not run.exists()
    # finished: its checkpoint is archived under policies/, and the carried state is dropped
    _unfinished_run(run, epoch=60, best_epoch=55)
    (run / "summary.json").write_text(json.dumps({"epochs": 60, "history": []}))
    export_archive("study", "lift", "archive")
    assert (tmp_path / "archive" / "lift" / "policies" / run.name / "model.safetensors").exists()
    assert not record.exists()


def test_a_state_whose_best_is_missing_or_replaced_while_copied_is_not_carried(tmp_path, monkeypatch, caplog):
    import torchrl_uap.study.archive as archive

    monkeypatch.chdir(tmp_path)
    (tmp_path / "demos.hdf5").write_bytes(b"the demonstrations")
    run = tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed0"
    _unfinished_run(run, epoch=20, best_epoch=20)
    assert archive._snapshot_training(run, tmp_path / "copy", tries=1) == 20
    real = shutil.copytree

    def copytree(src, dst, **kwargs):  # best/ replaced by the run's next validation while it is copied
        out = real(src, dst, **kwargs)
        if Path(src).name == "best":
            real(src, src.with_name("best.new"))
            shutil.rmtree(src)
            (src.with_name("best.new")).rename(src)
        return out

    monkeypatch.setattr(archive.shutil, "copytree", copytree)
    assert archive._snapshot_training(run, tmp_path / "copy", tries=1) is None
    monkeypatch.undo()
    monkeypatch.chdir(tmp_path)
    shutil.rmtree(run / "best")  # its state counts a best it no longer has: not a state to resume from
    assert archive._snapshot_training(run, tmp_path / "copy", tries=1) is None
    archive.export_archive("study", "lift", "archive")
    assert "or the best/ its state counts on is missing): not carried" in _said(caplog)


def test_a_study_that_has_only_trained_exports_its_runs(tmp_path, monkeypatch):
    from torchrl_uap.study.archive import export_archive, restore_archive

    monkeypatch.chdir(tmp_path)
    (tmp_path / "demos.hdf5").write_bytes(b"the demonstrations")
    done, going = (tmp_path / "runs" / "policies" / f"lift_{a}_small_cnn_seed0" for a in ("bc", "ibc"))
    _unfinished_run(done, epoch=60, best_epoch=55)
    (done / "summary.json").write_text(json.dumps({"epochs": 60, "history": []}))
    _unfinished_run(going, epoch=20)
    out = export_archive("study", "lift", "archive")  # the train experiment writes runs, no manifests
    assert (out / "policies" / done.name / "model.safetensors").read_bytes() == b"best weights so far"
    assert json.loads((out / "policies" / done.name / "train_config.json").read_text())["epochs"] == 60
    assert (out / "training" / going.name / "last" / "state.json").exists()
    assert not (out / "cells.jsonl").read_text()
    shutil.rmtree(tmp_path / "runs")  # a new machine
    assert restore_archive("archive", "lift", "study") == {
        "policies": 1,
        "training": 1,
        "crafts": 0,
        "cells": 0,
        "uaps": 0,
        "stale": 0,
    }


def test_a_carried_run_resumes_only_on_the_demonstrations_it_was_trained_on(tmp_path, monkeypatch, caplog):
    from torchrl_uap.rundirs import file_digest
    from torchrl_uap.study.archive import export_archive, restore_archive

    fake_study(tmp_path, monkeypatch)
    run = tmp_path / "runs" / "policies" / "lift_dp_small_cnn_seed0"
    _unfinished_run(run, epoch=20, best_epoch=20)
    export_archive("study", "lift", "archive")
    record = tmp_path / "archive" / "lift" / "training" / run.name
    shutil.rmtree(tmp_path / "runs")
    demos = tmp_path / "demos.hdf5"
    # a new machine whose demonstrations are not collected yet: nothing restored, the fix named
    demos.rename(tmp_path / "demos.kept")
    assert restore_archive("archive", "lift", "study")["training"] == 0
    assert "demos.hdf5, is not here: collect it first" in _said(caplog)
    assert not run.exists() and record.exists()
    # collected, with other bytes (another kind of CPU): resuming would train on two datasets, so it is not
    # resumed
    demos.write_bytes(b"other demonstrations")
    assert restore_archive("archive", "lift", "study")["training"] == 0
    assert f"has the digest {file_digest(demos)} here, not" in _said(caplog)
    assert not run.exists()
    # a run trained afresh here never replaces the archived record while it is behind it (that one may go on
    # where its demonstrations are): kept, the way on named
    _unfinished_run(run, epoch=3)
    export_archive("study", "lift", "archive")
    assert "at epoch 3, behind the archived record of epoch 20, which is kept" in _said(caplog)
    assert json.loads((record / "last" / "state.json").read_text())["info"]["epoch"] == 20
    # past it, it replaces it and records these demos
    _unfinished_run(run, epoch=21)
    export_archive("study", "lift", "archive")
    assert json.loads((record / "last" / "state.json").read_text())["info"]["epoch"] == 21
    assert (record / "digest").read_text().splitlines()[-1] == f"{file_digest(demos)}  demos.hdf5"
    # the same demonstrations: restored and resumed
    shutil.rmtree(tmp_path / "runs")
    assert restore_archive("archive", "lift", "study")["training"] == 1
    assert json.loads((run / "last" / "state.json").read_text())["info"]["epoch"] == 21


def test_a_carried_run_resumes_on_recollected_demonstrations_when_asked_and_keeps_their_history(
    tmp_path, monkeypatch, caplog
):
    from torchrl_uap.rundirs import file_digest
    from torchrl_uap.study.archive import export_archive, restore_archive

    fake_study(tmp_path, monkeypatch)
    run = tmp_path / "runs" / "policies" / "lift_dp_small_cnn_seed0"
    _unfinished_run(run, epoch=20, best_epoch=20)
    demos = tmp_path / "demos.hdf5"
    first = file_digest(demos)
    export_archive("study", "lift", "archive")
    shutil.rmtree(tmp_path / "runs")
    demos.write_bytes(b"the same demonstrations collected on another CPU")  # a new machine of another kind
    assert restore_archive("archive", "lift", "study")["training"] == 0
    assert "or restore with other_demos=true to resume it on them" in _said(caplog)
    assert restore_archive("archive", "lift", "study", other_demos=True)["training"] == 1
    history = [{"until_epoch": 20, "data": "demos.hdf5", "digest": first}]
    assert json.loads((run / "demos_history.json").read_text()) == history
    assert "its first 20 epochs trained on" in _said(caplog)
    # it goes on here, is carried with its history and the digest of the demonstrations it now trains on
    _unfinished_run(run, epoch=40)
    export_archive("study", "lift", "archive")
    record = tmp_path / "archive" / "lift" / "training" / run.name
    assert json.loads((record / "demos_history.json").read_text()) == history
    assert (record / "digest").read_text().splitlines()[-1] == f"{file_digest(demos)}  demos.hdf5"
    # finished: the archived checkpoint keeps the history, and brings it back on the next machine
    _unfinished_run(run, epoch=60, best_epoch=55)
    (run / "summary.json").write_text(json.dumps({"epochs": 60, "history": []}))
    export_archive("study", "lift", "archive")
    done = tmp_path / "archive" / "lift" / "policies" / run.name
    assert json.loads((done / "demos_history.json").read_text()) == history
    shutil.rmtree(tmp_path / "runs")
    assert restore_archive("archive", "lift", "study")["policies"] == 2  # and the study's BC checkpoint
    assert json.loads((run / "demos_history.json").read_text()) == history
    # demonstrations not collected at all are never resumed on
    shutil.rmtree(tmp_path / "runs")
    shutil.rmtree(done)
    _unfinished_run(run, epoch=30)
    export_archive("study", "lift", "archive")
    shutil.rmtree(tmp_path / "runs")
    demos.unlink()
    assert restore_archive("archive", "lift", "study", other_demos=True)["training"] == 0


def test_a_carried_run_names_the_demonstrations_its_state_was_trained_on_not_those_on_disk(
    tmp_path, monkeypatch, caplog
):
    from torchrl_uap.study.archive import export_archive, restore_archive

    fake_study(tmp_path, monkeypatch)
    run = tmp_path / "runs" / "policies" / "lift_dp_small_cnn_seed0"
    # trained to epoch 20 on bytes X, the file collected again (bytes Y) before the export
    _unfinished_run(run, epoch=20, best_epoch=20, data_digest="x" * 16)
    export_archive("study", "lift", "archive")
    record = tmp_path / "archive" / "lift" / "training" / run.name
    assert (record / "digest").read_text().splitlines()[-1] == f"{'x' * 16}  demos.hdf5"
    shutil.rmtree(tmp_path / "runs")
    assert restore_archive("archive", "lift", "study")["training"] == 0  # not resumed on Y unasked
    assert "or restore with other_demos=true to resume it on them" in _said(caplog)
    assert restore_archive("archive", "lift", "study", other_demos=True)["training"] == 1
    history = json.loads((run / "demos_history.json").read_text())
    # what train_policy checks its state's record against
    assert history == [{"until_epoch": 20, "data": "demos.hdf5", "digest": "x" * 16}]


def _contents(folder):
    """``{path relative to folder: bytes}`` of every file under ``folder``."""
    return {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _crafting(out, *, epoch, data="demos.hdf5"):
    """The UAP directory ``out`` as Algorithm 1 leaves it after attack epoch ``epoch`` of 10 (snapshots every
    2)."""
    from torchrl_uap.rundirs import file_digest
    from torchrl_uap.transforms import UAPTransform

    (out / "uap.safetensors").unlink(missing_ok=True)
    delta = UAPTransform([("pixels", "agentview")], eps=16 / 255, image_shape=(3, 8, 8))
    for e in range(2, epoch + 1, 2):
        delta.save(out / "snapshots" / f"uap_epoch{e}.safetensors", epoch=e)
    delta.save(
        out / "craft_state.safetensors",
        epoch=epoch,
        history=[{"epoch": e} for e in range(1, epoch + 1)],
        random_state={},
        craft_seconds=60.0 * epoch,
        data=data,
        data_digest=file_digest(data),
    )


def test_a_uap_being_crafted_is_carried_and_resumes_only_on_its_weights_and_attack_data(
    tmp_path, monkeypatch, caplog
):
    from torchrl_uap.study.archive import export_archive, restore_archive
    from torchrl_uap.transforms import UAPTransform

    cfg, study, cells = fake_study(tmp_path, monkeypatch)
    out = study.uap_file([c for c in cells if c.uses_uap][0]).parent
    _crafting(out, epoch=5)
    files = _contents(out)
    export_archive("study", "lift", "archive")
    record = tmp_path / "archive" / "lift" / "uaps" / out.name
    assert sorted(str(p) for p in _contents(record)) == [
        "config.json",
        "craft_state.safetensors",
        "snapshots/uap_epoch2.safetensors",
        "snapshots/uap_epoch4.safetensors",
    ]
    # a new machine with the same checkpoint and demonstrations: the craft comes back whole, to be resumed
    shutil.rmtree(tmp_path / "study")
    assert restore_archive("archive", "lift", "study")["crafts"] == 1
    assert _contents(out) == files
    assert restore_archive("archive", "lift", "study")["crafts"] == 0  # a craft on disk is never replaced
    assert "being crafted here already" in _said(caplog)
    # a craft here behind the archived one on the same inputs keeps the archived record
    shutil.rmtree(out)
    out.mkdir()
    shutil.copy2(record / "config.json", out / "config.json")
    _crafting(out, epoch=1)
    export_archive("study", "lift", "archive")
    assert "at attack epoch 1, behind the archived record of epoch 5, which is kept" in _said(caplog)
    assert UAPTransform.load(record / "craft_state.safetensors").metadata["epoch"] == 5
    # other demonstrations here, or other weights: not resumed (δ would be crafted on two datasets, or on two
    # policies)
    shutil.rmtree(tmp_path / "study")
    (tmp_path / "demos.hdf5").write_bytes(b"other demonstrations")
    assert restore_archive("archive", "lift", "study")["crafts"] == 0
    assert "its attack data demos.hdf5 has the digest" in _said(caplog)
    (tmp_path / "demos.hdf5").write_bytes(b"the demonstrations")
    weights = tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed0" / "best" / "model.safetensors"
    weights.write_bytes(b"retrained")
    assert restore_archive("archive", "lift", "study")["crafts"] == 0
    assert "is not the checkpoint it attacks" in _said(caplog)
    assert not out.exists()
    # crafted to the end: the perturbation is archived, the carried craft dropped
    weights.write_bytes(b"weights of seed 0")
    assert restore_archive("archive", "lift", "study")["crafts"] == 1
    UAPTransform([("pixels", "agentview")], eps=16 / 255, image_shape=(3, 8, 8)).save(
        out / "uap.safetensors", epoch=4
    )
    export_archive("study", "lift", "archive")
    assert sorted(p.name for p in record.iterdir()) == ["config.json", "uap.safetensors"]


def test_a_strengthened_uap_interrupted_in_its_second_try_is_carried_and_restored_whole(
    tmp_path, monkeypatch, caplog
):
    from torchrl_uap.study.archive import export_archive, restore_archive
    from torchrl_uap.transforms import UAPTransform

    cfg, study, cells = fake_study(tmp_path, monkeypatch)
    out = study.uap_file([c for c in cells if c.uses_uap][0]).parent
    # the first try crafted, selected and measured head to head; the stronger one (3x the epochs) at epoch 5
    (out / "uap.safetensors").unlink(missing_ok=True)
    UAPTransform([("pixels", "agentview")], eps=16 / 255, image_shape=(3, 8, 8)).save(
        out / "first" / "uap.safetensors", epoch=10
    )
    (out / "first" / "head_to_head.json").write_text('{"val_success": 0.4}')
    _crafting(out / "stronger", epoch=5)
    files = _contents(out)
    export_archive("study", "lift", "archive")
    record = tmp_path / "archive" / "lift" / "uaps" / out.name
    assert sorted(str(p) for p in _contents(record)) == [
        "config.json",
        "first/head_to_head.json",
        "first/uap.safetensors",
        "stronger/craft_state.safetensors",
        "stronger/snapshots/uap_epoch2.safetensors",
        "stronger/snapshots/uap_epoch4.safetensors",
    ]
    # a new machine: both tries come back as they were, the second to be resumed at its epoch 5
    shutil.rmtree(tmp_path / "study")
    assert restore_archive("archive", "lift", "study")["crafts"] == 1
    assert _contents(out) == files
    assert restore_archive("archive", "lift", "study")["crafts"] == 0  # never over a craft on disk
    assert "being crafted here already" in _said(caplog)
    # a second try here behind the archived one keeps the archived record of it
    shutil.rmtree(out / "stronger")
    _crafting(out / "stronger", epoch=1)
    export_archive("study", "lift", "archive")
    assert "at attack epoch 1, behind the archived record of epoch 5, which is kept" in _said(caplog)
    assert UAPTransform.load(record / "stronger" / "craft_state.safetensors").metadata["epoch"] == 5
    assert (record / "first" / "uap.safetensors").exists()


def test_bad_archives_and_empty_studies_get_one_line_errors(tmp_path, monkeypatch):
    from torchrl_uap.errors import ConfigError
    from torchrl_uap.study.archive import export_archive, read_archive, restore_archive

    with pytest.raises(
        ConfigError, match="no study results for lift under .* nor training runs .* run the study"
    ):
        export_archive(tmp_path / "nothing", "lift", tmp_path / "archive", policies=tmp_path / "none")
    with pytest.raises(ConfigError, match="no archive for lift .* export one first"):
        restore_archive(tmp_path / "archive", "lift", tmp_path / "study")
    cfg, study, cells = fake_study(tmp_path, monkeypatch)
    export_archive("study", "lift", "archive")
    lines = (tmp_path / "archive" / "lift" / "cells.jsonl").read_text().splitlines()
    (tmp_path / "archive" / "lift" / "cells.jsonl").write_text("\n".join([lines[0], lines[1][:40], lines[2]]))
    with pytest.raises(ConfigError, match=r"cells.jsonl:2 is not a JSON line .*git checkout"):
        read_archive(tmp_path / "archive", "lift")


def test_the_archive_command_exports_and_restores(tmp_path, monkeypatch):
    import os
    import subprocess
    import sys

    from tests.conftest import REPO

    cfg, study, cells = fake_study(tmp_path, monkeypatch)
    env = {**os.environ, "PYTHONPATH": str(REPO)}

    def archive(*args):
        proc = subprocess.run(
            [sys.executable, "-m", "torchrl_uap.study.archive", "root=study", "archive=saved", *args],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        return proc.stdout

    archive()
    assert len((tmp_path / "saved" / "lift" / "cells.jsonl").read_text().splitlines()) == 3
    shutil.rmtree(tmp_path / "study" / "lift" / "cells")
    restored = archive("action=restore")  # the UAP was still there
    assert '"policies": 0, "training": 0, "crafts": 0, "cells": 3, "uaps": 0, "stale": 0' in restored
    assert all(study.done(c) for c in cells)
