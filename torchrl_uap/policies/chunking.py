"""Closed-loop queues for policies that predict several actions per inference (Diffusion Policy, VQ-BeT)."""

from __future__ import annotations

from collections import deque

import torch
from tensordict import TensorDictBase

__all__ = ["ActionChunking"]


class ActionChunking:
    """Mixin for :class:`~torchrl_uap.policies.ImagePolicy` subclasses with ``config.n_obs``.

    Every call (one per control step) pushes the observation into a queue of the last ``n_obs``
    (filled with copies of the first observation when an episode starts, ``"is_init"``); when the
    action queue is empty, :meth:`predict_chunk` turns the observation window into the next actions
    and they are executed one per call. ``inferences`` counts the predictions made.
    Subclasses implement ``predict_chunk(window [B, n_obs], generator) -> actions [B, n, A]``.
    """

    @property
    def observed_steps(self) -> int:
        """The first ``n_obs`` steps of a window are observed; the later ones carry action targets only."""
        return int(self.config.n_obs)

    @property
    def plans_every(self) -> int:
        """A chunk of ``n_action`` actions per inference: the observation window is read every ``n_action``
        steps."""
        return int(self.config.n_action)

    @property
    def window_padding(self) -> tuple[int, int]:
        """Chi et al.'s ``pad_before`` / ``pad_after``: the first frame ``n_obs − 1`` times (the
        closed-loop queue at an episode start), the last one ``n_action − 1`` times."""
        return (self.config.n_obs - 1, self.config.n_action - 1)

    def _init_queues(self) -> None:
        self._obs: deque | None = None
        self._actions: deque = deque()
        self.inferences = 0

    def reset(self) -> None:
        self._obs, self._actions = None, deque()

    def predict_chunk(self, window: TensorDictBase, generator: torch.Generator) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.ndim > 1:
            raise ValueError(
                f"{self.algorithm}'s closed-loop call takes one observation or a [B] batch of them."
            )
        obs = tensordict.select(*self.in_keys).clone(False)
        is_init = tensordict.get("is_init", None)
        if self._obs is None or (is_init is not None and bool(is_init.any())):
            self._obs = deque([obs] * self.config.n_obs, maxlen=self.config.n_obs)
            self._actions = deque()
        else:
            self._obs.append(obs)
        if not self._actions:
            window = torch.stack(list(self._obs), dim=tensordict.ndim)  # [(B,) n_obs]
            window = window if tensordict.ndim == 1 else window.unsqueeze(0)
            self._actions.extend(self.predict_chunk(window, self.rollout_generator(tensordict)).unbind(1))
            self.inferences += 1
        tensordict.set("action", self._actions.popleft().reshape(*tensordict.shape, -1))
        return tensordict
