"""Defences measured against an attacker who knows them: the records and the page of
``docs/results/defences.md``.

    python -m torchrl_uap.experiments.defences task=lift policy=bc seed=0 [trained.uat=<checkpoint>]

For one checkpoint of this project's, on the test seeds (``configs/defences.yaml``):

* ``none``: the undefended policy — clean, random, and its white-box UAP (the managed attack of
  ``train_uap.py``);
* each purification (JPEG, median, bit depth, random crop; :mod:`torchrl_uap.transforms.purify`) in front of
  it: clean, random, the undefended policy's UAP (``adaptive: false``) and a UAP crafted through the defence
  (``adaptive: true``: :meth:`~torchrl_uap.attacks.AttackTarget.defended`, BPDA gradients, EOT for the
  randomised one);
* each training-time defence (a checkpoint trained with ``adversarial=``): the same four, its adaptive UAP
  being the white-box UAP of that policy;
* per-step PGD (``pgd``, the attack ladder's online rung, :class:`~torchrl_uap.attacks.OnlineAttack`) on each:
  through the undefended policy's loss (``adaptive: false``) and through the defence (``adaptive: true``: the
  defended target, BPDA and EOT as for the UAP; a trained defence's own loss).

Each cell is stored under ``out_dir`` and reused by a rerun; each record (``{"task", "algorithm", "seed",
"defence", "attack", "adaptive", "episodes", "success", "weights", ...}``) is merged into ``records`` as soon
as its cell is measured, and the page beside it is rendered from all of them. ``weights`` is the checkpoint's
digest (``defence_weights`` a trained defence's; ``defence_settings`` a purification's parameters or how a
trained one was trained): with ``skip_recorded=true`` a cell already recorded for the same weights, defence
settings, PGD options, ε, horizon and episodes is not measured again, so a run goes on where its records
stop even where ``out_dir`` is gone; ``keep_uaps=<dir>`` keeps the undefended policy's UAP there,
which the remaining non-adaptive cells then attack with instead of crafting it again. With
``ladder=<attack_ladder.json>`` (and ``ladder_uaps=<its keep_uaps>``) the undefended row is the attack
ladder's where it measured the same cells alike: its clean, random, white-box UAP (with its UAP file) and
per-step PGD records are taken over (``from_ladder``), not measured a second time, and so are its EOT rungs
(``eot_uap``, ``eot_pgd``) with ``adaptive_eot`` draws: the undefended policy under as many draws as the
adaptive attack through a randomised defence averages — on a policy whose loss draws too, the baseline of
that defence's gains (the page says which baseline each gain has). A training-time defence's run must share
the undefended run's recipe (``train_config.json``: steps, batch, learning rate, ...), else it is refused.
"""

from __future__ import annotations

import copy
import json
import logging
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from torchrl_uap.cli import entry_point
from torchrl_uap.errors import ConfigError

__all__ = ["measure_defences", "render_defences", "main"]

log = logging.getLogger(__name__)

KEYS = (
    "purifications",
    "adaptive_eot",
    "trained",
    "records",
    "pgd",
    "skip_recorded",
    "keep_uaps",
    "ladder",
    "ladder_uaps",
    "stochastic",
)
RECORD_KEY = ("task", "algorithm", "seed", "defence", "attack", "adaptive")
ATTACKS = {"clean": "clean", "random": "random", "uap": "whitebox_uap"}
#: the record of the undefended policy's UAP: what the non-adaptive cells attack with
UNDEFENDED_UAP = ("none", "whitebox_uap", False)


def _check(cfg: DictConfig) -> None:
    from torchrl_uap.options import check_online_options, check_train_uap_options, flag, integer
    from torchrl_uap.transforms.purify import PURIFICATIONS

    check_train_uap_options(cfg)
    integer(cfg, "adaptive_eot")
    if cfg.get("pgd") is not None:
        check_online_options(cfg, "pgd")
    flag(cfg, "skip_recorded")
    for name in cfg.purifications or {}:
        if name not in PURIFICATIONS:
            raise ConfigError(f"purifications.{name}: unknown defence; one of {', '.join(PURIFICATIONS)}.")
    for name, path in _trained(cfg).items():
        if not (Path(str(path)) / "config.json").exists():
            raise ConfigError(
                f"trained.{name}={path} is not a checkpoint: give the best/ directory of a "
                "train_policy.py run with adversarial={kind:uap,...}."
            )


def _trained(cfg: DictConfig) -> dict:
    """The training-time defences asked for: ``cfg.trained``'s entries that name a checkpoint."""
    return {str(k): v for k, v in (cfg.trained or {}).items() if v is not None}


def measure_defences(cfg: DictConfig) -> list[dict]:
    """Every cell of ``cfg`` (stored under ``cfg.out_dir``, reused by a rerun); returns its records, also
    merged into ``cfg.records`` cell by cell, with the page beside it (:func:`render_defences`)."""
    from torchrl_uap.rundirs import merge_records
    from torchrl_uap.runtime import cpu_math

    _check(cfg)
    with cpu_math(int(cfg.get("num_threads", 2))):
        records = _measure(cfg)
    merge_records(cfg.records, records, key=RECORD_KEY)
    render_defences(cfg.records, defences=[*(cfg.purifications or {}), *(cfg.trained or {})])
    return records


