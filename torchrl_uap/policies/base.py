"""What every learned image policy provides, whatever the algorithm."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_uap.policies.encoders import ObservationEncoder
from torchrl_uap.policies.registry import PolicyConfig

__all__ = ["ImagePolicy"]


class ImagePolicy(TensorDictModuleBase):
    """Base of the learned policies: reads ``("pixels", cam)`` and ``"state"``, writes ``"action"``.

    Subclasses build their heads in ``__init__`` and implement :meth:`forward`, the closed-loop
    call (exactly one per control step; stateful policies keep their memory between calls and
    start afresh where the rollout's ``"is_init"`` is set). Shared here: the observation encoder,
    the keys, dataset statistics (:meth:`fit_stats`), :meth:`reset`, the training-sample layout
    (:attr:`window`), batch predictions without rollout state (:meth:`predict`) and a per-episode
    random generator for stochastic policies (:meth:`rollout_generator`).
    """

    algorithm: str = ""
    #: salt mixed into the episode seed for the policy's own sampling (decorrelates it from the env)
    _SEED_SALT = 7919

    def __init__(self, config: PolicyConfig):
        super().__init__()
        self.config = config
        self.image_keys = [("pixels", cam) for cam in config.cameras]
        self.in_keys = [*self.image_keys, "state"]
        self.out_keys = ["action"]
        self.encoder = ObservationEncoder(
            config.cameras,
            backbone=config.encoder,
            crop=config.crop,
            num_kp=config.num_keypoints,
            feature_dim=config.feature_dim,
            state_dim=config.state_dim,
        )
        self._generator: torch.Generator | None = None

    @property
    def window(self) -> int:
        """Consecutive steps of one demo that make a training (and attack) sample.

        1: samples are single frames ``[B]``; ``T > 1``: samples are windows ``[B, T]`` (recurrent
        or sequence models). The training and attack loops read this; nothing else does.
        """
        return 1

    @property
    def observed_steps(self) -> int:
        """How many leading steps of a :attr:`window` the policy conditions on (the rest only carry
        action targets). Attack windows start every ``observed_steps`` frames, so every demo frame
        is seen by the policy once per attack epoch. Default: the whole window."""
        return self.window

    @property
    def resets_every(self) -> int | None:
        """A recurrent policy's cadence: in closed loop it conditions on the frames since its hidden state
        was last zeroed, at each episode start and every ``resets_every`` steps after. ``None`` (default): it
        keeps no state across calls, or conditions on its last :attr:`observed_steps` frames."""
        return None

    @property
    def plans_every(self) -> int:
        """In closed loop the policy turns observations into actions every ``plans_every`` steps from an
        episode's start (an action chunk is executed in between), each time from its last
        :attr:`observed_steps` observations; the others it never reads. Default 1: every step."""
        return 1

    @property
    def window_padding(self) -> tuple[int, int]:
        """Frames by which training and attack windows may reach before an episode's start and past
        its end (edge frames repeated, :func:`~torchrl_uap.data.windows.window_index`). Default none."""
        return (0, 0)

    @property
    def trains_on_images(self) -> bool:
        """Whether the training loss reads the images now. Default always; an algorithm whose first phase
        trains on actions alone (VQ-BeT's action VQ-VAE) says ``False`` there, so a training-time attack on
        the images (:class:`~torchrl_uap.training.AdversarialBatches`) waits for the phase that reads them."""
        return True

    def encode(self, tensordict: TensorDictBase) -> torch.Tensor:
        return self.encoder([tensordict.get(k) for k in self.image_keys], tensordict.get("state"))

    def fit_stats(self, data: TensorDictBase) -> None:
        """Set normalisation statistics from training data (a TensorDict with ``"state"``, ``"action"``)."""
        state = data["state"].float()
        self.encoder.set_state_stats(state.mean(0), state.std(0))

    def on_train_step(self) -> None:
        """Called by the training loop after every optimizer step (e.g. a moving average of weights)."""

    def inference_state_dict(self) -> dict[str, torch.Tensor]:
        """What a checkpoint (:func:`~torchrl_uap.policies.save_policy`) stores: the weights and buffers
        that closed-loop inference and attacks use. Default: the whole ``state_dict``; an algorithm that
        keeps a training-only copy (Diffusion Policy's live weights beside their average) leaves it out."""
        return self.state_dict()

    def load_inference_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Load what :meth:`inference_state_dict` returned (strict: every key, nothing else)."""
        self.load_state_dict(state, strict=True)

    def reset(self) -> None:
        """Forget the rollout state (recurrent memory, queued actions); stateless policies: nothing."""

    @torch.no_grad()
    def predict(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Actions for a batch of independent samples (frames or windows), leaving any rollout
        state untouched — e.g. clean-policy labels for an attack. Stochastic samplers (DP, VQ-BeT)
        draw from :meth:`rollout_generator`, so two calls differ unless its state is restored.

        Stateless policies: :meth:`forward` on the flattened samples. Stateful ones override it.
        """
        flat = tensordict.reshape(-1).select(*self.in_keys).clone(False)
        return self(flat).get("action").reshape(*tensordict.shape, -1)

    def rollout_generator(self, tensordict: TensorDictBase) -> torch.Generator:
        """The generator a stochastic policy samples with in closed loop.

        Re-seeded from ``"episode_seed"`` (written by :class:`~torchrl_uap.transforms.EpisodeSeeds`)
        whenever an episode starts (``"is_init"``), so an evaluation episode is the same every time
        it is run, whatever ran before it.
        """
        if self._generator is None:
            self._generator = torch.Generator().manual_seed(self._SEED_SALT)
        is_init = tensordict.get("is_init", None)
        seed = tensordict.get("episode_seed", None)
        if is_init is not None and seed is not None and bool(is_init.any()):
            self._generator.manual_seed(int(seed.reshape(-1)[0]) * 1_000_003 + self._SEED_SALT)
        return self._generator
