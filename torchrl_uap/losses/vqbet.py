"""The VQ-BeT loss: phase 1 trains the residual VQ-VAE, phase 2 the code focal loss + offset L1 (eq. 6)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import dispatch

from torchrl_uap.losses.common import PolicyLoss
from torchrl_uap.policies.registry import register_loss
from torchrl_uap.runtime import float32

__all__ = ["VQBeTLoss", "focal_loss"]


def focal_loss(logits: torch.Tensor, target: torch.Tensor, gamma: float = 2.0) -> torch.Tensor:
    """Softmax focal loss ``−(1 − p_y)^γ log p_y``, averaged (γ = 0: cross-entropy); in float32 under bf16
    autocast too, where ``1 − p_y`` would round to 0 for ``p_y`` above ~0.998."""
    region, (logits,) = float32(logits)
    with region:
        logp = logits.log_softmax(-1).gather(-1, target[..., None]).squeeze(-1)
        return (-((1 - logp.exp()) ** gamma) * logp).mean()


@register_loss("vqbet")
class VQBeTLoss(PolicyLoss):
    """Phase 1 (``not policy.discretized``): ``loss_vqvae`` = L1 reconstruction of the normalised action
    chunks + the residual VQ's commitment loss. Phase 2: ``loss_code`` = ``primary_weight`` · focal(primary)
    + ``secondary_weight`` · focal(secondary) against the frozen VQ-VAE's codes of the demonstrated
    chunks, and ``loss_offset`` = ``offset_weight`` · L1 between the demonstrated chunk and the one made
    of the drawn codes plus their offsets. The attack maximises the phase-2 sum.

    Metrics (detached): ``primary_codes`` / ``secondary_codes`` — distinct codes in the batch (a
    collapsed codebook shows as 1), and in phase 2 ``primary_accuracy`` of the code head's argmax.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_uap.policies import make_policy
        >>> policy = make_policy("vqbet", cameras=("agentview",), image_size=32, crop=0, feature_dim=8,
        ...                      num_keypoints=4, gpt_dim=16, gpt_layers=1, gpt_heads=2, latent_dim=8,
        ...                      vqvae_hidden=16, vqvae_steps=0)
        >>> td = TensorDict({("pixels", "agentview"): torch.rand(2, 9, 3, 32, 32),
        ...                  "state": torch.zeros(2, 9, 9), "action": torch.zeros(2, 9, 7)}, [2, 9])
        >>> sorted(k for k in VQBeTLoss(policy)(td).keys() if k.startswith("loss_"))
        ['loss_code', 'loss_offset']
    """

    out_keys = ["loss_vqvae", "loss_code", "loss_offset"]

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        policy = self.actor_network
        cfg = policy.config
        if tensordict.ndim != 2 or tensordict.shape[1] != policy.window:
            raise ValueError(
                f"vqbet's loss takes windows [B, {policy.window}], got {tuple(tensordict.shape)}."
            )
        chunks = policy.chunks(tensordict.get(self.tensor_keys.action))  # [B, Q, chunk·A]
        if not policy.discretized:
            recon, codes, commit = policy.quantize(chunks)
            out = {"loss_vqvae": F.l1_loss(recon, chunks) + commit}
        else:
            logits, offsets = policy.heads(tensordict[:, : cfg.n_obs])
            with torch.no_grad():
                _, codes, _ = policy.quantize(chunks)
            code = cfg.primary_weight * focal_loss(
                logits[..., 0, :], codes[..., 0], cfg.focal_gamma
            ) + cfg.secondary_weight * focal_loss(logits[..., 1, :], codes[..., 1], cfg.focal_gamma)
            _, predicted = policy.draw(logits, offsets)
            out = {
                "loss_code": code,
                "loss_offset": cfg.offset_weight * F.l1_loss(predicted, chunks),
                "primary_accuracy": (logits[..., 0, :].argmax(-1) == codes[..., 0]).float().mean().detach(),
            }
        out["primary_codes"] = torch.tensor(float(codes[..., 0].unique().numel()))
        out["secondary_codes"] = torch.tensor(float(codes[..., 1].unique().numel()))
        return TensorDict(out)
