"""Algorithm 1 of the paper, written once for every algorithm: it takes any LossModule.

    δ ← 0
    for e in 1..E:
        G ← 0
        for each batch (s, a) of the attack data:
            s̃ ← clip(s + δ, 0, 1)
            G += ∇_s̃ L_BC(π_θ(s̃), a)            (θ frozen; summed over the batch)
        δ ← clip(δ + α · sign(G), −ε, ε)

The gradient is taken with respect to the perturbed input s̃, as in the paper (it differs from
∇_δ only where clipping to [0, 1] is active). The policy runs in evaluation mode (centre crop).
On a GPU policy, batches and δ move to its device for the attack and δ comes back afterwards.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

import torch
from tensordict import TensorDictBase
from torchrl.objectives import LossModule

from torchrl_uap.errors import ConfigError
from torchrl_uap.policies.encoders import shared_encoding
from torchrl_uap.runtime import evaluation_mode
from torchrl_uap.transforms import UAPTransform

__all__ = ["craft_uap", "accumulate_gradient", "total_loss", "policy_labels", "target_labels"]


def total_loss(loss_td: TensorDictBase) -> torch.Tensor:
    """Sum of the ``loss_*`` entries of a LossModule's output (TorchRL convention)."""
    losses = [v for k, v in loss_td.items() if k.startswith("loss_")]
    if not losses:
        raise ConfigError(f"the loss module returned no 'loss_*' entry (got {list(loss_td.keys())}).")
    return sum(losses)


@torch.no_grad()
def policy_labels(policy, batch: TensorDictBase, action_key="action") -> TensorDictBase:
    """Replace the dataset labels by the clean policy's own actions (no ground truth needed).

    Uses :meth:`~torchrl_uap.policies.ImagePolicy.predict`, or an
    :class:`~torchrl_uap.attacks.AttackTarget`'s :meth:`~torchrl_uap.attacks.AttackTarget.predict_actions`
    (evaluation mode, frames or windows, rollout state untouched).
    """
    from torchrl_uap.attacks.target import AttackTarget

    if isinstance(policy, AttackTarget):
        actions = policy.predict_actions(batch)
    else:
        with evaluation_mode(policy):
            actions = policy.predict(batch)
    batch.set(action_key, actions.detach())
    return batch


def target_labels(
    action: Sequence[float] | torch.Tensor, *, dims: Sequence[int] | None = None, action_key="action"
) -> Callable[[TensorDictBase], TensorDictBase]:
    """Labels for a targeted attack: every sample's action (at every step of a window) set to ``action`` — on
    the dimensions ``dims`` only, where given, the others keeping their demonstrated values (e.g.
    ``action=[-1.0], dims=[6]``: the gripper open, the arm as demonstrated).

    >>> import torch
    >>> from tensordict import TensorDict
    >>> open_gripper = target_labels([-1.0], dims=[6])
    >>> open_gripper(TensorDict({"action": torch.ones(2, 7)}, [2]))["action"][0].tolist()
    [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, -1.0]
    """
    target = torch.as_tensor(action, dtype=torch.float32)

    def set_labels(batch: TensorDictBase) -> TensorDictBase:
        labels = batch.get(action_key).clone()
        value = target.to(labels.device, labels.dtype)
        if dims is None:
            labels[...] = value.expand_as(labels)
        else:
            labels[..., list(dims)] = value.expand(*labels.shape[:-1], len(dims))
        batch.set(action_key, labels)
        return batch

    return set_labels


