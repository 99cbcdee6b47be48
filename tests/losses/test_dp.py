from __future__ import annotations

import torch
import torch.nn.functional as F

from tests.conftest import image_batch, tiny_policy
from torchrl_uap.attacks.algorithm1 import accumulate_gradient
from torchrl_uap.policies import make_loss
from torchrl_uap.transforms import UAPTransform


def _policy():
    policy = tiny_policy("dp", crop=0)
    policy.fit_stats(image_batch(16))
    return policy


def test_loss_is_the_noise_prediction_mse_of_eq5():
    policy = _policy().train()
    windows = image_batch(3, window=8)
    torch.manual_seed(0)
    out = make_loss(policy)(windows)
    torch.manual_seed(0)
    a = policy.normalize(windows["action"])
    t = torch.randint(0, 100, (3,))
    noise = torch.randn_like(a)
    eps = policy.unet(policy.noise_scheduler.add_noise(a, noise, t), t, policy.condition(windows[:, :2]))
    assert torch.allclose(out["loss_diffusion"], F.mse_loss(eps, noise), atol=1e-6)
    assert not out["x0_error"].requires_grad


def test_attack_gradient_reaches_only_the_conditioning_frames_through_the_ema_networks():
    policy = _policy().eval()
    with torch.no_grad():  # live weights differ from the EMA copy: the attack must see the EMA ones
        for p in policy.unet.parameters():
            p.zero_()
    windows = image_batch(2, window=8)
    key = ("pixels", "agentview")
    windows.set(key, windows.get(key).movedim(-1, -3).float().div(255).requires_grad_(True))
    loss = make_loss(policy)(windows)["loss_diffusion"]
    (grad,) = torch.autograd.grad(loss, windows.get(key))
    assert grad[:, :2].abs().sum() > 0 and grad[:, 2:].abs().sum() == 0  # n_obs = 2
    uap = UAPTransform([("pixels", c) for c in policy.config.cameras], eps=8 / 255, image_shape=(3, 32, 32))
    grads, _ = accumulate_gradient(make_loss(policy), uap, image_batch(2, window=8))
    assert all(g.abs().sum() > 0 for g in grads.values())
