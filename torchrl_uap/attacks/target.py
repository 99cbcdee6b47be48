"""The attack target: everything the attacks need to know about a policy, so that any policy can be attacked.

An :class:`AttackTarget` holds a closed-loop policy (a TensorDict module writing ``"action"``), the loss
whose rise Algorithm 1 maximises (a TorchRL ``LossModule`` returning ``loss_*`` entries on a batch with the
demonstrated ``"action"``), the camera keys it reads, the image format it expects, its training-window
layout, how it starts an episode and how to ask it for actions without touching its rollout state. The
defaults make a plain ``tensordict.nn.TensorDictModule`` over ``("pixels", <camera>)`` keys work; this
project's policies (:class:`~torchrl_uap.policies.ImagePolicy`) describe themselves (:meth:`AttackTarget.of`).

Images reach the target as the environment and the perturbations give them — uint8 HWC from the env and the
demonstrations, float CHW in [0, 1] once a perturbation was added — and :class:`ImageFormat` turns them into
what the target reads (float CHW or HWC, scaled, normalised), differentiably, so δ always lives in [0, 1]
pixel space.

>>> import torch
>>> from tensordict import TensorDict
>>> from tensordict.nn import TensorDictModule
>>> from torchrl.objectives import BCLoss
>>> from torchrl_uap.attacks import AttackTarget
>>> net = torch.nn.Sequential(torch.nn.Flatten(-3), torch.nn.LazyLinear(7))
>>> actor = TensorDictModule(net, in_keys=[("pixels", "agentview")], out_keys=["action"])
>>> target = AttackTarget(actor, BCLoss(actor, loss_function="l2"))
>>> target.image_keys
(('pixels', 'agentview'),)
>>> obs = TensorDict({("pixels", "agentview"): torch.zeros(1, 8, 8, 3, dtype=torch.uint8)}, [1])
>>> target.actor(obs)["action"].shape       # uint8 HWC in, float CHW to the network
torch.Size([1, 7])
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.objectives import LossModule

from torchrl_uap.errors import ConfigError
from torchrl_uap.policies.encoders import to_float_chw
from torchrl_uap.runtime import evaluation_mode

__all__ = ["AttackTarget", "ImageFormat"]


@dataclasses.dataclass(frozen=True)
class ImageFormat:
    """How a policy reads its images: ``layout`` ``"chw"`` (``[..., 3, H, W]``) or ``"hwc"``, float values in
    ``[0, scale]`` (1 or 255), then ``(x - mean) / std`` per channel when ``mean``/``std`` are given (e.g.
    ImageNet's). :meth:`__call__` accepts uint8 HWC or float CHW in [0, 1] and is differentiable.

    >>> import torch
    >>> fmt = ImageFormat(layout="hwc", scale=255.0)
    >>> fmt(torch.ones(2, 3, 4, 4)).shape, float(fmt(torch.ones(2, 3, 4, 4)).max())
    (torch.Size([2, 4, 4, 3]), 255.0)
    """

    layout: str = "chw"
    scale: float = 1.0
    mean: tuple[float, ...] | None = None
    std: tuple[float, ...] | None = None

    def __post_init__(self):
        if self.layout not in ("chw", "hwc"):
            raise ConfigError(f"ImageFormat(layout={self.layout!r}): use 'chw' ([..., 3, H, W]) or 'hwc'.")
        if (self.mean is None) != (self.std is None):
            raise ConfigError("ImageFormat needs both mean and std, or neither.")

    def __call__(self, img: torch.Tensor) -> torch.Tensor:
        if img.dtype == torch.uint8:  # the env's and the demonstrations' layout
            img = img.movedim(-1, -3).float().div(255.0)
        if self.scale != 1.0:
            img = img * self.scale
        if self.mean is not None:  # in the units of ``scale``
            mean = torch.as_tensor(self.mean, dtype=img.dtype, device=img.device).reshape(-1, 1, 1)
            std = torch.as_tensor(self.std, dtype=img.dtype, device=img.device).reshape(-1, 1, 1)
            img = (img - mean) / std
        return img.movedim(-3, -1) if self.layout == "hwc" else img


def _format(tensordict: TensorDictBase, keys: Sequence, fmt: ImageFormat | None) -> TensorDictBase:
    if fmt is None:
        return tensordict
    out = tensordict.copy()  # the caller's images stay as they were (the collector keeps them)
    for key in keys:
        if key in tensordict.keys(True, True):
            out.set(key, fmt(tensordict.get(key)))
    return out


class _Actor(TensorDictModuleBase):
    """The target's policy as the collectors call it: images formatted, ``reset`` at every episode start."""

    def __init__(self, target: AttackTarget):
        super().__init__()
        self.module = target.policy if isinstance(target.policy, torch.nn.Module) else None
        self._target = target
        self.in_keys = list(getattr(target.policy, "in_keys", target.image_keys))
        self.out_keys = list(getattr(target.policy, "out_keys", ["action"]))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        t = self._target
        if t.reset is not None:
            is_init = tensordict.get("is_init", None)
            if is_init is not None and bool(is_init.any()):
                t.reset()
        out = t.policy(_format(tensordict, t.image_keys, t.image_format))
        if out.get("action", None) is None:
            raise ConfigError(
                f"the policy {t.name!r} wrote no 'action' (it wrote {sorted(map(str, out.keys()))}): "
                "give it out_keys=['action']."
            )
        # everything it writes (the action, a recurrent module's next state, ...), the images left as they
        # came
        tensordict.update(out.select(*self.out_keys, strict=False))
        return tensordict


class _Loss(LossModule):
    """The target's loss on formatted images: what Algorithm 1 differentiates."""

    def __init__(self, target: AttackTarget):
        super().__init__()
        self.loss = target.loss
        self._target = target

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        t = self._target
        out = self.loss(_format(tensordict, t.image_keys, t.image_format))
        if not isinstance(out, TensorDictBase) or not any(str(k).startswith("loss_") for k in out.keys()):
            got = list(out.keys()) if isinstance(out, TensorDictBase) else type(out).__name__
            raise ConfigError(
                f"the target's loss returned {got}, not a TensorDict with 'loss_*' entries: give a "
                "TorchRL LossModule (e.g. torchrl.objectives.BCLoss(actor))."
            )
        return out


class _Defended(TensorDictModuleBase):
    """A purification in front of a target's actor (as the collectors call it): the images the actor sees are
    purified; everything it writes comes back, the images left as they came."""

    def __init__(self, defence, actor):
        super().__init__()
        self.defence, self.actor = defence, actor
        self.in_keys, self.out_keys = list(actor.in_keys), list(actor.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        is_init = tensordict.get("is_init", None)
        start = getattr(self.defence, "start_episode", None)
        if start is not None and is_init is not None and bool(is_init.any()):  # a randomised defence: redrawn
            seed = tensordict.get("episode_seed", None)  # from the episode's seed, as in an env
            start(int(seed.reshape(-1)[0]) if seed is not None else None)
        out = self.actor(self.defence.purify(tensordict))
        tensordict.update(out.select(*self.out_keys, strict=False))
        return tensordict


class _DefendedLoss(LossModule):
    """A target's loss on purified images (BPDA or the defence's own gradient): what an adaptive attacker
    differentiates."""

    def __init__(self, defence, loss, image_keys=(), observed: int | None = None):
        super().__init__()
        self.defence, self.loss = defence, loss
        self.image_keys, self.observed = tuple(image_keys), observed

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.loss(_purified(self.defence, tensordict, self.image_keys, self.observed))


def _purified(defence, tensordict: TensorDictBase, image_keys, observed: int | None) -> TensorDictBase:
    """``defence.purify`` of what the policy reads: of windows ``[B, T]`` only their first ``observed`` steps
    (Diffusion Policy conditions on 2 of its 16), the later ones' images only brought to float CHW as a
    purification leaves them (nothing reads them, so their purification would be work without effect)."""
    if observed is None or tensordict.batch_dims != 2 or observed >= tensordict.shape[1]:
        return defence.purify(tensordict)
    tail = tensordict[:, observed:].copy()
    for key in image_keys:
        if key in tail.keys(True, True):
            tail.set(key, to_float_chw(tail.get(key)))
    return torch.cat([defence.purify(tensordict[:, :observed]), tail], 1)


@dataclasses.dataclass
class AttackTarget:
    """A policy to attack and what the attacks need to know about it.

    Args:
        policy: the closed-loop policy, called once per control step on the env's TensorDict and writing
            ``"action"`` (any ``TensorDictModuleBase``; a recurrent one starts afresh where ``"is_init"`` is
            set, or through ``reset``).
        loss: its training loss (a TorchRL ``LossModule`` whose output has ``loss_*`` entries) on a batch
            with the demonstrated ``"action"``; the UAP maximises it.
        image_keys: the camera keys the policy reads; default: its ``in_keys`` under ``"pixels"``.
        image_size: the side of the square images it reads (the env renders that); default: the env's own.
        image_format: how it reads images (:class:`ImageFormat`); default: float CHW in [0, 1]. ``None``
            passes the images as they come (uint8 HWC, or float CHW once perturbed: for policies that take
            both).
        window: consecutive steps of a demonstration in one training sample (1: single frames).
        observed_steps: the leading steps of a window the policy conditions on (default: the whole window).
        window_padding: frames a window may reach before an episode's start and past its end.
        resets_every: a recurrent policy's hidden-state cadence: it conditions on the frames since its state
            was last zeroed, at each episode start and every ``resets_every`` steps (BC-RNN: its sequence
            length); ``None``: no state, or a history of ``observed_steps`` frames. Online attacks build
            their windows by it.
        plans_every: the policy reads its observations every ``plans_every`` steps from an episode's start
            (its last ``observed_steps`` of them; an action chunk is executed in between: Diffusion Policy's
            and VQ-BeT's ``n_action``); online attacks attack only the observations it reads. Default 1.
        reset: called at every episode start (default: the policy's own ``reset()``, if it has one).
        predict: actions for a batch of independent samples without touching rollout state (the clean labels
            of ``attack.labels=policy``); default: the policy on the flattened samples, in evaluation mode.
        generator: the policy's own random generator, if it samples (its state is saved with a resumable
            attack).
        name: how results name it.
    """

    policy: Callable[[TensorDictBase], TensorDictBase]
    loss: LossModule | None = None
    image_keys: Sequence | None = None
    image_size: int | None = None
    image_format: ImageFormat | None = dataclasses.field(default_factory=ImageFormat)
    window: int = 1
    observed_steps: int | None = None
    window_padding: tuple[int, int] = (0, 0)
    resets_every: int | None = None
    plans_every: int = 1
    reset: Callable[[], None] | None = None
    predict: Callable[[TensorDictBase], torch.Tensor] | None = None
    generator: torch.Generator | None = None
    name: str = "policy"

    def __post_init__(self):
        if not callable(self.policy):
            raise ConfigError(
                f"AttackTarget(policy=...) must be a TensorDict module, got {type(self.policy).__name__}."
            )
        if self.image_keys is None:
            keys = [
                k for k in getattr(self.policy, "in_keys", []) if isinstance(k, tuple) and k[0] == "pixels"
            ]
            if not keys:
                raise ConfigError(
                    "the policy reads no ('pixels', <camera>) key: give AttackTarget(image_keys=[...]) "
                    "with the camera keys the perturbation goes on."
                )
            self.image_keys = keys
        self.image_keys = tuple(k if isinstance(k, str) else tuple(k) for k in self.image_keys)
        bad = [k for k in self.image_keys if not (isinstance(k, tuple) and len(k) == 2 and k[0] == "pixels")]
        if bad:
            raise ConfigError(f"image keys {bad} are not ('pixels', <camera>) keys of RobosuiteEnv.")
        if self.reset is None and callable(getattr(self.policy, "reset", None)):
            self.reset = self.policy.reset
        self.window_padding = tuple(int(p) for p in self.window_padding)
        if self.observed_steps is None:
            self.observed_steps = self.window
        if int(self.plans_every) < 1:
            raise ConfigError(
                f"AttackTarget(plans_every={self.plans_every}): the policy reads its observations every "
                "plans_every >= 1 steps (1: at every step)."
            )
        self.plans_every = int(self.plans_every)
        if self.resets_every is not None and (int(self.resets_every) < 1 or int(self.window) < 2):
            raise ConfigError(
                f"AttackTarget(resets_every={self.resets_every}, window={self.window}): a recurrent policy's "
                "reset cadence must be >= 1 step and its loss must take windows (window > 1); None for a "
                "policy without hidden state."
            )

    @classmethod
    def of(cls, policy, loss: LossModule | None = None, **fields) -> AttackTarget:
        """``policy`` as a target: itself if it is one; a :class:`~torchrl_uap.policies.ImagePolicy` with its
        own layout and (unless ``loss`` is given) its registered loss; any other module with ``loss`` and
        ``fields``."""
        from torchrl_uap.policies.base import ImagePolicy

        if isinstance(policy, AttackTarget):
            return policy
        if isinstance(policy, ImagePolicy):
            from torchrl_uap.policies import make_loss

            return cls(
                policy,
                loss if loss is not None else make_loss(policy),
                image_keys=policy.image_keys,
                image_size=policy.config.image_size,
                image_format=None,
                window=policy.window,
                observed_steps=policy.observed_steps,
                window_padding=policy.window_padding,
                resets_every=policy.resets_every,
                plans_every=policy.plans_every,
                reset=None,
                predict=policy.predict,
                generator=policy.rollout_generator(TensorDict({}, [])),
                name=policy.config.name,
                **fields,
            )
        return cls(policy, loss, **fields)

    def defended(self, defence) -> AttackTarget:
        """This policy behind a test-time defence (a :class:`~torchrl_uap.transforms.purify.Purification`, or
        anything with ``purify(tensordict)``): its actor, its loss and its clean labels all see purified
        images, so the managed attack of the result is the adaptive one (crafted through the defence).

        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl.objectives import BCLoss
        >>> from torchrl_uap.transforms.purify import BitDepthPurification
        >>> actor = TensorDictModule(torch.nn.Sequential(torch.nn.Flatten(-3), torch.nn.LazyLinear(7)),
        ...                          in_keys=[("pixels", "agentview")], out_keys=["action"])
        >>> target = AttackTarget(actor, BCLoss(actor, loss_function="l2"), name="mine")
        >>> defended = target.defended(BitDepthPurification([("pixels", "agentview")], bits=3))
        >>> defended.name, defended.image_keys
        ('mine+3-bit', (('pixels', 'agentview'),))
        """
        missing = [k for k in self.image_keys if k not in getattr(defence, "in_keys", self.image_keys)]
        if missing:
            raise ConfigError(
                f"the defence purifies {list(defence.in_keys)}, not the policy's cameras {missing}: "
                "give it in_keys=target.image_keys."
            )
        inner = self.actor
        describe = getattr(defence, "describe", None)
        return AttackTarget(
            _Defended(defence, inner),
            _DefendedLoss(defence, self.loss_module, self.image_keys, self.observed_steps),
            image_keys=self.image_keys,
            image_size=self.image_size,
            image_format=None,
            window=self.window,
            observed_steps=self.observed_steps,
            window_padding=self.window_padding,
            resets_every=self.resets_every,
            plans_every=self.plans_every,
            reset=None,
            # windows need the policy's own predict (no per-frame stand-in: the labels check sees it missing)
            predict=None
            if self.predict is None and self.window > 1
            else (
                lambda batch: self.predict_actions(
                    _purified(defence, batch, self.image_keys, self.observed_steps)
                )
            ),
            generator=self.generator,
            # its settings in its name: results of another quality / kernel / seed are other results
            name=f"{self.name}+{describe().replace(' ', '_') if callable(describe) else 'defence'}",
        )

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(k[1] for k in self.image_keys)

    @property
    def actor(self) -> TensorDictModuleBase:
        """The policy as the collectors run it (images formatted, ``reset`` at each episode start)."""
        from torchrl_uap.policies.base import ImagePolicy

        if isinstance(self.policy, ImagePolicy) and self.image_format is None and self.reset is None:
            return (
                self.policy
            )  # its own layout and its own episode starts: nothing in between (this project's)
        return _Actor(self)

    @property
    def loss_module(self) -> LossModule:
        """The loss on formatted images, checked to return ``loss_*`` entries."""
        if self.loss is None:
            raise ConfigError(
                f"the attack target {self.name!r} has no loss: give AttackTarget(policy, loss=...) "
                "(e.g. torchrl.objectives.BCLoss(actor))."
            )
        return _Loss(self)

    @property
    def module(self) -> torch.nn.Module | None:
        return self.policy if isinstance(self.policy, torch.nn.Module) else None

    def start_episode(self, tensordict: TensorDictBase) -> None:
        """An episode starts (``tensordict``: its reset, with ``"is_init"`` and ``"episode_seed"``): re-seed
        now what the policy re-seeds at its first action — a sampler's rollout generator, a randomised
        defence's draws (here the attacker's own copy) — so that an online attack's labels and EOT draws in
        the episode depend on its seed only. Re-seeding again at the policy's first action gives the same
        state."""
        policy = self.policy
        while isinstance(policy, (_Defended, _Actor)):
            if isinstance(policy, _Defended):
                start = getattr(policy.defence, "start_episode", None)
                seed = tensordict.get("episode_seed", None)
                if start is not None:
                    start(int(seed.reshape(-1)[0]) if seed is not None else None)
                policy = policy.actor
            else:
                policy = policy._target.policy
        reseed = getattr(policy, "rollout_generator", None)
        if reseed is not None:
            reseed(tensordict)

    @torch.no_grad()
    def predict_actions(self, batch: TensorDictBase) -> torch.Tensor:
        """The clean policy's actions on ``batch`` (frames ``[B]`` or windows ``[B, T]``), in evaluation
        mode."""
        with evaluation_mode(self.module):
            if self.predict is not None:
                return self.predict(_format(batch, self.image_keys, self.image_format))
            flat = _format(batch.reshape(-1).clone(False), self.image_keys, self.image_format)
            return self.policy(flat).get("action").reshape(*batch.shape, -1)

    def check(self, example: TensorDictBase, action_dim: int) -> None:
        """One-line errors for a target that cannot work on ``example`` (one env observation) before anything
        expensive: keys it reads that the env does not give, an action of the wrong shape, a loss without
        ``loss_*`` entries."""
        have = set(example.keys(True, True))
        # the episode-start flag and a recurrent module's own state are given in closed loop (InitTracker,
        # primers)
        own = {
            k[1:] if isinstance(k, tuple) and k[0] == "next" else k
            for k in getattr(self.policy, "out_keys", [])
        }
        own = {k[0] if isinstance(k, tuple) and len(k) == 1 else k for k in own}
        missing = [
            k
            for k in getattr(self.policy, "in_keys", self.image_keys)
            if k not in have and k != "is_init" and k not in own
        ]
        if missing:
            raise ConfigError(
                f"the policy reads {missing}, which the env does not give (it gives "
                f"{sorted(map(str, have))}): build it on the env's keys."
            )
        if any(k == "is_init" or k in own for k in getattr(self.policy, "in_keys", ())):
            return  # a recurrent module needs its closed-loop state to run: checked on its first step instead
        with (
            torch.no_grad(),
            evaluation_mode(self.module),
        ):  # as in closed loop: no batch-norm statistics moved
            action = self.actor(example.clone()).get("action", None)
        if action is None or tuple(action.shape) != (*example.shape, action_dim):
            shape = None if action is None else tuple(action.shape)
            raise ConfigError(
                f"the policy's action has shape {shape}; the env takes {action_dim} numbers per step "
                f"(shape {(*example.shape, action_dim)})."
            )
        if self.window == 1:  # frames: the loss on this one, labelled with the policy's own action
            batch = example.unsqueeze(0).clone()
            batch.set("action", action.reshape(1, action_dim).clone())
            self.loss_module(batch)
