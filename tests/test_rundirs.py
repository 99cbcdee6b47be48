"""Run-directory bookkeeping: settings claims, cached cells, devices, inference overrides."""

from __future__ import annotations

import json
import multiprocessing

import pytest
import torch
from omegaconf import OmegaConf

from torchrl_uap.errors import ConfigError
from torchrl_uap.rundirs import (
    cached_results,
    claim_run_dir,
    interrupted_write,
    is_complete,
    merge_records,
    policy_overrides,
    recover_dir,
    replace_dir,
)
from torchrl_uap.runtime import cpu_math, resolve_device
from torchrl_uap.study.queue import training_in_progress


def test_a_resumed_run_refuses_other_settings_but_not_a_new_empty_option(tmp_path):
    cfg_file = tmp_path / "config.json"
    claim_run_dir(
        cfg_file, {"lr": 1e-3, "progress": True}, resuming=False, ignore=("progress",), what="a run"
    )
    claim_run_dir(
        cfg_file, {"lr": 1e-3, "progress": False}, resuming=True, ignore=("progress",), what="a run"
    )
    # an option the code gained since the run began, at its empty default: the same run
    claim_run_dir(
        cfg_file,
        {"lr": 1e-3, "progress": False, "policy_overrides": {}},
        resuming=True,
        ignore=("progress",),
        what="a run",
    )
    assert json.loads(cfg_file.read_text())["policy_overrides"] == {}
    with pytest.raises(ConfigError, match=r"different settings \(lr\)"):
        claim_run_dir(
            cfg_file, {"lr": 3e-4, "policy_overrides": {}}, resuming=True, ignore=("progress",), what="a run"
        )
    fresh = tmp_path / "other.json"
    claim_run_dir(fresh, {"lr": 1e-3}, resuming=False, ignore=(), what="a run")
    with pytest.raises(ConfigError, match="policy_overrides"):  # a non-empty new option is a change
        claim_run_dir(
            fresh, {"lr": 1e-3, "policy_overrides": {"ddim_eta": 0.0}}, resuming=True, ignore=(), what="a run"
        )


def test_devices_resolve_or_fail_with_the_fix():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device(None) == resolve_device("auto")
    with pytest.raises(ConfigError, match="use device=cpu, cuda or auto"):
        resolve_device("gpu0")
    with pytest.raises(ConfigError, match="only cpu and cuda"):
        resolve_device("meta")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="no CUDA GPU"):
            resolve_device("cuda")


def test_policy_overrides_are_plain_dicts():
    assert policy_overrides(None) == {}
    assert policy_overrides(OmegaConf.create({"ddim_eta": 1.0})) == {"ddim_eta": 1.0}
    with pytest.raises(ConfigError, match="must map option names"):
        policy_overrides(OmegaConf.create([1, 2]))


def test_a_run_is_in_progress_until_its_summary_covers_its_last_epoch(tmp_path):
    run = tmp_path / "run"
    assert not training_in_progress(run)  # no train_policy state: a committed checkpoint, say
    (run / "last").mkdir(parents=True)
    (run / "last" / "state.json").write_text(json.dumps({"info": {"epoch": 5}}))
    assert training_in_progress(run)  # started, never finished
    (run / "summary.json").write_text(json.dumps({"epochs": 5}))
    assert not training_in_progress(run)
    (run / "last" / "state.json").write_text(json.dumps({"info": {"epoch": 7}}))
    assert training_in_progress(run)  # resumed with more epochs: its best may still change


def test_a_nested_setting_is_ignored_only_where_named(tmp_path):
    cfg_file = tmp_path / "config.json"
    settings = {"eval": {"every": 5, "episodes": 20, "horizon": 400}}
    claim_run_dir(cfg_file, settings, resuming=False, ignore=("eval.every",), what="a run")
    claim_run_dir(  # how often: may change
        cfg_file,
        {"eval": {**settings["eval"], "every": 10}},
        resuming=True,
        ignore=("eval.every",),
        what="a run",
    )
    with pytest.raises(ConfigError, match=r"different settings \(eval\)"):  # which validation: may not
        claim_run_dir(
            cfg_file,
            {"eval": {"every": 10, "episodes": 20, "horizon": 200}},
            resuming=True,
            ignore=("eval.every",),
            what="a run",
        )
    assert settings == {"eval": {"every": 5, "episodes": 20, "horizon": 400}}  # the caller's dict untouched


