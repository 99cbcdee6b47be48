from __future__ import annotations

import json

import pytest
import torch

from tests.conftest import image_batch, tiny_policy
from torchrl_uap.errors import ConfigError
from torchrl_uap.policies import available_policies, load_policy, make_loss, make_policy, save_policy
from torchrl_uap.policies.encoders import CropAugment, ObservationEncoder


def test_registry_finds_bc_and_its_loss():
    assert "bc" in available_policies()
    from torchrl.objectives import BCLoss as TorchRLBCLoss

    loss = make_loss(tiny_policy())
    assert isinstance(loss, TorchRLBCLoss)  # TorchRL's own loss, extended, not a second one
    with pytest.raises(ConfigError, match="unknown policy 'nope'"):
        make_policy("nope")
    with pytest.raises(ConfigError, match="has no option"):
        make_policy("bc", hiden=(3,))


def test_bc_loss_is_mse_of_eq2():
    policy = tiny_policy().eval()
    batch = image_batch(5)
    out = make_loss(policy)(batch)
    pred = policy(batch.clone())["action"]
    assert torch.allclose(out["loss_bc"], ((pred - batch["action"]) ** 2).mean())


def test_checkpoint_round_trip(tmp_path):
    policy = tiny_policy()
    policy.fit_stats(image_batch(8))
    path = save_policy(policy, tmp_path / "ckpt", meta={"epoch": 3})
    assert sorted(p.name for p in path.iterdir()) == ["config.json", "model.safetensors"]
    back = load_policy(path)
    batch = image_batch(3)
    policy.eval()
    assert torch.equal(policy(batch.clone())["action"], back(batch.clone())["action"])
    assert back.checkpoint_meta == {"epoch": 3} and not back.training


def test_checkpoint_with_mismatched_config_is_rejected(tmp_path):
    path = save_policy(tiny_policy(), tmp_path / "ckpt")
    cfg = json.loads((path / "config.json").read_text())
    cfg["config"]["hidden"] = [64]
    (path / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ConfigError, match="does not match the 'bc' architecture") as info:
        load_policy(path)
    assert "\n" not in str(info.value)
    with pytest.raises(ConfigError, match="not a policy checkpoint"):
        load_policy(tmp_path)


def test_resnet18_encoder_uses_groupnorm_and_spatial_softmax():
    enc = ObservationEncoder(("agentview",), backbone="resnet18", crop=0, feature_dim=8)
    kinds = {type(m).__name__ for m in enc.modules()}
    assert "GroupNorm" in kinds and "BatchNorm2d" not in kinds and "SpatialSoftmax" in kinds
    assert enc([torch.rand(2, 3, 64, 64)], torch.zeros(2, 9)).shape == (2, 17)


def test_crop_is_random_in_training_and_central_in_eval():
    crop = CropAugment(4)
    x = torch.arange(2 * 3 * 8 * 8, dtype=torch.float32).reshape(2, 3, 8, 8)
    crop.eval()
    assert torch.equal(crop(x), x[..., 2:6, 2:6])
    crop.train()
    outs = {tuple(crop(x)[0, 0, 0, :2].tolist()) for _ in range(30)}
    assert len(outs) > 1
    assert crop(x).shape == (2, 3, 4, 4)


def test_policy_accepts_uint8_hwc_and_float_chw_alike():
    policy = tiny_policy().eval()
    batch = image_batch(2)
    as_float = batch.clone()
    for key in policy.image_keys:
        as_float.set(key, batch[key].permute(0, 3, 1, 2).float() / 255)
    assert torch.allclose(policy(batch.clone())["action"], policy(as_float)["action"], atol=1e-6)
