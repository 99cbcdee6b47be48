"""Policy checkpoints: ``model.safetensors`` (the weights and buffers inference uses,
:meth:`~torchrl_uap.policies.ImagePolicy.inference_state_dict`) + ``config.json`` (algorithm, config).

Never pickle: loading runs no code from the file. A checkpoint whose weights do not fit the
architecture its config describes is rejected with the mismatching names.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path

from torchrl_uap.errors import ConfigError
from torchrl_uap.policies.registry import config_from_dict, make_policy
from torchrl_uap.resources import committed_checkpoints

__all__ = [
    "save_policy",
    "load_policy",
    "find_checkpoint",
    "checkpoint_lookup",
    "CHECKPOINT_FORMAT",
    "DEFAULT_RUNS",
]

CHECKPOINT_FORMAT = 1
DEFAULT_RUNS = "runs/policies"  # where train_policy.py writes its runs (configs/train_policy.yaml: run_dir)


def save_policy(policy, path: str | os.PathLike, *, meta: dict | None = None) -> Path:
    """Write ``policy`` to directory ``path`` (a temporary directory, then
    :func:`~torchrl_uap.rundirs.replace_dir`: a kill at any moment leaves the old checkpoint or the new
    one)."""
    from safetensors.torch import save_file

    from torchrl_uap.rundirs import replace_dir

    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)  # a write a kill cut short
    tmp.mkdir(parents=True)
    state = {k: v.detach().cpu().contiguous().clone() for k, v in policy.inference_state_dict().items()}
    save_file(state, str(tmp / "model.safetensors"))
    config = dataclasses.asdict(policy.config)
    (tmp / "config.json").write_text(
        json.dumps(
            {
                "format": CHECKPOINT_FORMAT,
                "algorithm": policy.algorithm,
                "config": config,
                "meta": meta or {},
            },
            indent=2,
        )
    )
    return replace_dir(tmp, path)


def read_checkpoint_config(path: str | os.PathLike) -> dict:
    path = Path(path)
    cfg_file = path / "config.json"
    if not cfg_file.exists():
        raise ConfigError(
            f"{path} is not a policy checkpoint: no config.json (train one with train_policy.py)."
        )
    try:
        info = json.loads(cfg_file.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"{cfg_file} is not valid JSON: {err.msg} at line {err.lineno}.") from None
    if info.get("format") != CHECKPOINT_FORMAT or "algorithm" not in info or "config" not in info:
        raise ConfigError(f"{cfg_file} is not a format-{CHECKPOINT_FORMAT} policy checkpoint.")
    return info


def load_policy(
    path: str | os.PathLike, *, eval_mode: bool = True, overrides: dict | None = None, device=None
):
    """Rebuild the policy saved in directory ``path``; raises :class:`ConfigError` on any mismatch.

    ``overrides`` replaces inference-time options of the saved config (e.g. Diffusion Policy's
    ``{"inference": "ddpm"}``); an override that changes the architecture fails the weight check.
    ``device`` moves the rebuilt policy there (default: CPU).
    """
    from safetensors.torch import load_file

    path = Path(path)
    info = read_checkpoint_config(path)
    cfg = config_from_dict(info["algorithm"], {**info["config"], **(overrides or {})})
    policy = make_policy(cfg)
    weights = path / "model.safetensors"
    if not weights.exists():
        raise ConfigError(f"{path} has a config but no model.safetensors.")
    try:
        state = load_file(str(weights))
    # noqa: BLE001 - safetensors raises several types for a bad file; nothing was run
    except Exception as err:
        raise ConfigError(
            f"{weights} is not a readable safetensors file ({type(err).__name__}: {err}); "
            "it is truncated or in another format (a checkpoint is never a pickle): write it again "
            "with train_policy.py, "
            f"or restore a committed one with `git checkout -- {weights}`."
        ) from None
    # a checkpoint holds the inference weights (save_policy) or, written before those existed, all of them
    own = min((policy.inference_state_dict(), policy.state_dict()), key=lambda o: len(set(o) ^ set(state)))
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    wrong = sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
    if missing or unexpected or wrong:
        detail = "; ".join(
            part
            for part in (
                f"missing {missing[:3]}{'...' if len(missing) > 3 else ''}" if missing else "",
                f"unexpected {unexpected[:3]}{'...' if len(unexpected) > 3 else ''}" if unexpected else "",
                f"wrong shape {wrong[:3]}{'...' if len(wrong) > 3 else ''}" if wrong else "",
            )
            if part
        )
        raise ConfigError(
            f"checkpoint {path} does not match the {info['algorithm']!r} architecture of its config: "
            f"{detail}."
        )
    policy.load_inference_state_dict(state)
    policy.checkpoint_meta = info.get("meta", {})
    if device is not None:
        policy.to(device)
    return policy.eval() if eval_mode else policy


def checkpoint_lookup(cfg) -> dict:
    """``find_checkpoint``'s ``runs`` and ``committed`` from a command's config (its ``policies`` option):
    the package's committed checkpoints stand in only where the default directory is searched.

    >>> checkpoint_lookup({"policies": "runs/policies/cpu_v2"})["committed"]
    False
    """
    runs = Path(cfg.get("policies") or DEFAULT_RUNS)
    return {"runs": runs, "committed": runs == Path(DEFAULT_RUNS)}


def find_checkpoint(
    task: str,
    policy: str,
    encoder: str,
    seed: int,
    checkpoint: str | None = None,
    *,
    runs: str | Path = DEFAULT_RUNS,
    committed: bool = True,
) -> Path:
    """``checkpoint`` if given, else ``<runs>/<task>_<policy>_<encoder>_seed<seed>/best`` (``runs``: by
    default ``runs/policies`` under the working directory, what ``train_policy.py`` writes), else, with
    ``committed``, the committed checkpoint of that name shipped with the package
    (:func:`torchrl_uap.resources.committed_checkpoints`). A study profile with checkpoints of its own
    (``profile.policies``) passes its directory and ``committed=False``: a checkpoint trained under another
    protocol never stands in.

    Examples:
        >>> find_checkpoint("lift", "bc", "small_cnn", 0, runs="runs/none").name  # the committed one
        'lift_bc_small_cnn_seed0'
    """
    if checkpoint:
        path = Path(checkpoint)
        if not (path / "config.json").exists():
            raise ConfigError(f"checkpoint {path} not found (no config.json): train it with train_policy.py.")
        return path
    name = f"{task}_{policy}_{encoder}_seed{seed}"
    trained = Path(runs) / name / "best"
    if (trained / "config.json").exists():
        return trained
    shipped = committed_checkpoints() / name
    if committed and (shipped / "config.json").exists():
        # recorded as it always was (checkpoints/<name> from a checkout): the same settings on every rerun
        try:
            return shipped.relative_to(Path.cwd())
        except ValueError:
            return shipped
    where = "" if Path(runs) == Path(DEFAULT_RUNS) else f" run_dir={Path(runs) / name}"
    raise ConfigError(
        f"no checkpoint for {name} under {runs}: run `python train_policy.py task={task} policy={policy} "
        f"seed={seed}{where}` or pass checkpoint=PATH."
    )
