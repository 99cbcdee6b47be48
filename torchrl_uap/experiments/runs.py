"""Run directories that survive kills: a rerun must continue the same run, never a different one."""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import json
import os
import shutil
import socket
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from torchrl_uap.errors import ConfigError

__all__ = ["claim_run_dir", "changed_settings", "cached_results", "is_complete", "find_checkpoint", "file_digest",
           "input_parts", "CellLock", "cpu_math", "estimate_minutes", "policy_overrides", "print_dry_run",
           "resolve_device", "seconds_left", "training_in_progress"]


def claim_run_dir(cfg_file: Path, settings: dict, *, resuming: bool, ignore: tuple[str, ...], what: str) -> None:
    """Write ``settings`` to ``cfg_file``; if a run is being resumed there, refuse other settings.

    Keys in ``ignore`` (progress bars, thread counts, evaluation budgets) may change between reruns;
    an option added since the run began is no change while it keeps its empty default (``{}``, ``None``).
    """
    if cfg_file.exists() and resuming:
        changed = changed_settings(json.loads(cfg_file.read_text()), settings, ignore=ignore)
        if changed:
            raise ConfigError(
                f"{cfg_file.parent} holds {what} with different settings ({', '.join(changed)}): "
                "pick another directory or delete it to start over."
            )
    cfg_file.parent.mkdir(parents=True, exist_ok=True)
    cfg_file.write_text(json.dumps(settings, indent=2))


def changed_settings(old: dict, new: dict, *, ignore: tuple[str, ...] = ()) -> list[str]:
    """The top-level keys whose values differ between ``old`` and ``new`` (sorted), leaving out ``ignore``
    and keys ``new`` added with an empty default (``{}``, ``[]``, ``None``)."""
    new_empty = {k for k in set(new) - set(old) if new[k] in (None, {}, [])}
    return sorted(k for k in set(old) | set(new) if k not in ignore and k not in new_empty and old.get(k) != new.get(k))


def print_dry_run(status: dict[str, tuple[str, str]], states: Sequence[str]) -> dict[str, int]:
    """Print a dry run's ``<state> <name> (why)`` lines; returns how many entries are in each of ``states``."""
    for name, (state, why) in status.items():
        print(f"{state:8s} {name}" + (f" ({why})" if why else ""))
    return {k: sum(state == k for state, _ in status.values()) for k in states}


def training_in_progress(run_dir: str | os.PathLike) -> bool:
    """Whether the ``train_policy`` run in ``run_dir`` has epochs after its last finish: it is training
    right now, or was stopped before its last epoch (its ``best`` may still change)."""
    run_dir = Path(run_dir)
    state = run_dir / "last" / "state.json"
    if not state.exists():
        return False  # not a train_policy run (e.g. a committed checkpoint)
    last = int(json.loads(state.read_text())["info"]["epoch"])
    try:
        finished = int(json.loads((run_dir / "summary.json").read_text())["epochs"])
    except (OSError, ValueError, KeyError):
        return True
    return last > finished


def seconds_left(deadline) -> float | None:
    """Seconds until ``deadline`` (an ISO 8601 time; without a zone, this machine's), ``None`` for none."""
    if deadline in (None, ""):
        return None
    try:
        when = datetime.datetime.fromisoformat(str(deadline))
    except ValueError:
        raise ConfigError(f"deadline={deadline!r} is not an ISO 8601 time: use e.g. deadline=2026-12-15T06:20:00+00:00 "
                          "(`date -Iseconds -d '+150 min'` prints one) or deadline=null.") from None
    return when.timestamp() - time.time()


def max_new(cfg) -> int | None:
    """``cfg.max_new``: how many new cells (``experiment=train``: checkpoints) a run computes before it returns;
    ``None`` for all. A lane that reruns its experiments after each one takes a checkpoint trained meanwhile first."""
    limit = cfg.get("max_new")
    if limit is None:
        return None
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ConfigError(f"max_new={limit!r} is not a positive whole number: use e.g. max_new=1 (one new cell, "
                          "then return) or max_new=null (all).")
    return limit


def limit_reached(limit: int | None, new: Sequence) -> bool:
    """Whether the run has computed its ``max_new`` (:func:`max_new`) new results ``new``."""
    return limit is not None and len(new) >= limit


