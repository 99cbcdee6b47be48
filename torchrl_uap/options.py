"""Checks of an entry point's options, run before its first expensive step.

Every check raises :class:`~torchrl_uap.errors.ConfigError` with one line that names the option, the
value it got and a value that works, so ``python train_uap.py eval.episodes=-1`` stops at once instead
of after minutes of crafting.

Examples:
    >>> from omegaconf import OmegaConf
    >>> cfg = OmegaConf.create({"eval": {"episodes": 50}})
    >>> integer(cfg, "eval.episodes")
    50
    >>> integer(OmegaConf.create({"eval": {"episodes": -1}}), "eval.episodes")
    Traceback (most recent call last):
    ...
    torchrl_uap.errors.ConfigError: eval.episodes must be an integer >= 1, got -1: e.g. eval.episodes=1.
"""

from __future__ import annotations

from collections.abc import Sequence

from omegaconf import DictConfig, OmegaConf

from torchrl_uap.errors import ConfigError

__all__ = [
    "integer",
    "number",
    "choice",
    "flag",
    "check_train_uap_options",
    "check_attack_options",
    "check_train_policy_options",
    "check_evaluate_options",
]

_MISSING = object()


def _get(cfg: DictConfig, key: str):
    value = OmegaConf.select(cfg, key, default=_MISSING)
    if value is _MISSING:
        raise ConfigError(f"the config has no option {key}: add it with +{key}=VALUE or check its spelling.")
    return value


def integer(cfg: DictConfig, key: str, *, minimum: int = 1, optional: bool = False) -> int | None:
    """``cfg.<key>`` as an int ``>= minimum`` (``None`` allowed when ``optional``)."""
    value = _get(cfg, key)
    if value is None and optional:
        return None
    if isinstance(value, float) and value.is_integer():  # steps=2e4 arrives as a float
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        hint = f"e.g. {key}={minimum}" + (f" or {key}=null" if optional else "")
        raise ConfigError(
            f"{key} must be an integer >= {minimum}{' or null' if optional else ''}, got {value!r}: {hint}."
        )
    return int(value)


def number(
    cfg: DictConfig,
    key: str,
    *,
    minimum: float = 0.0,
    strict: bool = True,
    optional: bool = False,
    example: str = "0.001",
) -> float | None:
    """``cfg.<key>`` as a float ``> minimum`` (``>=`` when not ``strict``; ``None`` allowed when
    ``optional``)."""
    value = _get(cfg, key)
    if value is None and optional:
        return None
    ok = (
        not isinstance(value, bool)
        and isinstance(value, (int, float))
        and (value > minimum if strict else value >= minimum)
        and value == value
    )
    if not ok:
        bound = f"{'>' if strict else '>='} {minimum:g}"
        raise ConfigError(
            f"{key} must be a number {bound}{' or null' if optional else ''}, got {value!r}: "
            f"e.g. {key}={example}."
        )
    return float(value)


def choice(cfg: DictConfig, key: str, choices: Sequence[str]) -> str:
    """``cfg.<key>``, one of ``choices``."""
    value = _get(cfg, key)
    if value not in choices:
        raise ConfigError(
            f"{key} must be one of {', '.join(choices)}, got {value!r}: e.g. {key}={choices[0]}."
        )
    return value


def flag(cfg: DictConfig, key: str) -> bool:
    """``cfg.<key>`` as a bool (true or false, nothing else)."""
    value = _get(cfg, key)
    if not isinstance(value, bool):
        raise ConfigError(f"{key} must be true or false, got {value!r}: e.g. {key}=true.")
    return value


def _common(cfg: DictConfig) -> None:
    from torchrl_uap.envs import get_task
    from torchrl_uap.runtime import resolve_device

    get_task(cfg.task)
    integer(cfg, "seed", minimum=0)
    integer(cfg, "image_size", minimum=8)
    integer(cfg, "num_threads")
    flag(cfg, "progress")
    resolve_device(cfg.get("device"))


def check_train_uap_options(cfg: DictConfig) -> None:
    """Every option of ``train_uap.py`` (configs/train_uap.yaml), before a checkpoint is loaded."""
    _common(cfg)
    check_attack_options(cfg)


def check_attack_options(cfg: DictConfig) -> None:
    """The ``attack`` and ``eval`` options of a ``train_uap`` config: what the managed attack of any policy
    reads."""
    from pathlib import Path

    from torchrl_uap.transforms.uap import _check_eps

    _check_eps(number(cfg, "attack.eps", example="0.0627"))
    number(cfg, "attack.alpha", optional=True, example="0.0078")
    integer(cfg, "attack.epochs")
    choice(cfg, "attack.source", ("dataset", "closed_loop"))
    choice(cfg, "attack.labels", ("dataset", "policy"))
    integer(cfg, "attack.batch_size")
    if OmegaConf.select(cfg, "attack.eot") is not None:
        integer(cfg, "attack.eot")
    integer(cfg, "attack.max_frames", optional=True)
    integer(cfg, "attack.collect_if_missing", minimum=0)
    integer(cfg, "attack.closed_loop_episodes")
    integer(cfg, "attack.select_every")
    integer(cfg, "attack.select_episodes")
    dataset = _get(cfg, "attack.dataset")
    if dataset and not Path(dataset).exists():
        raise ConfigError(
            f"attack.dataset={dataset} does not exist: collect it with "
            f"`python -m torchrl_uap.collect_demos task={cfg.task} out={dataset}` or leave it null."
        )
    integer(cfg, "eval.episodes")
    integer(cfg, "eval.horizon")
    flag(cfg, "eval.clean")
    flag(cfg, "eval.random")
    if OmegaConf.select(cfg, "eval.keep_frames") is not None:
        integer(cfg, "eval.keep_frames", minimum=0)


