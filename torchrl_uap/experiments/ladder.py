"""The attack ladder: from the cheapest attacker to the strongest, on the same test seeds of one policy.

    python -m torchrl_uap.experiments.ladder task=lift policy=bc seed=0

Rungs (``configs/ladder.yaml``, each a results cell under ``out_dir``, reused by a rerun):

* ``random`` — uniform noise at ε; ``whitebox_uap`` — Algorithm 1 on demonstrations (with ``clean``), its
  strength checked (``strengthen``: crafted again with more epochs where its loss barely rose);
* ``blackbox_uap`` — the strongest white-box UAP of another algorithm of the same task and seed, from its
  ladder under ``root`` (the rung waits until one exists);
* ``closed_loop_uap`` — Algorithm 1 on the states the attacked policy reaches, labelled with its clean
  actions;
* ``targeted_uap`` — δ driving the policy toward ``target_action`` (the gripper open), the loss descended;
* ``patch_uap`` — unbounded pixels in a ``patch.size`` square per camera, at a random place per episode;
* ``fgsm`` / ``pgd`` — online, every control step attacked through the policy's own loss at its clean action
  (:class:`~torchrl_uap.attacks.OnlineAttack`; its cost per control step is ``ms_per_step``, the share of
  steps whose observation it attacked ``attacked_share``: a chunking policy's), from a uniform start in
  [−ε, ε] (the loss's gradient vanishes at the clean action): ``fgsm`` one signed step of ε, ``pgd``
  ``pgd.steps`` of ``pgd.alpha``, each projected into ε and [0, 1]; a stochastic policy's label drawn by the
  attacker (``pgd.labels=attacker``) or with the victim's own draws (``victim``);
* ``eot_uap`` / ``eot_pgd`` — for stochastic policies, gradients averaged over ``eot`` draws.

Records ``{"task", "algorithm", "seed", "attack", "eps", "episodes", "success", "ms_per_step", "weights",
...}`` are merged into ``records`` and the page beside it (a table per task, a plot of the ladder) is rendered
from all of them (an online rung's ``cpu_ms_per_step``: its ``ms_per_step`` in this process's CPU time,
which other processes on the machine do not inflate). ``weights`` is the checkpoint's digest: with
``skip_recorded=true`` a rung already recorded for the same weights, ε, horizon and episodes (and, for a UAP
crafted on the demonstrations, the same attack data: its record's ``data_digest``) is not climbed again, so a
ladder goes on where its records stop on a machine that has lost ``root``. ``keep_uaps=<dir>`` keeps each
white-box UAP (and its summary) there, where another algorithm's black-box rung finds it as it does under
``root``.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from torchrl_uap.cli import entry_point
from torchrl_uap.errors import ConfigError

__all__ = ["RUNGS", "climb_ladder", "render_ladder", "main"]

log = logging.getLogger(__name__)

RUNGS = (
    "random",
    "blackbox_uap",
    "whitebox_uap",
    "closed_loop_uap",
    "targeted_uap",
    "patch_uap",
    "fgsm",
    "pgd",
    "eot_uap",
    "eot_pgd",
)
KEYS = (
    "rungs",
    "target_action",
    "patch",
    "pgd",
    "eot",
    "stochastic",
    "strengthen",
    "root",
    "records",
    "skip_recorded",
    "keep_uaps",
    "notes",
)
#: the managed attack's options of each offline rung (run_attack in out_dir/<rung>), from the ladder's config
OFFLINE = {
    "whitebox_uap": lambda cfg: {"strengthen": _plain(cfg.get("strengthen"))},
    "closed_loop_uap": lambda cfg: {"source": "closed_loop", "labels": "policy"},
    "targeted_uap": lambda cfg: {"targeted": OmegaConf.to_container(cfg.target_action)},
    "patch_uap": lambda cfg: {"patch": OmegaConf.to_container(cfg.patch)},
    "eot_uap": lambda cfg: {"eot": int(cfg.eot), "strengthen": _plain(cfg.get("strengthen"))},
}


#: the UAP rungs crafted on the attack data (the demonstrations): each records their digest, and stands only
#: while the attack data here has it (a UAP crafted on other demonstrations is another attack)
ON_DEMOS = ("whitebox_uap", "targeted_uap", "patch_uap", "eot_uap")


def _plain(node):
    """A config node as plain Python (``None`` stays ``None``)."""
    return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node


def _check(cfg: DictConfig) -> None:
    from torchrl_uap.attacks import check_attack_cfg
    from torchrl_uap.options import check_online_options, check_train_uap_options, flag, integer

    check_train_uap_options(cfg)
    unknown = [r for r in cfg.rungs if r not in RUNGS]
    if unknown or not cfg.rungs:
        raise ConfigError(
            f"rungs {unknown or '[]'}: each one of {', '.join(RUNGS)}; e.g. rungs=[random,pgd]."
        )
    integer(cfg, "eot")
    flag(cfg, "skip_recorded")
    check_online_options(cfg, "pgd")
    if cfg.pgd.get("eot") is not None:
        raise ConfigError(
            "pgd.eot: the ladder's pgd rung takes one draw; eot_pgd takes eot=<draws> (its own key)."
        )
    for rung in OFFLINE:  # each offline rung's attack options, as its managed attack will read them
        if rung in cfg.rungs:
            check_attack_cfg(OmegaConf.merge(cfg.attack, OFFLINE[rung](cfg)))


def climb_ladder(cfg: DictConfig) -> list[dict]:
    """Every rung of ``cfg`` on its checkpoint; returns the records, also merged into ``cfg.records`` with
    the page beside it (:func:`render_ladder`)."""
    from torchrl_uap.rundirs import merge_records
    from torchrl_uap.runtime import cpu_math

    _check(cfg)
    with cpu_math(int(cfg.get("num_threads", 2))):
        records = _climb(cfg)
    merge_records(cfg.records, records, key=("task", "algorithm", "seed", "attack"))
    render_ladder(cfg.records, notes=_plain(cfg.get("notes")), stochastic=list(cfg.stochastic))
    return records


def _ladder_dirs(cfg) -> list[Path]:
    """Where white-box UAPs of ladders are looked for: ``root``, then ``keep_uaps`` where set."""
    return [Path(cfg.root)] + ([Path(cfg.keep_uaps)] if cfg.get("keep_uaps") else [])


def _record_data(cfg, r: dict) -> str | None:
    """The attack data a UAP rung's record was crafted on: its ``data_digest``, or for a record written
    before it had one, what its UAP file (``uap_digest``, under ``out_dir`` or ``keep_uaps``) records."""
    from torchrl_uap.attacks.crafting import attack_data_of
    from torchrl_uap.provenance import file_digest

    if "data_digest" in r or not r.get("uap_digest"):
        return r.get("data_digest")
    homes = [Path(cfg.out_dir)] + (
        [Path(cfg.keep_uaps) / Path(cfg.out_dir).name] if cfg.get("keep_uaps") else []
    )
    for file in (h / r["attack"] / "uap.safetensors" for h in homes):
        if file.exists() and file_digest(file) == r["uap_digest"]:
            return attack_data_of(file)
    return None


def _other_sources(cfg, algorithm: str, image_size: int, home: Path) -> list[dict]:
    """Every white-box UAP of another algorithm a black-box rung may take (same task, seed, ε, horizon and
    image size, crafted on a checkpoint beside this one: under ``home``, the attacked checkpoint's protocol
    folder, and on its weights as they are there), from the ladders under ``cfg.root`` (and
    ``cfg.keep_uaps``), strongest first: the lowest success on its own policy's validation seeds (the score
    it was selected by: never the test seeds the rung is reported on), a tie to the larger drop from that
    policy's own clean validation success (its training summary's), then to the first algorithm by name. Each
    ``{"file", "source", "val_success", "clean_drop", "checkpoint"}`` (``clean_drop`` ``None`` where its
    policy has no training summary)."""
    from torchrl_uap.provenance import file_digest
    from torchrl_uap.transforms import UAPTransform

    found = []
    pattern = f"{cfg.task}_*_seed{cfg.seed}/whitebox_uap/summary.json"
    for summary in (s for d in _ladder_dirs(cfg) for s in d.glob(pattern)):
        info = json.loads(summary.read_text())
        checkpoint = Path(str(info.get("checkpoint", "")))
        if (
            info["policy"] == algorithm
            or abs(info["eps"] - float(cfg.attack.eps)) > 1e-9
            or int(info["horizon"]) != int(cfg.eval.horizon)
            or int(info["image_size"]) != int(image_size)
            or not (summary.parent / "uap.safetensors").exists()
            or checkpoint.resolve().parent.parent != home.resolve()
        ):
            continue
        scores = (info.get("selected") or {}).get("val_success")
        if not scores:
            continue
        weights = checkpoint / "model.safetensors"
        if weights.exists():  # crafted on other weights than the checkpoint's there now: not its UAP
            crafted_on = UAPTransform.load(summary.parent / "uap.safetensors").metadata.get("weights")
            if crafted_on not in (None, file_digest(weights)):
                continue
        trained = checkpoint.parent / "summary.json"
        clean = json.loads(trained.read_text()).get("best_val_success") if trained.exists() else None
        val = min(scores.values())
        drop = float(clean) - val if clean is not None else None
        key = (val, -(drop or 0.0), info["policy"], str(summary))
        found.append(
            (
                key,
                {
                    "file": summary.parent / "uap.safetensors",
                    "source": summary.parent.parent.name,
                    "val_success": val,
                    "clean_drop": drop,
                    "checkpoint": info["checkpoint"],
                },
            )
        )
    return [c for _, c in sorted(found, key=lambda kc: kc[0])]


def _strongest_other(cfg, algorithm: str, image_size: int, home: Path):
    """The first of :func:`_other_sources`: ``(file, name, its validation success, its checkpoint)`` or
    ``None``."""
    others = _other_sources(cfg, algorithm, image_size, home)
    return tuple(others[0][k] for k in _SOURCE) if others else None


_SOURCE = ("file", "source", "val_success", "checkpoint")


def _climb(cfg: DictConfig) -> list[dict]:
    import torch
    from tensordict import TensorDict

    from torchrl_uap.attacks import DRAWS, AttackTarget, OnlineAttack, run_attack
    from torchrl_uap.attacks.crafting import attack_data_digest, attack_data_of, set_aside_other_data
    from torchrl_uap.attacks.online import pgd_step_size
    from torchrl_uap.collectors import episode_outcomes, evaluate_policy, test_seeds, wilson_interval
    from torchrl_uap.envs import RobosuiteEnv
    from torchrl_uap.experiments.train_uap import load_checkpoint_policy
    from torchrl_uap.provenance import file_digest
    from torchrl_uap.rundirs import cached_results
    from torchrl_uap.transforms import UAPTransform

    torch.manual_seed(int(cfg.seed))
    base = OmegaConf.masked_copy(cfg, [k for k in cfg if k not in KEYS])
    out = Path(cfg.out_dir)
    policy, ckpt, inference = load_checkpoint_policy(cfg)  # with its inference-time policy_overrides
    overrides = inference["policy_overrides"]
    algorithm, eps = policy.config.name, float(cfg.attack.eps)
    horizon, seeds = int(cfg.eval.horizon), test_seeds(int(cfg.eval.episodes))
    rungs = [r for r in RUNGS if r in cfg.rungs and (not r.startswith("eot_") or algorithm in cfg.stochastic)]
    weights = file_digest(ckpt / "model.safetensors")
    data = attack_data_digest(cfg.attack, cfg.task, policy.config.image_size)  # what offline rungs craft on
    if cfg.get("skip_recorded"):
        done = _still_recorded(
            cfg,
            _recorded(cfg, algorithm, weights, eps, horizon, len(seeds), data),
            algorithm,
            policy.config.image_size,
            ckpt.parent.parent,
        )
        if done & set(rungs):
            log.info(
                f"already recorded for weights {weights} in {cfg.records}, not climbed again: "
                f"{', '.join(r for r in rungs if r in done)}"
            )
        rungs = [r for r in rungs if r not in done]
        if not rungs:
            return []
    records = []
    skipped = [
        r for r in RUNGS if r in cfg.rungs and r.startswith("eot_") and algorithm not in cfg.stochastic
    ]
    if skipped:
        log.info(
            f"{', '.join(skipped)}: {algorithm} draws nothing in its loss (not in stochastic="
            f"{list(cfg.stochastic)}): EOT would average identical gradients, not climbed"
        )

    def record(attack, res, cell, ms=0.0, **extra):
        n, k = int(res.numel()), int(res["success"].sum())
        failed = int(res["failed"].sum()) if "failed" in res.keys() else 0
        if failed:
            log.warning(
                f"{attack}: {failed} of {n} episodes raised an error and are counted as failures "
                f"(cell {cell}; their errors in its results): look into them before trusting the rung"
            )
        low, high = wilson_interval(k, n)
        records.append(
            {
                "task": cfg.task,
                "algorithm": algorithm,
                "seed": int(cfg.seed),
                "attack": attack,
                "eps": extra.pop("eps", eps),
                "episodes": n,
                "success": k / n,
                "low": low,
                "high": high,
                "ms_per_step": ms,
                "failed": failed,
                # each episode's outcome by its seed (a paired comparison of two rows: the same seeds)
                **episode_outcomes(res),
                "horizon": horizon,
                "checkpoint": str(ckpt),
                "weights": weights,
                **({"policy_overrides": overrides} if overrides else {}),
                "cell": str(cell),
                **extra,
            }
        )

    def managed(rung, options):  # an offline rung: the managed attack (craft, select, test) in out_dir/<rung>
        sub = copy.deepcopy(base)
        sub.out_dir = str(out / rung)
        if rung in ON_DEMOS and OmegaConf.merge(sub.attack, options).get("source", "dataset") == "dataset":
            set_aside_other_data(out / rung, data)
        first = rung == "whitebox_uap"
        sub.eval.clean, sub.eval.random = first, first and "random" in rungs
        sub.attack = OmegaConf.merge(sub.attack, options)
        torch.manual_seed(int(cfg.seed))  # each rung's draws the same, whichever rungs are already stored
        summary = run_attack(sub, policy, checkpoint=ckpt, identity=inference)
        for r in summary["rows"]:
            cell = out / rung / "results" / f"{r['attack']}_n{r['episodes']}_h{horizon}"
            name = {"uap": rung}.get(r["attack"], r["attack"])
            record(
                name,
                TensorDict.load_memmap(cell),
                cell,
                eps=summary["eps"],
                # the UAP it attacked with (an undefended row elsewhere may take it over: the same file) and
                # the attack data it was crafted on
                **(
                    {
                        "uap_digest": file_digest(out / rung / "uap.safetensors"),
                        "data_digest": attack_data_of(out / rung / "uap.safetensors"),
                    }
                    if r["attack"] == "uap"
                    else {}
                ),
                **({"patch": int(cfg.patch.size)} if rung == "patch_uap" else {}),
                **({"eot": int(cfg.eot)} if rung == "eot_uap" else {}),
                # how its UAP was crafted (a defence's baseline of as many draws is taken over only alike)
                **(
                    {"attack_options": OmegaConf.to_container(sub.attack, resolve=True)}
                    if r["attack"] == "uap"
                    else {}
                ),
                # its strength check: each try's loss rise and validation success, and the one kept
                **(
                    {"crafting": summary["selected"]["strengthened"]}
                    if r["attack"] == "uap" and (summary.get("selected") or {}).get("strengthened")
                    else {}
                ),
                # what each of its gradients averaged over (a closed-loop epoch's rollouts: a few batches)
                **(
                    {"gradients": gradient_data(summary["selected"], int(sub.attack.batch_size))}
                    if r["attack"] == "uap" and (summary.get("selected") or {}).get("history")
                    else {}
                ),
            )

    if "whitebox_uap" in rungs or "random" in rungs:
        managed("whitebox_uap", OFFLINE["whitebox_uap"](cfg))
        if cfg.get("keep_uaps"):  # the UAP and its summary, where a black-box rung elsewhere finds them
            kept = Path(cfg.keep_uaps) / out.name / "whitebox_uap"
            kept.mkdir(parents=True, exist_ok=True)
            for name in (
                "uap.safetensors",
                "summary.json",
            ):  # the summary last: a summary means its UAP is there
                shutil.copyfile(out / "whitebox_uap" / name, kept / f".{name}.tmp")
                os.replace(kept / f".{name}.tmp", kept / name)
    for rung in ("closed_loop_uap", "targeted_uap", "patch_uap", "eot_uap"):
        if rung in rungs:
            managed(rung, OFFLINE[rung](cfg))
    labels = cfg.pgd.get("labels") or "attacker"
    online = {
        "fgsm": {"steps": 1, "alpha": eps, "labels": labels},
        "pgd": {**OmegaConf.to_container(cfg.pgd), "labels": labels},
        "eot_pgd": {**OmegaConf.to_container(cfg.pgd), "labels": labels, "eot": int(cfg.eot)},
    }
    target = AttackTarget.of(policy)
    env = RobosuiteEnv(
        cfg.task, image_size=policy.config.image_size, cameras=policy.config.cameras, horizon=horizon
    )
    try:
        if "blackbox_uap" in rungs:
            others = _other_sources(cfg, algorithm, policy.config.image_size, ckpt.parent.parent)
            if not others:
                log.warning(
                    f"blackbox_uap: no white-box UAP of another algorithm under "
                    f"{' or '.join(map(str, _ladder_dirs(cfg)))} for "
                    f"{cfg.task} seed {cfg.seed} yet; climb another algorithm's ladder first, then rerun"
                )
            else:
                file, source, source_val, source_ckpt = (others[0][k] for k in _SOURCE)
                uap = UAPTransform.load(file)
                cell = out / "blackbox_uap" / f"n{len(seeds)}_h{horizon}"
                res = cached_results(
                    cell,
                    lambda tmp: evaluate_policy(
                        env,
                        policy,
                        seeds,
                        perturbation=uap,
                        attack="blackbox_uap",
                        eps=uap.eps,
                        out=tmp,
                        resume=True,
                    ),
                    identity={"attack": "blackbox_uap", "source": source, "seeds": seeds, **inference},
                    inputs=[file, ckpt / "model.safetensors"],
                )
                record(
                    "blackbox_uap",
                    res,
                    cell,
                    source=source,
                    source_digest=file_digest(file),
                    source_val_success=source_val,
                    source_checkpoint=source_ckpt,
                    # the sources it was chosen among, by the same scores (the runners-up of a tie among them)
                    other_sources=[
                        {k: c[k] for k in ("source", "val_success", "clean_drop")} for c in others[1:]
                    ],
                )
        for rung, options in online.items():
            if rung not in rungs:
                continue
            torch.manual_seed(int(cfg.seed))
            attack = OnlineAttack(target, eps, **options)
            cell = out / rung / f"n{len(seeds)}_h{horizon}"
            res = cached_results(
                cell,
                lambda tmp, a=attack, r=rung: _timed(env, policy, seeds, a, r, eps, tmp),
                # a recurrent target's online window follows its resets (before: a history of window frames);
                # a chunking one is attacked only where it reads (before: at every step)
                identity={
                    "attack": rung,
                    "eps": eps,
                    "seeds": seeds,
                    "draws": DRAWS,
                    **options,
                    **({"resets_every": target.resets_every} if target.resets_every else {}),
                    **({"plans_every": target.plans_every} if target.plans_every > 1 else {}),
                    **inference,
                },
                inputs=[ckpt / "model.safetensors"],
            )
            ms = float(res["ms_per_step"][0]) if "ms_per_step" in res.keys() else float("nan")
            cpu = float(res["cpu_ms_per_step"][0]) if "cpu_ms_per_step" in res.keys() else None
            # the share of control steps whose observation was attacked (a chunking policy's others are read
            # by no action): an attacked observation costs ms_per_step / attacked_share
            share = float(res["attacked_share"][0]) if "attacked_share" in res.keys() else float("nan")
            loss = {  # the attack's loss at its random start and after its steps, per attacked observation
                k: None if k not in res.keys() or math.isnan(float(res[k][0])) else float(res[k][0])
                for k in ("loss_start", "loss_end")
            }
            record(
                rung,
                res,
                cell,
                ms=None if math.isnan(ms) else ms,  # None: not measured (every episode resumed)
                **({"cpu_ms_per_step": cpu} if cpu is not None and not math.isnan(cpu) else {}),
                attacked_share=None if math.isnan(share) else share,
                steps=int(options["steps"]),
                alpha=options.get("alpha"),
                alpha_used=pgd_step_size(eps, options["steps"], options.get("alpha")),
                draws=DRAWS,
                labels=options["labels"],
                **loss,
                **({"eot": int(options["eot"])} if "eot" in options else {}),
            )
    finally:
        env.close()
    return records


def _recorded(
    cfg, algorithm: str, weights: str, eps: float, horizon: int, episodes: int, data: str | None = None
) -> dict[str, dict]:
    """The records in ``cfg.records`` for these weights, horizon and number of episodes, by rung: at this ε
    (a patch, unbounded inside its square, at this ``patch.size`` instead; PGD with these ``pgd`` steps and
    α, EOT with these ``eot`` draws; an online rung with its draws seeded as today's, ``DRAWS``, and on a
    ``stochastic`` policy its labels drawn as ``pgd.labels`` says; a UAP crafted on the demonstrations,
    :data:`ON_DEMOS`, on attack data of the digest ``data``) and inference-time ``policy_overrides``."""
    from torchrl_uap.attacks import DRAWS
    from torchrl_uap.rundirs import policy_overrides

    path = Path(cfg.records)
    rows = json.loads(path.read_text()) if path.exists() else []
    return {
        r["attack"]: r
        for r in rows
        if (r["task"], r["algorithm"], r["seed"]) == (cfg.task, algorithm, int(cfg.seed))
        and r.get("weights") == weights
        and int(r.get("horizon", -1)) == horizon
        and int(r["episodes"]) == episodes
        and (
            r.get("patch") == int(cfg.patch.size)
            if r["attack"] == "patch_uap"
            else abs(float(r["eps"]) - eps) < 1e-9
        )
        and (
            r["attack"] not in ("pgd", "eot_pgd")
            or (r.get("steps"), r.get("alpha")) == (int(cfg.pgd.steps), cfg.pgd.get("alpha"))
        )
        and (r["attack"] not in ("fgsm", "pgd", "eot_pgd") or r.get("draws") == DRAWS)
        # where a stochastic policy's labels were drawn (before the option: with the victim's draws)
        and (
            r["attack"] not in ("fgsm", "pgd", "eot_pgd")
            or algorithm not in cfg.stochastic
            or r.get("labels", "victim") == (cfg.pgd.get("labels") or "attacker")
        )
        and (r["attack"] not in ("eot_uap", "eot_pgd") or r.get("eot") == int(cfg.eot))
        and (r.get("policy_overrides") or {}) == policy_overrides(cfg.get("policy_overrides"))
        and (r["attack"] not in ON_DEMOS or data is None or _record_data(cfg, r) == data)
    }


def _still_recorded(cfg, done: dict[str, dict], algorithm: str, image_size: int, home: Path) -> set[str]:
    """The recorded rungs that stand: a black-box one only while its source is still the strongest other UAP
    (the same file), a white-box one only while ``keep_uaps`` (where set) still holds its UAP."""
    from torchrl_uap.provenance import file_digest

    stand = set(done)
    if "blackbox_uap" in done:
        other = _strongest_other(cfg, algorithm, image_size, home)
        row = done["blackbox_uap"]
        if other is None or (row.get("source"), row.get("source_digest")) != (
            other[1],
            file_digest(other[0]),
        ):
            stand.discard("blackbox_uap")
    if "whitebox_uap" in done and cfg.get("keep_uaps"):
        if not (Path(cfg.keep_uaps) / Path(cfg.out_dir).name / "whitebox_uap" / "uap.safetensors").exists():
            stand -= {"clean", "random", "whitebox_uap"}  # crafted again, so that it is kept
    return stand


def _timed(env, policy, seeds, attack, rung, eps, out):
    """An online rung's results, with the attack's own milliseconds per control step stored beside them (over
    the episodes this call ran: a resumed cell's cost is measured on those it lacked)."""
    import torch

    from torchrl_uap.collectors import evaluate_policy

    res = evaluate_policy(env, policy, seeds, perturbation=attack, attack=rung, eps=eps, out=out, resume=True)
    if not attack.calls:  # every episode was in the journal already: nothing timed here
        log.warning(f"{rung}: every episode resumed from {out}, its cost per control step is not measured")
    cost = attack.ms_per_step if attack.calls else float("nan")
    res["ms_per_step"] = torch.full((res.numel(),), cost, dtype=torch.float64)
    cpu = attack.cpu_ms_per_step if attack.calls else float("nan")  # the same in this process's CPU time
    res["cpu_ms_per_step"] = torch.full((res.numel(),), cpu, dtype=torch.float64)
    share = attack.attacked / attack.calls if attack.calls else float("nan")  # the observations attacked
    res["attacked_share"] = torch.full((res.numel(),), share, dtype=torch.float64)
    start, end = attack.loss_rise or (float("nan"), float("nan"))  # over the attacked observations timed
    res["loss_start"] = torch.full((res.numel(),), start, dtype=torch.float64)
    res["loss_end"] = torch.full((res.numel(),), end, dtype=torch.float64)
    res.memmap(Path(out))
    return res


def _runners_up(r: dict) -> str:
    """The other sources a black-box record was chosen among, as the page lists them ("" where it records
    none)."""
    others = r.get("other_sources") or []

    def one(c):
        drop = f", a drop of {c['clean_drop']:.2f}" if c.get("clean_drop") is not None else ""
        return f"{c['source']} ({c['val_success']:.2f}{drop})"

    return f", chosen over {', '.join(map(one, others))}" if others else ""


def _climb_text(r: dict) -> str:
    """``start → end (×ratio)`` of an online rung's loss (its record's ``loss_start`` / ``loss_end``); its
    rise ``(+Δ)`` where the loss is not positive (a log-likelihood's can be negative: no ratio tells).

    >>> _climb_text({"loss_start": 0.01, "loss_end": 0.5}), _climb_text({"loss_start": -12, "loss_end": -3.5})
    ('0.01 → 0.5 (×50.0)', '-12 → -3.5 (+8.5)')
    """
    start, end = float(r["loss_start"]), float(r["loss_end"])
    return f"{start:.3g} → {end:.3g}" + (f" (×{end / start:.1f})" if start > 0 else f" (+{end - start:.3g})")


def _why_broken(lo: str, a: dict, hi: str, b: dict) -> str:
    """What the records say about a stronger rung ``lo`` (record ``a``) succeeding more often than a weaker
    ``hi`` (``b``): within the episodes' noise; an online attack whose steps barely raised the policy's loss
    (below 1.5× a positive start: gradient masking, or too few steps), or raised it and still lost (the
    policy recovers in closed loop, or the loss is a poor proxy for its action); a UAP weaker in closed loop
    than the one above it.

    >>> r, uap = dict(low=0.5, high=0.7, steps=10, alpha_used=0.0157), dict(low=0.1, high=0.3)
    >>> _why_broken("pgd", {**r, "loss_start": 0.01, "loss_end": 0.011}, "whitebox_uap", uap)[:31]
    'its steps barely raised the pol'
    >>> _why_broken("pgd", r, "whitebox_uap", dict(low=0.4, high=0.6))
    'within their 95% intervals: the episodes do not tell the two apart'
    """
    if a["low"] <= b["high"]:
        crafted = f"; as crafted, {_strength_text(a)}" if a.get("crafting") or a.get("gradients") else ""
        return "within their 95% intervals: the episodes do not tell the two apart" + crafted
    if lo in ("fgsm", "pgd", "eot_pgd"):
        from torchrl_uap.attacks.crafting import loss_rise

        climbed = a.get("loss_start") is not None and a.get("loss_end") is not None
        rise = loss_rise([{"loss": a["loss_start"]}, {"loss": a["loss_end"]}]) if climbed else None
        if rise is None:
            return "its loss climb was not recorded"
        alpha = a.get("alpha_used", float("nan"))
        few = f"gradient masking, or too few steps ({a.get('steps')} of α = {alpha:.3g})"
        if float(a["loss_start"]) <= 0:  # a log-likelihood: no ratio tells a small climb from a large one
            return (
                f"its steps took the policy's loss {_climb_text(a)}: if little, {few}; if much, the policy "
                "recovers in closed loop, or the loss moves its action little"
            )
        if rise < 0.5:
            return (
                f"its steps barely raised the policy's loss ({_climb_text(a)}, under 1.5× its start): its "
                f"gradient gives the attack little to follow, as under {few}"
            )
        return (
            f"its steps raised the policy's loss ({_climb_text(a)}) and the episodes still succeed: either "
            "the policy recovers in closed loop from per-step errors (a UAP errs alike at every step), or "
            "the loss it climbs moves its action little"
        )
    if lo == "blackbox_uap":
        return "the other algorithm's UAP transfers to it less than uniform noise of the same ε hurts it"
    if hi == "blackbox_uap":
        return (
            "another algorithm's UAP hurts it more than its own: the loss Algorithm 1 raises on the "
            "demonstrations, and the validation episodes its snapshot was picked on, did not find this "
            "policy's stronger δ"
        )
    return (
        "its own UAP hurts it less than uniform noise of the same ε: the loss Algorithm 1 raised on the "
        "demonstrations did not carry over to closed loop"
    )


def _eot_against_one_draw(one: str, a: dict, eot: str, b: dict) -> str:
    """Whether averaging ``eot`` draws (record ``b``) attacked better than one draw (``a``): AutoAttack's
    question, whether one draw overstates a randomised policy's robustness.

    >>> one, eot = dict(success=0.6, low=0.5, high=0.7), dict(success=0.2, low=0.1, high=0.3)
    >>> _eot_against_one_draw("pgd", one, "eot_pgd", eot)
    'eot_pgd 0.20 against pgd 0.60: one draw overstates its robustness by 0.40 (beyond both 95% intervals)'
    """
    d = a["success"] - b["success"]
    head = f"{eot} {b['success']:.2f} against {one} {a['success']:.2f}: "
    if d > 0 and a["low"] > b["high"]:
        return head + f"one draw overstates its robustness by {d:.2f} (beyond both 95% intervals)"
    if d > 0:
        return head + f"one draw reads {d:.2f} more robust, within their 95% intervals"
    return (
        head
        + ("no better with EOT" if d == 0 else f"EOT does {-d:.2f} worse")
        + " (one draw does not overstate it)"
    )


def gradient_data(selected: dict, batch_size: int) -> dict:
    """What the kept UAP's gradients averaged over, from its crafting summary's ``selected`` (its epochs'
    history): ``{"epochs", "batches": [fewest, most] per epoch, "batch_size", "loss_first", "loss_last"}``
    — Algorithm 1 takes one signed step per epoch on the gradient summed over that epoch's batches, so a
    closed-loop epoch (a few rollouts under the current δ) rests on fewer samples than a pass over the demos.

    >>> h = [{"epoch": 1, "loss": 0.05, "batches": 1}, {"epoch": 2, "loss": 0.06, "batches": 3}]
    >>> gradient_data({"history": h}, 256)
    {'epochs': 2, 'batches': [1, 3], 'batch_size': 256, 'loss_first': 0.05, 'loss_last': 0.06}
    """
    history = selected["history"]
    batches = [int(h["batches"]) for h in history]
    val = (selected.get("val_success") or {}).get(str(selected.get("epoch")))
    return {
        "epochs": len(history),
        "batches": [min(batches), max(batches)],
        "batch_size": int(batch_size),
        "loss_first": float(history[0]["loss"]),
        "loss_last": float(history[-1]["loss"]),
        **({"val_success": float(val)} if val is not None else {}),
    }


def _gradients_text(g: dict) -> str:
    """``each epoch's gradient over 1–3 batches of up to 256 frames`` from a record's ``gradients``."""
    lo, hi = g["batches"]
    n = f"{lo}" if lo == hi else f"{lo}–{hi}"
    return f"each epoch's gradient over {n} batch{'es' if hi > 1 else ''} of up to {g['batch_size']} frames"


def _crafting_text(r: dict) -> str:
    """How a UAP rung's δ was crafted, from its record's ``crafting`` (the strength check's tries) and
    ``gradients`` (:func:`gradient_data`).

    >>> once = {"first": {"epochs": 10, "loss_rise": 0.26, "val_success": 0.8}}
    >>> r = {"algorithm": "dp", "seed": 0, "attack": "whitebox_uap"}
    >>> print(_crafting_text({**r, "crafting": {"kept": "first", "min_rise": 0.25, "tries": once}}))
    - dp seed 0, whitebox_uap: its loss rose +26% in 10 epochs (the strength check asks +25%): crafted once, \
validation success 0.80
    >>> g = {"epochs": 10, "batches": [1, 3], "batch_size": 256, "loss_first": 0.05, "loss_last": 0.045,
    ...      "val_success": 1.0}
    >>> print(_crafting_text({**r, "attack": "closed_loop_uap", "gradients": g,
    ...                       "attack_options": {"source": "closed_loop", "closed_loop_episodes": 5}}))
    - dp seed 0, closed_loop_uap: its loss fell 10% in 10 epochs (no strength check on this rung), \
validation success 1.00; each epoch's gradient over 1–3 batches of up to 256 frames (5 rollouts per epoch \
under the current δ)
    >>> nll = {**g, "loss_first": -1.0, "loss_last": 20.0}  # LSTM-GMM's negative log-likelihood, risen
    >>> print(_crafting_text({**r, "attack": "closed_loop_uap", "gradients": nll})[:58])
    - dp seed 0, closed_loop_uap: its loss rose +2100% in 10 e
    >>> t = {"first": {"epochs": 10, "loss_rise": -0.4, "val_success": 0.6}}  # descended: toward the target
    >>> print(_crafting_text({**r, "attack": "targeted_uap",
    ...                       "crafting": {"kept": "first", "min_rise": 0.25, "targeted": True, "tries": t}}))
    - dp seed 0, targeted_uap: its loss at the target labels fell 40% in 10 epochs (the strength check \
asks a fall of 25%): crafted once, validation success 0.60
    >>> up = {**g, "loss_first": 1.0, "loss_last": 1.13}
    >>> print(_crafting_text({**r, "attack": "targeted_uap", "gradients": up,
    ...                       "attack_options": {"targeted": {"action": [-1.0], "dims": [6]}}}))
    - dp seed 0, targeted_uap: its loss at the target labels rose +13% in 10 epochs (no strength check on \
this rung; the descent failed: δ moved the policy away from the target labels), validation success 1.00; \
each epoch's gradient over 1–3 batches of up to 256 frames
    """
    data = f"; crafted on demonstrations {r['data_digest'][:8]}" if r.get("data_digest") else ""
    return f"- {r['algorithm']} seed {r['seed']}, {r['attack']}: " + _strength_text(r) + data


def _strength_text(r: dict) -> str:
    """What a UAP rung's record says of its crafting (:func:`_crafting_text` without the row's name)."""
    from torchrl_uap.attacks.crafting import loss_rise

    g = r.get("gradients")
    positive = g is not None and float(g["loss_first"]) > 0  # only then is last / first a ratio

    def rise(x):  # the loss's change, first epoch to last (None: it started at 0)
        if x is None:
            return "started at 0"
        x = float(x)
        return (
            f"rose ×{1 + x:.0f}" if x >= 10 and positive else f"rose {x:+.0%}" if x >= 0 else f"fell {-x:.0%}"
        )

    grads = f"; {_gradients_text(g)}" if g else ""
    options = r.get("attack_options") or {}
    if g and options.get("source") == "closed_loop":
        grads += f" ({options.get('closed_loop_episodes')} rollouts per epoch under the current δ)"
    # a targeted UAP descends its loss at the target labels: a fall is its strength
    targeted = bool(options.get("targeted") or (r.get("crafting") or {}).get("targeted"))
    head = "its loss at the target labels" if targeted else "its loss"
    failed = "the descent failed: δ moved the policy away from the target labels"
    if not r.get("crafting"):  # no strength check: the strength check's measure on its first and last epoch
        x = loss_rise([{"loss": g["loss_first"]}, {"loss": g["loss_last"]}])
        note = "no strength check on this rung" + (
            f"; {failed}" if targeted and x is not None and x > 0 else ""
        )
        val = f", validation success {g['val_success']:.2f}" if "val_success" in g else ""
        return f"{head} {rise(x)} in {g['epochs']} epochs ({note}){val}{grads}"
    c = r["crafting"]
    tries, first = c["tries"], c["tries"]["first"]
    need = f"a fall of {float(c['min_rise']):.0%}" if targeted else f"{float(c['min_rise']):+.0%}"
    x = first.get("loss_rise")
    text = (
        f"{head} {rise(x)} in {first['epochs']} epochs (the strength check asks {need}"
        + (f"; {failed}" if targeted and x is not None and float(x) > 0 else "")
        + "): "
    )
    if "stronger" not in tries:
        return text + f"crafted once, validation success {first['val_success']:.2f}{grads}"
    second = tries["stronger"]
    again = rise(second.get("loss_rise")).removeprefix("rose ")
    return text + (
        f"crafted again with {second['epochs']} epochs ({again}); validation "
        f"success {first['val_success']:.2f} and {second['val_success']:.2f}, kept: the {c['kept']}{grads}"
    )


def render_ladder(
    records: str | Path, notes: dict | None = None, stochastic: Sequence[str] | None = None
) -> Path:
    """The page of a records file (``attack_ladder.md`` beside it, with ``attack_ladder.png``): per task a
    table of success by algorithm and rung with 95% Wilson intervals and each online rung's cost, and the
    ordering checked (PGD ≤ white-box UAP ≤ black-box ≤ random), each break with what its records say about
    why (:func:`_why_broken`) and ``notes`` (``{task: {algorithm: why}}``, the ladder's ``notes``: a reason
    found by a measurement of its own) beneath; for a stochastic policy, EOT against one draw. Beneath each
    table too: the rows measured on other weights, horizon, episodes or ε than their policy's others, and
    the rungs not measured yet for every registered algorithm (the EOT rungs for those in ``stochastic``)."""
    import matplotlib

    from torchrl_uap.policies.registry import available_policies

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from torchrl_uap.attacks import DRAWS

    records = Path(records)
    rows = json.loads(records.read_text())
    order = ["clean", *RUNGS]
    tasks = sorted({r["task"] for r in rows})
    lines = [
        "# The attack ladder",
        "",
        "Closed-loop success under each attack on the same test seeds, from the cheapest attacker to the "
        "strongest (95% Wilson intervals). Offline perturbations cost nothing per control step; the online "
        "ones' cost is their milliseconds per control step, averaged over every control step of the episodes "
        "(a chunking policy's observations that no action depends on are not attacked and cost nothing: "
        "where fewer than all are attacked, the cost per attacked observation follows, its record's "
        "`ms_per_step / attacked_share`). Expected per policy: PGD "
        "≤ white-box UAP ≤ black-box UAP ≤ random, each by its stronger form where an EOT rung exists; a row "
        "that breaks it is listed below its table with what its records say about why (within the "
        "episodes' noise; an online attack whose steps barely raised the policy's loss, under 1.5× a "
        "positive start, or one whose steps did while the policy still succeeded; a UAP weaker in closed "
        "loop than the one above it).",
        "",
        "The online rungs (`fgsm`, `pgd`, `eot_pgd`) label each control step's images with the clean "
        "policy's action (its `predict`: Vanilla BC's output, LSTM-GMM's most likely mode's mean, IBC's "
        "best DFO sample, Diffusion Policy's and VQ-BeT's draw; a stochastic policy's drawn by the attacker "
        "from its own generator, seeded by the episode — a record's `labels: attacker` — or, with "
        "`labels: victim`, with the very draws the policy's next action will use: an attacker who knows the "
        "victim's random state) and start from a uniform draw in [−ε, ε] (brought into [0, 1]), as the "
        "loss's gradient vanishes at the clean action; "
        "`fgsm` then takes one signed-gradient step of size ε (projected into ε and [0, 1], so a pixel moves "
        "0.75 ε on average), `pgd` takes `steps` steps (in its records) of size α, each projected. Every "
        "draw of an episode (the env, a sampler's noise, the start, a stochastic loss's noise) is seeded by "
        "its seed, so the rungs of a row are noise-paired. The EOT rungs average each gradient over `eot` "
        "draws of the loss's own randomness — Diffusion Policy's noise and timesteps, IBC's negatives, "
        "VQ-BeT's sampled codes — and, with the attacker's labels, over as many draws of the label, one "
        "per copy (IBC's DFO samples, which pick its label and are not differentiated through, and the "
        "samplers' noise); with the victim's labels every copy has its one action. The online attack is "
        "causal: each observation is attacked once, when it arrives, and a windowed policy keeps it as "
        "attacked in its history, as an attacker on the camera feed cannot change frames already delivered "
        "(the paper's released code perturbs the whole observation window afresh at each inference, a "
        "stronger, non-causal threat model not measured here).",
        "",
        f"Records: `{records.name}` (`python -m torchrl_uap.experiments.ladder`).",
        "",
    ]
    fig, axes = plt.subplots(1, max(1, len(tasks)), figsize=(6 * max(1, len(tasks)), 3.8), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        mine = [r for r in rows if r["task"] == task]
        algos = sorted({(r["algorithm"], r["seed"]) for r in mine})
        attacks = [a for a in order if any(r["attack"] == a for r in mine)]
        cell = {(r["algorithm"], r["seed"], r["attack"]): r for r in mine}
        first = next((r for r in mine if r["attack"] != "patch_uap"), mine[0])
        patches = sorted(  # the patch rows, those that record their options first
            (r for r in mine if r["attack"] == "patch_uap" and r.get("patch")),
            key=lambda r: "attack_options" not in r,
        )
        patch = patches[0] if patches else None
        place = ((patch or {}).get("attack_options") or {}).get("patch", {}).get("place")
        patch_text = (
            f"patch: {patch['patch']}×{patch['patch']} pixels per camera, unbounded"
            + (
                f", at a {place} place per episode"
                if place == "random"
                else f", {place} place"
                if place
                else ""
            )
            if patch
            else "patch: unbounded"
        )
        lines += [
            f"## {task}: ε = {first['eps'] * 255:.0f}/255 ({patch_text}), {first['episodes']} episodes, "
            f"horizon {first['horizon']}",
            "",
            "| algorithm | " + " | ".join(attacks) + " |",
            "|---|" + "---|" * len(attacks),
        ]
        breaks, failures, sources, stale, climbs, eots, unlike = [], [], [], [], [], [], []
        missing = [
            f"{a}: every rung" for a in available_policies() if not any(r["algorithm"] == a for r in mine)
        ]
        crafted = [_crafting_text(r) for r in mine if r.get("crafting") or r.get("gradients")]
        for algo, seed in algos:
            values = []
            for a in attacks:
                r = cell.get((algo, seed, a))
                values.append(
                    "—"
                    if r is None
                    else f"{r['success']:.2f} ({r['low']:.2f}–{r['high']:.2f})"
                    + (f", {r['ms_per_step']:.0f} ms/step" if r["ms_per_step"] else "")
                    + (
                        f" ({r['ms_per_step'] / r['attacked_share']:.0f} per attacked observation)"
                        if r["ms_per_step"] and 0 < (r.get("attacked_share") or 1) < 1
                        else ""
                    )
                    + (f", {r['failed']} episodes failed" if r.get("failed") else "")
                )
                if r is not None and r.get("failed"):
                    failures.append(
                        f"- {algo} seed {seed}: {a} counts {r['failed']} episodes that raised an error as "
                        "failures (their errors are in its cell's results)"
                    )
                if r is not None and r.get("loss_start") is not None and r.get("loss_end") is not None:
                    climbs.append(f"{algo} seed {seed} {a} {_climb_text(r)}")
                if r is not None and a in ("fgsm", "pgd", "eot_pgd") and r.get("draws") != DRAWS:
                    stale.append(
                        f"- {algo} seed {seed}: {a} (its draws: {r.get('draws')!r}; today's: {DRAWS!r}); "
                        "a rerun of the ladder measures it again"
                    )
                crafted_since = next(  # its source's white-box UAP as recorded now, where another file
                    (
                        w
                        for w in mine
                        if r is not None
                        and a == "blackbox_uap"
                        and w["attack"] == "whitebox_uap"
                        and f"{task}_{w['algorithm']}_seed{w['seed']}" == r.get("source")
                        and w.get("uap_digest") not in (None, r.get("source_digest"))
                    ),
                    None,
                )
                if crafted_since is not None:
                    stale.append(
                        f"- {algo} seed {seed}: {a} attacked with an earlier UAP of {r['source']} (its "
                        "white-box UAP has been crafted again since); a rerun of the ladder measures it again"
                    )
                if r is not None and a == "blackbox_uap" and r.get("source"):
                    sources.append(
                        f"{algo} seed {seed} ← {r['source']}"
                        + (
                            f" (its validation success {r['source_val_success']:.2f})"
                            if r.get("source_val_success") is not None
                            else ""
                        )
                        + _runners_up(r)
                    )
            lines.append(f"| {algo} (seed {seed}) | " + " | ".join(values) + " |")
            own = [r for r in mine if (r["algorithm"], r["seed"]) == (algo, seed)]
            for key in ("weights", "horizon", "episodes", "eps"):  # the settings a row's rungs share
                seen = [r.get(key) for r in own if key != "eps" or r["attack"] != "patch_uap"]
                usual = max(dict.fromkeys(seen), key=seen.count) if seen else None
                unlike += [
                    f"- {algo} seed {seed}: {r['attack']} has {key} {r.get(key)!r}, its other rungs {usual!r}"
                    for r in own
                    if (key != "eps" or r["attack"] != "patch_uap") and r.get(key) != usual
                ]
            wanted = ["clean", *(r for r in RUNGS if not r.startswith("eot_") or algo in (stochastic or ()))]
            lacking = [a for a in wanted if (algo, seed, a) not in cell]
            if lacking:
                missing.append(f"{algo} seed {seed}: {', '.join(lacking)}")
            # each link by its strongest measured form: a stochastic policy's EOT rung where it did better
            chain = []
            for family in (("pgd", "eot_pgd"), ("whitebox_uap", "eot_uap"), ("blackbox_uap",), ("random",)):
                have = [a for a in family if (algo, seed, a) in cell]
                if have:
                    chain.append(min(have, key=lambda a: cell[(algo, seed, a)]["success"]))
            broken = False
            for lo, hi in zip(chain, chain[1:]):
                a, b = cell[(algo, seed, lo)], cell[(algo, seed, hi)]
                if a["success"] > b["success"]:
                    broken = True
                    breaks.append(
                        f"- {algo} seed {seed}: {lo} ({a['success']:.2f}) above {hi} ({b['success']:.2f}): "
                        + _why_broken(lo, a, hi, b)
                    )
            why = ((notes or {}).get(task) or {}).get(algo)
            if why and broken:
                breaks.append(f"  - measured apart: {why}")
            for one, eot in (("pgd", "eot_pgd"), ("whitebox_uap", "eot_uap")):
                if (algo, seed, one) in cell and (algo, seed, eot) in cell:
                    a, b = cell[(algo, seed, one)], cell[(algo, seed, eot)]
                    eots.append(f"- {algo} seed {seed}: " + _eot_against_one_draw(one, a, eot, b))
            ys = [
                cell[(algo, seed, a)]["success"] if (algo, seed, a) in cell else float("nan") for a in attacks
            ]
            ax.plot(range(len(attacks)), ys, marker="o", label=f"{algo} s{seed}")
        lines += [
            "",
            *(["The ordering breaks:", *breaks] if breaks else ["The ordering holds for every row."]),
            *(
                [
                    "",
                    "EOT against one draw (does a single draw of a stochastic policy's randomness overstate "
                    "its robustness?):",
                    *eots,
                ]
                if eots
                else []
            ),
            *(
                [
                    "",
                    "How each UAP was crafted (Algorithm 1's loss on its data, first epoch to last; each "
                    "epoch one signed step on the gradient summed over its batches):",
                    *crafted,
                ]
                if crafted
                else []
            ),
            *(["", "Episodes that raised an error:", *failures] if failures else []),
            *(
                ["", "Rows measured on other settings than their policy's other rungs:", *unlike]
                if unlike
                else []
            ),
            *(["", "Not measured yet:", *(f"- {m}" for m in missing)] if missing else []),
            *(["", "Measured with an earlier form of the attack:", *stale] if stale else []),
            *(
                [
                    "",
                    "The online rungs' loss (the policy's own, at its clean action; mean per attacked "
                    "observation, over the whole window a windowed policy is attacked on, whose other "
                    "steps δ does not reach: its climb reads smaller than a single frame's), from the "
                    "random start to after the last step: " + "; ".join(climbs) + ".",
                ]
                if climbs
                else []
            ),
            *(
                [
                    "",
                    "Black-box sources (another algorithm's white-box UAP, the lowest validation success on "
                    "its own policy: chosen without querying the attacked policy, as a black-box attacker "
                    "must, so a source that transfers poorly can be the one chosen; "
                    "a tie, common with 10 validation episodes, goes to the larger drop from its policy's "
                    "clean validation success, then to the first algorithm by name; a rerun of the ladder "
                    "climbs a black-box rung again where another UAP has become the strongest; the others "
                    "it was chosen over, with their validation success and drop, where the record has them): "
                    + "; ".join(sources)
                    + ".",
                ]
                if sources
                else []
            ),
            "",
        ]
        ax.set_xticks(range(len(attacks)), attacks, rotation=40, ha="right", fontsize=7)
        ax.set_ylim(-0.03, 1.03)
        ax.set_ylabel("success")
        ax.set_title(task, fontsize=9)
        ax.legend(fontsize=6)
    fig.tight_layout()
    png = records.with_suffix(".png")
    fig.savefig(png, dpi=120)
    plt.close(fig)
    lines.insert(6, f"![the ladder]({png.name})\n")
    page = records.with_suffix(".md")
    page.write_text("\n".join(lines))
    return page


@entry_point("ladder")
def main(cfg: DictConfig) -> None:
    """``python -m torchrl_uap.experiments.ladder`` / ``torchrl-uap-ladder``: :func:`climb_ladder`."""
    for r in climb_ladder(cfg):
        cost = f" {r['ms_per_step']:.0f} ms/step" if r["ms_per_step"] else ""
        print(f"{r['attack']:>16} {r['success']:.2f}{cost}")
    print(f"records: {cfg.records}; page: {Path(cfg.records).with_suffix('.md')}")


if __name__ == "__main__":
    main()