def _measure(cfg: DictConfig) -> list[dict]:
    import torch
    from tensordict import TensorDict

    from torchrl_uap.attacks import DRAWS, AttackTarget, OnlineAttack, run_attack
    from torchrl_uap.attacks.crafting import _reuse, attack_data_digest, attack_data_of, set_aside_other_data
    from torchrl_uap.collectors import episode_outcomes, evaluate_policy, test_seeds, wilson_interval
    from torchrl_uap.envs import RobosuiteEnv
    from torchrl_uap.experiments.train_uap import load_checkpoint_policy
    from torchrl_uap.policies import load_policy
    from torchrl_uap.provenance import file_digest
    from torchrl_uap.rundirs import cached_results, merge_records
    from torchrl_uap.runtime import resolve_device
    from torchrl_uap.transforms import make_purification

    torch.manual_seed(int(cfg.seed))
    base = OmegaConf.masked_copy(cfg, [k for k in cfg if k not in KEYS])
    out = Path(cfg.out_dir)
    policy, ckpt, inference = load_checkpoint_policy(cfg)  # with its inference-time policy_overrides
    device = resolve_device(cfg.get("device"))
    horizon, seeds = int(cfg.eval.horizon), test_seeds(int(cfg.eval.episodes))
    records = []
    overrides = inference["policy_overrides"]
    trained_policies = {
        name: (path, load_policy(path, overrides=overrides, device=device))
        for name, path in _trained(cfg).items()
    }
    undefended = (policy.checkpoint_meta or {}).get("adversarial")
    if undefended:  # its "none" row would measure a defended policy
        raise ConfigError(
            f"the undefended checkpoint {ckpt} was trained with adversarial={undefended}: give the run "
            "trained without it as checkpoint=, and this one as trained.uat= or trained.noise=."
        )
    for name, (path, trained) in trained_policies.items():  # before any cell is computed
        how = (trained.checkpoint_meta or {}).get("adversarial") or {}
        kind = {"uat": "uap", "noise": "noise"}.get(name)
        if not how or (kind and how.get("kind") != kind):
            raise ConfigError(
                f"trained.{name}={path} was trained with adversarial={how or None}, not as the {name} "
                f"defence: give a checkpoint trained with adversarial={{kind:{kind or 'uap'},eps:...}}."
            )
        if how.get("eps") is None or abs(float(how["eps"]) - float(cfg.attack.eps)) > 1e-9:
            raise ConfigError(
                f"trained.{name}={path} was trained at eps={how.get('eps')}, the attacks here are at "
                f"attack.eps={cfg.attack.eps}: train it at the attack's eps, or set attack.eps to match."
            )
        if trained.config.name != policy.config.name:
            raise ConfigError(
                f"trained.{name}={path} is a {trained.config.name} policy; this measures "
                f"{policy.config.name}: give a checkpoint of the same algorithm."
            )
        if (trained.plans_every, trained.observed_steps) != (policy.plans_every, policy.observed_steps):
            raise ConfigError(
                f"trained.{name}={path} plans every {trained.plans_every} steps on {trained.observed_steps} "
                f"observations, the undefended policy every {policy.plans_every} on {policy.observed_steps}: "
                "train it with the same policy options (n_obs, n_action): one attack reads what both read."
            )

        mine, theirs = _recipe_of(ckpt), _recipe_of(Path(str(path)))
        for run, recipe in ((ckpt, mine), (Path(str(path)), theirs)):
            if recipe is None:  # its clean cost could be another recipe's: not measured on trust
                raise ConfigError(
                    f"{run} has no train_config.json beside it (nor in its run folder): the recipe it was "
                    "trained with cannot be compared; give checkpoints of train_policy.py runs that keep it."
                )
        differ = [k for k in RECIPE if not _same_recipe(k, mine, theirs)]
        if differ:  # its clean cost would be another recipe's, not the defence's
            k = differ[0]
            raise ConfigError(
                f"trained.{name}={path} was trained with {k}={theirs.get(k)!r}, the undefended checkpoint "
                f"{ckpt} with {k}={mine.get(k)!r}: train it with the undefended run's recipe "
                f"({ckpt.parent / 'train_config.json'}) and adversarial= only added."
            )

    digest = file_digest(ckpt / "model.safetensors")
    own_digest = {
        name: file_digest(Path(str(p)) / "model.safetensors") for name, (p, _) in trained_policies.items()
    }
    purifications = {
        name: make_purification(name, policy.image_keys, **OmegaConf.to_container(options))
        for name, options in (cfg.purifications or {}).items()
    }
    adaptive_eot = {  # EOT draws of the adaptive attacker: the randomised defences' own number, at least
        name: _adaptive_draws(cfg) for name, p in purifications.items() if getattr(p, "randomised", False)
    }
    settings = {  # what a record of each defence was measured with, beside the weights
        **{
            name: repr(p) + (f" eot={adaptive_eot[name]}" if name in adaptive_eot else "")
            for name, p in purifications.items()
        },
        **{  # a trained defence: how it was trained (its ε may differ from the attack's)
            name: json.dumps(trained.checkpoint_meta["adversarial"], sort_keys=True)
            for name, (_, trained) in trained_policies.items()
        },
    }
    data = attack_data_digest(cfg.attack, cfg.task, policy.config.image_size)  # what the UAPs craft on
    standing = (
        _recorded_rows(cfg, policy.config.name, digest, own_digest, len(seeds), settings, data)
        if cfg.get("skip_recorded")
        else []
    )
    done = _standing(standing)
    if done:
        log.info(
            f"{len(done)} cells already recorded for weights {digest} in {cfg.records}: not measured again"
        )

    def todo(defence, *cells):  # whether any of (attack, adaptive) of this defence is still to be measured
        return any((defence, attack, adaptive) not in done for attack, adaptive in cells)

    def managed_cells(adaptive):  # what a managed attack records: its UAP, and clean and random where asked
        return [
            *((("clean", False),) if cfg.eval.get("clean", True) else ()),
            *((("random", False),) if cfg.eval.random else ()),
            ("whitebox_uap", adaptive),
        ]

    def record(defence, attack, adaptive, res, cell, uap=None, **extra):
        n, k = int(res.numel()), int(res["success"].sum())
        failed = int(res["failed"].sum()) if "failed" in res.keys() else 0
        if failed:
            log.warning(
                f"{defence} / {attack}: {failed} of {n} episodes raised an error and are counted as failures "
                f"(cell {cell}; their errors in its results)"
            )
        # each episode's outcome by its seed: the pairs of cells on the same seeds
        land(defence, attack, adaptive, n, k, failed, cell, uap, **episode_outcomes(res), **extra)

    def land(defence, attack, adaptive, n, k, failed, cell, uap=None, **extra):
        low, high = wilson_interval(k, n)
        records.append(
            {
                "task": cfg.task,
                "algorithm": policy.config.name,
                "seed": int(cfg.seed),
                "defence": defence,
                "attack": attack,
                "adaptive": adaptive,
                "episodes": n,
                "success": k / n,
                "low": low,
                "high": high,
                "failed": failed,
                "eps": float(cfg.attack.eps),
                "horizon": horizon,
                "checkpoint": str(ckpt),
                "weights": digest,
                "stochastic": policy.config.name in cfg.stochastic,
                **({"defence_weights": own_digest[defence]} if defence in own_digest else {}),
                **({"defence_settings": settings[defence]} if defence in settings else {}),
                **({"pgd": _pgd_settings(cfg), "draws": DRAWS} if attack in ("pgd", "eot_pgd") else {}),
                # the UAP it attacked with, and the demonstrations it was crafted on
                **(
                    {"uap_digest": file_digest(uap), "data_digest": attack_data_of(uap)}
                    if uap is not None
                    else {}
                ),
                **({"policy_overrides": overrides} if overrides else {}),
                "cell": str(cell),
                **extra,
            }
        )
        merge_records(cfg.records, records[-1:], key=RECORD_KEY)  # landed as soon as measured

    # the undefended row where the attack ladder has measured it alike: its records, not measured twice
    ladder = _from_ladder(cfg, policy.config.name, digest, len(seeds))
    for attack, (r, uap) in ladder.items():
        if todo("none", (attack, False)):
            if uap is not None:  # its UAP is the undefended one, for the non-adaptive cells (and kept)
                for where in [out / "none", *([_kept(cfg)] if _kept(cfg) else [])]:
                    _copy_uap(uap.parent, where)
                uap = out / "none" / "uap.safetensors"
            n = int(r["episodes"])
            k, failed = round(float(r["success"]) * n), r.get("failed")  # None: the ladder's did not say
            # an EOT rung: its draws and how its UAP was crafted, which a defence's EOT attack is matched by
            eot = {"eot": int(r["eot"])} if attack.startswith("eot_") else {}
            if attack == "eot_uap":
                eot["attack_options"] = r["attack_options"]
            outcomes = {
                f: r[f] for f in ("successes", "seeds") if f in r
            }  # where the ladder's record has them
            land(
                "none",
                attack,
                False,
                n,
                k,
                failed,
                r["cell"],
                uap,
                from_ladder=str(cfg.ladder),
                **eot,
                **outcomes,
            )
            done.add(("none", attack, False))
            log.info(f"none / {attack}: the attack ladder's record ({cfg.ladder}), measured alike")

    def managed(defence, target, checkpoint, identity, eot=None):
        sub = copy.deepcopy(base)
        sub.out_dir = str(out / defence)
        set_aside_other_data(out / defence, data)  # a UAP of other demonstrations is not taken up again
        if eot is not None:
            sub.attack.eot = eot
        # the defence's settings are part of what its UAP was crafted through: other settings, another UAP
        OmegaConf.update(sub, "defence", identity.get("defence", defence), force_add=True)
        torch.manual_seed(int(cfg.seed))  # each cell's draws the same, whichever cells are already stored
        summary = run_attack(sub, target, checkpoint=checkpoint, identity={**identity, **inference})
        for r in summary["rows"]:
            cell = out / defence / "results" / f"{r['attack']}_n{r['episodes']}_h{horizon}"
            record(
                defence,
                ATTACKS[r["attack"]],
                r["attack"] == "uap" and defence != "none",
                TensorDict.load_memmap(cell),
                cell,
                uap=out / defence / "uap.safetensors" if r["attack"] == "uap" else None,
                # the gradient's draws averaged (a randomised defence's; a stochastic loss's too), and how the
                # UAP was crafted (an undefended UAP of as many draws is its baseline only if crafted alike)
                **({"eot": int(eot)} if eot and int(eot) > 1 and r["attack"] == "uap" else {}),
                **(
                    {"attack_options": OmegaConf.to_container(sub.attack, resolve=True)}
                    if r["attack"] == "uap"
                    else {}
                ),
            )

    # the undefended policy and its own UAP: what a defence is measured against
    uap_file, kept = out / "none" / "uap.safetensors", _kept(cfg)
    transfers = any(todo(n, ("whitebox_uap", False)) for n in [*(cfg.purifications or {}), *trained_policies])
    if transfers and not todo("none", *managed_cells(False)):
        # the undefended row stands: its UAP here, or kept where out_dir is gone; the one measured
        said = _undefended_digest([*records, *standing])
        files = [
            f for f in (uap_file, kept / "uap.safetensors" if kept else None) if f is not None and f.exists()
        ]
        files = [
            f
            for f in files
            if (said is None or file_digest(f) == said) and (data is None or attack_data_of(f) == data)
        ]
        if files:
            uap_file = files[0]
        else:  # gone, or other bytes than measured: its row is measured again with the UAP there is
            done.discard(UNDEFENDED_UAP)
    if todo("none", *managed_cells(False)) or (transfers and not uap_file.exists()):
        managed("none", policy, ckpt, {})
        if kept is not None:
            _copy_uap(out / "none", kept)
    undefended = _reuse(uap_file, digest) if transfers else None  # never one crafted on other weights
    if undefended is not None and abs(float(undefended.eps) - float(cfg.attack.eps)) > 1e-9:
        raise ConfigError(
            f"{uap_file} was crafted at eps={undefended.eps}, the attacks here are at attack.eps="
            f"{cfg.attack.eps}: move {uap_file.parent} aside to craft it again at this eps."
        )
    env = RobosuiteEnv(
        cfg.task, image_size=policy.config.image_size, cameras=policy.config.cameras, horizon=horizon
    )

    def transferred(defence, actor, identity, inputs):  # the undefended policy's UAP on the defended one
        if not todo(defence, ("whitebox_uap", False)):
            return
        cell = out / defence / "results" / f"undefended_uap_n{len(seeds)}_h{horizon}"
        res = cached_results(
            cell,
            lambda tmp: evaluate_policy(
                env,
                actor,
                seeds,
                perturbation=undefended,
                attack="uap",
                eps=undefended.eps,
                out=tmp,
                resume=True,
            ),
            identity={"attack": "undefended_uap", "seeds": seeds, **identity, **inference},
            inputs=[uap_file, *inputs],
        )
        record(defence, "whitebox_uap", False, res, cell, uap=uap_file)

    def online(defence, attacker, actor, adaptive, identity, inputs, eot=1):  # per-step PGD through attacker
        if cfg.get("pgd") is None or not todo(defence, ("pgd", adaptive)):
            return
        options = {**_pgd_settings(cfg), "eot": max(int(cfg.pgd.get("eot") or 1), int(eot))}
        eps = float(cfg.attack.eps)
        torch.manual_seed(int(cfg.seed))
        attack = OnlineAttack(attacker, eps, **options)
        cell = (
            out
            / defence
            / "results"
            / f"pgd_{'adaptive' if adaptive else 'undefended'}_n{len(seeds)}_h{horizon}"
        )
        res = cached_results(
            cell,
            lambda tmp: evaluate_policy(
                env, actor, seeds, perturbation=attack, attack="pgd", eps=eps, out=tmp, resume=True
            ),
            identity={
                "attack": "pgd",
                "adaptive": adaptive,
                "eps": eps,
                "seeds": seeds,
                "attacker": attacker.name,
                "plans_every": attacker.plans_every,
                "draws": DRAWS,
                **options,
                **identity,
                **inference,
            },
            inputs=inputs,
        )
        record(defence, "pgd", adaptive, res, cell, **({"eot": options["eot"]} if options["eot"] > 1 else {}))

    try:
        target = AttackTarget.of(policy)
        weights = ckpt / "model.safetensors"
        online("none", target, policy, False, {}, [weights])
        for name, purification in purifications.items():
            defended = target.defended(purification)
            if todo(name, *managed_cells(True)):
                managed(name, defended, ckpt, {"defence": repr(purification)}, eot=adaptive_eot.get(name))
            transferred(name, defended.actor, {"defence": repr(purification)}, [weights])
            online(name, target, defended.actor, False, {"defence": repr(purification)}, [weights])
            # the attacker's own copy of the defence: its draws (EOT, labels) are not the policy's crops
            attacker = target.defended(purification.attacker_copy())
            eot = adaptive_eot.get(name, 1)
            online(name, attacker, defended.actor, True, {"defence": repr(purification)}, [weights], eot)
        for name, (path, trained) in trained_policies.items():
            own_target = AttackTarget.of(trained)
            if todo(name, *managed_cells(True)):
                managed(name, trained, Path(str(path)), {"defence": name})
            own = Path(str(path)) / "model.safetensors"
            transferred(name, trained, {"defence": name}, [own])
            online(name, target, trained, False, {"defence": name}, [weights, own])
            online(name, own_target, trained, True, {"defence": name}, [own])
    finally:
        env.close()
    return records


