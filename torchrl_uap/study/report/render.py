"""Rendering the report: :func:`write_report` puts together, from a study root or an archive of one, the
header (what was rendered from, on which machines, what was left out), the tables, the claims, the
checkpoints and the videos into ``<out_dir>/README.md`` (exporting the archive first, when asked);
:func:`main` is the Hydra command (``python -m torchrl_uap.study.report``, on ``configs/report.yaml``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from omegaconf import DictConfig

from torchrl_uap.cli import entry_point
from torchrl_uap.errors import ConfigError
from torchrl_uap.study.report.claims import _against_paper, _claims, _first_seed_claims
from torchrl_uap.study.report.earlier import against_earlier
from torchrl_uap.study.report.load import _episodes, _machines, _manifest, drop_stale, load_cells
from torchrl_uap.study.report.media import _media
from torchrl_uap.study.report.tables import (
    _beside_paper,
    _checkpoints,
    _first_seed_entries,
    _sweep,
    _targets,
    _transfer,
    _transfer_beside_paper,
    _uap_rows,
    _whitebox,
)
from torchrl_uap.study.report.verdicts import _judge, _stability

__all__ = ["write_report", "main"]


def write_report(
    root: str | Path,
    tasks: Sequence[str],
    out_dir: str | Path,
    *,
    archive: str | Path | None = None,
    policies: str | Path = "runs/policies",
    carry_mb: float = 16.0,
    weights_mb: float = 25.0,
    earlier: str | Path | None = None,
    earlier_policies: str | Path = "runs/policies",
    targets: Mapping | None = None,
    missed_targets: Mapping | None = None,
    verdict_changes: Mapping | None = None,
) -> Path:
    """Render the study's report for ``tasks`` from ``root`` (a study root or an archive of one) into
    ``out_dir``; returns its README. With ``archive``, the results it renders are first exported there
    (:func:`~torchrl_uap.study.archive.export_archive`, carrying unfinished training runs of at most
    ``carry_mb`` megabytes and finished checkpoints' weights of at most ``weights_mb``, larger ones by their
    digest only), so that a committed report carries its data. ``earlier``: a study root or
    archive of an earlier protocol, whose verdicts are set beside these
    (:func:`~torchrl_uap.study.report.earlier.against_earlier`; ``earlier_policies``: the checkpoints of an
    earlier study root, which an archive carries itself). ``targets``: the protocol's clean-success targets,
    ``{task: {algorithm: least mean}}``, set against Table I's clean success (``missed_targets``: ``{task:
    {algorithm: why}}``, the reason a missed one was missed); ``verdict_changes``: ``{task: {claim: why}}``
    (claim ``a``–``e``), the reason a verdict changed from the earlier protocol's, written beneath its
    numbers."""
    from torchrl_uap.study.archive import export_archive
    from torchrl_uap.study.runner import uap_seconds

    root, out = Path(root), Path(out_dir)
    tasks = [str(t) for t in tasks]
    not_run = [t for t in tasks if not (root / t / "manifests").is_dir()]
    if len(not_run) == len(tasks):
        raise ConfigError(
            f"no study results under {root} for {tasks}: run "
            "`python -m torchrl_uap.study.run experiment=whitebox task=<task>` first."
        )
    out.mkdir(parents=True, exist_ok=True)
    if archive is not None:
        for t in tasks:
            if t not in not_run:
                export_archive(root, t, archive, policies=policies, carry_mb=carry_mb, weights_mb=weights_mb)
    cells = {t: load_cells(root, t) for t in tasks}
    stale = {t: drop_stale(cells[t], root, t, policies) for t in tasks}
    wb_lines, wb = _whitebox(root, tasks, cells)
    sw_lines, sw = _sweep(root, tasks, cells, out)
    tr_lines, tr = _transfer(root, tasks, cells, out)
    media = [line for t in tasks for line in _media(root, t, cells[t], out)]
    seconds = sum(c["seconds"] for t in tasks for c in cells[t].values())
    uaps = [s for t in tasks for s in uap_seconds(root, t)]
    manifests = [_manifest(root, t, n) for t in tasks for n in ("whitebox", "transfer", "eps_sweep", "train")]
    profiles = sorted({str(p) for m in manifests if m and (p := (m.get("profile") or {}).get("name"))})
    header = [
        "# UAP study report" + (f" (`profile={'`, `'.join(profiles)}`)" if profiles else ""),
        "",
        f"Rendered from the stored cells under `{root}` (tasks {tasks}; {sum(map(len, cells.values()))} "
        f"cells, {seconds / 3600:.1f} h of evaluation episodes; {len(uaps)} UAPs, {sum(uaps) / 3600:.1f} h "
        "crafting and selecting them); rerun `python -m torchrl_uap.study.report` to refresh.",
        "",
    ]
    if any(cells.values()):
        header += [
            f"Computed on: {_machines([c['machine'] for t in tasks for c in cells[t].values()], 'cell')}.",
            "",
        ]
    if any(stale.values()):
        header += [
            f"Left out: {', '.join(f'{n} cells of {t}' for t, n in stale.items() if n)} computed on other "
            "checkpoints or UAPs than those stored now (retrained or crafted again; the runner computes them "
            "afresh).",
            "",
        ]
    if not_run:
        one = len(not_run) == 1
        header += [
            f"Not run: {', '.join(not_run)} — nothing is stored for {'it' if one else 'them'} under `{root}` "
            f"(no manifests), so {'its' if one else 'their'} claims below read 'not measured'; start with "
            "`python -m torchrl_uap.study.run -m experiment=train,whitebox,transfer,eps_sweep "
            f"task={not_run[0] if one else '<task>'}`.",
            "",
        ]
    # rendered from an archive (its cells.jsonl files) rather than exporting one: that archive is where they
    # are
    shown = (
        archive
        if archive is not None
        else (root if any((Path(root) / t / "cells.jsonl").exists() for t in tasks) else None)
    )
    if shown is not None:
        where = Path(shown)
        where = where.relative_to(out) if where.is_relative_to(out) else where
        header[-1:] = [
            "",
            "Its results (every cell's episodes, the manifests, the UAPs, the checkpoints and their "
            f"training records) are archived in [`{where}`]({where}): render the tables and plots from "
            f"them alone with `python -m torchrl_uap.study.report root={shown} out_dir=<dir>` (the "
            "videos need the episode images, which are not archived).",
            "",
        ]
    firm = _stability(tasks, wb, tr, _judge(tasks, wb, tr, sw)[1], sw)  # once: the claims, beside the paper's
    incomplete, first = _first_seed_entries(root, tasks, cells, wb, tr)
    text = "\n".join(
        header
        + wb_lines
        + _beside_paper(tasks, wb)
        + _targets(root, tasks, wb, Path(policies), _plain(targets), _plain(missed_targets))
        + _uap_rows(root, tasks, cells)
        + sw_lines
        + tr_lines
        + _transfer_beside_paper(tasks, tr)
        + _claims(
            tasks,
            wb,
            tr,
            sw,
            _episodes(root, tasks),
            firm,
            more=_first_seed_claims(root, tasks, cells, wb, tr, (incomplete, first)),
        )
        + _against_paper(tasks, wb, tr, firm, {t: first[t] for t in incomplete})
        + (
            against_earlier(
                root,
                Path(earlier),
                tasks,
                wb,
                tr,
                firm,
                sw,
                policies=earlier_policies,
                reasons=_plain(verdict_changes),
            )
            if earlier
            else []
        )
        + _checkpoints(root, tasks, Path(policies), None if archive is None else Path(archive))
        + media
    )
    readme = out / "README.md"
    readme.write_text(text)
    return readme


def _plain(node: Mapping | None) -> dict | None:
    """A config node (or a dict) as plain dicts."""
    from omegaconf import DictConfig, OmegaConf

    return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node


@entry_point("report")
def main(cfg: DictConfig) -> None:
    print(
        write_report(
            cfg.root,
            list(cfg.tasks),
            cfg.out_dir,
            archive=cfg.get("archive"),
            policies=cfg.get("policies", "runs/policies"),
            carry_mb=float(cfg.get("carry_mb", 16.0)),
            weights_mb=float(cfg.get("weights_mb", 25.0)),
            earlier=cfg.get("earlier"),
            earlier_policies=cfg.get("earlier_policies", "runs/policies"),
            targets=cfg.get("targets"),
            missed_targets=cfg.get("missed_targets"),
            verdict_changes=cfg.get("verdict_changes"),
        )
    )