def estimate_minutes(profile, key: str, task: str, algo: str) -> float | None:
    """The profile's deadline estimate ``profile[key][algo]`` (minutes, measured on Lift: ``train_minutes`` or
    ``craft_minutes``) times its ``task_cost[task]`` (1 where it names none); ``None`` where it has no such entry."""
    minutes = (profile.get(key) or {}).get(algo)
    if minutes is None:
        return None
    return float(minutes) * float((profile.get("task_cost") or {}).get(task, 1.0))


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


def _flushing_denormals() -> bool:
    import torch

    return torch.tensor([1e-39]).mul(1.0).item() == 0.0  # 1e-39 is a float32 subnormal: zero when flushed


@contextlib.contextmanager
def cpu_math(num_threads: int):
    """Run the block on ``num_threads`` CPU threads with subnormal floats flushed to zero; both are put
    back as they were on exit (they are process-wide: a test or caller in the same process is not left
    in flush-to-zero mode).

    Trained networks carry tiny activations and gradients; computing on subnormals made a trained Can IBC
    step 3.7x slower on this CPU (``benchmarks/bench_denormals.py``). Flushing changes results only in
    values below ~1e-38.

    >>> import torch
    >>> with cpu_math(1):
    ...     torch.tensor([1e-39]).mul(1.0).item()
    0.0
    >>> torch.tensor([1e-39]).mul(1.0).item() > 0
    True
    """
    import numpy as np
    import torch

    for dtype in (np.float16, np.float32, np.float64):  # numpy caches these; met first while flushing, it warns
        np.finfo(dtype)
    threads, flushing = torch.get_num_threads(), _flushing_denormals()
    torch.set_num_threads(int(num_threads))
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(flushing)
        torch.set_num_threads(threads)


def resolve_device(name: str | None):
    """The torch device of a ``device`` option: ``cpu``, ``cuda``, ``cuda:K`` or ``auto`` (a GPU when
    there is one). Networks and batches go there; simulation and perturbations stay on the CPU."""
    import torch

    name = "auto" if name is None else str(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError as err:
        raise ConfigError(f"device={name!r} is not a torch device ({err}); use device=cpu, cuda or auto.") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device={name} but this machine has no CUDA GPU for torch: use device=cpu or device=auto.")
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"device={name!r}: only cpu and cuda are supported; use device=cpu, cuda or auto.")
    return device


def policy_overrides(node) -> dict:
    """A ``policy_overrides`` config node (``{field: value}``, or ``None``) as a plain dict for
    :func:`~torchrl_uap.policies.load_policy` and for cell identities."""
    from omegaconf import DictConfig, OmegaConf

    if node is None:
        return {}
    if isinstance(node, DictConfig):
        node = OmegaConf.to_container(node, resolve=True)
    if not isinstance(node, dict):
        raise ConfigError(f"policy_overrides must map option names to values (e.g. +policy_overrides.ddim_eta=1.0), "
                          f"got {node!r}.")
    return dict(node)