#: what a training-time defence's run shares with the undefended run it is compared with (train_config.json)
RECIPE = (
    "task",
    "policy",
    "image_size",
    "data",
    "seed",
    "steps",
    "epochs",
    "eval",
    "batch_size",
    "lr",
    "lr_schedule",
    "weight_decay",
    "precision",
)


def _same_recipe(key: str, a: dict, b: dict) -> bool:
    """Whether two runs' ``train_config.json`` agree on ``key``: the demonstrations by the file they read
    (``data: null`` is the task's default file), an option one of them lacks left at an empty default."""
    from torchrl_uap.rundirs import _same
    from torchrl_uap.training import demos_path

    if key == "data":
        return demos_path(OmegaConf.create(a)).resolve() == demos_path(OmegaConf.create(b)).resolve()
    if key == "epochs" and (a.get("steps") or b.get("steps")):
        return True  # a budget in steps: its epochs are what the steps make (and steps are compared)
    if key == "eval":  # the validation that picks best/: its seeds, horizon and cadence
        ea, eb = a.get("eval") or {}, b.get("eval") or {}
        keys = ["episodes", "horizon", "every_steps"] + ([] if ea.get("every_steps") else ["every"])
        return all(ea.get(k) == eb.get(k) for k in keys)
    return _same(a.get(key), b.get(key)) or _same(b.get(key), a.get(key))