def _state(path, text):
    path.mkdir(parents=True)
    (path / "f").write_text(text)


def _kill_replace_dir_after(monkeypatch, renames: int):
    """Make :func:`replace_dir` stop, as a kill would, after ``renames`` of its three renames (``3``: while it
    removes the old version)."""
    import torchrl_uap.rundirs as rundirs

    real, real_rmtree, calls = rundirs.os.replace, rundirs.shutil.rmtree, []

    def replace(src, dst):
        if len(calls) == renames:
            raise KeyboardInterrupt
        calls.append(src)
        real(src, dst)

    def rmtree(*args, **kwargs):
        if len(calls) == 3:  # the old one's removal, once all three are done
            raise KeyboardInterrupt
        real_rmtree(*args, **kwargs)

    monkeypatch.setattr(rundirs.os, "replace", replace)
    monkeypatch.setattr(rundirs.shutil, "rmtree", rmtree)


@pytest.mark.parametrize("killed_after", [0, 1, 2, 3])
def test_a_directory_replaced_under_a_kill_is_the_old_or_the_new_one_never_neither(
    tmp_path, monkeypatch, killed_after
):
    path, tmp = tmp_path / "last", tmp_path / "last.tmp"
    _state(path, "old")
    _state(tmp, "new")
    _kill_replace_dir_after(monkeypatch, killed_after)
    with pytest.raises(KeyboardInterrupt):
        replace_dir(tmp, path)
    monkeypatch.undo()
    assert interrupted_write(path) == (killed_after in (1, 2))  # the new one waits beside or instead of it
    assert training_in_progress(tmp_path) == (killed_after in (1, 2))  # an export would not call it finished
    assert recover_dir(path) == (killed_after > 0)
    assert (path / "f").read_text() == ("old" if killed_after == 0 else "new")
    left = ["last", "last.tmp"] if killed_after == 0 else ["last"]  # a .tmp that never became .new stays
    assert sorted(p.name for p in tmp_path.iterdir()) == left
    assert not recover_dir(path)  # nothing left to finish


def test_a_write_after_an_interrupted_one_never_loses_the_whole_version(tmp_path, monkeypatch):
    path = tmp_path / "last"
    _state(path, "epoch 1")
    _state(tmp_path / "last.tmp", "epoch 2")
    _kill_replace_dir_after(monkeypatch, 2)  # epoch 1 aside, epoch 2 not yet in place
    with pytest.raises(KeyboardInterrupt):
        replace_dir(tmp_path / "last.tmp", path)
    monkeypatch.undo()
    _state(tmp_path / "last.tmp", "half of epoch 3")  # the next write, without anyone recovering first ...
    _kill_replace_dir_after(monkeypatch, 0)  # ... killed before its own version is whole
    with pytest.raises(KeyboardInterrupt):
        replace_dir(tmp_path / "last.tmp", path)
    monkeypatch.undo()
    recover_dir(path)
    assert (path / "f").read_text() == "epoch 2"  # finished by the second write before it began


def test_a_half_written_state_is_never_taken_for_a_whole_one(tmp_path):
    _state(tmp_path / "last.tmp", "half")  # killed while writing the first state: nothing to finish
    assert not recover_dir(tmp_path / "last") and not interrupted_write(tmp_path / "last")
    assert not (tmp_path / "last").exists()
    _state(tmp_path / "last.old", "epoch 1")  # the old one aside with no whole new one beside it: it goes
    assert recover_dir(tmp_path / "last") and (tmp_path / "last" / "f").read_text() == "epoch 1"  # back


def _subnormals_flushed() -> bool:
    return torch.tensor([1e-39]).mul(1.0).item() == 0.0