def check_online_options(cfg: DictConfig, key: str = "pgd") -> None:
    """The per-step PGD options ``cfg.<key>`` (``steps``, ``alpha``, ``labels``, and ``eot``) of an online
    attack (:class:`~torchrl_uap.attacks.OnlineAttack`)."""
    from torchrl_uap.attacks.online import LABELS

    example = f"e.g. {key}={{steps:10,alpha:null,labels:attacker}}"
    options = OmegaConf.select(cfg, key)
    if not isinstance(options, DictConfig):
        raise ConfigError(f"{key}={options!r}: give a mapping, {example}.")
    unknown = sorted(set(options) - {"steps", "alpha", "labels", "eot"})
    if unknown:
        raise ConfigError(
            f"{key}.{unknown[0]}: unknown; {key} takes steps, alpha, labels and eot, {example}."
        )
    integer(cfg, f"{key}.steps")
    number(cfg, f"{key}.alpha", optional=True, example="0.0157")
    if options.get("labels") is not None:
        choice(cfg, f"{key}.labels", LABELS)
    if options.get("eot") is not None:
        integer(cfg, f"{key}.eot")


def check_evaluate_options(cfg: DictConfig) -> None:
    """Every option of ``python -m torchrl_uap.experiments.evaluate`` (configs/evaluate.yaml), before
    loading."""
    from torchrl_uap.envs import get_task
    from torchrl_uap.runtime import resolve_device

    get_task(cfg.task)
    integer(cfg, "image_size", minimum=8)
    integer(cfg, "episodes")
    integer(cfg, "horizon")
    integer(cfg, "num_threads")
    flag(cfg, "progress")
    resolve_device(cfg.get("device"))
    choice(cfg, "split", ("test", "validation"))
    seeds = _get(cfg, "train_seeds")
    if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
        raise ConfigError(
            f"train_seeds must list training seeds (integers >= 0), got {seeds!r}: e.g. train_seeds=[0,1,2]."
        )


def check_train_policy_options(cfg: DictConfig) -> None:
    """Every option of ``train_policy.py`` (configs/train_policy.yaml), before the demos are read."""
    _common(cfg)
    if OmegaConf.select(cfg, "adversarial"):
        from torchrl_uap.transforms.uap import _check_eps

        example = "e.g. adversarial={kind:uap,eps:0.0627}"
        if not isinstance(cfg.adversarial, DictConfig):
            raise ConfigError(f"adversarial={cfg.adversarial!r}: give a mapping, {example}.")
        kind = choice(cfg, "adversarial.kind", ("uap", "noise"))
        unknown = sorted(set(cfg.adversarial) - {"kind", "eps", "alpha"})
        if unknown:
            raise ConfigError(
                f"adversarial.{unknown[0]}: unknown; adversarial takes kind, eps and (uap only) alpha, "
                f"{example}."
            )
        _check_eps(number(cfg, "adversarial.eps", example="0.0627"))
        if OmegaConf.select(cfg, "adversarial.alpha") is not None:
            if kind == "noise":
                raise ConfigError(
                    "adversarial.alpha is the step of the UAP's ascent and uniform noise takes none: "
                    "leave it out with adversarial.kind=noise."
                )
            number(cfg, "adversarial.alpha", example="0.0078")
    integer(cfg, "epochs")
    integer(cfg, "steps", optional=True)
    integer(cfg, "batch_size")
    number(cfg, "lr", example="0.0003")
    if OmegaConf.select(cfg, "lr_schedule"):
        from torchrl_uap.training import LR_SCHEDULES

        if not isinstance(cfg.lr_schedule, DictConfig):
            raise ConfigError(
                f"lr_schedule={cfg.lr_schedule!r}: give a mapping, "
                "e.g. lr_schedule={name:cosine,warmup_steps:500}."
            )
        unknown = sorted(set(cfg.lr_schedule) - {"name", "warmup_steps"})
        if unknown:
            raise ConfigError(
                f"lr_schedule.{unknown[0]}: unknown; lr_schedule takes name and warmup_steps, "
                "e.g. lr_schedule={name:cosine,warmup_steps:500}."
            )
        choice(cfg, "lr_schedule.name", LR_SCHEDULES)
        if "warmup_steps" in cfg.lr_schedule:
            integer(cfg, "lr_schedule.warmup_steps", minimum=0, optional=True)
    number(cfg, "weight_decay", strict=False, example="0")
    from torchrl_uap.training import PRECISIONS

    precision = OmegaConf.select(cfg, "precision")
    if precision is not None and precision not in PRECISIONS:
        raise ConfigError(
            f"precision={precision!r}: leave it out for float32 (precision=null) or give one of "
            f"{', '.join(PRECISIONS)}, e.g. precision=bf16."
        )
    integer(cfg, "eval.every")
    integer(cfg, "eval.every_steps", optional=True)
    integer(cfg, "eval.episodes")
    integer(cfg, "eval.horizon")
