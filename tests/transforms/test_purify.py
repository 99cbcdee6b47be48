"""Test-time defences: what each purification does to an image, its gradient (BPDA or its own), and a defended
policy attacked through its defence, in a real env at 32 px."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import Compose, TransformedEnv

from tests.conftest import SIZE, image_batch, tiny_policy
from torchrl_uap.attacks import AttackTarget, craft_uap, total_loss
from torchrl_uap.errors import ConfigError
from torchrl_uap.policies.encoders import to_float_chw
from torchrl_uap.transforms import (
    BitDepthPurification,
    EpisodeSeeds,
    JPEGPurification,
    MedianPurification,
    RandomCropPurification,
    UAPTransform,
    make_purification,
)

KEYS = [("pixels", "agentview"), ("pixels", "robot0_eye_in_hand")]


def test_each_purification_changes_noise_more_than_the_image_it_is_on():
    torch.manual_seed(0)
    batch = image_batch(4, seed=3)
    ramp = torch.linspace(0.2, 0.8, 32)
    smooth = (ramp[:, None] * ramp[None, :]).expand(4, 3, 32, 32)  # smooth shading, as of a table or a wall
    noisy = (smooth + (8 / 255) * torch.sign(torch.randn_like(smooth))).clamp(0, 1)
    for defence in (JPEGPurification(quality=50), MedianPurification(kernel=3), BitDepthPurification(bits=3)):
        out = defence.purify_image(noisy)
        assert out.shape == noisy.shape and out.dtype == torch.float32
        assert 0 <= float(out.min()) <= float(out.max()) <= 1
        moved = float((out - noisy).abs().mean())
        assert moved > 1 / 255, defence  # it does something
    # the median and JPEG move a noisy image back toward the smooth one
    for defence in (JPEGPurification(quality=50), MedianPurification(kernel=3)):
        assert float((defence.purify_image(noisy) - smooth).abs().mean()) < float(
            (noisy - smooth).abs().mean()
        )
    # uint8 HWC (the env's) and float CHW (after a perturbation) give the same
    u8 = batch.get(KEYS[0])
    assert torch.equal(
        MedianPurification().purify_image(u8), MedianPurification().purify_image(to_float_chw(u8))
    )


def test_bpda_passes_the_identitys_gradient_and_the_median_its_own_without_it():
    x = torch.rand(2, 3, 8, 8, requires_grad=True)
    for defence in (JPEGPurification(), MedianPurification(), BitDepthPurification()):
        (g,) = torch.autograd.grad((defence.purify_image(x) * 3).sum(), x)
        assert torch.equal(g, torch.full_like(x, 3.0)), defence
    (g,) = torch.autograd.grad(MedianPurification(bpda=False).purify_image(x).sum(), x)
    assert float(g.sum()) == pytest.approx(x[0].numel() * 2) and float((g == 0).float().mean()) > 0.2
    with pytest.raises(ConfigError, match="has no gradient"):
        JPEGPurification(bpda=False).purify_image(x)
    # deployed (no gradient asked): exactly the defence's output, not the straight-through sum's rounding
    plain = torch.rand(2, 3, 8, 8)
    for defence in (JPEGPurification(), MedianPurification(), BitDepthPurification(bits=3)):
        assert torch.equal(defence.purify_image(plain), defence._purify(plain).clamp(0, 1)), defence


def test_the_random_crop_is_a_new_draw_each_call_and_its_eot_gradient_averages_draws():
    x = torch.rand(3, 3, 16, 16, requires_grad=True)
    crop = RandomCropPurification(min_scale=0.7, seed=1)
    a, b = crop.purify_image(x), crop.purify_image(x)
    assert not torch.equal(a, b) and a.shape == x.shape
    grads = [torch.autograd.grad(crop.purify_image(x).sum(), x)[0] for _ in range(2)]
    assert not torch.equal(*grads) and all(float(g.abs().sum()) > 0 for g in grads)
    assert RandomCropPurification(min_scale=1.0).purify_image(x).sub(x).abs().max() < 1e-5  # the whole image
    with pytest.raises(ConfigError, match="min_scale"):
        RandomCropPurification(min_scale=0)
    with pytest.raises(ConfigError, match="unknown defence 'blur'"):
        make_purification("blur")


def test_a_craft_through_a_random_crop_resumes_with_the_crops_a_whole_run_draws():
    from torchrl_uap.attacks.crafting import _random_state, _restore_random_state

    x = torch.rand(2, 3, 16, 16)
    target = AttackTarget.of(tiny_policy().eval())
    whole = target.defended(RandomCropPurification(KEYS, seed=1))
    whole.policy.defence.purify_image(x)  # the draws of the epochs before a kill
    state = _random_state(whole)  # what the craft stores after an epoch
    after = whole.policy.defence.purify_image(x)
    resumed = target.defended(RandomCropPurification(KEYS, seed=1))  # a new process: the crops from the start
    _restore_random_state(resumed, state)
    assert torch.equal(resumed.policy.defence.purify_image(x), after)


def test_in_an_env_after_the_perturbation_reproducible_per_episode_seed(lift_env):
    uap = UAPTransform(KEYS, eps=16 / 255, image_shape=(3, SIZE, SIZE))
    with torch.no_grad():
        for k in KEYS:
            uap.delta[k].uniform_(-16 / 255, 16 / 255)

    def first_frames(defence):
        env = TransformedEnv(lift_env, Compose(EpisodeSeeds([7, 7]), uap.clone(), defence))
        return [env.reset()[KEYS[0]] for _ in range(2)]

    one, two = first_frames(RandomCropPurification(seed=3))
    assert one.shape == (3, SIZE, SIZE) and one.dtype == torch.float32
    assert torch.equal(one, two)  # the same episode seed: the same crop
    bits = first_frames(BitDepthPurification(bits=2))[0]
    assert len(bits.unique()) <= 4


def test_a_defended_policy_is_attacked_through_its_defence():
    torch.manual_seed(0)
    target = AttackTarget.of(tiny_policy().eval())
    defence = BitDepthPurification(bits=5)
    defended = target.defended(defence)
    assert defended.name == "bc+5-bit"  # its settings in its name: other settings, other results
    batch = image_batch(8, seed=5)
    batch.set("action", target.predict_actions(batch))
    # the defended actor and loss see purified images
    purified = defence.purify(batch)
    assert torch.allclose(defended.predict_actions(batch), target.predict_actions(purified), atol=1e-6)
    with torch.no_grad():  # the same random draws (the loss's crops) on both sides
        torch.manual_seed(1)
        through = float(total_loss(defended.loss_module(batch)))
        torch.manual_seed(1)
        assert through == pytest.approx(float(total_loss(target.loss_module(purified))), rel=1e-5)
    # Algorithm 1 on the defended target raises the defended loss (BPDA gradients reach δ)
    uap = UAPTransform(KEYS, eps=8 / 255, image_shape=(3, SIZE, SIZE))
    history = craft_uap(defended.loss_module, uap, lambda epoch: [batch], epochs=3, alpha=2 / 255)
    assert history[-1]["loss"] > history[0]["loss"] and uap.linf() > 0
    with pytest.raises(ConfigError, match="not the policy's cameras"):
        target.defended(BitDepthPurification([KEYS[0]]))


def test_an_attackers_copy_of_a_random_crop_draws_other_crops_and_leaves_the_policys_alone():
    from torchrl_uap.transforms import make_purification

    policy_side = make_purification("random_crop")
    attacker = policy_side.attacker_copy()
    x = torch.rand(2, 3, SIZE, SIZE)
    for p in (policy_side, attacker):
        p.start_episode(7)
    state = policy_side.generator.get_state()
    drawn = attacker.purify_image(x)
    assert torch.equal(policy_side.generator.get_state(), state)  # the attacker's draws are its own
    assert not torch.equal(drawn, policy_side.purify_image(x))  # and not the policy's crops
    jpeg = make_purification("jpeg")
    assert torch.equal(jpeg.attacker_copy().purify_image(x), jpeg.purify_image(x))  # deterministic: the same
    # an episode's crops are not the uniform-noise baseline's draws, which are seeded by the episode alone
    noise = torch.Generator().manual_seed(7)
    policy_side.start_episode(7)
    assert not torch.equal(torch.rand(8, generator=policy_side.generator), torch.rand(8, generator=noise))
