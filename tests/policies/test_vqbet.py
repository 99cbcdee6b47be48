from __future__ import annotations

import pytest
import torch

from tests.conftest import closed_loop, image_batch, tiny_policy
from torchrl_uap.policies import load_policy, make_loss, save_policy


def _windows(n=4, seed=0):
    return image_batch(n, window=9, seed=seed)  # window = n_obs 3 + 3 query tokens - 1 + chunk 5 - 1


def _policy(**kwargs):
    policy = tiny_policy("vqbet", **kwargs)
    policy.fit_stats(image_batch(32))
    return policy


def test_vq_encode_decode_shapes_and_codebook_usage():
    policy = _policy(vqvae_steps=5).train()
    windows = _windows()
    chunks = policy.chunks(windows["action"])
    assert chunks.shape == (4, 5, 35)  # 9 - 5 + 1 chunks of 5 x 7
    assert torch.allclose(chunks[:, 1, :7], policy.normalize(windows["action"][:, 1]))
    recon, codes, commit = policy.quantize(chunks)
    assert recon.shape == chunks.shape and codes.shape == (4, 5, 2) and commit.ndim == 0
    assert codes.min() >= 0 and codes.max() < policy.config.codebook_size
    assert policy.decode_codes(codes).shape == chunks.shape
    usage = policy.codebook_usage(windows["action"])
    assert 1 <= usage["primary_codes"] <= 16 and usage["code_pairs"] >= usage["primary_codes"]


def test_phase_one_trains_the_vqvae_then_freezes_it():
    policy = _policy(vqvae_steps=2).train()
    loss = make_loss(policy)
    windows = _windows()
    assert set(k for k in loss(windows).keys() if k.startswith("loss_")) == {"loss_vqvae"}
    embed = policy.rvq.layers[0]._codebook.embed
    policy.on_train_step()
    assert not policy.discretized
    policy.on_train_step()
    assert policy.discretized and not policy.rvq.training and not policy.vq_decoder[0].weight.requires_grad
    policy.train()  # the training loop's train() keeps the frozen parts in eval mode
    assert not policy.rvq.training
    before = embed.clone()
    out = loss(windows)
    assert set(k for k in out.keys() if k.startswith("loss_")) == {"loss_code", "loss_offset"}
    assert torch.equal(embed, before)  # codebooks no longer move


def test_one_prediction_per_n_action_steps_and_label_shape():
    policy = _policy(n_action=3).eval()
    obs = image_batch(1)[0].exclude("action")
    assert closed_loop(policy, obs, 7).shape == (7, 7)
    assert policy.inferences == 3  # steps 0, 3, 6
    assert policy.predict(_windows(2)).shape == (2, 9, 7)


@pytest.mark.parametrize("sizes", [{"n_action": 3}, {"n_obs": 4, "chunk": 2, "n_action": 2}])
def test_labels_give_the_executed_query_its_own_chunk(sizes):
    # the loss scores query i on steps i .. i + chunk - 1: the query executed in closed loop (n_obs - 1) must
    # be labelled with its own drawn chunk (an attack's clean label), not earlier queries' overlapping ones
    policy = _policy(**sizes).eval()
    cfg = policy.config
    windows = image_batch(2, window=policy.window, seed=0)
    generator = policy.rollout_generator(windows)
    state = generator.get_state()
    labels = policy.predict(windows)
    assert labels.shape == (
        2,
        policy.window,
        7,
    )  # a label for every step of the window (n_obs - 1 > chunk too)
    generator.set_state(state)
    executed = policy.predict_chunk(windows[:, : cfg.n_obs], generator)  # what the rollout would execute
    now = cfg.n_obs - 1
    assert torch.allclose(labels[:, now : now + cfg.n_action], executed, atol=1e-6)
    chunks = policy.chunks(labels)  # the loss's view: query `now`'s label is that chunk
    own = policy.normalize(executed).flatten(1)
    assert chunks.shape[1] == cfg.n_obs + cfg.n_pred_tokens - 1  # one label chunk per query
    assert torch.allclose(chunks[:, now, : cfg.n_action * 7], own, atol=1e-5)


def test_checkpoint_round_trip_keeps_codebooks_and_phase(tmp_path):
    policy = _policy(vqvae_steps=1).train()
    make_loss(policy)(_windows())  # kmeans-initialises the codebooks
    policy.on_train_step()
    back = load_policy(save_policy(policy, tmp_path / "ckpt"))
    assert back.discretized and torch.equal(
        back.rvq.layers[1]._codebook.embed, policy.rvq.layers[1]._codebook.embed
    )
    policy.eval()
    codes = torch.randint(0, 16, (3, 2))
    assert torch.equal(policy.decode_codes(codes), back.decode_codes(codes))
