"""Shared helpers of the study's tests."""

from __future__ import annotations

import json

import torch

from tests.conftest import compose


def fake_study(tmp_path, monkeypatch):
    """A one-policy white-box study stored the way the runner stores it, without simulating anything:
    a checkpoint file, its UAP and three cells (clean, random, UAP) of 3 episodes each."""
    from tensordict import TensorDict

    from torchrl_uap.rundirs import cached_results, file_digest
    from torchrl_uap.study.runner import _Study, plan, write_manifest
    from torchrl_uap.transforms import UAPTransform

    monkeypatch.chdir(tmp_path)  # checkpoints are found under ./runs/policies
    run = tmp_path / "runs" / "policies" / "lift_bc_small_cnn_seed0"
    (run / "best").mkdir(parents=True)
    (run / "best" / "model.safetensors").write_bytes(b"weights of seed 0")
    (tmp_path / "demos.hdf5").write_bytes(b"the demonstrations")
    (run / "best" / "config.json").write_text(
        json.dumps({"algorithm": "bc", "meta": {"data": "demos.hdf5", "epoch": 55}})
    )
    summary = {
        "epochs": 60,
        "best_val_success": 1.0,
        "machine": "CPU A",
        "history": [
            {"epoch": 1, "seconds": 1800.0, "val_success": 0.5},
            {"epoch": 2, "seconds": 900.0, "val_success": 1.0, "val_seconds": 360.0},
        ],
    }
    (run / "summary.json").write_text(json.dumps(summary))
    (run / "train_config.json").write_text(json.dumps({"task": "lift", "batch_size": 64, "epochs": 60}))
    cfg = compose(
        "run",
        [
            "experiment=whitebox",
            "root=study",
            "algorithms=[bc]",
            "train_seeds=[0]",
            "experiment.episodes=3",
            "profile.horizon=4",
        ],
    )
    cells = plan(cfg)
    write_manifest(cfg, cells)
    study = _Study(cfg)
    ckpt = study.checkpoint("bc", 0)
    uap = [c for c in cells if c.uses_uap][0]
    out = study.uap_file(uap).parent
    out.mkdir(parents=True)
    (out / "config.json").write_text(json.dumps(study.uap_settings(uap, ckpt)))
    delta = UAPTransform([("pixels", "agentview")], eps=uap.eps, image_shape=(3, 8, 8))
    delta.save(out / "uap.safetensors", craft_seconds=12.5, epoch=10)
    for k, cell in enumerate(cells):

        def episodes(tmp, k=k, cell=cell):
            res = TensorDict(
                {
                    "seed": torch.tensor([1000000, 1000001, 1000002]),
                    "success": torch.tensor([True, k == 0, False]),
                    "length": torch.tensor([40, 57, 4]),
                    "return": torch.tensor([1.0, 0.25, 1 / 3]),
                    "seconds": torch.tensor([1.5, 2.25, 0.1], dtype=torch.float64),
                    "failed": torch.tensor([False, False, k == 2]),
                    "eps": torch.full((3,), cell.eps, dtype=torch.float64),
                },
                batch_size=[3],
            )
            res.set_non_tensor("attack", cell.kind)
            res.set_non_tensor("errors", {"1000002": "MujocoException: unstable"} if k == 2 else {})
            res.set_non_tensor("machine", "CPU A" if k else "CPU B")
            res.memmap(tmp)

        files = [ckpt / "model.safetensors"] + ([study.uap_file(cell)] if cell.uses_uap else [])
        cached_results(study.path(cell), episodes, identity=study.identity(cell), inputs=files)
    assert file_digest(ckpt / "model.safetensors")
    return cfg, study, cells
