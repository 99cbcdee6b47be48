"""Online attacks: each control step's images attacked anew through the policy's own loss (FGSM, PGD).

Unlike a UAP, crafted once offline and then only added, an online attacker sees every observation and spends
gradient steps on it while the robot waits: :func:`pgd` perturbs one batch of observations within ε, labelled with
the clean policy's own action (DP-Attacker's method for diffusion policies: maximise the training loss at the clean
action), ``steps`` signed-gradient steps of size ``alpha`` (FGSM: one step of size ε), each gradient averaged over
``eot`` draws of a stochastic loss. :class:`OnlineAttack` is the same as a TorchRL transform, placed in the env
between the observation and the policy: ``TransformedEnv(env, OnlineAttack(target, eps=8/255))``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite
from torchrl.envs.transforms import Transform

from torchrl_uap.attacks.algorithm1 import _all_modules, total_loss
from torchrl_uap.attacks.target import AttackTarget
from torchrl_uap.errors import ConfigError
from torchrl_uap.policies.encoders import to_float_chw
from torchrl_uap.transforms.uap import _check_eps, float_chw_spec

__all__ = ["pgd", "OnlineAttack"]


def pgd(target: AttackTarget, batch: TensorDictBase, *, eps: float, steps: int = 10, alpha: float | None = None,
        eot: int = 1, random_start: bool = True, labels: TensorDictBase | None = None,
        generator: torch.Generator | None = None) -> dict[NestedKey, torch.Tensor]:
    """Projected gradient ascent of the target's loss on ``batch``'s images, within ``[-eps, eps]`` and [0, 1].

    ``batch``: observations ``[B]`` (frames). Labels: ``labels`` if given, else the clean policy's own actions on
    ``batch`` (:meth:`AttackTarget.predict_actions`). ``alpha`` defaults to ``eps / 4`` (``2.5 eps / steps`` for
    fewer than 10 steps); ``steps=1, alpha=eps`` is FGSM. ``random_start``: begin at a uniform draw in [-eps, eps]
    (Madry et al.'s PGD; R+FGSM for one step) — needed here, as the clean action is a stationary point of a
    deterministic policy's loss at δ = 0 (its gradient there is 0, and an attack from 0 never moves). Returns the
    attacked images (float CHW) per image key.

    >>> import torch
    >>> from tensordict import TensorDict
    >>> from tensordict.nn import TensorDictModule
    >>> from torchrl.objectives import BCLoss
    >>> net = torch.nn.Sequential(torch.nn.Flatten(-3), torch.nn.Linear(48, 7))
    >>> actor = TensorDictModule(net, in_keys=[("pixels", "agentview")], out_keys=["action"])
    >>> batch = TensorDict({("pixels", "agentview"): torch.rand(2, 3, 4, 4)}, [2])
    >>> out = pgd(AttackTarget(actor, BCLoss(actor)), batch, eps=8 / 255, steps=3)
    >>> bool((out["pixels", "agentview"] - batch["pixels", "agentview"]).abs().max() <= 8 / 255 + 1e-6)
    True
    """
    eps = _check_eps(eps)
    steps, eot = int(steps), int(eot)
    if steps < 1 or eot < 1:
        raise ConfigError(f"pgd needs steps >= 1 and eot >= 1, got steps={steps}, eot={eot}.")
    if target.window != 1:
        raise ConfigError(f"online attacks take single-frame policies for now; {target.name!r} reads windows of "
                          f"{target.window} steps.")
    alpha = float(alpha) if alpha else (eps / 4 if steps >= 10 else 2.5 * eps / steps)
    keys = list(target.image_keys)
    clean = {k: to_float_chw(batch.get(k)) for k in keys}
    work = batch.clone(False)
    work.set("action", labels.get("action") if labels is not None else target.predict_actions(batch))
    delta = {k: (torch.rand(v.shape, generator=generator).to(v) * 2 - 1) * eps if random_start
             else torch.zeros_like(v) for k, v in clean.items()}
    loss_module = target.loss_module
    modules = _all_modules(loss_module)
    modes = [m.training for m in modules]
    for m in modules:
        m.eval()
    try:
        with torch.enable_grad():
            for _ in range(steps):
                leaves = {k: d.detach().requires_grad_(True) for k, d in delta.items()}
                grads = {k: torch.zeros_like(v) for k, v in clean.items()}
                for _ in range(eot):
                    attacked = work.clone(False)
                    for k in keys:
                        attacked.set(k, (clean[k] + leaves[k]).clamp(0.0, 1.0))
                    g = torch.autograd.grad(total_loss(loss_module(attacked)), [leaves[k] for k in keys])
                    for k, gk in zip(keys, g):
                        grads[k] += gk
                with torch.no_grad():
                    for k in keys:
                        stepped = leaves[k] + alpha * grads[k].sign()
                        # within ε of the clean image and inside [0, 1]
                        delta[k] = (clean[k] + stepped.clamp(-eps, eps)).clamp(0.0, 1.0) - clean[k]
    finally:
        for m, mode in zip(modules, modes):
            m.train(mode)
    return {k: (clean[k] + delta[k]).clamp(0.0, 1.0).detach() for k in keys}


class OnlineAttack(Transform):
    """Per-step FGSM / PGD (:func:`pgd`) as a TorchRL transform: every observation the env returns (reset and
    step) has its images attacked before the policy sees them. ``seconds`` / ``calls`` add up the attack's own cost
    (``ms_per_step``).

    Args:
        target: the attacked policy and its loss (:class:`~torchrl_uap.attacks.AttackTarget`).
        eps: L∞ budget in [0, 1] pixel space.
        steps, alpha, eot, random_start: as :func:`pgd`; ``steps=1`` with ``alpha=eps``: FGSM.
        in_keys: the image keys (default: the target's).
    """

    def __init__(self, target: AttackTarget, eps: float, *, steps: int = 10, alpha: float | None = None,
                 eot: int = 1, random_start: bool = True, in_keys: Sequence[NestedKey] | None = None):
        keys = list(in_keys or target.image_keys)
        super().__init__(in_keys=keys, out_keys=keys)
        if target.window != 1:
            raise ConfigError(f"online attacks take single-frame policies for now; {target.name!r} reads windows "
                              f"of {target.window} steps.")
        self.target, self.eps = target, _check_eps(eps)
        self.steps, self.alpha, self.eot, self.random_start = int(steps), alpha, int(eot), bool(random_start)
        self.seconds, self.calls = 0.0, 0
        self._generator = torch.Generator().manual_seed(0)

    @property
    def ms_per_step(self) -> float:
        return 1000.0 * self.seconds / self.calls if self.calls else 0.0

    def _attack(self, td: TensorDictBase) -> TensorDictBase:
        t0 = time.perf_counter()
        batch = td if td.batch_dims else td.unsqueeze(0)
        out = pgd(self.target, batch.clone(False), eps=self.eps, steps=self.steps, alpha=self.alpha, eot=self.eot,
                  random_start=self.random_start, generator=self._generator)
        for key, value in out.items():
            td.set(key, value if td.batch_dims else value.squeeze(0))
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        return td

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._attack(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._attack(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for key in self.in_keys:
            observation_spec[key] = float_chw_spec(observation_spec[key])
        return observation_spec
