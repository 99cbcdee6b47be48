"""Run directories that survive kills: a rerun must continue the same run, never a different one."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

from torchrl_uap.errors import ConfigError

__all__ = ["claim_run_dir", "cached_results", "find_checkpoint"]


def claim_run_dir(cfg_file: Path, settings: dict, *, resuming: bool, ignore: tuple[str, ...], what: str) -> None:
    """Write ``settings`` to ``cfg_file``; if a run is being resumed there, refuse other settings.

    Keys in ``ignore`` (progress bars, thread counts, evaluation budgets) may change between reruns.
    """
    if cfg_file.exists() and resuming:
        old = json.loads(cfg_file.read_text())
        changed = sorted(k for k in set(old) | set(settings) if k not in ignore and old.get(k) != settings.get(k))
        if changed:
            raise ConfigError(
                f"{cfg_file.parent} holds {what} with different settings ({', '.join(changed)}): "
                "pick another directory or delete it to start over."
            )
    cfg_file.parent.mkdir(parents=True, exist_ok=True)
    cfg_file.write_text(json.dumps(settings, indent=2))


def find_checkpoint(task: str, policy: str, encoder: str, seed: int, checkpoint: str | None = None) -> Path:
    """``checkpoint`` if given, else ``runs/policies/<task>_<policy>_<encoder>_seed<seed>/best``, else
    the committed ``checkpoints/<same>``."""
    if checkpoint:
        path = Path(checkpoint)
        if not (path / "config.json").exists():
            raise ConfigError(f"checkpoint {path} not found (no config.json): train it with train_policy.py.")
        return path
    name = f"{task}_{policy}_{encoder}_seed{seed}"
    for path in (Path("runs/policies") / name / "best", Path("checkpoints") / name):
        if (path / "config.json").exists():
            return path
    raise ConfigError(
        f"no checkpoint for {name}: run `python train_policy.py task={task} policy={policy} seed={seed}` "
        "or pass checkpoint=PATH."
    )


def cached_results(path: Path, run: Callable[[Path], object]):
    """The results TensorDict at ``path`` if complete, else ``run(tmp)`` writes it and it is published.

    ``run`` memmaps its results into the temporary directory it is given; only a finished cell
    is renamed into place (with a ``COMPLETE`` marker), so a kill never leaves half a cell.
    """
    from tensordict import TensorDict

    path = Path(path)
    if (path / "COMPLETE").exists():
        return TensorDict.load_memmap(path)
    tmp = path.with_name(path.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    run(tmp)
    (tmp / "COMPLETE").write_text("")
    shutil.rmtree(path, ignore_errors=True)
    tmp.rename(path)
    return TensorDict.load_memmap(path)
