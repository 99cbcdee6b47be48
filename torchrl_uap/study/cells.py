"""The study's cells and where they are stored: what a finished cell is, read from disk alone.

:class:`Cell` names one evaluation of the study; :class:`CellStore` knows, for a study config, which
checkpoint and perturbation files a cell depends on, where it lives (``<root>/<task>/cells/<name>``) and
whether it is complete (:meth:`CellStore.done`); :func:`uap_dir` is where a UAP lives. Nothing here loads a
policy or an
environment: the runner (:class:`~torchrl_uap.study.runner._Study`) adds those to compute cells, and the
    floor rule
(:mod:`~torchrl_uap.study.floor`) reads clean cells through the same store, so that the training experiment
can use it without the runner.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from torchrl_uap.errors import ConfigError
from torchrl_uap.rundirs import changed_settings, file_digest, is_complete, policy_overrides
from torchrl_uap.study.queue import training_in_progress

__all__ = ["Cell", "CellStore", "uap_dir"]


@dataclasses.dataclass(frozen=True)
class Cell:
    """One evaluation of the study.

    Examples:
        >>> Cell("lift", "bc", 0, "dp", 2, 16, 10, 200).name
        'bc_seed0__dp_seed2__eps16_n10_h200'
        >>> Cell("lift", "bc", 0, "dp", 2, 16, 10, 200).kind, Cell("lift", "dp", 0, "dp", 2, 16, 10, 200).kind
        ('blackbox', 'greybox')
    """

    task: str
    attacker: str  # "clean" | "random" | the algorithm whose UAP is applied
    source_seed: int | None  # training seed of the UAP's source policy (None for clean / random)
    target: str
    target_seed: int
    eps255: float  # ε in units of 1/255 of the [0, 1] pixel range
    episodes: int
    horizon: int

    @property
    def eps(self) -> float:
        return float(self.eps255) / 255.0

    @property
    def uses_uap(self) -> bool:
        return self.attacker not in ("clean", "random")

    @property
    def kind(self) -> str:
        if not self.uses_uap:
            return self.attacker
        if self.attacker != self.target:
            return "blackbox"
        return "whitebox" if self.source_seed == self.target_seed else "greybox"

    @property
    def name(self) -> str:
        source = f"_seed{self.source_seed}" if self.source_seed is not None else ""
        return (
            f"{self.attacker}{source}__{self.target}_seed{self.target_seed}__eps{self.eps255:g}"
            f"_n{self.episodes}_h{self.horizon}"
        )

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def uap_dir(root: Path, task: str, algo: str, encoder: str, seed: int, eps255: float) -> Path:
    return Path(root) / task / "uaps" / f"{algo}_{encoder}_seed{seed}_eps{eps255:g}"


class CellStore:
    """The cells of a study config as stored: their input files, their directory and whether they are done."""

    def __init__(self, cfg: DictConfig):
        self.cfg = cfg
        self.root = Path(cfg.root)
        self.encoder = str(cfg.profile.encoder)

    # ------------------------------------------------------------------ inputs
    def checkpoint(self, algo: str, seed: int) -> Path:
        from torchrl_uap.policies.checkpoint import checkpoint_lookup, find_checkpoint

        # the package's committed checkpoints stand in only where the study keeps the default directory
        lookup = checkpoint_lookup(self.cfg)
        try:
            ckpt = find_checkpoint(str(self.cfg.task), algo, self.encoder, seed, **lookup)
        except ConfigError:  # the study's own recipe trains it (not train_policy's defaults)
            raise ConfigError(
                f"no checkpoint {self.cfg.task}_{algo}_{self.encoder}_seed{seed} under {lookup['runs']}: "
                f"train it with `python -m torchrl_uap.study.run profile={self.cfg.profile.name} "
                f"experiment=train task={self.cfg.task} algorithms=[{algo}] train_seeds=[{seed}]`."
            ) from None
        if training_in_progress(ckpt.parent):  # its best may still change: evaluating it now would be wasted
            raise ConfigError(
                f"{ckpt.parent} is still training (or stopped before its last epoch): finish it "
                "(experiment=train resumes it), then rerun."
            )
        return ckpt

    def overrides(self, algo: str) -> dict:
        """Inference-time options this study sets for ``algo``'s checkpoints (``policy_overrides.<algo>``)."""
        return policy_overrides((self.cfg.get("policy_overrides") or {}).get(algo))

    def uap_file(self, cell: Cell) -> Path:
        return (
            uap_dir(self.root, cell.task, cell.attacker, self.encoder, cell.source_seed, cell.eps255)
            / "uap.safetensors"
        )

    def uap_settings(self, cell: Cell, ckpt: Path) -> dict:
        """What the cell's UAP is crafted with (its directory's ``config.json``): the attack-strength check
        (``attack.strengthen``) only at the ε of ``strengthen_eps255`` (Table I's; every ε when unset)."""
        attack = OmegaConf.merge(self.cfg.attack, {"eps": cell.eps})
        only = self.cfg.get("strengthen_eps255")
        if (
            attack.get("strengthen") is not None
            and only is not None
            and float(cell.eps255) not in map(float, only)
        ):
            attack.strengthen = None
        return {
            "attack": OmegaConf.to_container(attack, resolve=True),
            "checkpoint": str(ckpt),
            "weights": file_digest(ckpt / "model.safetensors"),
            "task": cell.task,
            "horizon": cell.horizon,
            "policy_overrides": self.overrides(cell.attacker),
        }

    @staticmethod
    def _reusable(out: Path, settings: dict, ckpt: Path) -> bool:
        """Whether ``out`` holds a finished UAP made with ``settings``; one made otherwise is refused, not
        reused."""
        if not (out / "uap.safetensors").exists():
            return False
        if not (out / "config.json").exists():
            raise ConfigError(
                f"{out} holds a UAP without the config.json it was crafted with: delete that "
                "directory to craft it again."
            )
        changed = changed_settings(json.loads((out / "config.json").read_text()), settings)
        if "weights" in changed:
            raise ConfigError(
                f"{out} was crafted on other weights than {ckpt} holds now (retrained?): "
                "delete that directory to craft it again."
            )
        if changed:
            raise ConfigError(
                f"{out} was crafted with other settings ({', '.join(changed)}) than this run asks for: "
                "delete that directory to craft it again, or set root= to a new study directory."
            )
        return True

    # ------------------------------------------------------------------ cells
    def inputs(self, cell: Cell) -> tuple[Path, list[Path]]:
        """The target checkpoint and the files the cell's result depends on; ``ConfigError`` if one is
        missing, still training, or (a stored UAP) made with other settings than this run's."""
        ckpt = self.checkpoint(cell.target, cell.target_seed)
        files = [ckpt / "model.safetensors"]
        if cell.uses_uap:
            files.append(self.uap_file(cell))
            source = self.checkpoint(cell.attacker, cell.source_seed)
            self._reusable(files[-1].parent, self.uap_settings(cell, source), source)
        return ckpt, files

    def identity(self, cell: Cell) -> dict:
        from torchrl_uap.collectors import test_seeds

        seeds = test_seeds(cell.episodes)
        return {
            "cell": cell.to_dict(),
            "seeds": [seeds[0], seeds[-1]],
            "encoder": self.encoder,
            "policy_overrides": self.overrides(cell.target),
        }

    def path(self, cell: Cell) -> Path:
        return self.root / cell.task / "cells" / cell.name

    def longer(self, cell: Cell) -> Cell | None:
        """A complete cell of the same evaluation over more test seeds whose first ``cell.episodes`` episodes
        all ran (none failed), the longest; ``None`` if there is none. Its first episodes are ``cell``'s own:
        the test seeds of ``n`` episodes are the first ``n`` of any more, and everything an episode draws is
        seeded by its test seed."""
        import re

        from tensordict import TensorDict

        head = f"{dataclasses.replace(cell, episodes=0).name.rsplit('_n0_h', 1)[0]}_n"
        found = []
        for path in (self.root / cell.task / "cells").glob(f"{head}*_h{cell.horizon}"):
            n = re.fullmatch(rf"{re.escape(head)}(\d+)_h{cell.horizon}", path.name)
            if n is not None and int(n.group(1)) > cell.episodes:
                found.append(dataclasses.replace(cell, episodes=int(n.group(1))))
        for other in sorted(found, key=lambda c: -c.episodes):
            if self.done(other) and not bool(
                TensorDict.load_memmap(self.path(other))["failed"][: cell.episodes].any()
            ):
                return other
        return None

    def done(self, cell: Cell) -> bool:
        try:
            ckpt, files = self.inputs(cell)
        except ConfigError:
            return False
        if cell.uses_uap and not files[-1].exists():
            return False
        return is_complete(self.path(cell), self.identity(cell), files)