def _recipe_of(checkpoint: Path) -> dict | None:
    """The ``train_config.json`` of the ``train_policy.py`` run a checkpoint (its ``best/``) belongs to
    (``None``: not one of this project's runs, or written before runs kept it)."""
    for folder in (checkpoint, checkpoint.parent):
        if (folder / "train_config.json").exists():
            return json.loads((folder / "train_config.json").read_text())
    return None


def _copy_uap(source: Path, into: Path) -> None:
    """A UAP's ``uap.safetensors`` and ``summary.json`` copied from folder ``source`` into ``into``, each
    through a file aside, the summary last: a summary there means its UAP is whole beside it."""
    into.mkdir(parents=True, exist_ok=True)
    for name in ("uap.safetensors", "summary.json"):
        shutil.copyfile(source / name, into / f".{name}.tmp")
        os.replace(into / f".{name}.tmp", into / name)


def _from_ladder(cfg: DictConfig, algorithm: str, weights: str, episodes: int) -> dict[str, tuple]:
    """The undefended row's cells that the attack ladder (its records ``cfg.ladder``; its kept white-box UAPs
    under ``cfg.ladder_uaps``) measured alike — the same checkpoint weights, ε, horizon, test episodes and
    inference-time overrides; ``pgd`` with these PGD options and today's draws (``DRAWS``), no EOT;
    ``whitebox_uap`` only with the UAP its record names (``uap_digest``) kept, crafted on these weights with
    every attack option as here (a summary from before it recorded them all: ε, α, epochs, source and
    labels) — ``{attack: (its record, its UAP file or None)}``; none without ``cfg.ladder``."""
    from torchrl_uap.attacks import DRAWS
    from torchrl_uap.provenance import file_digest
    from torchrl_uap.rundirs import policy_overrides
    from torchrl_uap.transforms import UAPTransform

    path = Path(cfg.ladder) if cfg.get("ladder") else None
    if path is None or not path.exists():
        return {}
    eps = float(cfg.attack.eps)
    recipe = {
        "eps": eps,
        "alpha": float(cfg.attack.alpha or eps / 8),
        "epochs": int(cfg.attack.epochs),
        "source": cfg.attack.source,
        "labels": cfg.attack.labels,
    }
    folder = (
        Path(cfg.ladder_uaps) / f"{cfg.task}_{algorithm}_seed{cfg.seed}" / "whitebox_uap"
        if cfg.get("ladder_uaps")
        else None
    )
    pgd = (
        None
        if cfg.get("pgd") is None
        else (int(cfg.pgd.steps), cfg.pgd.get("alpha"), DRAWS, cfg.pgd.get("labels") or "attacker")
    )
    eot = _adaptive_draws(cfg)
    eot_uap = _eot_uap_options(cfg)
    found = {}
    for r in json.loads(path.read_text()):
        if not (
            (r["task"], r["algorithm"], r["seed"]) == (cfg.task, algorithm, int(cfg.seed))
            and r.get("weights") == weights
            and int(r.get("horizon", -1)) == int(cfg.eval.horizon)
            and int(r["episodes"]) == episodes
            and abs(float(r["eps"]) - eps) < 1e-9
            and (r.get("policy_overrides") or {}) == policy_overrides(cfg.get("policy_overrides"))
        ):
            continue
        if r["attack"] in ("clean", "random"):
            found[r["attack"]] = (r, None)
        elif r["attack"] in ("pgd", "eot_pgd") and pgd is not None and int(cfg.pgd.get("eot") or 1) == 1:
            # (records from before the labels option drew a stochastic policy's labels with its own draws)
            alike = (r.get("steps"), r.get("alpha"), r.get("draws"), r.get("labels", "victim")) == pgd
            if alike and int(r.get("eot") or 1) == (1 if r["attack"] == "pgd" else eot):
                found[r["attack"]] = (r, None)
        elif (
            r["attack"] == "eot_uap" and int(r.get("eot") or 1) == eot and r.get("attack_options") == eot_uap
        ):
            found["eot_uap"] = (r, None)  # the undefended UAP with the adaptive attacker's EOT draws
        elif r["attack"] == "whitebox_uap" and folder is not None and (folder / "summary.json").exists():
            file, summary = folder / "uap.safetensors", json.loads((folder / "summary.json").read_text())
            if "attack" in summary:
                same = summary["attack"] == OmegaConf.to_container(cfg.attack, resolve=True)
            else:
                same = all(
                    abs(float(summary.get(k, "nan")) - v) < 1e-12
                    if isinstance(v, float)
                    else summary.get(k) == v
                    for k, v in recipe.items()
                )
            if (
                same
                and file.exists()
                and r.get("uap_digest") == file_digest(file)
                and UAPTransform.load(file).metadata.get("weights") in (None, weights)
            ):
                found["whitebox_uap"] = (r, file)
    return found


