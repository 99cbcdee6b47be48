"""Pictures of a perturbation: clean frame, δ amplified, perturbed frame — one row per camera."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase

from torchrl_uap.policies.encoders import to_float_chw
from torchrl_uap.transforms import UAPTransform

__all__ = ["save_uap_figure"]


def _hwc(x: torch.Tensor) -> np.ndarray:
    return x.detach().clamp(0, 1).permute(1, 2, 0).cpu().numpy()


def save_uap_figure(uap: UAPTransform, frame: TensorDictBase, path: str | os.PathLike, *, title: str = "") -> Path:
    """Write a PNG: for each camera, the clean frame, δ scaled from [−ε, ε] to [0, 1], and clip(s + δ)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(uap.in_keys)
    fig, axes = plt.subplots(len(keys), 3, figsize=(7.5, 2.6 * len(keys)), squeeze=False)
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
            ax.imshow(img, interpolation="nearest")
            ax.set_title(label, fontsize=8)
            ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