def accumulate_gradient(
    loss_module: LossModule, uap: UAPTransform, batch: TensorDictBase, *, eot: int = 1
) -> tuple[dict, float]:
    """``(Σ_batch ∇_s̃ L, L)`` for one batch: the inner loop body of Algorithm 1.

    ``eot``: expectation over transformation — the gradient and the loss averaged over ``eot`` evaluations of
    the loss on the same batch, each with its own random draws (a stochastic loss: DP's noise and timesteps,
    IBC's negatives; a perturbation with random placement: :class:`~torchrl_uap.transforms.PatchUAP`).
    ``eot=1`` is one draw, exactly Algorithm 1. Where every draw sees the same perturbed images, the encoder
    works once for all of them (:func:`~torchrl_uap.policies.encoders.shared_encoding`): the same draws, the
    same average.
    """
    if int(eot) < 1:
        raise ConfigError(f"eot must be an integer >= 1 (draws averaged per gradient), got {eot}.")
    if int(eot) > 1 and not uap.perturb_draws:
        return _shared_draws(loss_module, uap, batch, int(eot))
    out, total = {}, 0.0
    for _ in range(int(eot)):
        perturbed = batch.clone(False)
        leaves = {}
        with torch.no_grad():
            inputs = {key: uap.perturb(key, batch.get(key)) for key in _keys(uap, batch)}
        for key, value in inputs.items():
            leaf = value.detach().requires_grad_(True)
            perturbed.set(key, leaf)
            leaves[key] = leaf
        loss = total_loss(loss_module(perturbed))
        grads = torch.autograd.grad(loss, list(leaves.values()))
        for (key, _), g in zip(leaves.items(), grads):
            g = uap.delta_gradient(key, g)
            out[key] = out[key] + g if key in out else g
        total += float(loss.detach())
    if eot > 1:
        out = {key: g / eot for key, g in out.items()}
    return out, total / eot


def _shared_draws(
    loss_module: LossModule, uap: UAPTransform, batch: TensorDictBase, eot: int
) -> tuple[dict, float]:
    """:func:`accumulate_gradient`'s average over ``eot`` draws of the loss where every draw sees the same
    perturbed images (a perturbation drawn at no random place): the loss called once per draw, in the same
    order and so with the same draws. Where the encoder sees the same inputs again (no randomised defence in
    the loss), it works once (:func:`shared_encoding`) and one backward pass serves every draw; otherwise each
    draw is back-propagated on its own, as soon as that is known (at most two draws' graphs held)."""
    leaves = {}
    with torch.no_grad():
        for key in _keys(uap, batch):
            leaves[key] = uap.perturb(key, batch.get(key)).detach().requires_grad_(True)

    def draw():
        perturbed = batch.clone(False)
        for key, leaf in leaves.items():
            perturbed.set(key, leaf)
        return total_loss(loss_module(perturbed))

    def grads(loss):
        return torch.autograd.grad(loss, list(leaves.values()))

    with shared_encoding() as shared:
        losses = [draw(), draw()]
        if shared["hits"]:  # the second draw took the first's features: one backward for all
            losses += [draw() for _ in range(eot - 2)]
            loss = torch.stack(losses).mean()
            mean = dict(zip(leaves, grads(loss)))
            return {key: uap.delta_gradient(key, g) for key, g in mean.items()}, float(loss.detach())
    # every draw encoded on its own (a randomised defence before the encoder): each back-propagated at once
    summed, total = None, 0.0
    for _ in range(eot):
        loss = losses.pop(0) if losses else draw()
        g = grads(loss)
        summed = list(g) if summed is None else [a + b for a, b in zip(summed, g)]
        total += float(loss.detach())
    return {key: uap.delta_gradient(key, g / eot) for key, g in zip(leaves, summed)}, total / eot


def _all_modules(loss_module: LossModule) -> list[torch.nn.Module]:
    """Every module of a loss, including the networks TorchRL keeps outside ``_modules``.

    A TorchRL ``LossModule`` stores its networks (``actor_network``, ...) in ``__dict__`` and only
    their parameters as submodules, so ``loss_module.eval()`` alone leaves the policy in training
    mode (random crops, dropout) — the attack must switch the networks themselves.
    """
    seen, out, todo = set(), [], [loss_module]
    while todo:  # submodules, and the networks kept in the __dict__ of any of them (a loss wrapping a loss)
        for m in todo.pop().modules():
            if id(m) not in seen:
                seen.add(id(m))
                out.append(m)
                todo.extend(
                    v for v in vars(m).values() if isinstance(v, torch.nn.Module) and id(v) not in seen
                )
    return out


