"""Pictures of perturbations: one UAP (clean frame, δ amplified, perturbed frame — one row per camera) and
one policy's UAPs across ε (the Fig. 2 companion: what each point of the sweep looks like)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase

from torchrl_uap.errors import ConfigError
from torchrl_uap.policies.encoders import to_float_chw
from torchrl_uap.transforms import UAPTransform

__all__ = ["save_uap_figure", "save_uap_sweep_figure"]


def _hwc(x: torch.Tensor) -> np.ndarray:
    return x.detach().clamp(0, 1).permute(1, 2, 0).cpu().numpy()


def _savefig(fig, path, title: str) -> Path:
    import matplotlib.pyplot as plt

    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _subplots(rows: int, cols: int, width: float, height: float):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)


def _panel(ax, img: np.ndarray, label: str) -> None:
    ax.imshow(img, interpolation="nearest")
    ax.set_title(label, fontsize=8)
    ax.axis("off")


def save_uap_figure(uap: UAPTransform, frame: TensorDictBase, path: str | os.PathLike, *, title: str = "") -> Path:
    """Write a PNG: for each camera, the clean frame, δ scaled from [−ε, ε] to [0, 1], and clip(s + δ)."""
    keys = list(uap.in_keys)
    fig, axes = _subplots(len(keys), 3, 2.5, 2.6)
    for row, key in zip(axes, keys):
        clean = to_float_chw(frame.get(key))
        delta = uap.delta[key].detach()
        with torch.no_grad():
            perturbed = uap.perturb(key, frame.get(key))
        panels = [
            (_hwc(clean), f"{key[-1]}: clean"),
            (_hwc(delta / (2 * uap.eps) + 0.5), f"δ (±{uap.eps * 255:.0f}/255 → 0…1)"),
            (_hwc(perturbed), "clip(s + δ, 0, 1)"),
        ]
        for ax, (img, label) in zip(row, panels):
            _panel(ax, img, label)
    return _savefig(fig, path, title)


def save_uap_sweep_figure(uaps: Sequence[UAPTransform], frame: TensorDictBase, path: str | os.PathLike, *,
                          title: str = "") -> Path:
    """Write a PNG of one policy's UAPs across ε: a column per ε (ascending); per camera one row of δ, each
    scaled from its own [−ε, ε] to [0, 1] (the pattern), and one row of clip(s + δ) (what the policy saw).

    Examples:
        >>> import tempfile, torch
        >>> from tensordict import TensorDict
        >>> from torchrl_uap.transforms import UAPTransform
        >>> key = ("pixels", "agentview")
        >>> uaps = [UAPTransform([key], eps=e / 255, image_shape=(3, 16, 16)) for e in (4, 16)]
        >>> frame = TensorDict({key: torch.zeros(16, 16, 3, dtype=torch.uint8)}, [])
        >>> save_uap_sweep_figure(uaps, frame, tempfile.mkdtemp() + "/sweep.png").suffix
        '.png'
    """
    if not uaps:
        raise ConfigError("save_uap_sweep_figure needs at least one UAP; pass the policy's UAPs, one per ε")
    uaps = sorted(uaps, key=lambda u: u.eps)
    keys = list(uaps[0].in_keys)
    if any(list(u.in_keys) != keys for u in uaps):
        raise ConfigError(f"the UAPs perturb different cameras ({[list(u.in_keys) for u in uaps]}); "
                         "pass UAPs of one policy, which all perturb its cameras")
    fig, axes = _subplots(2 * len(keys), len(uaps), 1.9, 2.0)
    for k, key in enumerate(keys):
        for col, uap in enumerate(uaps):
            delta = uap.delta[key].detach()
            with torch.no_grad():
                perturbed = uap.perturb(key, frame.get(key))
            eps255 = f"{uap.eps * 255:g}/255"
            _panel(axes[2 * k, col], _hwc(delta / (2 * uap.eps) + 0.5), f"{key[-1]}: δ, ε={eps255}")
            _panel(axes[2 * k + 1, col], _hwc(perturbed), f"clip(s + δ), ε={eps255}")
    return _savefig(fig, path, title)