def test_cpu_math_flushes_subnormals_inside_and_puts_the_process_back_after_even_on_error():
    threads = torch.get_num_threads()
    assert not _subnormals_flushed()
    with cpu_math(1):
        assert _subnormals_flushed() and torch.get_num_threads() == 1
    assert not _subnormals_flushed() and torch.get_num_threads() == threads
    with pytest.raises(KeyError), cpu_math(1):
        raise KeyError("boom")
    assert not _subnormals_flushed() and torch.get_num_threads() == threads
    torch.set_flush_denormal(True)  # a caller that flushes itself keeps flushing
    try:
        with cpu_math(1):
            pass
        assert _subnormals_flushed()
    finally:
        torch.set_flush_denormal(False)


def test_a_cell_is_kept_when_its_study_root_moves_and_redone_when_an_input_changes(tmp_path):
    import shutil

    from tensordict import TensorDict

    def inputs(root):  # a checkpoint and a UAP, named as the study names them
        return [
            root / "policies" / "lift_bc_small_cnn_seed0" / "best" / "model.safetensors",
            root / "lift" / "uaps" / "bc_small_cnn_seed0_eps16" / "uap.safetensors",
        ]

    old = tmp_path / "study"
    for file in inputs(old):
        file.parent.mkdir(parents=True)
        file.write_bytes(b"weights")
    runs = []

    def run(out):
        runs.append(out)
        TensorDict({"success": torch.ones(2)}, batch_size=[2]).memmap_(out)

    cell = old / "lift" / "cells" / "bc_seed0__bc_seed0__eps16_n2_h4"
    cached_results(cell, run, identity={"seeds": [0, 1]}, inputs=inputs(old))
    new = tmp_path / "moved"
    shutil.move(old, new)  # the whole study, checkpoints and UAPs with it
    moved = new / "lift" / "cells" / cell.name
    assert is_complete(moved, {"seeds": [0, 1]}, inputs(new))  # the same files by content: kept
    inputs(new)[1].write_bytes(b"crafted again")
    assert not is_complete(moved, {"seeds": [0, 1]}, inputs(new))  # another UAP: computed again
    assert len(runs) == 1


def test_a_cell_a_kill_interrupted_is_resumed_for_its_identity_and_begun_afresh_for_another(tmp_path):
    from tensordict import TensorDict

    found = []

    def killed(out):  # half the work written, then the process dies
        (out / "half").write_text("")
        raise KeyboardInterrupt

    def run(out):
        found.append((out / "half").exists())
        TensorDict({"success": torch.ones(2)}, batch_size=[2]).memmap_(out)

    import contextlib

    cell = tmp_path / "cells" / "clean_n2_h4"
    for name, again in ((cell.name, {"seeds": [0, 1]}), ("other_n2_h4", {"seeds": [2, 3]})):
        for identity, step in (({"seeds": [0, 1]}, killed), (again, run)):
            with contextlib.suppress(KeyboardInterrupt):
                cached_results(tmp_path / "cells" / name, step, identity=identity)
    assert found == [True, False]  # the same cell's half is given back; another identity's never
    assert is_complete(cell, {"seeds": [0, 1]}) and (cell / "half").exists()  # the resumed one, published
    assert not cell.with_name(cell.name + ".tmp").exists()


def _merge_many(path, worker: int, n: int) -> None:
    for i in range(n):
        merge_records(path, [{"worker": worker, "i": i}], key=("worker", "i"))


def test_records_merged_by_processes_at_once_are_all_kept(tmp_path):
    path = tmp_path / "records.json"
    ctx = multiprocessing.get_context("fork")
    workers = [ctx.Process(target=_merge_many, args=(path, w, 40)) for w in range(3)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert [w.exitcode for w in workers] == [0, 0, 0]
    kept = {(r["worker"], r["i"]) for r in json.loads(path.read_text())}
    assert kept == {(w, i) for w in range(3) for i in range(40)}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["records.json"]  # no lock or temporary file left
    # a record with a stored key replaces it, in place of being added
    assert len(merge_records(path, [{"worker": 0, "i": 0, "new": True}], key=("worker", "i"))) == 120