def file_digest(path: str | os.PathLike) -> str:
    """Short SHA-256 of a file: what identifies a checkpoint or a perturbation inside a cell's identity."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]


def cell_identity(identity: dict | None, inputs: Sequence[str | os.PathLike]) -> dict | None:
    """``identity`` plus the digest of every input file (checkpoint weights, perturbation)."""
    if identity is None and not inputs:
        return None
    return json.loads(json.dumps({**(identity or {}), "inputs": {str(p): file_digest(p) for p in inputs}}))


def input_parts(path: str | os.PathLike) -> tuple[str, ...]:
    """How a cell's input file is named wherever its study lives: its last three path parts,
    ``(<run>, "best", "model.safetensors")`` for a checkpoint, ``("uaps", <name>, "uap.safetensors")`` for a UAP."""
    return Path(path).parts[-3:]


def _portable(identity: dict | None) -> dict | None:
    """``identity`` with its inputs named by :func:`input_parts`: a study root moved or renamed keeps its cells."""
    if not identity or "inputs" not in identity:
        return identity
    return {**identity, "inputs": {"/".join(input_parts(p)): d for p, d in identity["inputs"].items()}}


def _load_complete(path: Path, identity: dict | None, inputs: Sequence[str | os.PathLike] = ()):
    """The stored cell, or ``None`` (with the reason printed) when it is missing, stale or corrupt."""
    from tensordict import TensorDict

    if not (path / "COMPLETE").exists():
        return None
    if identity is not None:
        stored_file = path / "identity.json"
        if not stored_file.exists():
            # written before cells carried identities: keep it only if it is newer than all its inputs
            newest = max((os.path.getmtime(p) for p in inputs), default=0.0)
            if (path / "COMPLETE").stat().st_mtime < newest:
                print(f"{path}: older than its checkpoint/perturbation: recomputing")
                return None
            stored_file.write_text(json.dumps(identity, indent=2))
        try:
            stored = json.loads(stored_file.read_text())
        except (OSError, json.JSONDecodeError):
            stored = None
        if _portable(stored) != _portable(identity):
            print(f"{path}: stored for other inputs (checkpoint, perturbation or seeds changed): recomputing")
            return None
    try:
        return TensorDict.load_memmap(path)
    except Exception as err:  # a truncated or hand-edited cell: redo it rather than fail the study
        print(f"{path}: unreadable ({type(err).__name__}: {err}): recomputing")
        return None


def cached_results(path: Path, run: Callable[[Path], object], identity: dict | None = None,
                   inputs: Sequence[str | os.PathLike] = ()):
    """The results TensorDict at ``path`` if complete, else ``run(tmp)`` writes it and it is published.

    ``run`` memmaps its results into the temporary directory it is given; only a finished cell
    is renamed into place (with a ``COMPLETE`` marker), so a kill never leaves half a cell.
    ``identity`` (JSON-able: seeds, horizon, …) and the digests of the ``inputs`` files (checkpoint
    weights, perturbation) are stored beside the results; a complete cell whose identity differs —
    the checkpoint was retrained, say — or that no longer loads is computed again, not reused.
    """
    from tensordict import TensorDict

    path = Path(path)
    identity = cell_identity(identity, inputs)
    done = _load_complete(path, identity, inputs)
    if done is not None:
        return done
    tmp = path.with_name(path.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    run(tmp)
    if identity is not None:
        (tmp / "identity.json").write_text(json.dumps(identity, indent=2))
    (tmp / "COMPLETE").write_text("")
    shutil.rmtree(path, ignore_errors=True)
    tmp.rename(path)
    return TensorDict.load_memmap(path)


def is_complete(path: Path, identity: dict | None = None, inputs: Sequence[str | os.PathLike] = ()) -> bool:
    """Whether :func:`cached_results` would reuse the cell at ``path``."""
    return _load_complete(Path(path), cell_identity(identity, inputs), inputs) is not None


class CellLock:
    """An exclusive claim on a cell (or a perturbation) by one process, so that several workers
    running the same study never compute the same thing twice.

    The claim is a ``<path>.lock`` file created with ``O_EXCL`` holding the owner's host and pid; a
    claim whose process is gone (a killed worker) is stale and taken over.

    Examples:
        >>> import tempfile, pathlib
        >>> cell = pathlib.Path(tempfile.mkdtemp()) / "cell"
        >>> with CellLock(cell) as mine:
        ...     mine, CellLock(cell).acquire()
        (True, False)
    """

    def __init__(self, path: str | os.PathLike):
        self.file = Path(str(path) + ".lock")
        self.held = False

    def _owner_alive(self) -> bool:
        try:
            host, pid = self.file.read_text().split(":")
        except (OSError, ValueError):
            return False  # unreadable: treat as stale (its writer died between create and write)
        if host != socket.gethostname():
            return True  # another machine's worker: cannot check, assume alive
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True

    def claimed_by_other(self) -> bool:
        """Whether a live process other than this one holds the claim (read only: nothing taken over)."""
        return not self.held and self.file.exists() and self._owner_alive()

    def acquire(self) -> bool:
        self.file.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.file, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                if self._owner_alive():
                    return False
                self.file.unlink(missing_ok=True)  # stale claim of a dead worker
                continue
            with os.fdopen(fd, "w") as f:
                f.write(f"{socket.gethostname()}:{os.getpid()}")
            self.held = True
            return True
        return False

    def release(self) -> None:
        if self.held:
            self.file.unlink(missing_ok=True)
            self.held = False

    def __enter__(self) -> bool:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
