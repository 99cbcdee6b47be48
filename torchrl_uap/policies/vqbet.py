"""VQ-BeT (Lee et al., after LeRobot's port): residual-VQ action codes predicted by a causal GPT.

Phase 1 (the first ``vqvae_steps`` optimizer steps): a residual VQ-VAE — MLP encoder, a
:class:`vector_quantize_pytorch.ResidualVQ` with ``num_quantizers`` codebooks of
``codebook_size`` codes, MLP decoder — learns to reconstruct normalised action chunks of
``chunk`` steps. Then it is frozen (codebooks included).

Phase 2: per observation step the GPT reads one token per camera, one for proprio and an action
query token (both cameras, not LeRobot's one); ``n_pred_tokens − 1`` further query tokens ask for
future chunks. At every query token two heads predict the codes of each quantizer (focal loss) and
per-code offsets (the chunk = decoded codes + offset of the drawn codes, L1 loss; paper eq. 6).
In closed loop the policy keeps the last ``n_obs`` observations (the first one repeated at an
episode start), draws codes at ``temperature`` from the query token of the current step and
executes ``n_action`` actions of that chunk before predicting again.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torch import nn

from torchrl_uap.errors import ConfigError
from torchrl_uap.policies.base import ImagePolicy
from torchrl_uap.policies.chunking import ActionChunking
from torchrl_uap.policies.normalize import MinMaxActions
from torchrl_uap.policies.registry import PolicyConfig, register_policy
from torchrl_uap.runtime import float32

__all__ = ["VQBeTConfig", "VQBeTPolicy"]


@dataclass
class VQBeTConfig(PolicyConfig):
    n_obs: int = 3  # LeRobot: 5
    n_pred_tokens: int = 3  # query tokens from the current step on (LeRobot: n_action_pred_token = 3)
    chunk: int = 5  # actions per code (LeRobot: action_chunk_size = 5)
    n_action: int = 5  # actions executed per prediction (<= chunk)
    codebook_size: int = 16  # LeRobot: vqvae_n_embed = 16
    num_quantizers: int = 2  # primary + secondary code
    latent_dim: int = 64  # LeRobot: 256
    vqvae_hidden: int = 128
    vqvae_steps: int = 1000  # phase-1 optimizer steps (LeRobot: 20000)
    commitment_weight: float = 1.0
    gpt_dim: int = 128  # LeRobot: 512
    gpt_layers: int = 4  # LeRobot: 8
    gpt_heads: int = 4  # LeRobot: 8
    dropout: float = 0.1
    temperature: float = 0.1  # code sampling at inference
    primary_weight: float = 5.0
    secondary_weight: float = 0.5
    offset_weight: float = 10000.0  # LeRobot's default (normalised actions)
    focal_gamma: float = 2.0


def _mlp(din: int, hidden: int, dout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(din, hidden), nn.GELU(), nn.Linear(hidden, hidden), nn.GELU(), nn.Linear(hidden, dout)
    )


@register_policy("vqbet", config=VQBeTConfig)
class VQBeTPolicy(ActionChunking, MinMaxActions, ImagePolicy):
    """VQ-BeT with observation and action queues.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> cfg = VQBeTConfig(name="vqbet", cameras=("agentview",), image_size=32, crop=0, feature_dim=8,
        ...                   num_keypoints=4, gpt_dim=16, gpt_layers=1, gpt_heads=2, latent_dim=8,
        ...                   vqvae_hidden=16)
        >>> policy = VQBeTPolicy(cfg).eval()
        >>> step = TensorDict({("pixels", "agentview"): torch.zeros(32, 32, 3, dtype=torch.uint8),
        ...                    "state": torch.zeros(9)}, batch_size=[])
        >>> policy(step)["action"].shape
        torch.Size([7])
        >>> policy.window  # n_obs + n_pred_tokens - 1 query tokens, each with a chunk of 5
        9
    """

    def __init__(self, config: VQBeTConfig):
        super().__init__(config)
        if not 1 <= config.n_action <= config.chunk or config.n_obs < 1 or config.n_pred_tokens < 1:
            raise ConfigError(
                f"vqbet needs n_obs >= 1, n_pred_tokens >= 1 and 1 <= n_action <= chunk, got "
                f"n_obs={config.n_obs}, n_pred_tokens={config.n_pred_tokens}, "
                f"n_action={config.n_action}, chunk={config.chunk}."
            )
        if config.num_quantizers != 2:
            raise ConfigError("vqbet uses a primary and a secondary code: num_quantizers must be 2.")
        from vector_quantize_pytorch import ResidualVQ

        self._init_action_stats()
        a, k, d = config.action_dim, config.codebook_size, config.gpt_dim
        # phase 1: residual VQ-VAE over action chunks
        self.vq_encoder = _mlp(config.chunk * a, config.vqvae_hidden, config.latent_dim)
        self.rvq = ResidualVQ(
            dim=config.latent_dim,
            num_quantizers=config.num_quantizers,
            codebook_size=k,
            kmeans_init=True,
            decay=0.8,
            commitment_weight=config.commitment_weight,
        )
        self.vq_decoder = _mlp(config.latent_dim, config.vqvae_hidden, config.chunk * a)
        self.register_buffer("vq_steps", torch.zeros((), dtype=torch.long))
        # phase 2: tokens → causal GPT → code and offset heads
        feat = config.feature_dim
        self.camera_proj = nn.ModuleList(nn.Linear(feat, d) for _ in config.cameras)
        self.state_proj = nn.Linear(config.state_dim, d)
        self.query = nn.Parameter(torch.randn(1, 1, d) * 0.02)
        self.per_step = len(config.cameras) + 2  # cameras, proprio, query
        self.n_tokens = config.n_obs * self.per_step + config.n_pred_tokens - 1
        self.position = nn.Parameter(torch.zeros(1, self.n_tokens, d))
        layer = nn.TransformerEncoderLayer(
            d, config.gpt_heads, 4 * d, config.dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.gpt = nn.TransformerEncoder(
            layer, config.gpt_layers, norm=nn.LayerNorm(d), enable_nested_tensor=False
        )
        self.register_buffer(
            "causal_mask", nn.Transformer.generate_square_subsequent_mask(self.n_tokens), persistent=False
        )
        self.code_head = nn.Linear(d, config.num_quantizers * k)
        self.offset_head = nn.Linear(d, config.num_quantizers * k * config.chunk * a)
        self._init_queues()

    @property
    def window(self) -> int:
        cfg = self.config
        return cfg.n_obs + cfg.n_pred_tokens - 1 + cfg.chunk - 1

    @property
    def window_padding(self) -> tuple[int, int]:
        # every frame is the current step of some window (LeRobot pads episode edges alike)
        return (self.config.n_obs - 1, self.window - self.config.n_obs)

    @property
    def discretized(self) -> bool:
        """Phase 2: the VQ-VAE has had its ``vqvae_steps`` and is frozen."""
        return int(self.vq_steps) >= self.config.vqvae_steps

    @property
    def trains_on_images(self) -> bool:
        """Phase 1 trains the action VQ-VAE on action chunks alone."""
        return self.discretized

    def train(self, mode: bool = True):
        super().train(mode)
        if self.discretized:  # frozen codebooks: never EMA-updated again
            for m in (self.vq_encoder, self.rvq, self.vq_decoder):
                m.eval()
        return self

    def on_train_step(self) -> None:
        was = self.discretized
        self.vq_steps += 1
        if self.discretized and not was:
            for m in (self.vq_encoder, self.rvq, self.vq_decoder):
                m.requires_grad_(False)
            self.train(self.training)

    # ------------------------------------------------------------------ phase 1: the residual VQ-VAE
    def chunks(self, actions: torch.Tensor) -> torch.Tensor:
        """Normalised sliding chunks ``[B, n_chunks, chunk · A]`` of action windows ``[B, T, A]``."""
        c = self.config.chunk
        return self.normalize(actions).unfold(1, c, 1).transpose(-1, -2).flatten(-2)

    def quantize(self, chunks: torch.Tensor):
        """``(reconstruction, codes [..., 2], commitment loss)`` of flattened normalised chunks."""
        lead = chunks.shape[:-1]
        # float32 under bf16 autocast too: the codebook's distances and EMA sums, and the codes training
        # targets must be the ones evaluation decodes (vector-quantize-pytorch turns off CUDA's autocast only)
        region, (chunks,) = float32(chunks)
        with region:
            z = self.vq_encoder(chunks.reshape(-1, 1, chunks.shape[-1]))
            zq, codes, commit = self.rvq(z)
            return self.vq_decoder(zq).reshape(*lead, -1), codes.reshape(*lead, -1), commit.sum()

    def decode_codes(self, codes: torch.Tensor) -> torch.Tensor:
        """Normalised chunks ``[..., chunk · A]`` from codes ``[..., 2]`` (the frozen decoder)."""
        lead = codes.shape[:-1]
        region, _ = float32(codes)
        with region:
            zq = self.rvq.get_output_from_indices(codes.reshape(-1, 1, codes.shape[-1]))
            return self.vq_decoder(zq).reshape(*lead, -1)

    # ------------------------------------------------------------------ phase 2: GPT over tokens
    def heads(self, obs: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """Code logits ``[B, Q, 2, K]`` and offsets ``[B, Q, 2, K, chunk · A]`` at the ``Q`` query tokens
        of observation windows ``[B, n_obs]``."""
        cfg = self.config
        b, n = obs.shape
        flat = obs.reshape(-1)
        *cams, state = self.encoder.parts([flat.get(k) for k in self.image_keys], flat.get("state"))
        tokens = [proj(f) for proj, f in zip(self.camera_proj, cams)] + [self.state_proj(state)]
        per_step = torch.stack(
            [*tokens, self.query.reshape(1, -1).expand(b * n, -1)], 1
        )  # [b·n, per_step, d]
        seq = per_step.reshape(b, n * self.per_step, -1)
        seq = torch.cat([seq, self.query.expand(b, cfg.n_pred_tokens - 1, -1)], 1) + self.position
        out = self.gpt(seq, mask=self.causal_mask, is_causal=True)
        query_at = [i * self.per_step + self.per_step - 1 for i in range(n)]
        query_at += list(range(n * self.per_step, self.n_tokens))
        h = out[:, query_at]  # [b, Q, d]
        k = cfg.codebook_size
        logits = self.code_head(h).unflatten(-1, (cfg.num_quantizers, k))
        offsets = self.offset_head(h).unflatten(-1, (cfg.num_quantizers, k, -1))
        return logits, offsets

    def draw(self, logits: torch.Tensor, offsets: torch.Tensor, generator: torch.Generator | None = None):
        """Codes drawn at ``temperature`` and the normalised chunks they give (decoded + summed offsets)."""
        probs = (logits / self.config.temperature).softmax(-1)
        flat = probs.reshape(-1, probs.shape[-1])
        codes = (
            torch.multinomial(flat.cpu(), 1, generator=generator).to(logits.device).reshape(probs.shape[:-1])
        )
        picked = offsets.gather(
            -2, codes[..., None, None].expand(*codes.shape, 1, offsets.shape[-1])
        ).squeeze(-2)
        with torch.no_grad():
            decoded = self.decode_codes(codes)
        return codes, decoded + picked.sum(-2)

    @torch.no_grad()
    def codebook_usage(self, actions: torch.Tensor) -> dict:
        """Distinct codes per quantizer and distinct (primary, secondary) pairs over action windows."""
        _, codes, _ = self.quantize(
            self.chunks(actions).reshape(-1, self.config.chunk * self.config.action_dim)
        )
        return {
            "primary_codes": int(codes[:, 0].unique().numel()),
            "secondary_codes": int(codes[:, 1].unique().numel()),
            "code_pairs": int(codes.unique(dim=0).shape[0]),
        }

    @torch.no_grad()
    def predict(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Actions ``[B, window, A]`` for windows ``[B, window]``, as labels of the training loss (query ``i``
        is scored on steps ``i`` to ``i + chunk − 1``): the whole chunk of the query the policy executes in
        closed loop (the current step's, ``n_obs − 1``) in its place, the first action of each earlier query
        before it and the last action of each later query after it — so the executed chunk is labelled with
        itself, not with the overlapping predictions of earlier queries."""
        cfg = self.config
        logits, offsets = self.heads(tensordict[:, : cfg.n_obs])
        _, chunks = self.draw(logits, offsets, self.rollout_generator(tensordict))
        chunks = self.unnormalize(chunks.unflatten(-1, (cfg.chunk, -1)))  # [B, Q, chunk, A]
        now = cfg.n_obs - 1
        return torch.cat([chunks[:, :now, 0], chunks[:, now], chunks[:, now + 1 :, -1]], 1)

    def predict_chunk(self, window: TensorDictBase, generator: torch.Generator) -> torch.Tensor:
        """The first ``n_action`` actions of the current step's chunk."""
        logits, offsets = self.heads(window)
        _, chunks = self.draw(logits, offsets, generator)
        chunk = self.unnormalize(chunks[:, self.config.n_obs - 1].unflatten(-1, (self.config.chunk, -1)))
        return chunk[:, : self.config.n_action]