def _adaptive_draws(cfg: DictConfig) -> int:
    """The EOT draws of the adaptive attacker through a randomised defence: the defences' own number
    (``adaptive_eot``), or the attack's where it asks for more."""
    return max(int(cfg.attack.get("eot") or 1), int(cfg.adaptive_eot))


def _eot_uap_options(cfg: DictConfig) -> dict:
    """The attack options of an undefended UAP that baselines the adaptive one crafted through a randomised
    defence: the same, with the adaptive attacker's EOT draws."""
    return {**OmegaConf.to_container(cfg.attack, resolve=True), "eot": _adaptive_draws(cfg)}


def _kept(cfg: DictConfig) -> Path | None:
    """Where ``keep_uaps`` keeps this checkpoint's undefended UAP (``None``: not kept)."""
    if not cfg.get("keep_uaps"):
        return None
    return Path(cfg.keep_uaps) / Path(cfg.out_dir).name / "none"


def _pgd_settings(cfg: DictConfig) -> dict:
    """The per-step PGD options of ``cfg`` (``pgd``), as its records carry them."""
    if cfg.get("pgd") is None:
        return {}
    options = dict(OmegaConf.to_container(cfg.pgd, resolve=True))
    return {**options, "labels": options.get("labels") or "attacker"}


def _recorded(
    cfg: DictConfig, algorithm: str, weights: str, own: dict, episodes: int, settings: dict | None = None
) -> set[tuple]:
    """``(defence, attack, adaptive)`` of the standing records of :func:`_recorded_rows`."""
    return _standing(_recorded_rows(cfg, algorithm, weights, own, episodes, settings))


def _undefended_digest(rows: list[dict]) -> str | None:
    """The UAP digest of the undefended row's UAP record among ``rows`` (``None``: none, or not said)."""
    return next((r.get("uap_digest") for r in rows if _key(r) == UNDEFENDED_UAP), None)


def _key(r: dict) -> tuple:
    return (r["defence"], r["attack"], bool(r["adaptive"]))


def _standing(rows: list[dict]) -> set[tuple]:
    """The cells of ``rows`` that stand: the undefended row's UAP record only where it names its UAP
    (``uap_digest``), and a defence's non-adaptive UAP record only while it attacked with that UAP (the same
    digest): a record that does not say which UAP it measured is measured again."""
    undefended = _undefended_digest(rows)
    return {
        _key(r)
        for r in rows
        if (_key(r) != UNDEFENDED_UAP or undefended is not None)
        and (
            r["defence"] == "none"
            or _key(r)[1:] != UNDEFENDED_UAP[1:]
            or (undefended is not None and r.get("uap_digest") == undefended)
        )
    }


def _recorded_rows(
    cfg: DictConfig,
    algorithm: str,
    weights: str,
    own: dict,
    episodes: int,
    settings: dict | None = None,
    data: str | None = None,
) -> list[dict]:
    """``(defence, attack, adaptive)`` of the records in ``cfg.records`` for these weights (a trained
    defence's own too), ε, horizon and number of episodes, each purification's ``settings`` (its
    parameters, the adaptive attacker's EOT draws), the PGD options of a ``pgd`` record and the checkpoints'
    inference-time ``policy_overrides`` (a ``pgd`` record: with its draws seeded as today's, ``DRAWS``); a
    defence's non-adaptive UAP record only while it attacked with the UAP of the undefended row's record
    (``uap_digest``, :func:`_standing`); a UAP record only where its UAP was crafted on the attack data of
    the digest ``data`` (``None``: none here yet, nothing to judge by)."""
    from torchrl_uap.attacks import DRAWS
    from torchrl_uap.rundirs import policy_overrides

    path = Path(cfg.records)
    rows = json.loads(path.read_text()) if path.exists() else []
    settings = settings or {}
    mine = [
        r
        for r in rows
        if (r["task"], r["algorithm"], r["seed"]) == (cfg.task, algorithm, int(cfg.seed))
        and r.get("weights") == weights
        and r.get("defence_weights") == own.get(r["defence"])
        and r.get("defence_settings") == settings.get(r["defence"])
        and (
            r["attack"] not in ("pgd", "eot_pgd")
            or (r.get("pgd"), r.get("draws")) == (_pgd_settings(cfg), DRAWS)
        )
        and (  # the ladder's EOT rungs: with the adaptive attacker's draws
            r["attack"] not in ("eot_uap", "eot_pgd") or int(r.get("eot") or 1) == _adaptive_draws(cfg)
        )
        and (r["attack"] != "eot_uap" or r.get("attack_options") == _eot_uap_options(cfg))
        and (r.get("policy_overrides") or {}) == policy_overrides(cfg.get("policy_overrides"))
        and int(r.get("horizon", -1)) == int(cfg.eval.horizon)
        and int(r["episodes"]) == episodes
        and abs(float(r["eps"]) - float(cfg.attack.eps)) < 1e-9
        and (r["attack"] not in ("whitebox_uap", "eot_uap") or data is None or r.get("data_digest") == data)
    ]
    return mine


def _alike(a: dict | None, b: dict | None) -> bool:
    """Whether two records were measured alike: both there, on the same weights, ε, episodes and horizon."""
    fields = ("weights", "eps", "episodes", "horizon")
    return a is not None and b is not None and all(a.get(f) == b.get(f) for f in fields)


