from __future__ import annotations

import math

import torch

from tests.conftest import image_batch, tiny_policy
from torchrl_uap.attacks.algorithm1 import accumulate_gradient
from torchrl_uap.policies import make_loss
from torchrl_uap.transforms import UAPTransform


def test_infonce_is_log_n_plus_one_for_a_constant_energy():
    policy = tiny_policy("ibc")
    with torch.no_grad():
        last = policy.trunk[-1]
        last.weight.zero_()
        last.bias.fill_(2.5)
    for n in (1, 15, 100):
        out = make_loss(policy, num_negatives=n)(image_batch(6))
        assert math.isclose(float(out["loss_infonce"].detach()), math.log(n + 1), rel_tol=1e-5)
        assert float(out["energy_gap"]) == 0.0


def test_infonce_falls_when_the_demonstrated_action_gets_the_lowest_energy():
    policy = tiny_policy("ibc").eval()
    batch = image_batch(6)
    loss = make_loss(policy, num_negatives=31)
    before = float(loss(batch)["loss_infonce"].detach())
    target = policy.normalize(batch["action"])[:, None]
    policy.energy = lambda feats, actions: 10 * ((actions - target) ** 2).sum(-1)
    after = loss(batch)
    assert float(after["loss_infonce"]) < before and float(after["rank_accuracy"]) == 1.0


def test_attack_gradient_reaches_every_camera():
    policy = tiny_policy("ibc").eval()
    uap = UAPTransform([("pixels", c) for c in policy.config.cameras], eps=8 / 255, image_shape=(3, 32, 32))
    grads, _ = accumulate_gradient(make_loss(policy), uap, image_batch(4))
    assert set(grads) == set(uap.in_keys)
    assert all(g.shape == (3, 32, 32) and g.abs().sum() > 0 for g in grads.values())
