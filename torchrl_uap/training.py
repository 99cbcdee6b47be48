"""Policy training: one loop for every algorithm (its registered LossModule does the rest).

Each epoch is one pass over the training demos (``mask/train``): single frames in random order,
or — for a policy whose :attr:`~torchrl_uap.policies.ImagePolicy.window` is ``T > 1`` — as many
random ``T``-step windows (``SliceSampler``, or :class:`~torchrl_uap.data.windows.PaddedWindowSampler` for
policies whose windows reach past the demo edges; ``batch_size`` windows per step) as there are frames; every
``eval.every`` epochs the policy is rolled out closed-loop on validation seeds and the best one is
kept in ``<run_dir>/best``. ``steps=N`` gives the budget in gradient steps instead (``eval.every_steps``
the validation interval): epochs of one pass each, the last one cut at ``N``. ``<run_dir>/last`` holds
everything needed to resume (weights, optimizer, RNG, epoch, best score) and is rewritten after every epoch,
so a killed run resumes
from its last finished epoch. Metrics go to a TorchRL CSV logger under ``<run_dir>/logs``.

``adversarial={kind: uap, eps: ...}`` trains on perturbed images, a training-time defence
(:class:`AdversarialBatches`): universal adversarial training, or its control, uniform noise of the same ε.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_uap.errors import ConfigError
from torchrl_uap.provenance import file_digest, machine_description
from torchrl_uap.rundirs import CellLock, claim_run_dir, recover_dir
from torchrl_uap.runtime import cpu_math, resolve_device

__all__ = [
    "train_policy",
    "training_batches",
    "optimizer_step",
    "policy_config_from_cfg",
    "image_reliance",
    "AdversarialBatches",
    "RunBusyError",
    "trained_without_state",
]

#: the settings a run may change between reruns of its run_dir (how often it validates, its budget, threads,
#: device, progress bars, and the run_dir itself: a run moved or copied elsewhere goes on there); on which
#: seeds, how many and at which horizon it validates may not — the best checkpoint is picked by comparing
#: those validations — nor anything it trains with
RESUMABLE_SETTINGS = (
    "run_dir",
    "progress",
    "eval.every",
    "eval.every_steps",
    "epochs",
    "steps",
    "num_threads",
    "device",
)

log = logging.getLogger(__name__)


class RunBusyError(ConfigError):
    """Another live process is training the same run directory."""


def policy_config_from_cfg(cfg: DictConfig):
    from torchrl_uap.policies.registry import config_from_dict

    values = OmegaConf.to_container(cfg.policy, resolve=True)
    name = values.pop("name")
    for key, value in values.items():
        if isinstance(value, list):
            values[key] = tuple(value)
    values.setdefault("image_size", int(cfg.image_size))
    return config_from_dict(name, values)


@torch.no_grad()
def image_reliance(loss_module, batch) -> float:
    """How much the loss rises when images are shuffled across the batch: ``L(shuffled) − L(true)``.

    A policy whose visual features died learns from proprio alone and gives ~0 here — and an
    attack on its images then "does nothing". A difference, not a ratio, so that it also reads
    right for losses that can be negative (a Gaussian-mixture NLL). Both losses see the same random
    draws, so stochastic losses (Diffusion Policy's step and noise, IBC's negatives) do not drown the
    difference in their own noise. Logged at every validation.
    """
    keys = [k for k in batch.keys(True, True) if isinstance(k, tuple) and k[0] == "pixels"]
    shuffled = batch.clone()
    perm = torch.randperm(batch.shape[0])
    for k in keys:
        shuffled.set(k, batch.get(k)[perm])
    seed = int(torch.randint(0, 2**31 - 1, ()))

    def loss(td):  # the same random draws (diffusion steps and noise, negatives, crops) for both
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            return sum(v for k, v in loss_module(td).items() if k.startswith("loss_"))

    return float(loss(shuffled) - loss(batch))


def training_batches(policy, data_path, batch_size: int, device=None, filter_key: str = "train"):
    """The training loop's data: ``(dataset, sample)`` with ``sample()`` one batch on ``device``.

    ``policy.window == 1``: ``batch_size`` single frames, without replacement within a pass; ``T > 1``:
    ``batch_size`` windows ``[batch_size, T]`` of ``T`` consecutive steps of one demo (``SliceSampler``, or
    :class:`~torchrl_uap.data.windows.PaddedWindowSampler` for windows that reach past the demo edges, as
    Diffusion Policy's). Reads the ``filter_key`` demos of a robomimic-layout file (``train``; ``valid``: the
    held-out ones).
    """
    from torchrl.data.replay_buffers import SamplerWithoutReplacement, SliceSampler

    from torchrl_uap.data import RobomimicDataset
    from torchrl_uap.data.windows import PaddedWindowSampler

    window = policy.window  # 1: frames; T: windows of T consecutive steps of one demo
    if window == 1:
        sampler = SamplerWithoutReplacement(drop_last=True)
    elif policy.window_padding == (0, 0):
        sampler = SliceSampler(slice_len=window, traj_key="episode", strict_length=True)
    else:  # windows reaching past the demo edges (edge frames repeated), as Diffusion Policy's sampler
        sampler = PaddedWindowSampler(window, policy.window_padding)
    dataset = RobomimicDataset(
        data_path,
        batch_size=batch_size * window,
        cameras=policy.config.cameras,
        image_size=policy.config.image_size,
        filter_key=filter_key,
        sampler=sampler,
    )

    def sample():
        batch = dataset.sample()
        batch = batch.to(device) if device is not None else batch
        return batch if window == 1 else batch.reshape(-1, window)

    return dataset, sample


class AdversarialBatches:
    """Training batches perturbed for a training-time defence, for any algorithm's LossModule.

    * ``kind="uap"``: universal adversarial training (Shafahi et al., AAAI 2020). One δ per camera is shared
      by every batch; at each step it takes one ascent step of Algorithm 1 on this batch (``δ ← Π_ε(δ +
      α·sign ∇_δ L)``, :func:`~torchrl_uap.attacks.accumulate_gradient`), then the policy trains on ``clip(s
      + δ)``.
    * ``kind="noise"``: the control: each image gets its own uniform noise in ``[−ε, ε]``, drawn anew each
      step.

    ``alpha`` defaults to ε / 8, as Algorithm 1's (one such step per batch: a slower adversary than steps of
    ε; ``adversarial.alpha`` sets it). The δ (:attr:`uap`) is saved with the training state.
    While the policy's loss reads no images (:attr:`~torchrl_uap.policies.base.ImagePolicy.trains_on_images`:
    VQ-BeT's action VQ-VAE phase) δ takes no step and the batch goes through as it is, so such a phase's
    networks see no second forward pass either.

    The ascent step attacks the network being trained, as it trains (random crop, Diffusion Policy's live
    weights rather than their average); δ lies on the whole image before the crop, as the test-time UAP does.
    The noise is drawn per image and per window frame, where the test-time random rung draws one δ per camera
    per episode: both uniform in ``[−ε, ε]``.

    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl_uap.policies import make_loss, make_policy
    >>> policy = make_policy("bc", cameras=("agentview",), image_size=32, crop=28, feature_dim=8,
    ...                      num_keypoints=4)
    >>> adv = AdversarialBatches(make_loss(policy), policy, kind="uap", eps=8 / 255)
    >>> batch = TensorDict({("pixels", "agentview"): torch.rand(4, 3, 32, 32), "state": torch.zeros(4, 9),
    ...                     "action": torch.zeros(4, 7)}, [4])
    >>> out = adv(batch)
    >>> 0 < adv.uap.linf() <= 8 / 255 + 1e-6, out["pixels", "agentview"].shape
    (True, torch.Size([4, 3, 32, 32]))
    """

    def __init__(self, loss_module, policy, *, kind: str, eps: float, alpha: float | None = None):
        from torchrl_uap.transforms import UAPTransform

        if kind not in ("uap", "noise"):
            raise ConfigError(
                f"adversarial.kind must be uap or noise, got {kind!r}: e.g. adversarial.kind=uap."
            )
        self.loss_module, self.policy, self.kind, self.eps = loss_module, policy, kind, float(eps)
        self.alpha = float(alpha) if alpha is not None else self.eps / 8
        size = int(policy.config.image_size)
        self.uap = UAPTransform(list(policy.image_keys), eps=self.eps, image_shape=(3, size, size))

    def __call__(self, batch):
        from torchrl_uap.attacks import accumulate_gradient
        from torchrl_uap.policies.encoders import to_float_chw

        out = batch.clone(False)
        if self.kind == "noise":
            for key in self.uap.in_keys:
                img = to_float_chw(batch.get(key))
                noise = torch.empty_like(img).uniform_(-self.eps, self.eps)
                out.set(key, (img + noise).clamp(0, 1))
            return out
        if not self.policy.trains_on_images:
            return out
        self.uap.to(next(iter(self.loss_module.parameters())).device)
        grads, _ = accumulate_gradient(self.loss_module, self.uap, batch)
        with torch.no_grad():
            for key, g in grads.items():
                self.uap.delta[key].add_(self.alpha * g.sign())
            self.uap.project_()
            for key in self.uap.in_keys:
                out.set(key, self.uap.perturb(key, batch.get(key)))
        return out


def _adversarial(cfg: DictConfig, loss_module, policy):
    node = cfg.get("adversarial")
    if not node:
        return None
    return AdversarialBatches(
        loss_module,
        policy,
        kind=node.kind,
        eps=float(node.eps),
        alpha=node.get("alpha"),
    )


LR_SCHEDULES = ("linear", "cosine", "cosine_with_restarts", "polynomial", "constant", "constant_with_warmup")


def lr_schedule(optimizer, node, *, done: int, total: int):
    """The learning-rate schedule ``node`` (``{name, warmup_steps}``, ``name`` one of :data:`LR_SCHEDULES`:
    diffusers' ``get_scheduler``) over a budget of ``total`` gradient steps, placed after the ``done`` steps
    already taken, so that a resumed run goes on at the rate it stopped at; ``None`` (a constant rate) when
    ``node`` is empty. Step ``i`` (from 0) trains at ``lr × factor(i)``; call ``.step()`` after each.

    Examples:
        >>> import torch
        >>> from omegaconf import OmegaConf
        >>> node = OmegaConf.create({"name": "cosine", "warmup_steps": 2})
        >>> opt = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))], lr=1.0)
        >>> sched, rates = lr_schedule(opt, node, done=0, total=6), []
        >>> for _ in range(6):
        ...     rates.append(round(opt.param_groups[0]["lr"], 3)); opt.step(); sched.step()
        >>> rates
        [0.0, 0.5, 1.0, 0.854, 0.5, 0.146]
        >>> opt = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))], lr=1.0)
        >>> _ = lr_schedule(opt, node, done=4, total=6)  # resumed after 4 steps
        >>> round(opt.param_groups[0]["lr"], 3)
        0.5
    """
    if not node:
        return None
    from diffusers.optimization import get_scheduler

    for group in optimizer.param_groups:  # a resumed optimizer keeps the rate its schedule started from
        group.setdefault("initial_lr", group["lr"])
    return get_scheduler(
        str(node.name),
        optimizer,
        num_warmup_steps=int(node.get("warmup_steps") or 0),
        num_training_steps=int(total),
        last_epoch=int(done) - 1,
    )


#: the training step's lower-precision math (``precision=``): autocast dtypes by name; float32 is ``None``
PRECISIONS = {"bf16": torch.bfloat16}


def optimizer_step(loss_module, optimizer, policy, batch, precision: str | None = None):
    """One gradient step of the training loop on ``batch``: ``(summed loss, the loss module's output)``.

    ``precision``: ``None`` (float32) or a key of :data:`PRECISIONS`, the loss's forward then run under
    autocast to that dtype on the policy's device (its backward follows the forward's dtypes); the weights,
    their gradients, the optimiser's state and the EMA stay float32.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_uap.policies import make_loss, make_policy
        >>> policy = make_policy("bc", cameras=("agentview",), image_size=32, crop=28, feature_dim=8,
        ...                      num_keypoints=4)
        >>> loss_module = make_loss(policy)
        >>> optimizer = torch.optim.AdamW(loss_module.parameters(), lr=1e-3)
        >>> batch = TensorDict({("pixels", "agentview"): torch.rand(4, 3, 32, 32), "state": torch.zeros(4, 9),
        ...                     "action": torch.zeros(4, 7)}, [4])
        >>> loss, out = optimizer_step(loss_module, optimizer, policy, batch)
        >>> loss.shape, sorted(k for k in out.keys() if k.startswith("loss_"))
        (torch.Size([]), ['loss_bc'])
        >>> loss, _ = optimizer_step(loss_module, optimizer, policy, batch, precision="bf16")
        >>> loss.dtype, next(policy.parameters()).dtype
        (torch.float32, torch.float32)
    """
    device = next(policy.parameters()).device.type
    dtype = PRECISIONS[precision] if precision is not None else None
    with torch.autocast(device, dtype=dtype, enabled=dtype is not None):
        out = loss_module(batch)
        loss = sum(v.float() for k, v in out.items() if k.startswith("loss_"))
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    policy.on_train_step()
    return loss.detach(), out


def train_policy(cfg: DictConfig) -> dict:
    """Train (or resume) the run of ``cfg`` in ``cfg.run_dir``; one process at a time per directory.

    Every option is checked first (:func:`~torchrl_uap.options.check_train_policy_options`).
    """
    from torchrl_uap.options import check_train_policy_options

    check_train_policy_options(cfg)
    run_dir = Path(cfg.run_dir)
    lock = CellLock(run_dir / "training")
    if not lock.acquire():
        raise RunBusyError(
            f"{run_dir} is being trained by another process ({lock.owner()}): "
            "wait for it to finish, or pick another run_dir."
        )
    try:
        with cpu_math(cfg.num_threads):
            return _train_policy(cfg)
    finally:
        lock.release()


def demos_path(cfg: DictConfig) -> Path:
    """The demonstrations ``train_policy`` trains on: ``cfg.data``, else ``collect_demos``' default file for
    the task and image size.

    >>> from omegaconf import OmegaConf
    >>> demos_path(OmegaConf.create({"data": None, "task": "can", "image_size": 84})).name
    'can_84px.hdf5'
    """
    from torchrl_uap.data import default_demo_path
    from torchrl_uap.envs import get_task

    return Path(cfg.data) if cfg.data else default_demo_path(get_task(cfg.task).name, int(cfg.image_size))


def trained_without_state(run_dir: str | Path) -> bool:
    """Whether ``run_dir`` holds a trained policy (``best/``, ``summary.json``) without the training state
    (``last/``) that would take it further: a finished checkpoint an archive restored.

    >>> import tempfile, pathlib
    >>> run = pathlib.Path(tempfile.mkdtemp())
    >>> trained_without_state(run), (run / "summary.json").touch(), trained_without_state(run)
    (False, None, True)
    """
    run_dir = Path(run_dir)
    return not (run_dir / "last").exists() and any((run_dir / n).exists() for n in ("best", "summary.json"))


def _check_same_demos(run_dir: Path, data_path: Path, digest: str) -> None:
    """Refuse to resume ``run_dir`` on demonstrations other than those its training state records it was
    trained on (one run made of two datasets), unless its ``demos_history.json`` says it moved on from those
    deliberately (the archive's ``other_demos=true``). A state that records none (older code) or cannot be
    read passes."""
    from torchrl_uap.training_state import training_state_info

    trained_on = (training_state_info(run_dir / "last") or {}).get("data_digest")
    if trained_on in (None, digest):
        return
    moves = run_dir / "demos_history.json"
    try:
        history = json.loads(moves.read_text()) if moves.exists() else []
    except ValueError:
        history = []
    if history and history[-1].get("digest") == trained_on:
        return
    raise ConfigError(
        f"{run_dir} was trained on {data_path} of digest {trained_on}, which has the digest {digest} now: "
        "put those demonstrations back to resume it, or train anew in another run_dir."
    )


def _train_policy(cfg: DictConfig) -> dict:
    from torchrl.record.loggers import CSVLogger
    from tqdm import tqdm

    from torchrl_uap.collectors import evaluate_policy, validation_seeds
    from torchrl_uap.data.robomimic import require_demos
    from torchrl_uap.envs import RobosuiteEnv, get_task
    from torchrl_uap.policies import make_loss, make_policy, save_policy
    from torchrl_uap.training_state import load_training_state, save_training_state

    task = get_task(cfg.task)
    data_path = require_demos(demos_path(cfg))  # before the run's folder is made or claimed
    device = resolve_device(cfg.get("device"))
    torch.manual_seed(int(cfg.seed))
    pcfg = policy_config_from_cfg(cfg)
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    for sub in ("last", "best", "final"):  # a write a kill interrupted is finished before anything is read
        recover_dir(run_dir / sub)
    if trained_without_state(run_dir):
        raise ConfigError(
            f"{run_dir} holds a trained policy without the training state that would take it further "
            "(last/: an archive restores finished checkpoints without it): use it as it is, or give another "
            "run_dir to train anew."
        )
    data_digest = file_digest(data_path)  # the demonstrations' bytes: in every checkpoint, state and summary
    _check_same_demos(run_dir, data_path, data_digest)
    claim_run_dir(
        run_dir / "train_config.json",
        OmegaConf.to_container(cfg, resolve=True),
        resuming=(run_dir / "last").exists(),
        ignore=RESUMABLE_SETTINGS,
        what="a run",
    )

    policy = make_policy(pcfg)
    window = policy.window
    dataset, sample = training_batches(policy, data_path, int(cfg.batch_size), device)
    policy.fit_stats(dataset.data)
    policy.to(device)  # the data stays on the CPU; each batch goes to the policy's device
    loss_module = make_loss(policy)
    optimizer = torch.optim.AdamW(
        loss_module.parameters(), lr=float(cfg.lr), weight_decay=float(cfg.weight_decay)
    )
    logger = CSVLogger(exp_name="logs", log_dir=str(run_dir))
    adversarial = _adversarial(cfg, loss_module, policy)  # a training-time defence, or None
    defence = OmegaConf.to_container(cfg.adversarial) if cfg.get("adversarial") else None  # in checkpoints
    extra = adversarial.uap if adversarial is not None else None

    start_epoch, best, history, info = 0, -1.0, [], {}
    if (run_dir / "last").exists():
        info = load_training_state(
            run_dir / "last", model=policy, optimizer=optimizer, sampler=dataset.sampler, extra=extra
        )
        start_epoch, best, history = info["epoch"], info["best_success"], info["history"]
        log.info(f"resuming {run_dir} after epoch {start_epoch} (best validation success {best:.2f})")

    env = RobosuiteEnv(
        task.name, image_size=pcfg.image_size, cameras=pcfg.cameras, horizon=int(cfg.eval.horizon)
    )
    val_seeds = validation_seeds(int(cfg.eval.episodes))
    steps_per_epoch = max(1, len(dataset) // (int(cfg.batch_size) * window))  # one pass over the frames
    # steps already taken: the record of the last finished epoch (it may have been cut short by an earlier
    # budget)
    offset = int(history[-1].get("step", start_epoch * steps_per_epoch)) if history else 0
    budget = cfg.get("steps")  # gradient steps: the same meaning on every task (an epoch of Lift is short)
    if budget:
        epochs = start_epoch + max(0, -(-(int(budget) - offset) // steps_per_epoch))
        total_steps = max(int(budget), offset)  # a budget cut below what was done ends the run where it is
    else:
        epochs = max(int(cfg.epochs), start_epoch)
        total_steps = offset + (epochs - start_epoch) * steps_per_epoch
    every_steps = cfg.eval.get("every_steps")
    spanned = info.get("lr_schedule_steps")  # the budget a resumed run's schedule was laid over
    if cfg.get("lr_schedule") and spanned is not None and int(spanned) != total_steps:
        raise ConfigError(
            f"{run_dir}: its learning-rate schedule spans {spanned} steps; a budget of {total_steps} would "
            f"reshape it mid-run: resume with steps={spanned}, or train the new budget in another run_dir."
        )
    schedule = lr_schedule(optimizer, cfg.get("lr_schedule"), done=offset, total=total_steps)

    def steps_done(
        n_epochs,
    ):  # after epoch n_epochs (>= start_epoch), each a full pass but the last of a budget
        return min(offset + (n_epochs - start_epoch) * steps_per_epoch, total_steps)

    def validates(
        epoch,
    ):  # after epoch ``epoch`` (1-based): every eval.every epochs, or eval.every_steps steps
        if epoch == epochs:
            return True
        if every_steps:
            return steps_done(epoch) // int(every_steps) > steps_done(epoch - 1) // int(every_steps)
        return epoch % int(cfg.eval.every) == 0

    policy.train()
    for epoch in range(start_epoch, epochs):
        t0 = time.perf_counter()
        total, count, metrics = 0.0, 0, {}
        n_steps = steps_done(epoch + 1) - steps_done(epoch)  # the last epoch of a step budget may be partial
        bar = tqdm(range(n_steps), desc=f"epoch {epoch + 1}/{epochs}", disable=not cfg.progress, leave=False)
        for _ in bar:
            batch = sample()
            loss, out = optimizer_step(
                loss_module,
                optimizer,
                policy,
                adversarial(batch) if adversarial is not None else batch,
                precision=cfg.get("precision"),
            )
            if schedule is not None:
                schedule.step()
            total += float(loss)
            count += 1
            for key, value in out.items():  # the loss's detached metrics, averaged over the epoch
                if not key.startswith("loss_"):
                    metrics[key] = metrics.get(key, 0.0) + float(value)
            bar.set_postfix(loss=f"{total / count:.4f}")
        record = {
            "epoch": epoch + 1,
            "step": steps_done(epoch + 1),
            "train_loss": total / count,
            "seconds": time.perf_counter() - t0,
            **{key: value / count for key, value in metrics.items()},
        }
        if schedule is not None:
            record["lr"] = optimizer.param_groups[0]["lr"]  # the rate of the next step
        if adversarial is not None and adversarial.kind == "uap":
            record["adversarial_linf"] = adversarial.uap.linf()
        if validates(epoch + 1):
            record["image_reliance"] = image_reliance(loss_module, sample())
            t_val = time.perf_counter()
            results = evaluate_policy(env, policy, val_seeds, attack="validation")  # restores train mode
            record["val_success"] = float(results["success"].float().mean())
            record["val_seconds"] = time.perf_counter() - t_val
            if record["val_success"] >= best:
                best = record["val_success"]
                save_policy(
                    policy,
                    run_dir / "best",
                    meta={
                        "epoch": epoch + 1,
                        "step": record["step"],
                        "val_success": best,
                        "val_seeds": [val_seeds[0], val_seeds[-1]],
                        "task": task.name,
                        "data": str(data_path),
                        "data_digest": data_digest,
                        "adversarial": defence,
                    },
                )
        for key, value in record.items():
            if key != "epoch":
                logger.log_scalar(key, value, step=epoch + 1)
        history.append(record)
        log.info(json.dumps(record))
        save_policy(
            policy,
            run_dir / "final",
            meta={
                "epoch": epoch + 1,
                "task": task.name,
                "data": str(data_path),
                "data_digest": data_digest,
                "adversarial": defence,
            },
        )
        save_training_state(
            run_dir / "last",
            model=policy,
            optimizer=optimizer,
            sampler=dataset.sampler,
            info={
                "epoch": epoch + 1,
                "best_success": best,
                "history": history,
                "data_digest": data_digest,  # what these epochs were trained on (a resume checks it)
                "policy_config": dataclasses.asdict(pcfg),
                **({"lr_schedule_steps": total_steps} if schedule is not None else {}),
            },
            extra=extra,
        )
    env.close()
    summary = {
        "run_dir": str(run_dir),
        "epochs": epochs,
        "steps": steps_done(epochs),
        "steps_per_epoch": steps_per_epoch,
        "best_val_success": best,
        "history": history,
        "data": str(data_path),
        "data_digest": data_digest,
        "machine": machine_description(),
    }
    tmp = run_dir / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2))
    os.replace(tmp, run_dir / "summary.json")  # whole or not at all: TrainJob.finished reads it
    return summary