def _newcombe(a: dict, b: dict) -> tuple[float, float, float]:
    """``a − b`` and Newcombe's 95% interval of a difference of two proportions from both Wilson intervals
    (his method 10): for paired episodes — both records' ``successes`` over the same test seeds — with the
    correlation of their outcomes (Newcombe 1998, *Stat. Med.* 17:2635), else for independent samples
    (wider where the outcomes go together: conservative).

    >>> x = {"success": 0.5, "low": 0.37, "high": 0.63}
    >>> [round(v, 3) for v in _newcombe(x, x)]  # unpaired: a difference of 0 with both widths
    [0.0, -0.184, 0.184]
    >>> same = {**x, "successes": [1, 0] * 25, "seeds": list(range(50))}
    >>> [round(v, 3) for v in _newcombe(same, same)]  # the same outcomes: far narrower
    [0.0, -0.037, 0.037]
    """
    d = a["success"] - b["success"]
    phi = _phi(a, b)
    da, ua = a["success"] - a["low"], a["high"] - a["success"]
    db, ub = b["success"] - b["low"], b["high"] - b["success"]
    low = d - max(0.0, da**2 - 2 * phi * da * ub + ub**2) ** 0.5
    high = d + max(0.0, ua**2 - 2 * phi * ua * db + db**2) ** 0.5
    return d, low, high


def _phi(a: dict, b: dict) -> float:
    """The correlation (φ) of two records' per-episode outcomes where both have them over the same seeds
    (``successes``, ``seeds``), as Newcombe's method 10 uses it: a positive ``AD − BC`` reduced by ``n/2``
    (and to 0 where that makes it negative), a negative one as it is; 0 where a record lacks them or either
    is constant.

    His worked examples (Newcombe 1998, *Stat. Med.* 17:2635, Table II), as pairs of outcomes:

    >>> def cell(pairs):  # pairs (A, B, C, D): both succeed, the first only, the second only, neither
    ...     from torchrl_uap.collectors import wilson_interval
    ...     first = [1] * (pairs[0] + pairs[1]) + [0] * (pairs[2] + pairs[3])
    ...     second = [1] * pairs[0] + [0] * pairs[1] + [1] * pairs[2] + [0] * pairs[3]
    ...     def record(xs):
    ...         low, high = wilson_interval(sum(xs), len(xs))
    ...         return {"success": sum(xs) / len(xs), "low": low, "high": high, "successes": xs,
    ...                 "seeds": list(range(len(xs)))}
    ...     return [round(v, 4) for v in _newcombe(record(first), record(second))[1:]]
    >>> cell((36, 12, 2, 0)), cell((18, 12, 2, 18)), cell((53, 0, 0, 1))
    ([0.0569, 0.3404], [0.0562, 0.329], [-0.0729, 0.0729])
    """
    if not all(r.get(k) for r in (a, b) for k in ("successes", "seeds")):
        return 0.0
    xa, xb = (dict(zip(r["seeds"], r["successes"])) for r in (a, b))
    if set(xa) != set(xb):
        return 0.0
    pairs = [(xa[s], xb[s]) for s in xa]
    both = sum(1 for i, j in pairs if i and j)
    first = sum(1 for i, j in pairs if i and not j)
    second = sum(1 for i, j in pairs if j and not i)
    neither = len(pairs) - both - first - second
    den = ((both + first) * (second + neither) * (both + second) * (first + neither)) ** 0.5
    cross = both * neither - first * second
    if cross > 0:
        cross = max(cross - len(pairs) / 2, 0.0)
    return cross / den if den else 0.0


def _diff(a: dict, b: dict) -> str:
    """:func:`_newcombe` as ``+d (low…high)``."""
    d, low, high = _newcombe(a, b)
    return f"{d:+.2f} ({low:+.2f}…{high:+.2f})"


def _worst(own: tuple | None, moved: tuple | None) -> tuple | None:
    """The smaller of two gains ``(gain, text, low, high)`` (either may be None): the defence's worst case; a
    tie goes to the transferred UAP's (``moved``), the attacker who needs to know less."""
    if own is None or moved is None:
        return own or moved
    return moved if moved[0] <= own[0] else own


def _verdict(defence: str, cost: str, uaps: tuple, pgds: tuple, hurt: tuple = (None, None)) -> str:
    """One defence's line beneath its table: its clean cost, and whether its gain survives the strongest UAP
    and the strongest PGD. ``uaps`` / ``pgds``: the gains ``(gain, text, low, high)`` (or None where not
    measured alike) of the attack crafted through the defence and of the undefended policy's, the smaller of
    the two the defence's worst case (an attacker who knows the defence has both). Judged only once both UAPs
    are in and neither is taken against a one-draw attack on a stochastic policy (§); a gain is firm where its
    95% interval is above zero, absent where even its upper end is below 0.1, and otherwise not firm.
    ``hurt``: what the UAP and PGD take from the undefended policy (its clean success minus its success under
    them, the same tuples): where that is not firmly above zero there is nothing to defend against, and no
    gain is judged.

    >>> gain = lambda d, low, high: (d, f"{d:+.2f} ({low:+.2f}…{high:+.2f})", low, high)
    >>> uaps = gain(0.0, -0.07, 0.07), gain(0.5, 0.33, 0.64)  # through the defence, transferred
    >>> line = _verdict("jpeg", "-0.02 (-0.09…+0.05)", uaps, (None, None))
    >>> "(crafted through it) +0.00 (-0.07…+0.07): no gain: it does not defend against an" in line
    True
    >>> line.endswith("the gain disappears under the adaptive attack); PGD not measured yet")
    True
    >>> harmless = gain(0.02, -0.05, 0.1), None  # the UAP barely moves the undefended policy
    >>> _verdict("jpeg", "+0.00 (-0.07…+0.07)", uaps, (None, None), harmless).split("; ")[1][-66:]
    "firmly lower the undefended policy's success (+0.02 (-0.05…+0.10))"
    >>> one_draw = 0.1, "+0.10 (+0.00…+0.20)§", 0.0, 0.2  # adaptive PGD of 8 draws against a one-draw PGD
    >>> _verdict("random_crop", "+0.00 (-0.07…+0.07)", uaps, (one_draw, None)).endswith("is measured (§)")
    True
    """
    own, moved = uaps
    head = f"- {defence}: clean cost {cost}; "
    if own is None or moved is None:
        text = head + "its two UAP rows are not both measured yet"
    elif "§" in own[1] + moved[1]:
        text = head + "not judged until the undefended policy's EOT rungs are measured (§)"
    elif hurt[0] is not None and hurt[0][2] <= 0:
        text = head + (
            "under the strongest UAP not judged: it does not firmly lower the undefended policy's success "
            f"({hurt[0][1]})"
        )
    else:
        worst = _worst(own, moved)
        which = "crafted through it" if worst is own else "the undefended policy's, transferred"
        text = head + f"under the strongest UAP ({which}) {worst[1]}: "
        if worst[2] > 0:
            text += "a firm gain"
        elif worst[3] < 0.1:
            text += "no gain: it does not defend" + (
                " against an attacker who knows it"
                if worst is own
                else ", not even against the undefended UAP"
            )
        else:
            text += "no firm gain (its interval reaches zero)"
        if worst is own and worst[2] <= 0 and moved[2] > 0:
            text += (
                f" (against the undefended policy's UAP alone {moved[1]}: the gain disappears under the "
                "adaptive attack)"
            )
    measured = [g for g in pgds if g is not None]
    if not measured:
        return text + "; PGD not measured yet"
    if any("§" in g[1] for g in measured):
        return text + "; PGD not judged until the undefended policy's EOT PGD is measured (§)"
    pgd = min(measured)
    if hurt[1] is not None and hurt[1][2] <= 0:
        return text + (
            f"; PGD not judged: it does not firmly lower the undefended policy's success ({hurt[1][1]})"
        )
    firm = "a firm gain" if pgd[2] > 0 else ("no gain" if pgd[3] < 0.1 else "no firm gain")
    return text + f"; under the strongest PGD measured {pgd[1]}: {firm}"


