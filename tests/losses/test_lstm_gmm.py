from __future__ import annotations

import torch

from tests.conftest import image_batch, tiny_policy
from torchrl_uap.attacks.algorithm1 import accumulate_gradient
from torchrl_uap.policies import make_loss
from torchrl_uap.transforms import UAPTransform


def test_nll_of_the_mode_mean_is_below_that_of_a_far_action():
    policy = tiny_policy("lstm_gmm", crop=0).eval()
    loss = make_loss(policy)
    windows = image_batch(3, window=10)
    mode = policy.predict(windows)
    near = loss(windows.clone().set("action", mode))
    far = loss(windows.clone().set("action", (mode + 1.5).clamp(-3, 3)))
    assert near["loss_nll"] < far["loss_nll"]
    assert near["mode_error"] < 1e-5 and far["mode_error"] > 1.0
    # the likelihood is the learned one in eval mode too (low noise only affects rollout actions)
    policy.train()
    assert torch.allclose(loss(windows.clone().set("action", mode))["loss_nll"], near["loss_nll"])


def test_nll_matches_a_hand_computed_mixture_likelihood():
    policy = tiny_policy("lstm_gmm", crop=0, num_modes=2).eval()
    windows = image_batch(2, window=4)
    out = make_loss(policy)(windows)
    dist = policy.distribution(windows)
    comp, mix = dist.component_distribution, dist.mixture_distribution
    a = windows["action"].unsqueeze(-2)
    z = (a - comp.mean) / comp.stddev
    log_n = (-0.5 * z**2 - comp.stddev.log() - 0.5 * torch.log(torch.tensor(2 * torch.pi))).sum(-1)
    manual = -torch.logsumexp(log_n + mix.logits.log_softmax(-1), -1).mean()
    assert torch.allclose(out["loss_nll"], manual, atol=1e-4)
    assert not out["mode_error"].requires_grad and out["loss_nll"].requires_grad


def test_attack_gradient_reaches_every_camera_through_the_sequence():
    policy = tiny_policy("lstm_gmm").eval()
    uap = UAPTransform([("pixels", c) for c in policy.config.cameras], eps=8 / 255, image_shape=(3, 32, 32))
    windows = image_batch(2, window=10)
    windows.update({k: windows.get(k).movedim(-1, -3).float() / 255 for k in uap.in_keys})
    grads, value = accumulate_gradient(make_loss(policy), uap, windows)
    assert set(grads) == set(uap.in_keys)
    for g in grads.values():
        assert g.shape == (3, 32, 32) and g.abs().sum() > 0
