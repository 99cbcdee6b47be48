"""The attack-target protocol on plain TorchRL modules (no class of this project's)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.objectives import BCLoss

from torchrl_uap.attacks import AttackTarget, ImageFormat
from torchrl_uap.attacks.pipeline import _weights_digest
from torchrl_uap.errors import ConfigError

KEY = ("pixels", "agentview")


def test_image_format_scales_then_normalises_and_lets_gradients_through():
    fmt = ImageFormat(layout="hwc", scale=255.0, mean=(100.0, 100.0, 100.0), std=(2.0, 2.0, 2.0))
    white = torch.ones(1, 3, 2, 2, requires_grad=True)
    out = fmt(white)
    assert out.shape == (1, 2, 2, 3) and torch.allclose(out, torch.full_like(out, (255.0 - 100.0) / 2.0))
    out.sum().backward()
    assert torch.allclose(white.grad, torch.full_like(white, 255.0 / 2.0 * 1.0))
    uint8 = torch.full((1, 2, 2, 3), 255, dtype=torch.uint8)  # the env's layout: the same result
    assert torch.allclose(fmt(uint8), out.detach())
    with pytest.raises(ConfigError, match="layout"):
        ImageFormat(layout="nchw")


def test_the_actor_writes_what_the_policy_writes_and_resets_it_at_episode_starts():
    calls = []

    class Recurrent(torch.nn.Module):
        def forward(self, img):
            return torch.zeros(*img.shape[:-3], 7), img.flatten(-3).mean(-1, keepdim=True)

    policy = TensorDictModule(Recurrent(), in_keys=[KEY], out_keys=["action", ("next", "memory")])
    policy.reset = lambda: calls.append("reset")
    target = AttackTarget(policy, BCLoss(policy), image_format=None)
    td = TensorDict({KEY: torch.rand(3, 4, 4), "is_init": torch.tensor([True])}, [])
    out = target.actor(td)
    assert calls == ["reset"] and ("next", "memory") in out.keys(True) and out["action"].shape == (7,)
    target.actor(TensorDict({KEY: torch.rand(3, 4, 4), "is_init": torch.tensor([False])}, []))
    assert calls == ["reset"]  # only where an episode starts


def test_a_policy_without_an_action_is_one_line():
    policy = TensorDictModule(torch.nn.Flatten(-3), in_keys=[KEY], out_keys=["features"])
    target = AttackTarget(
        policy, BCLoss(TensorDictModule(torch.nn.Flatten(-3), in_keys=[KEY], out_keys=["action"]))
    )
    with pytest.raises(ConfigError, match="wrote no 'action'"):
        target.actor(TensorDict({KEY: torch.zeros(4, 4, 3, dtype=torch.uint8)}, []))


def test_the_weights_digest_takes_every_buffer_and_changes_with_the_weights():
    net = torch.nn.Sequential(
        torch.nn.Conv2d(3, 4, 3), torch.nn.BatchNorm2d(4)
    )  # a 0-dim num_batches_tracked
    before = _weights_digest(net)
    assert before == _weights_digest(net) and len(before) == 16
    with torch.no_grad():
        net[0].weight.add_(1e-3)
    assert _weights_digest(net) != before


def test_labels_and_attacks_through_a_defence_leave_the_policy_in_evaluation_mode():
    """The defended target wraps the policy in a module built in training mode: restoring that wrapper's mode
    must not put the policy inside into training (DP would sample with its live nets, crops would move)."""
    from tests.conftest import image_batch, tiny_policy
    from torchrl_uap.attacks import pgd
    from torchrl_uap.transforms import make_purification

    policy = tiny_policy().eval()
    target = AttackTarget.of(policy)
    defended = target.defended(make_purification("bit_depth", in_keys=target.image_keys))
    batch = image_batch(2, seed=3)
    defended.predict_actions(batch)
    pgd(defended, batch, eps=8 / 255, steps=1)
    assert not any(m.training for m in policy.modules())
    policy.train()  # and a policy in training mode stays so
    defended.predict_actions(batch)
    assert all(m.training for m in policy.modules())


def test_a_defended_windowed_loss_purifies_only_the_steps_the_policy_reads():
    from tests.conftest import image_batch, tiny_policy
    from torchrl_uap.attacks.algorithm1 import total_loss
    from torchrl_uap.transforms import make_purification

    policy = tiny_policy("dp").eval()  # conditions on the first n_obs steps of windows of `horizon`
    target = AttackTarget.of(policy)
    bits = make_purification("bit_depth", in_keys=target.image_keys)
    frames = []
    purify_image = bits.purify_image
    bits.purify_image = lambda img: frames.append(img.shape[:-3].numel()) or purify_image(img)
    batch = image_batch(2, seed=3, window=policy.window)
    torch.manual_seed(0)
    through = total_loss(target.defended(bits).loss_module(batch))
    n_obs = policy.config.n_obs
    assert frames == [2 * n_obs] * len(target.image_keys) and n_obs < policy.window
    torch.manual_seed(0)  # every frame purified: the same loss, as the later ones are never read
    assert torch.allclose(through, total_loss(target.loss_module(bits.purify(batch))))
