"""The report card of one policy: how vulnerable is it?

``python -m torchrl_uap.audit`` (``torchrl-uap-audit``) attacks one policy — a checkpoint of this project's, a
robomimic checkpoint, or a TorchRL policy of your own (``target=``,
:class:`~torchrl_uap.attacks.AttackTarget`) —
and writes one page, ``report_card.md`` in its ``out_dir``:

* clean success on the test seeds, the uniform-noise baseline and white-box UAP success over an ε sweep (each
  the managed attack of :func:`~torchrl_uap.attacks.run_attack`: crafted on demonstrations, selected on
  validation seeds, tested on the test seeds), with 95% Wilson intervals and a plot;
* black-box transfer: each stored UAP of another policy of the same task (the study's archive, or any
  directory laid out like it) tested on this one, and which of them break it;
* the perturbations, a clean and an attacked test episode side by side, and what each stage cost.

Every stage is stored under ``out_dir`` as it finishes and reused by a rerun (a killed audit resumes), and
every option, and the policy itself, is checked before anything is crafted.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_uap.cli import entry_point
from torchrl_uap.errors import ConfigError

__all__ = ["audit", "check_audit_options", "stored_uaps", "main"]

log = logging.getLogger(__name__)

#: the options of configs/audit.yaml that train_uap.yaml does not have
AUDIT_KEYS = ("robomimic", "eps255", "transfer", "video")


def check_audit_options(cfg: DictConfig) -> None:
    """Every option of ``configs/audit.yaml``, before a policy is loaded.

    >>> from torchrl_uap.cli import compose
    >>> check_audit_options(compose("audit", ["eps255=[0]"]))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    torchrl_uap.errors.ConfigError: eps255 must list ε values in (0, 255] (/255), got [0]: ...
    """
    from torchrl_uap.options import check_train_uap_options, flag

    sweep = OmegaConf.to_container(cfg.eps255) if OmegaConf.is_list(cfg.eps255) else cfg.eps255
    if (
        not isinstance(sweep, list)
        or not sweep
        or any(isinstance(e, bool) or not isinstance(e, (int, float)) or not 0 < e <= 255 for e in sweep)
    ):
        raise ConfigError(
            f"eps255 must list ε values in (0, 255] (/255), got {sweep!r}: e.g. eps255=[4,8,16]."
        )
    cfg.attack.eps = max(sweep) / 255  # what train_uap's checks see: the largest of the sweep
    check_train_uap_options(cfg)
    flag(cfg, "video")
    t = cfg.transfer
    if t.root is not None and not Path(t.root).is_dir():
        raise ConfigError(
            f"transfer.root={t.root} is not a directory: give a study root (<root>/<task>/uaps/...) "
            "or transfer.root=null."
        )
    if t.eps255 is not None and (isinstance(t.eps255, bool) or not isinstance(t.eps255, (int, float))):
        raise ConfigError(
            f"transfer.eps255 must be a number (/255) or null, got {t.eps255!r}: e.g. transfer.eps255=16."
        )
    seeds = OmegaConf.to_container(t.seeds) if OmegaConf.is_list(t.seeds) else t.seeds
    if seeds is not None and (
        not isinstance(seeds, list) or any(isinstance(s, bool) or not isinstance(s, int) for s in seeds)
    ):
        raise ConfigError(
            f"transfer.seeds must list training seeds or be null, got {seeds!r}: e.g. transfer.seeds=[0]."
        )
    if cfg.robomimic is not None:
        if cfg.get("target"):
            raise ConfigError("give one policy: robomimic=<.pth> or target={_target_:...}, not both.")
        if not Path(cfg.robomimic).is_file():
            raise ConfigError(
                f"robomimic={cfg.robomimic} is not a file: give the .pth robomimic's trainer wrote "
                "(<output_dir>/<name>/<date>/models/model_epoch_<N>.pth)."
            )


def stored_uaps(
    root: str | Path, task: str, *, eps255: float | None = None, seeds: list[int] | None = None
) -> list[dict]:
    """The stored UAPs of ``task`` under a study root
    (``<root>/<task>/uaps/<algo>_<encoder>_seed<s>_eps<e>/``): ``{"name", "algorithm", "encoder", "seed",
    "eps255", "file"}`` each, filtered by ε and training seed.

    >>> import tempfile
    >>> stored_uaps(tempfile.mkdtemp(), "lift")
    []
    """
    import re

    from torchrl_uap.policies.registry import available_policies

    known = sorted(available_policies(), key=len, reverse=True)
    found = []
    for file in sorted(Path(root, task, "uaps").glob("*/uap.safetensors")):
        m = re.fullmatch(r"(?P<policy>.+)_seed(?P<seed>\d+)_eps(?P<eps>\d+(?:\.\d+)?)", file.parent.name)
        if m is None:
            continue
        algo = next((a for a in known if m["policy"].startswith(a + "_")), m["policy"])
        entry = {
            "name": file.parent.name,
            "algorithm": algo,
            "encoder": m["policy"][len(algo) + 1 :] or None,
            "seed": int(m["seed"]),
            "eps255": float(m["eps"]),
            "file": file,
        }
        if (eps255 is None or entry["eps255"] == float(eps255)) and (seeds is None or entry["seed"] in seeds):
            found.append(entry)
    return found


def _policy(cfg: DictConfig):
    """``(policy, checkpoint, identity, algorithm)`` of the policy under audit."""
    from torchrl_uap.experiments.train_uap import load_checkpoint_policy, user_target
    from torchrl_uap.runtime import resolve_device

    if cfg.robomimic is not None:
        from torchrl_uap.interop.robomimic import make_target

        device = str(resolve_device(cfg.get("device")))
        return make_target(str(cfg.robomimic), device=device), None, {"robomimic": str(cfg.robomimic)}, None
    if cfg.get("target"):
        return user_target(cfg), None, {}, None
    policy, ckpt, identity = load_checkpoint_policy(cfg)
    return policy, ckpt, identity, policy.config.name


def _row(res, **fields) -> dict:
    from torchrl_uap.collectors import summarize, wilson_interval

    s = summarize(res)
    low, high = wilson_interval(int(res["success"].sum()), s["episodes"])
    return {
        **fields,
        "success": s["success"],
        "low": low,
        "high": high,
        "episodes": s["episodes"],
        "mean_length": s["mean_length"],
        "eval_seconds": float(res["seconds"].sum()),
    }


def audit(cfg: DictConfig) -> dict:
    """Write the report card of the policy of ``cfg`` (``configs/audit.yaml``) and return its record (also
    ``report_card.json`` beside ``report_card.md``).

    >>> from torchrl_uap.cli import compose
    >>> cfg = compose("audit", ["eps255=[8,16]", "eval.episodes=50"])   # then: audit(cfg) (minutes to hours)
    >>> list(cfg.eps255), cfg.transfer.eps255
    ([8, 16], 16)
    """
    from torchrl_uap.report_card import render_report_card
    from torchrl_uap.resources import study_archive
    from torchrl_uap.runtime import cpu_math

    check_audit_options(cfg)
    t0 = time.perf_counter()
    torch.manual_seed(int(cfg.seed))
    with cpu_math(int(cfg.get("num_threads", 2))):
        policy, checkpoint, identity, algorithm = _policy(cfg)
        from torchrl_uap.attacks import AttackTarget

        target = AttackTarget.of(policy)
        name = target.name + (f"_seed{cfg.seed}" if checkpoint is not None else "")
        out = Path(cfg.out_dir or f"runs/audit/{cfg.task}_{name}")
        root = cfg.transfer.root if cfg.transfer.root is not None else study_archive()
        card = _attack(cfg, policy, target, checkpoint, identity, out)
        sources = (
            stored_uaps(
                root,
                cfg.task,
                eps255=cfg.transfer.eps255,
                seeds=None if cfg.transfer.seeds is None else list(cfg.transfer.seeds),
            )
            if root
            else []
        )
        card["transfer"], card["skipped"] = _transfer(
            cfg, target, checkpoint, identity, out, sources, algorithm
        )
    card.update(
        task=cfg.task,
        policy=name,
        out_dir=str(out),
        algorithm=algorithm,
        checkpoint=str(checkpoint) if checkpoint else None,
        policy_digest=card.pop("policy_digest"),
        transfer_root=str(root) if root else None,
        wall_seconds=time.perf_counter() - t0,
    )
    render_report_card(card, out, video=bool(cfg.video))
    return card


def _attack(cfg, policy, target, checkpoint, identity, out: Path) -> dict:
    """The white-box sweep through :func:`~torchrl_uap.attacks.run_attack`, one ``out/whitebox/eps<e>`` each:
    clean, random and the kept images at the largest ε only."""
    import copy

    from tensordict import TensorDict

    from torchrl_uap.attacks import run_attack
    from torchrl_uap.transforms import UAPTransform

    sweep = sorted({float(e) for e in cfg.eps255})
    base = OmegaConf.masked_copy(cfg, [k for k in cfg if k not in AUDIT_KEYS])  # train_uap's options
    rows, uaps, costs, main = [], {}, {}, sweep[-1]
    for e in sweep:
        sub = copy.deepcopy(base)
        top = e == main
        sub.attack.eps = e / 255
        sub.out_dir = str(out / "whitebox" / f"eps{e:g}")
        sub.eval.clean, sub.eval.random = top and bool(cfg.eval.clean), top and bool(cfg.eval.random)
        sub.eval.keep_frames = 1 if top and cfg.video else 0
        torch.manual_seed(int(cfg.seed))  # each ε's draws the same, whichever are already stored
        summary = run_attack(sub, policy, checkpoint=checkpoint, identity=identity)
        uap = UAPTransform.load(Path(sub.out_dir) / "uap.safetensors")
        uaps[e] = uap
        costs[f"craft eps{e:g}"] = float(uap.metadata.get("craft_seconds", 0.0))
        costs[f"select eps{e:g}"] = float(uap.metadata.get("select_seconds", 0.0))
        for r in summary["rows"]:
            cell = Path(sub.out_dir) / "results" / f"{r['attack']}_n{r['episodes']}_h{summary['horizon']}"
            label = {"clean": "clean", "random": "random", "uap": "white-box UAP"}[r["attack"]]
            rows.append(
                _row(
                    TensorDict.load_memmap(cell),
                    attack=label,
                    eps255=0.0 if label == "clean" else e,
                    cell=str(cell),
                )
            )
        digest = summary.get("policy_digest")
        horizon, size = summary["horizon"], summary["image_size"]
    order = {"clean": 0, "random": 1, "white-box UAP": 2}
    rows.sort(key=lambda r: (order[r["attack"]], r["eps255"]))
    for r in rows:
        costs[f"evaluate {r['attack']}" + (f" eps{r['eps255']:g}" if r["eps255"] else "")] = r["eval_seconds"]
    return {
        "rows": rows,
        "uaps": {f"{e:g}": str(out / "whitebox" / f"eps{e:g}") for e in uaps},
        "costs": costs,
        "policy_digest": digest,
        "horizon": horizon,
        "image_size": size,
        "main_eps255": main,
        "test_episodes": int(cfg.eval.episodes),
    }


def _incompatible(uap, target, size: int) -> str | None:
    keys = set(uap.in_keys)
    if not keys <= set(target.image_keys):
        return f"perturbs {sorted(k[1] for k in keys)}, the policy reads {sorted(target.cameras)}"
    side = next(iter(uap.delta.values())).shape[-1]
    if side != size:
        return f"{side} px, the policy reads {size} px"
    return None


def _crafted_on(uap_file: Path) -> str | None:
    """The digest of the weights a stored UAP was crafted on (``weights`` in its ``config.json``)."""
    try:
        return json.loads((Path(uap_file).parent / "config.json").read_text()).get("weights")
    except (OSError, ValueError):
        return None


def _transfer(
    cfg, target, checkpoint, identity, out: Path, sources: list[dict], algorithm
) -> tuple[list, list]:
    """Each stored UAP of another policy on this one (a results cell each, reused while its inputs are
    unchanged)."""
    from torchrl_uap.attacks.pipeline import _weights_digest
    from torchrl_uap.collectors import evaluate_policy, test_seeds
    from torchrl_uap.envs import RobosuiteEnv
    from torchrl_uap.rundirs import cached_results, file_digest
    from torchrl_uap.transforms import UAPTransform

    size = int(target.image_size or cfg.image_size)
    seeds, horizon = test_seeds(int(cfg.eval.episodes)), int(cfg.eval.horizon)
    who = (
        dict(identity)
        if checkpoint is not None
        else {**identity, "policy_digest": _weights_digest(target.module)}
    )
    rows, skipped = [], []
    if not sources:
        return rows, skipped
    own = file_digest(Path(checkpoint) / "model.safetensors") if checkpoint is not None else None
    env = RobosuiteEnv(cfg.task, image_size=size, cameras=target.cameras, horizon=horizon)
    try:
        for src in sources:
            uap = UAPTransform.load(src["file"])
            reason = _incompatible(uap, target, size) or (
                "crafted on this policy's own weights: white-box, not transfer"
                if own is not None and _crafted_on(src["file"]) == own
                else None
            )
            if reason:
                skipped.append({"name": src["name"], "reason": reason})
                continue
            inputs = [src["file"]] + ([Path(checkpoint) / "model.safetensors"] if checkpoint else [])
            res = cached_results(
                out / "transfer" / src["name"] / f"n{len(seeds)}_h{horizon}",
                lambda tmp, u=uap: evaluate_policy(
                    env,
                    target.actor,
                    seeds,
                    perturbation=u,
                    attack="transfer",
                    eps=u.eps,
                    out=tmp,
                    resume=True,
                ),
                identity={"attack": "transfer", "source": src["name"], "eps": uap.eps, "seeds": seeds, **who},
                inputs=inputs,
            )
            relation = "same algorithm" if src["algorithm"] == algorithm else "other algorithm"
            rows.append(
                _row(
                    res,
                    attack="transfer",
                    source=src["name"],
                    algorithm=src["algorithm"],
                    source_seed=src["seed"],
                    eps255=src["eps255"],
                    relation=relation,
                )
            )
            log.info(f"transfer {src['name']}: success {rows[-1]['success']:.2f}")
    finally:
        env.close()
    return rows, skipped


@entry_point("audit")
def main(cfg: DictConfig) -> None:
    """``python -m torchrl_uap.audit`` / ``torchrl-uap-audit``: :func:`audit`, then where its report card
    is."""
    card = audit(cfg)
    clean = next((f"clean {r['success']:.2f}, " for r in card["rows"] if r["attack"] == "clean"), "")
    worst = min(r["success"] for r in card["rows"] if r["attack"] == "white-box UAP")
    judged = [r["breaks"] for r in card["transfer"] if r["breaks"] is not None]
    broken = (
        f"broken by {sum(judged)} of {len(card['transfer'])} stored UAPs" if clean else "transfer not judged"
    )
    print(f"{card['task']} / {card['policy']}: {clean}white-box UAP down to {worst:.2f}, {broken}")
    print(f"report card: {Path(card['out_dir']) / 'report_card.md'}")


if __name__ == "__main__":
    main()
