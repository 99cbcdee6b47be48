"""LSTM-GMM (robomimic BC-RNN-GMM): observation encoder → 2-layer LSTM → 5-mode Gaussian mixture.

Training sees windows of ``seq_length`` consecutive steps, the LSTM starting from zeros at the
start of each window (paper eq. 3: NLL of the expert action sequence). In closed loop the
policy is called once per control step, keeps its hidden state between calls, and zeroes it at
the start of an episode and every ``seq_length`` steps after — robomimic's rollout cadence,
matching what the network saw in training. Evaluation is low-noise, as robomimic: a mode is
drawn from the mixture weights and its mean is perturbed by ``eval_std`` only.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torch import distributions as D
from torch import nn

from torchrl_uap.policies.base import ImagePolicy
from torchrl_uap.policies.registry import PolicyConfig, register_policy
from torchrl_uap.runtime import float32

__all__ = ["LSTMGMMConfig", "LSTMGMMPolicy"]


@dataclass
class LSTMGMMConfig(PolicyConfig):
    rnn_hidden: int = 400  # robomimic image configs: 1000
    rnn_layers: int = 2
    seq_length: int = 10  # training window and rollout reset cadence (robomimic rnn horizon)
    num_modes: int = 5
    min_std: float = 1e-4  # added to the softplus std
    eval_std: float = 1e-4  # low-noise evaluation: std of the sampled mode
    eval_sample_mode: bool = True  # False: always the most likely mode (deterministic)
    # true: a training (and attack) window starts at every step of a demo, its last step repeated past the
    # end (robomimic's pad_seq_length), so a demo's last steps are trained on at every place of a window;
    # null (false): windows inside the demo only, which see its last steps late in a window, and rarely
    pad_windows: bool | None = None


@register_policy("lstm_gmm", config=LSTMGMMConfig)
class LSTMGMMPolicy(ImagePolicy):
    """Recurrent Gaussian-mixture policy.

    :meth:`distribution` gives the mixture over a batch of windows ``[B, T]`` (training, attack);
    :meth:`forward` is the stateful closed-loop call on ``[]`` or ``[B]`` observations.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> cfg = LSTMGMMConfig(name="lstm_gmm", cameras=("agentview",), image_size=32, crop=0,
        ...                     feature_dim=8, num_keypoints=4, rnn_hidden=16)
        >>> policy = LSTMGMMPolicy(cfg).eval()
        >>> step = TensorDict({("pixels", "agentview"): torch.zeros(32, 32, 3, dtype=torch.uint8),
        ...                    "state": torch.zeros(9)}, batch_size=[])
        >>> policy(step)["action"].shape
        torch.Size([7])
        >>> windows = TensorDict({("pixels", "agentview"): torch.rand(2, 10, 3, 32, 32),
        ...                       "state": torch.zeros(2, 10, 9)}, batch_size=[2, 10])
        >>> policy.distribution(windows).batch_shape
        torch.Size([2, 10])
    """

    def __init__(self, config: LSTMGMMConfig):
        super().__init__(config)
        if config.seq_length < 1 or config.num_modes < 1 or config.min_std <= 0:
            from torchrl_uap.errors import ConfigError

            raise ConfigError("lstm_gmm needs seq_length >= 1, num_modes >= 1 and min_std > 0.")
        self.rnn = nn.LSTM(
            self.encoder.out_dim, config.rnn_hidden, num_layers=config.rnn_layers, batch_first=True
        )
        k, a = config.num_modes, config.action_dim
        self.head = nn.Linear(config.rnn_hidden, k * (2 * a + 1))
        self._state: tuple[torch.Tensor, torch.Tensor] | None = None
        self._steps: torch.Tensor | None = None  # control steps since the episode started, per env
        self.resets: list[int] = []  # steps (of the current episode, env 0) at which memory was zeroed

    @property
    def window(self) -> int:
        return int(self.config.seq_length)

    @property
    def resets_every(self) -> int:
        return int(self.config.seq_length)  # the rollout's hidden-state zeroing (:meth:`_memory`)

    @property
    def window_padding(self) -> tuple[int, int]:
        """``(0, seq_length − 1)`` with ``pad_windows`` (robomimic's padded sequences), else none."""
        return (0, int(self.config.seq_length) - 1) if self.config.pad_windows else (0, 0)

    # ------------------------------------------------------------------ mixture
    def _mixture_params(self, out: torch.Tensor):
        k, a = self.config.num_modes, self.config.action_dim
        region, (out,) = float32(out)  # under bf16 autocast, means and scales in bf16 would floor the NLL
        with region:
            raw = self.head(out)
        means = torch.tanh(raw[..., : k * a].unflatten(-1, (k, a)))
        stds = F.softplus(raw[..., k * a : 2 * k * a].unflatten(-1, (k, a))) + self.config.min_std
        logits = raw[..., 2 * k * a :]
        return means, stds, logits

    @staticmethod
    def _mixture(means, stds, logits) -> D.MixtureSameFamily:
        return D.MixtureSameFamily(D.Categorical(logits=logits), D.Independent(D.Normal(means, stds), 1))

    def _features(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Encoder features ``[*batch, F]`` for a TensorDict of any batch shape."""
        flat = tensordict.reshape(-1)
        return self.encode(flat).reshape(*tensordict.shape, -1)

    def distribution(self, tensordict: TensorDictBase) -> D.MixtureSameFamily:
        """The action mixture over windows ``[B, T]``, LSTM started from zeros at ``t = 0``.

        Always the learned stds (also in eval mode): this is the likelihood the loss and the
        attack use. Low-noise sampling applies to closed-loop actions only.
        """
        if tensordict.ndim != 2:
            raise ValueError(
                f"distribution() takes windows [B, T], got batch shape {tuple(tensordict.shape)}."
            )
        out, _ = self._recur(self._features(tensordict))
        return self._mixture(*self._mixture_params(out))

    def _recur(self, feats: torch.Tensor, state=None):
        """The LSTM over ``feats``. Evaluated (closed loop, an attack's gradient through the policy), it takes
        the native kernel, which computes the same function: cuDNN's LSTM has no backward in eval mode, and on
        the CPU oneDNN's is slower for one env's steps and for a gradient that reaches the inputs alone
        (``benchmarks/bench_lstm_kernels.py``); training keeps the fused kernels."""
        if self.training:
            return self.rnn(feats, state)
        if feats.is_cuda:
            if not torch.is_grad_enabled():
                return self.rnn(feats, state)
            cudnn = torch.backends.cudnn
            with cudnn.flags(enabled=False, benchmark=cudnn.benchmark, deterministic=cudnn.deterministic):
                return self.rnn(feats, state)
        before = torch._C._get_mkldnn_enabled()  # the one flag (the process's: one policy call at a time)
        torch._C._set_mkldnn_enabled(False)
        try:
            return self.rnn(feats, state)
        finally:
            torch._C._set_mkldnn_enabled(before)

    @staticmethod
    def most_likely_mean(dist: D.MixtureSameFamily) -> torch.Tensor:
        """Mean of the highest-weight component, per batch element."""
        means = dist.component_distribution.mean
        best = dist.mixture_distribution.logits.argmax(-1)
        return means.gather(-2, best[..., None, None].expand(*means.shape[:-2], 1, means.shape[-1])).squeeze(
            -2
        )

    @torch.no_grad()
    def predict(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Mean of the most likely mode, per step of windows ``[B, T]`` (frames: windows of 1)."""
        td = tensordict if tensordict.ndim == 2 else tensordict.reshape(-1, 1)
        return self.most_likely_mean(self.distribution(td)).reshape(*tensordict.shape, -1)

    # ------------------------------------------------------------------ closed loop
    def reset(self) -> None:
        self._state, self._steps = None, None
        self.resets = []

    def _memory(self, n: int, is_init: torch.Tensor | None, like: torch.Tensor):
        """Hidden state for ``n`` envs after the episode-start and every-``seq_length`` resets."""
        layers, hidden = self.config.rnn_layers, self.config.rnn_hidden
        if self._state is None or self._state[0].shape[1] != n:
            self._state = (like.new_zeros(layers, n, hidden), like.new_zeros(layers, n, hidden))
            self._steps = torch.zeros(n, dtype=torch.long)
        if is_init is not None:
            self._steps = torch.where(is_init.reshape(n).cpu(), 0, self._steps)
        zero = self._steps % self.config.seq_length == 0
        if bool(zero[0]):
            self.resets.append(int(self._steps[0]))
        if bool(zero.any()):
            keep = (~zero).to(like.dtype).to(like.device)[None, :, None]
            self._state = (self._state[0] * keep, self._state[1] * keep)
        return self._state

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        shape = tensordict.shape
        feats = self.encode(tensordict).reshape(-1, 1, self.encoder.out_dim)
        n = feats.shape[0]
        is_init = tensordict.get("is_init", None)
        state = self._memory(n, is_init, feats)
        out, (h, c) = self._recur(feats, state)
        self._state = (h.detach(), c.detach())
        self._steps = self._steps + 1
        means, stds, logits = self._mixture_params(out[:, 0])
        if self.training:
            action = self._mixture(means, stds, logits).sample()
        else:
            gen = self.rollout_generator(tensordict)
            if self.config.eval_sample_mode:
                mode = torch.multinomial(logits.softmax(-1).cpu(), 1, generator=gen).to(means.device)
            else:
                mode = logits.argmax(-1, keepdim=True)
            mean = means.gather(-2, mode[..., None].expand(n, 1, means.shape[-1])).squeeze(-2)
            noise = torch.randn(mean.shape, generator=gen).to(mean.device)
            action = mean + self.config.eval_std * noise
        tensordict.set("action", action.reshape(*shape, -1))
        return tensordict
