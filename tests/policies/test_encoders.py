"""policies/encoders.py: the observation encoder, and encoding identical inputs once (``shared_encoding``)."""

from __future__ import annotations

import contextlib

import torch

from torchrl_uap.policies.encoders import ObservationEncoder, shared_encoding


def _encoder():
    torch.manual_seed(0)
    return ObservationEncoder(("a", "b"), crop=28, feature_dim=16, state_dim=9).eval()


@contextlib.contextmanager
def _rows(enc):
    """The rows each call of a camera backbone encodes, in a list."""
    rows = []
    hooks = [
        e.backbone.register_forward_hook(lambda m, i, o: rows.append(i[0].shape[0])) for e in enc.encoders
    ]
    try:
        yield rows
    finally:
        for h in hooks:
            h.remove()


def _features_and_gradients(enc, images, state, copies, shared):
    leaves = [x.clone().requires_grad_(True) for x in images]
    with _rows(enc) as rows, shared_encoding(copies) if shared else contextlib.nullcontext():
        feats = enc([torch.cat([x] * copies) for x in leaves], state.repeat(copies, 1))
    weights = torch.randn(feats.shape, generator=torch.Generator().manual_seed(1))
    (feats * weights).sum().backward()
    return feats.detach(), [x.grad for x in leaves], rows


def test_identical_copies_are_encoded_once_with_the_features_and_gradients_of_encoding_each():
    enc = _encoder()
    images = [torch.rand(2, 3, 32, 32, generator=torch.Generator().manual_seed(s)) for s in (2, 3)]
    state = torch.randn(2, 9, generator=torch.Generator().manual_seed(4))
    plain = _features_and_gradients(enc, images, state, 3, shared=False)
    shared = _features_and_gradients(enc, images, state, 3, shared=True)
    assert plain[2] == [6, 6] and shared[2] == [2, 2]  # per camera: every copy, against one block
    assert torch.allclose(plain[0], shared[0], atol=1e-6)
    assert all(torch.allclose(p, s, atol=1e-6) for p, s in zip(plain[1], shared[1]))


def test_the_same_inputs_again_reuse_their_features_and_anything_else_is_encoded():
    enc = _encoder()
    images = [torch.rand(4, 3, 32, 32) for _ in range(2)]
    state = torch.zeros(4, 9)
    other = [images[0].flip(0), images[1]]  # copies of different images: no block shared
    with _rows(enc) as rows, shared_encoding(copies=2):
        first = enc(images, state)
        again = enc([x.clone() for x in images], state.clone())  # equal values, other tensors
        assert again is not first and torch.equal(again, first) and rows == [4, 4]
        images[0].add_(0.5)  # the tensors seen first, changed in place: encoded afresh
        changed = enc(images, state)
        assert rows == [4, 4] * 2 and not torch.equal(changed, first)
        enc(other, state)
        assert rows == [4, 4] * 3


def test_an_encoder_in_training_mode_encodes_every_copy():
    enc = _encoder().train()  # random crops: each copy its own
    x = torch.rand(2, 3, 32, 32)
    with _rows(enc) as rows, shared_encoding(copies=3):
        enc([x.repeat(3, 1, 1, 1)] * 2, torch.zeros(6, 9))
        enc([x.repeat(3, 1, 1, 1)] * 2, torch.zeros(6, 9))
    assert rows == [6, 6, 6, 6]