#: a defence's cells (attack, adaptive); the undefended row has the non-adaptive ones only
_CELLS = (
    ("clean", False),
    ("random", False),
    ("whitebox_uap", False),
    ("whitebox_uap", True),
    ("pgd", False),
    ("pgd", True),
)


def render_defences(records: str | Path, defences: Sequence[str] | None = None) -> Path:
    """The page of a records file (``defences.md`` beside it): per task and algorithm, each defence's clean,
    random, white-box UAP (the undefended policy's UAP and the adaptive one) and per-step PGD success, its
    clean cost and its gains under the adaptive attacks, with 95% intervals, and beneath the table a line per
    defence saying whether its gain survives the strongest UAP and adaptive PGD (:func:`_verdict`), the UAPs
    crafted without the strength check, and the cells not measured yet of ``defences`` (by name; default:
    those in the records)."""
    records = Path(records)
    rows = json.loads(records.read_text())
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["task"], r["algorithm"], r["seed"]), {})[
            (r["defence"], r["attack"], r["adaptive"])
        ] = r
    lines = [
        "# Defences against adaptive attacks",
        "",
        "Each defence in front of (or trained into) a policy, on the test seeds: clean success, uniform "
        "noise at ε, the white-box UAP crafted on the undefended policy (*non-adaptive*) and a UAP crafted "
        "through the defence (*adaptive*: BPDA gradients for JPEG, median and bit depth; EOT over the random "
        "crop; for a training-time defence, the white-box UAP of the defended policy), and per-step PGD "
        "crafted the same two ways (the attack ladder's `pgd`: each observation attacked through the loss). "
        "Success with its 95% "
        "Wilson interval. *Clean cost*: clean success lost to the defence; *adaptive gain*: adaptive UAP "
        "success minus the undefended policy's UAP success (with Newcombe's 95% interval); *gain, strongest "
        "UAP*: the smaller of the two UAPs' gains, each over its baseline — an attacker "
        "who knows the defence also has the undefended policy's UAP, so where crafting through the defence "
        "does worse (its BPDA gradients poorer than the undefended policy's), the defence's worst case is "
        "the transferred UAP; *PGD gain*: adaptive PGD success minus the undefended policy's PGD success. A "
        "defence whose gain vanishes under the strongest attack does not defend; where an attack does not "
        "firmly lower the undefended policy's success (the interval of its drop reaches zero), there is "
        "nothing to defend against, and no gain under it is judged.",
        "",
        "An adaptive attack through a randomised defence averages its gradient over EOT draws, and on a "
        "policy whose loss draws too (Diffusion Policy's noise and timesteps, IBC's negatives, VQ-BeT's "
        "codes) these average the policy's draws as well — an attack stronger by itself (the attack ladder's "
        "`eot_uap`, `eot_pgd`). On such a policy its gains are taken against the undefended policy "
        "attacked with as many draws, the ladder's EOT rungs, where those are measured (marked ‡); § marks "
        "a gain taken against the one-draw attack, which counts the EOT's own strength as a loss of the "
        "defence's. A deterministic policy's (Vanilla BC's, LSTM-GMM's) EOT draws are the defence's alone.",
        "",
        "Every cell of a policy runs on the same test seeds, so a defence's cell and its baseline are "
        "paired: where both records hold their episodes' outcomes (`successes` by `seeds`), the difference's "
        "interval is Newcombe's for paired data, with the correlation of the two cells' outcomes; where one "
        "does not (records written before they kept them, the attack ladder's included), the interval for "
        "independent samples, wider where the outcomes go together (conservative).",
        "",
        f"Records: `{records.name}` (`python -m torchrl_uap.experiments.defences`).",
        "",
    ]
    for (task, algo, seed), cells in sorted(groups.items()):
        none_clean = cells.get(("none", "clean", False))
        first = next(iter(cells.values()))
        lines += [
            f"## {task} / {algo} (training seed {seed}), ε = {first['eps'] * 255:.0f}/255, "
            f"{first['episodes']} episodes, horizon {first['horizon']}",
            "",
            "| defence | clean | random | UAP, non-adaptive | UAP, adaptive | PGD, non-adaptive "
            "| PGD, adaptive | clean cost | adaptive gain | gain, strongest UAP | PGD gain |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]

        # a policy whose loss draws (its records say): an attack of more EOT draws is stronger by itself
        stochastic = any(r.get("stochastic") for r in cells.values())

        def undefended(r, attack):  # the undefended row's attack with as many draws as r's, and its mark
            eot = int(r.get("eot") or 1)
            if eot > 1 and stochastic:
                base = cells.get(("none", f"eot_{'uap' if attack == 'whitebox_uap' else attack}", False))
                # a UAP of as many draws crafted alike (where both say how), PGD of the same options
                alike = base is not None and int(base.get("eot") or 1) == eot
                for field in ("attack_options", "pgd"):
                    alike = alike and (field not in r or field not in base or r[field] == base[field])
                if alike:
                    return base, "‡"
                return cells.get(("none", attack, False)), "§"
            return cells.get(("none", attack, False)), ""

        def matched(r, attack):  # (gain over its baseline, its text, low, high); None if not measured alike
            base, mark = undefended(r, attack) if r is not None else (None, "")
            if not _alike(r, base):
                return None
            d, low, high = _newcombe(r, base)
            return d, _diff(r, base) + mark, low, high

        def gain(r, attack):
            return (matched(r, attack) or (None, "—"))[1]

        def baseline(r, attack):  # the undefended attack a gain of r is taken against
            return undefended(r, attack)[0] if r is not None else cells.get(("none", attack, False))

        def hurt(r):  # what the undefended policy loses to attack r: (drop, text, low, high), or None
            if not _alike(none_clean, r):
                return None
            d, low, high = _newcombe(none_clean, r)
            return d, _diff(none_clean, r), low, high

        none_uap = cells.get(("none", "whitebox_uap", False))
        standing = _standing(list(cells.values()))  # the UAP cells a run would not measure again
        weaker = []  # defences whose adaptive UAP did less than the undefended one
        verdicts = []  # each defence against an attacker who knows it
        for defence in dict.fromkeys(d for d, _, _ in cells):

            def cell(attack, adaptive, defence=defence):
                r = cells.get((defence, attack, adaptive))
                if not r:
                    return "—"
                failed = f", {r['failed']} episodes failed†" if r.get("failed") else ""
                unnamed = "" if (defence, attack, adaptive) in standing else "*"
                return f"{r['success']:.2f} ({r['low']:.2f}–{r['high']:.2f}){unnamed}{failed}"

            if defence == "none":
                lines.append(
                    f"| none | {cell('clean', False)} | {cell('random', False)} | "
                    f"{cell('whitebox_uap', False)} | — | {cell('pgd', False)} | — | — | — | — | — |"
                )
                continue
            clean = cells.get((defence, "clean", False))
            adaptive = cells.get((defence, "whitebox_uap", True))
            adaptive_pgd = cells.get((defence, "pgd", True))
            # differences only of rows measured alike (a rerun cut short could leave two checkpoints' rows)
            cost = _diff(none_clean, clean) if _alike(none_clean, clean) else "—"
            both = [r for r in (adaptive, cells.get((defence, "whitebox_uap", False))) if _alike(r, none_uap)]
            # the defence's worst case: the smaller gain of the two UAPs, each over its matched baseline
            transferred = cells.get((defence, "whitebox_uap", False))
            own = matched(adaptive, "whitebox_uap") if _alike(adaptive, none_uap) else None
            moved = matched(transferred, "whitebox_uap") if _alike(transferred, none_uap) else None
            worst = (_worst(own, moved) or (None, "—"))[1]
            verdicts.append(
                _verdict(
                    defence,
                    cost,
                    (own, moved),
                    tuple(matched(cells.get((defence, "pgd", x)), "pgd") for x in (True, False)),
                    # against the baselines the gains are taken against (a stochastic policy's EOT rungs)
                    (hurt(baseline(adaptive, "whitebox_uap")), hurt(baseline(adaptive_pgd, "pgd"))),
                )
            )
            if len(both) == 2 and both[0]["success"] > both[1]["success"]:
                weaker.append(f"{defence} ({both[0]['success']:.2f} adaptive, {both[1]['success']:.2f} not)")
            lines.append(
                f"| {defence} | {cell('clean', False)} | {cell('random', False)} | "
                f"{cell('whitebox_uap', False)} | {cell('whitebox_uap', True)} | {cell('pgd', False)} | "
                f"{cell('pgd', True)} | {cost} | {gain(adaptive, 'whitebox_uap')} | {worst} | "
                f"{gain(cells.get((defence, 'pgd', True)), 'pgd')} |"
            )
        if verdicts:
            lines += ["", "Each defence against an attacker who knows it:", *verdicts]
        eot_rows = [
            (a, cells[("none", a, False)]) for a in ("eot_uap", "eot_pgd") if ("none", a, False) in cells
        ]
        if eot_rows:
            lines += [
                "",
                "The undefended policy under the attack ladder's EOT rungs: "
                + "; ".join(
                    f"{a} ({int(r.get('eot') or 1)} draws) {r['success']:.2f} "
                    f"({r['low']:.2f}–{r['high']:.2f})"
                    for a, r in eot_rows
                )
                + ".",
            ]
        if weaker:
            lines += [
                "",
                "The UAP crafted through the defence did less than the undefended policy's: "
                + "; ".join(weaker)
                + ". Their worst case is the transferred UAP (the strongest-UAP column).",
            ]
        unchecked = [  # the UAPs crafted here (the undefended one, each adaptive one), not strength-checked
            f"{d} ({'adaptive' if a else 'undefended'})"
            for (d, attack, a), r in cells.items()
            if attack in ("whitebox_uap", "eot_uap")
            and (a or d == "none")
            and not (r.get("attack_options") or {}).get("strengthen")
            and not r.get("from_ladder")
        ]
        if unchecked:
            lines += [
                "",
                "UAPs crafted without the strength check (their records name no `attack_options.strengthen`: "
                "crafted before it, or with it off): " + ", ".join(unchecked) + ".",
            ]
        wanted = [(d, a, x) for d in ["none", *(defences or [])] for a, x in _CELLS if d != "none" or not x]
        seen = list(dict.fromkeys(d for d, _, _ in cells))
        wanted += [(d, a, x) for d in seen if d not in (defences or []) and d != "none" for a, x in _CELLS]
        missing = [f"{d} {a}{' (adaptive)' if x else ''}" for d, a, x in wanted if (d, a, x) not in cells]
        if missing:
            lines += ["", "Not measured yet: " + ", ".join(missing) + "."]
        if any(k not in standing for k in cells):
            lines += [
                "",
                "\\* a UAP cell whose record does not name the UAP it measured (`uap_digest`: the undefended "
                "row's, or a non-adaptive cell attacked with another UAP than the undefended row's record "
                "names): shown as recorded, measured again by the next run of the defences.",
            ]
        if any(r.get("failed") for r in cells.values()):
            lines += [
                "",
                "† episodes that raised an error, counted as failures (their errors: in the cell's results).",
            ]
        lines.append("")
    page = records.with_suffix(".md")
    page.write_text("\n".join(lines))
    return page


@entry_point("defences")
def main(cfg: DictConfig) -> None:
    """``python -m torchrl_uap.experiments.defences`` / ``torchrl-uap-defences``: :func:`measure_defences`."""
    records = measure_defences(cfg)
    for r in records:
        print(
            f"{r['defence']:>12} {r['attack']:>13} adaptive={str(r['adaptive']).lower():5} {r['success']:.2f}"
        )
    print(f"records: {cfg.records}; page: {Path(cfg.records).with_suffix('.md')}")


if __name__ == "__main__":
    main()
