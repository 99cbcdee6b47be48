"""The report card (``python -m torchrl_uap.audit``) of this project's checkpoint and of a plain TorchRL
actor."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from tests.conftest import REPO, SIZE, compose, tiny_policy_overrides
from tests.experiments.test_train_uap import USER_MODULE
from torchrl_uap.errors import ConfigError


def _options(tiny_demos):
    return [
        f"image_size={SIZE}",
        f"attack.dataset={tiny_demos}",
        "attack.epochs=1",
        "attack.select_episodes=1",
        "eval.episodes=2",
        "eval.horizon=5",
        "eps255=[8,16]",
        "progress=false",
    ]


def test_a_report_card_for_a_checkpoint_then_for_a_plain_torchrl_actor_that_the_first_ones_uap_transfers_to(
    tiny_demos, tmp_path
):
    from omegaconf import OmegaConf

    from torchrl_uap.audit import audit
    from torchrl_uap.rundirs import file_digest
    from torchrl_uap.training import train_policy
    from torchrl_uap.transforms import UAPTransform

    run = tmp_path / "policy"
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1)))
    empty = tmp_path / "no_study"
    empty.mkdir()
    out = tmp_path / "card"
    cfg = compose(
        "audit",
        [f"checkpoint={run / 'best'}", f"transfer.root={empty}", f"out_dir={out}", *_options(tiny_demos)],
    )
    card = audit(cfg)
    assert [(r["attack"], r["eps255"]) for r in card["rows"]] == [
        ("clean", 0),
        ("random", 16),
        ("white-box UAP", 8),
        ("white-box UAP", 16),
    ]
    assert all(r["episodes"] == 2 and 0 <= r["low"] <= r["success"] <= r["high"] <= 1 for r in card["rows"])
    page = (out / "report_card.md").read_text()
    assert "| white-box UAP | 8/255 |" in page and "| clean | — |" in page and "No stored UAP" in page
    for picture in ("eps_sweep.png", "perturbations.png", "clean_vs_attacked.webp"):
        assert (out / picture).stat().st_size > 1000 and f"]({picture})" in page
    assert card["costs"]["craft eps8"] > 0 and card["policy"] == "bc_seed0"
    # a rerun computes nothing again
    stamp = (out / "whitebox" / "eps16" / "results" / "uap_n2_h5" / "COMPLETE").stat().st_mtime_ns
    assert [r["success"] for r in audit(cfg)["rows"]] == [r["success"] for r in card["rows"]]
    assert (out / "whitebox" / "eps16" / "results" / "uap_n2_h5" / "COMPLETE").stat().st_mtime_ns == stamp

    # a study root holding that policy's UAP, and one at another image size that cannot apply
    root = tmp_path / "study"
    (root / "lift" / "uaps" / "bc_small_cnn_seed0_eps16").mkdir(parents=True)
    shutil.copy(
        out / "whitebox" / "eps16" / "uap.safetensors", root / "lift" / "uaps" / "bc_small_cnn_seed0_eps16"
    )
    keys = [("pixels", "agentview"), ("pixels", "robot0_eye_in_hand")]
    UAPTransform(keys, eps=16 / 255, image_shape=(3, 16, 16)).save(
        root / "lift" / "uaps" / "dp_small_cnn_seed0_eps16" / "uap.safetensors"
    )
    # as a study stores it: the digest of the weights it was crafted on, which are the audited checkpoint's
    (root / "lift" / "uaps" / "bc_small_cnn_seed0_eps16" / "config.json").write_text(
        json.dumps({"weights": file_digest(run / "best" / "model.safetensors")})
    )
    again = audit(OmegaConf.merge(cfg, {"transfer": {"root": str(root)}}))
    assert again["transfer"] == [] and [s["reason"] for s in again["skipped"]] == [
        "crafted on this policy's own weights: white-box, not transfer",
        "16 px, the policy reads 32 px",
    ]
    (tmp_path / "my_policies.py").write_text(USER_MODULE)
    mine = tmp_path / "mine"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "torchrl_uap.audit",
            "target={_target_:my_policies.make_target,size:32}",
            f"transfer.root={root}",
            f"out_dir={mine}",
            *_options(tiny_demos),
        ],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{REPO}"},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (
        "lift / my_policy: clean" in proc.stdout and f"report card: {mine / 'report_card.md'}" in proc.stdout
    )
    card = json.loads((mine / "report_card.json").read_text())
    assert [(r["source"], r["relation"], r["episodes"]) for r in card["transfer"]] == [
        ("bc_small_cnn_seed0_eps16", "other algorithm", 2)
    ]
    assert card["skipped"] == [
        {"name": "dp_small_cnn_seed0_eps16", "reason": "16 px, the policy reads 32 px"}
    ]
    page = (mine / "report_card.md").read_text()
    assert "| bc_small_cnn_seed0_eps16 | other algorithm | 16/255 |" in page and "weights digest" in page


def test_bad_audit_options_end_in_one_line_before_any_work(tmp_path):
    from torchrl_uap.audit import audit

    for option, says in (
        (f"robomimic={tmp_path / 'none.pth'}", "is not a file"),
        (f"transfer.root={tmp_path / 'none'}", "is not a directory"),
        ("eps255=[4,300]", "eps255 must list"),
        ("transfer.seeds=[a]", "transfer.seeds must list"),
    ):
        with pytest.raises(ConfigError, match=says):
            audit(compose("audit", [option, f"out_dir={tmp_path / 'out'}"]))
    assert not (tmp_path / "out").exists()
    proc = subprocess.run(
        [sys.executable, "-m", "torchrl_uap.audit", "eps255=[]"],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "eps255" in proc.stderr
