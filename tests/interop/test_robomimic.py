"""robomimic 0.3.0 both ways: its own trainer on this project's demos, its checkpoints attacked here."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest
import torch

from tests.conftest import REPO, SIZE
from torchrl_uap.errors import ConfigError

robomimic = pytest.importorskip(
    "robomimic", reason="optional: pip install --no-deps robomimic==0.3.0 psutil tensorboardX protobuf"
)


def _train(tiny_demos, out, name, **kwargs):
    from torchrl_uap.interop.robomimic import train_config

    cfg = tmp = out / f"{name}.json"
    tmp.write_text(json.dumps(train_config(str(tiny_demos), str(out), name, steps_per_epoch=5, **kwargs)))
    proc = subprocess.run(
        [sys.executable, "-m", "robomimic.scripts.train", "--config", str(cfg)],
        capture_output=True,
        text=True,
        timeout=600,
        stdin=subprocess.DEVNULL,
    )
    found = sorted((out / name).glob("*/models/model_epoch_1.pth"))  # the trainer exits 0 even when it failed
    assert found, proc.stdout[-3000:] + proc.stderr[-3000:]
    return found[-1]


def test_robomimic_trains_on_our_demos_and_its_bc_checkpoint_is_attacked_here(tiny_demos, tmp_path):
    from torchrl_uap.attacks import attack_policy
    from torchrl_uap.data import RobomimicDataset
    from torchrl_uap.interop.robomimic import load_checkpoint, make_target

    pth = _train(tiny_demos, tmp_path, "bc")
    assert set(load_checkpoint(pth)) >= {"model", "config", "algo_name", "shape_metadata"}  # weights_only
    target = make_target(str(pth))
    assert target.window == 1 and target.image_size == SIZE and target.name == "robomimic_bc"
    batch = RobomimicDataset(tiny_demos, batch_size=8).sample()
    images = {k: (batch.get(k).movedim(-1, -3).float() / 255).requires_grad_(True) for k in target.image_keys}
    for k, v in images.items():
        batch.set(k, v)
    loss = target.loss_module(batch)["loss_action"]  # robomimic's own training loss
    grads = torch.autograd.grad(loss, list(images.values()))
    assert torch.isfinite(loss) and all(float(g.abs().sum()) > 0 for g in grads)
    summary = attack_policy(
        target,
        "lift",
        tmp_path / "attack",
        [
            f"image_size={SIZE}",
            f"attack.dataset={tiny_demos}",
            "attack.epochs=1",
            "attack.select_episodes=1",
            "eval.episodes=1",
            "eval.horizon=4",
        ],
    )
    assert [r["attack"] for r in summary["rows"]] == ["clean", "random", "uap"]
    assert summary["policy"] == "robomimic_bc"
    # the same from the command line (the guide's command)
    out = tmp_path / "cli"
    proc = subprocess.run(
        [
            sys.executable,
            "train_uap.py",
            f"target={{_target_:torchrl_uap.interop.robomimic.make_target,checkpoint:'{pth}'}}",
            f"image_size={SIZE}",
            f"attack.dataset={tiny_demos}",
            "attack.epochs=1",
            "attack.select_episodes=1",
            "eval.episodes=1",
            "eval.horizon=4",
            f"out_dir={out}",
            "progress=false",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "| uap | 16/255 | 1 |" in proc.stdout
    # its report card (the white-box part; transfer and video are tested on this project's policies)
    from torchrl_uap.audit import audit
    from torchrl_uap.cli import compose

    card = audit(
        compose(
            "audit",
            [
                f"robomimic={pth}",
                f"image_size={SIZE}",
                f"attack.dataset={tiny_demos}",
                "attack.epochs=1",
                "attack.select_episodes=1",
                "eval.episodes=1",
                "eval.horizon=4",
                "eps255=[16]",
                f"transfer.root={tmp_path}",
                "video=false",
                f"out_dir={tmp_path / 'card'}",
                "progress=false",
            ],
        )
    )
    assert card["policy"] == "robomimic_bc" and [r["attack"] for r in card["rows"]] == [
        "clean",
        "random",
        "white-box UAP",
    ]
    assert "# Report card: robomimic_bc on lift" in (tmp_path / "card" / "report_card.md").read_text()
    # a file another robomimic version wrote: an option 0.3.0 does not know, an algorithm it does not have
    ckpt = torch.load(pth, weights_only=True)
    config = json.loads(ckpt["config"])
    config["train"]["action_keys"] = ["actions"]
    torch.save({**ckpt, "config": json.dumps(config)}, tmp_path / "newer.pth")
    torch.save({**ckpt, "algo_name": "diffusion_policy"}, tmp_path / "diffusion.pth")
    for file, says in (
        ("newer.pth", "another robomimic version (options robomimic 0.3.0 does not know: train.action_keys)"),
        ("diffusion.pth", "'diffusion_policy' policy, an algorithm robomimic 0.3.0 does not have"),
    ):
        with pytest.raises(ConfigError, match=re.escape(says)) as err:
            make_target(str(tmp_path / file))
        assert "\n" not in str(err.value)


def test_a_bc_rnn_gmm_checkpoint_is_a_windowed_target_with_robomimics_sequence_loss(tiny_demos, tmp_path):
    from torchrl_uap.data import RobomimicDataset
    from torchrl_uap.interop.robomimic import load_checkpoint, make_target

    pth = _train(tiny_demos, tmp_path, "rnn", rnn=True, crop=28, rnn_hidden=32)
    assert json.loads(load_checkpoint(pth)["config"])["algo"]["rnn"]["hidden_dim"] == 32
    target = make_target(str(pth))
    assert target.window == 10 and target.name == "robomimic_bc_rnn_gmm"
    windows = RobomimicDataset(tiny_demos, batch_size=40, slice_len=10).sample().reshape(4, 10)
    loss = target.loss_module(windows)[
        "loss_action"
    ]  # the GMM's negative log-likelihood with its learned std
    assert torch.isfinite(loss) and abs(float(loss)) < 1e4


def test_checkpoints_that_need_unpickling_or_are_not_robomimics_are_refused_in_one_line(tmp_path):
    import numpy as np

    from torchrl_uap.interop.robomimic import load_checkpoint

    torch.save(
        {"model": {}, "config": "{}", "algo_name": "bc", "shape_metadata": {"ac_dim": np.int64(7)}},
        tmp_path / "numpy.pth",
    )
    with pytest.raises(ConfigError, match="cannot be read without unpickling code") as err:
        load_checkpoint(tmp_path / "numpy.pth")
    assert "\n" not in str(err.value)
    torch.save({"weights": torch.zeros(2)}, tmp_path / "other.pth")
    with pytest.raises(ConfigError, match="not a robomimic checkpoint"):
        load_checkpoint(tmp_path / "other.pth")
