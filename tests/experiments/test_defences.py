"""Defences measured end to end at test size: a purification and a training-time defence, each against the
undefended policy's UAP and an adaptive one, their records and their page."""

from __future__ import annotations

import json
import shutil

import pytest
from omegaconf import OmegaConf, open_dict

from tests.conftest import SIZE, compose, tiny_policy_overrides
from torchrl_uap.training import train_policy


def test_defences_are_measured_against_the_undefended_uap_and_an_adaptive_one(tiny_demos, tmp_path):
    from torchrl_uap.experiments.defences import _recorded, measure_defences
    from torchrl_uap.provenance import file_digest

    plain, uat = tmp_path / "plain", tmp_path / "uat"
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, plain, epochs=1)))
    train_policy(
        compose(
            "train_policy",
            [*tiny_policy_overrides(tiny_demos, uat, epochs=1), "adversarial={kind:uap,eps:0.0627}"],
        )
    )
    records = tmp_path / "results" / "defences.json"
    cfg = compose(
        "defences",
        [
            f"checkpoint={plain / 'best'}",
            f"image_size={SIZE}",
            f"attack.dataset={tiny_demos}",
            "attack.epochs=1",
            "attack.select_episodes=1",
            "eval.episodes=2",
            "eval.horizon=5",
            "~purifications.jpeg",
            "~purifications.median",
            "~purifications.bit_depth",
            "purifications.random_crop.min_scale=0.9",
            "adaptive_eot=2",
            "pgd.steps=1",
            f"trained.uat={uat / 'best'}",
            f"records={records}",
            f"out_dir={tmp_path / 'cells'}",
            f"keep_uaps={tmp_path / 'kept'}",
            "progress=false",
        ],
    )
    rows = measure_defences(cfg)
    got = {(r["defence"], r["attack"], r["adaptive"]) for r in rows}
    assert got == {
        ("none", "clean", False),
        ("none", "random", False),
        ("none", "whitebox_uap", False),
        *{(d, a, False) for d in ("random_crop", "uat") for a in ("clean", "random", "whitebox_uap")},
        ("random_crop", "whitebox_uap", True),
        ("uat", "whitebox_uap", True),
        ("none", "pgd", False),
        *{(d, "pgd", adaptive) for d in ("random_crop", "uat") for adaptive in (False, True)},
    }
    assert all(
        r["episodes"] == 2 and r["task"] == "lift" and r["algorithm"] == "bc" and r["seed"] == 0 for r in rows
    )
    assert set(json.loads(records.read_text())[0]) >= {
        "task",
        "algorithm",
        "seed",
        "defence",
        "attack",
        "adaptive",
        "episodes",
        "success",
    }
    page = records.with_suffix(".md").read_text()
    assert "| random_crop |" in page and "| uat |" in page and "## lift / bc (training seed 0)" in page
    assert "| PGD, non-adaptive | PGD, adaptive |" in page
    # the adaptive attacker crafted through the defence, with EOT: its own UAP, not the undefended one
    from torchrl_uap.transforms import UAPTransform

    adaptive = UAPTransform.load(tmp_path / "cells" / "random_crop" / "uap.safetensors")
    undefended = UAPTransform.load(tmp_path / "cells" / "none" / "uap.safetensors")
    assert any(not (adaptive.delta[k] == undefended.delta[k]).all() for k in adaptive.in_keys)
    # a rerun reuses every cell and replaces its own records
    assert [r["success"] for r in measure_defences(cfg)] == [r["success"] for r in rows]
    assert len(json.loads(records.read_text())) == len(rows)
    # what counts as recorded: these weights (and the trained defence's), this horizon and ε only
    plain_weights = file_digest(plain / "best" / "model.safetensors")
    own = {"uat": file_digest(uat / "best" / "model.safetensors")}
    settings = {r["defence"]: r["defence_settings"] for r in rows if "defence_settings" in r}
    assert "random crop 0.9-1" in settings["random_crop"] and "eot=2" in settings["random_crop"]
    assert json.loads(settings["uat"]) == {
        "kind": "uap",
        "eps": 0.0627,
    }  # how the trained defence was trained
    assert len(_recorded(cfg, "bc", plain_weights, own, 2, settings)) == len(rows)
    assert _recorded(cfg, "bc", "0" * 16, own, 2, settings) == set()
    assert {d for d, _, _ in _recorded(cfg, "bc", plain_weights, {"uat": "0" * 16}, 2, settings)} == {
        "none",
        "random_crop",
    }
    horizon = OmegaConf.merge(cfg, {"eval": {"horizon": 6}})
    assert _recorded(horizon, "bc", plain_weights, own, 2, settings) == set()
    # a defence with other settings, other PGD steps: their cells are not recorded
    other = {**settings, "random_crop": settings["random_crop"].replace("eot=2", "eot=4")}
    assert {d for d, _, _ in _recorded(cfg, "bc", plain_weights, own, 2, other)} == {"none", "uat"}
    overridden = OmegaConf.merge(cfg, {})  # other inference-time options of the checkpoints: none recorded
    with open_dict(overridden):
        overridden.policy_overrides["ddim_eta"] = 1.0
    assert _recorded(overridden, "bc", plain_weights, own, 2, settings) == set()
    steps = OmegaConf.merge(cfg, {"pgd": {"steps": 3}})
    assert {a for _, a, _ in _recorded(steps, "bc", plain_weights, own, 2, settings)} == {
        "clean",
        "random",
        "whitebox_uap",
    }
    assert {r["weights"] for r in rows} == {file_digest(plain / "best" / "model.safetensors")}
    assert {r.get("defence_weights") for r in rows if r["defence"] == "uat"} == {
        file_digest(uat / "best" / "model.safetensors")
    }
    # a new machine: out_dir gone, two records missing; skip_recorded measures only those two, attacking with
    # the kept undefended UAP rather than crafting it again
    missing = {("random_crop", "whitebox_uap", False), ("none", "pgd", False)}
    kept_rows = [
        r
        for r in json.loads(records.read_text())
        if (r["defence"], r["attack"], r["adaptive"]) not in missing
    ]
    records.write_text(json.dumps(kept_rows))
    shutil.rmtree(tmp_path / "cells")
    again = measure_defences(OmegaConf.merge(cfg, {"skip_recorded": True}))
    assert {(r["defence"], r["attack"], r["adaptive"]) for r in again} == missing
    assert not (tmp_path / "cells" / "none" / "uap.safetensors").exists()
    before = {(r["defence"], r["attack"], r["adaptive"]): r["success"] for r in rows}
    assert all(r["success"] == before[(r["defence"], r["attack"], r["adaptive"])] for r in again)
    assert len(json.loads(records.read_text())) == len(rows)
    # a checkpoint that was not trained as the defence it is given as: refused before anything is measured
    from torchrl_uap.errors import ConfigError

    with pytest.raises(ConfigError, match="was trained with adversarial=None, not as the uat defence"):
        measure_defences(OmegaConf.merge(cfg, {"trained": {"uat": str(plain / "best")}}))
