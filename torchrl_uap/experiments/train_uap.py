"""Craft a white-box UAP against a trained policy (Algorithm 1), select it on validation seeds,
then report clean vs random-noise vs UAP success on test seeds: :func:`torchrl_uap.attacks.run_attack` on this
project's checkpoints (any other policy: :func:`torchrl_uap.attacks.attack_policy`).

Every stage writes its output as soon as it is done (snapshots, the selected δ, one results
TensorDict per condition) and a rerun of the same command skips what is already there.
"""

from __future__ import annotations

from pathlib import Path

import torch
from omegaconf import DictConfig

from torchrl_uap.attacks.pipeline import check_attack_cfg, format_table, run_attack
from torchrl_uap.cli import entry_point
from torchrl_uap.errors import ConfigError, UserInputError
from torchrl_uap.policies.checkpoint import checkpoint_lookup, find_checkpoint
from torchrl_uap.rundirs import policy_overrides
from torchrl_uap.runtime import cpu_math, resolve_device

__all__ = ["train_uap", "resolve_checkpoint", "load_checkpoint_policy", "user_target", "main"]


def resolve_checkpoint(cfg: DictConfig) -> Path:
    """``cfg.checkpoint``, else the train_policy run of this task/policy/seed under ``cfg.policies``, else
    (for the default directory) the committed one."""
    return find_checkpoint(
        cfg.task, cfg.policy.name, cfg.policy.encoder, int(cfg.seed), cfg.checkpoint, **checkpoint_lookup(cfg)
    )


def train_uap(cfg: DictConfig) -> dict:
    """Craft (or resume) the UAP of ``cfg`` in ``cfg.out_dir``, then test clean / random / UAP on the test
    seeds.

    The attacked policy is the checkpoint of ``cfg.task`` / ``cfg.policy`` / ``cfg.seed`` (or
    ``cfg.checkpoint``), or the :class:`~torchrl_uap.attacks.AttackTarget` that the factory ``cfg.target``
    returns. Every option is checked first (:func:`~torchrl_uap.options.check_train_uap_options`), then the
    policy is loaded: bad input ends in a one-line error before anything is crafted.
    """
    from torchrl_uap.options import check_train_uap_options

    check_train_uap_options(cfg)
    with cpu_math(cfg.get("num_threads", 2)):
        return _train_uap(cfg)


def user_target(cfg: DictConfig):
    """The :class:`~torchrl_uap.attacks.AttackTarget` that ``cfg.target`` (a Hydra ``_target_`` factory)
    builds."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    from torchrl_uap.attacks import AttackTarget

    if "_target_" not in cfg.target:
        raise ConfigError(
            "target= needs a factory: target={_target_:my_module.make_target} (a function returning "
            "an AttackTarget, my_module on PYTHONPATH)."
        )
    if str(cfg.out_dir).startswith(f"runs/uap/{cfg.task}_{cfg.policy.name}_seed"):
        raise ConfigError(
            "a policy of your own needs its own out_dir (the default is this project's "
            f"{cfg.policy.name} checkpoint's): add out_dir=runs/uap/<name>."
        )
    try:
        made = instantiate(cfg.target, _convert_="all")
    except InstantiationException as err:
        cause = err.__cause__ or err
        if isinstance(cause, UserInputError):
            raise cause from None  # the factory's own one-line error
        first = str(cause).splitlines()[0] if str(cause) else ""
        hint = "; is its module on PYTHONPATH?" if isinstance(cause, (ImportError, AttributeError)) else ""
        raise ConfigError(
            f"target._target_={cfg.target._target_} could not be built ({type(cause).__name__}: "
            f"{first}){hint}"
        ) from None
    if not isinstance(made, AttackTarget):
        raise ConfigError(
            f"target._target_={cfg.target._target_} returned a {type(made).__name__}, not an "
            "AttackTarget: return AttackTarget(policy, loss) (torchrl_uap.attacks)."
        )
    return made


def load_checkpoint_policy(cfg: DictConfig):
    """``(policy, checkpoint, identity)``: the checkpoint of ``cfg`` (:func:`resolve_checkpoint`) loaded with
    its inference-time ``policy_overrides`` on ``cfg.device``, checked against ``cfg.image_size``."""
    from torchrl_uap.policies import load_policy

    ckpt = resolve_checkpoint(cfg)
    overrides = policy_overrides(cfg.get("policy_overrides"))
    policy = load_policy(ckpt, overrides=overrides, device=resolve_device(cfg.get("device")))
    if policy.config.image_size != int(cfg.image_size):
        raise ConfigError(
            f"checkpoint {ckpt} was trained at {policy.config.image_size}px but image_size={cfg.image_size}."
        )
    return policy, ckpt, {"policy_overrides": overrides}


def _train_uap(cfg: DictConfig) -> dict:
    check_attack_cfg(cfg.attack)
    torch.manual_seed(int(cfg.seed))
    if cfg.get("target"):  # a policy of the user's own: no checkpoint of this project's
        return run_attack(cfg, user_target(cfg))
    policy, ckpt, identity = load_checkpoint_policy(cfg)
    return run_attack(cfg, policy, checkpoint=ckpt, identity=identity)


@entry_point("train_uap")
def main(cfg: DictConfig) -> None:
    """``python train_uap.py`` / ``torchrl-uap-train-uap``: :func:`train_uap`, then its table on stdout."""
    summary = train_uap(cfg)
    print(
        f"\n{summary['task']} / {summary['policy']} ({summary['encoder']}, {summary['image_size']}px), "
        f"{summary['test_episodes']} test episodes, horizon {summary['horizon']}:"
    )
    print(format_table(summary["rows"]))
    print(f"results, uap.safetensors and uap.png in {cfg.out_dir}")


if __name__ == "__main__":
    main()