def _keys(uap: UAPTransform, batch: TensorDictBase):
    if not uap.in_keys:
        uap._discover(list(batch.keys(True, True)))
    return uap.in_keys


def craft_uap(
    loss_module: LossModule,
    uap: UAPTransform,
    batches: Callable[[int], Iterable[TensorDictBase]],
    *,
    epochs: int,
    alpha: float,
    label_policy=None,
    on_epoch: Callable[[int, UAPTransform, dict], None] | None = None,
    progress: bool = False,
    start_epoch: int = 0,
    labels: Callable[[TensorDictBase], TensorDictBase] | None = None,
    targeted: bool = False,
    eot: int = 1,
) -> list[dict]:
    """Run Algorithm 1 on ``uap`` in place; returns per-epoch records (mean loss, |δ|∞, batches).

    Args:
        loss_module: any registered policy loss (its parameters are frozen for the attack).
        uap: the perturbation; zeroed first, as the paper (δ = 0).
        batches: ``batches(epoch)`` yields the attack data of that epoch (a dataset pass, or the
            states a closed-loop rollout under the current δ visited).
        epochs: E.
        alpha: step size α (paper: a fraction of ε).
        label_policy: if given, labels are this (clean) policy's own actions on the clean states.
        labels: if given, ``labels(batch)`` sets the labels of each batch (after ``label_policy``'s): e.g.
            :func:`target_labels` for a targeted attack.
        targeted: descend the loss instead of ascending it: with target labels, δ drives the policy toward
            them.
        eot: draws of a stochastic loss averaged per gradient (:func:`accumulate_gradient`).
        on_epoch: ``on_epoch(epoch, uap, record)`` after each update (snapshots, logging).
        start_epoch: resume after this many epochs: ``uap`` then holds their δ (not zeroed) and the
            caller has restored the random state they left (stochastic losses); the records returned
            are those of the epochs run here.
    """
    from tqdm import tqdm

    if epochs < 1 or alpha <= 0:
        raise ConfigError(f"need epochs >= 1 and alpha > 0, got epochs={epochs}, alpha={alpha}.")
    if not 0 <= start_epoch <= epochs:
        raise ConfigError(f"start_epoch must be in [0, epochs={epochs}], got {start_epoch}.")
    params = list(loss_module.parameters())
    flags = [p.requires_grad for p in params]
    for p in params:
        p.requires_grad_(False)
    device = params[0].device if params else torch.device("cpu")
    home = next(iter(uap.parameters()), torch.empty(0)).device  # where the env-side transform lives
    uap.to(device)
    if not start_epoch:
        uap.zero_()
    history = []
    try:
        with evaluation_mode(*_all_modules(loss_module)):
            for epoch in range(start_epoch, epochs):
                grad_sum: dict = {}
                losses, n_batches = [], 0
                desc = f"UAP epoch {epoch + 1}/{epochs}"
                for batch in tqdm(batches(epoch), desc=desc, disable=not progress, leave=False):
                    batch = batch.to(device)
                    if label_policy is not None:
                        batch = policy_labels(label_policy, batch)
                    if labels is not None:
                        batch = labels(batch)
                    grads, loss = accumulate_gradient(loss_module, uap, batch, eot=eot)
                    for key, g in grads.items():
                        grad_sum[key] = grad_sum[key] + g if key in grad_sum else g
                    losses.append(loss)
                    n_batches += 1
                if not n_batches:
                    raise ConfigError("the attack data is empty: no batch to compute a gradient on.")
                with torch.no_grad():
                    for key, g in grad_sum.items():
                        delta = uap.delta[key]
                        delta.add_((-alpha if targeted else alpha) * g.sign().to(delta.device))
                    uap.project_()
                record = {
                    "epoch": epoch + 1,
                    "loss": sum(losses) / len(losses),
                    "linf": uap.linf(),
                    "batches": n_batches,
                }
                history.append(record)
                if on_epoch is not None:
                    on_epoch(epoch + 1, uap, record)
    finally:
        uap.to(home)
        for p, flag in zip(params, flags):
            p.requires_grad_(flag)
    return history
