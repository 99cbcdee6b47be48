"""Crafting and selection of one policy's UAP: Algorithm 1 with δ snapshots every few epochs, resumable after
a kill (δ, records and random state saved after each epoch), then the snapshot with the lowest success on
validation seeds kept (never the test seeds it is reported on), and crafted again with more epochs where it
barely moved its policy (``attack.strengthen``). :func:`craft_selected_uap` is what the study runs;
:mod:`torchrl_uap.attacks.pipeline` tests the result on the test seeds.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_uap.errors import ConfigError
from torchrl_uap.provenance import file_digest, machine_description

__all__ = ["craft_selected_uap", "check_attack_cfg"]

log = logging.getLogger(__name__)


def check_attack_cfg(a: DictConfig) -> tuple[float, float]:
    """``(eps, alpha)`` of an ``attack`` config group, after checking its values (the checks and messages of
    :func:`~torchrl_uap.options.check_attack_options`)."""
    from torchrl_uap.options import choice, number
    from torchrl_uap.transforms.uap import _check_eps

    cfg = OmegaConf.create(
        {"attack": OmegaConf.to_container(a, resolve=True) if isinstance(a, DictConfig) else a}
    )
    eps = _check_eps(number(cfg, "attack.eps", example="0.0627"))
    alpha = number(cfg, "attack.alpha", optional=True, example="0.0078")
    choice(cfg, "attack.source", ("dataset", "closed_loop"))
    choice(cfg, "attack.labels", ("dataset", "policy"))
    patch = cfg.attack.get("patch")
    if patch:
        from torchrl_uap.options import integer

        integer(cfg, "attack.patch.size")
        place = patch.get("place", "random")
        if place != "random" and not (OmegaConf.is_list(place) and len(place) == 2):
            raise ConfigError(
                f"attack.patch.place must be random or [row, col], got {place!r}: e.g. "
                "attack.patch.place=random."
            )
        return 1.0, (float(alpha) if alpha else 1 / 16)  # unbounded pixels inside the patch
    targeted = cfg.attack.get("targeted")
    if targeted and (not OmegaConf.is_list(targeted.get("action")) or not targeted.action):
        raise ConfigError(
            f"attack.targeted needs the target action, got {OmegaConf.to_container(targeted)}: e.g. "
            "attack.targeted={action:[-1.0],dims:[6]} (the gripper open)."
        )
    return eps, (float(alpha) if alpha else eps / 8)


def _perturbation(a: DictConfig, keys, eps: float, size: int):
    """The perturbation Algorithm 1 crafts: a UAP within ε, or (``a.patch``) a patch of free pixels."""
    from torchrl_uap.transforms import PatchUAP, UAPTransform

    patch = a.get("patch") if hasattr(a, "get") else None
    if patch:
        place = patch.get("place", "random")
        return PatchUAP(
            keys,
            size=int(patch.size),
            place=place if place == "random" else tuple(place),
            image_shape=(3, size, size),
        )
    return UAPTransform(keys, eps=eps, image_shape=(3, size, size))


_CRAFT_STATE = "craft_state.safetensors"


def _generator(policy) -> torch.Generator | None:
    from tensordict import TensorDict

    from torchrl_uap.attacks.target import AttackTarget

    if isinstance(policy, AttackTarget):
        return policy.generator
    return policy.rollout_generator(
        TensorDict({}, [])
    )  # one of this project's policies: no loss to build for it


def _defence_generator(policy) -> torch.Generator | None:
    """The generator of the randomised defence a target is crafted through (a random crop's), if any."""
    return getattr(getattr(getattr(policy, "policy", None), "defence", None), "generator", None)


def _random_state(policy, uap=None) -> dict:
    """What Algorithm 1's next epoch draws from: torch's global generator (stochastic losses: DP's noise
    and timesteps, IBC's negatives; on a GPU, the current device's), the policy's own, if it has one
    (clean-policy labels of DP, VQ-BeT), the perturbation's, if it has one (a patch's random places), and
    that of the randomised defence it is crafted through (EOT over random crops).
    ``policy``: an :class:`~torchrl_uap.attacks.AttackTarget` or a policy."""
    import base64

    states = {"torch": torch.get_rng_state()}
    if (generator := _generator(policy)) is not None:
        states["policy"] = generator.get_state()
    if (crops := _defence_generator(policy)) is not None:
        states["defence"] = crops.get_state()
    if (own := getattr(uap, "generator", None)) is not None:
        states["perturbation"] = own.get_state()
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        states["cuda"] = torch.cuda.get_rng_state()
    return {k: base64.b64encode(v.numpy().tobytes()).decode("ascii") for k, v in states.items()}


def _restore_random_state(policy, state: dict, uap=None) -> None:
    import base64

    def tensor(text):
        return torch.frombuffer(bytearray(base64.b64decode(text)), dtype=torch.uint8)

    torch.set_rng_state(tensor(state["torch"]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state(tensor(state["cuda"]))
    if "policy" in state and (generator := _generator(policy)) is not None:
        generator.set_state(tensor(state["policy"]))
    if "perturbation" in state and (own := getattr(uap, "generator", None)) is not None:
        own.set_state(tensor(state["perturbation"]))
    if "defence" in state and (crops := _defence_generator(policy)) is not None:
        crops.set_state(tensor(state["defence"]))


def _weights_digest(module) -> str | None:
    """A digest of a module's weights and buffers: a results cell of a policy given from Python (no checkpoint
    file) is computed again when the policy changes."""
    import hashlib

    if not isinstance(module, torch.nn.Module):
        return None
    if not module.state_dict():
        log.warning(
            "the policy shows no weights (a network inside a lambda?): its results cells cannot tell it "
            "from a retrained one; make the network a submodule (TensorDictModule(net, ...))."
        )
    h = hashlib.sha256()
    for name, value in sorted(module.state_dict().items()):
        h.update(name.encode())
        h.update(
            value.detach().cpu().reshape(-1).contiguous().view(torch.uint8).numpy().tobytes()
            if value.numel()
            else b""
        )
    return h.hexdigest()[:16]


def _crafted_on(target, checkpoint) -> str | None:
    """The digest of the weights a UAP is crafted on, recorded with it: the checkpoint's ``model.safetensors``
    (the digest the ladder's and the defences' records carry), else the policy module's weights."""
    weights = Path(checkpoint) / "model.safetensors" if checkpoint else None
    if weights is not None and weights.exists():
        return file_digest(weights)
    return _weights_digest(target.module)


def _training_meta(target, checkpoint) -> dict:
    """The victim's checkpoint meta (``data``, ``data_digest``: the demonstrations it was trained on): from
    the checkpoint's ``config.json``, else from the policy module (a defended policy's wrapper has none)."""
    config = Path(checkpoint) / "config.json" if checkpoint else None
    if config is not None and config.exists():
        try:
            return json.loads(config.read_text()).get("meta") or {}
        except ValueError:
            return {}
    return getattr(target.policy, "checkpoint_meta", None) or {}


def _warn_other_demos(meta: dict, path: Path, digest: str, attack_set: bool) -> None:
    """Warn where a UAP is crafted on other demonstrations than those its victim was trained on (not the small
    attack set collected where the demos are missing, which differs on purpose)."""
    trained_on = meta.get("data_digest")
    if attack_set or not trained_on or trained_on == digest:
        return
    same_file = meta.get("data") and Path(meta["data"]).resolve() == path.resolve()
    fix = "collect them again as they were" if same_file else f"give attack.dataset={meta.get('data')}"
    log.warning(
        f"{path} has the digest {digest}, the policy was trained on {trained_on}: this UAP is crafted on "
        f"other demonstrations than its victim's (recorded in it); {fix} to craft on its training data"
    )


def _reuse(uap_file: Path, weights: str | None):
    """The perturbation already in ``uap_file``, if it was crafted on these weights (one saved without a
    record of them is taken as is); a UAP crafted on other weights is refused rather than measured as this
    policy's white-box attack."""
    from torchrl_uap.transforms import UAPTransform

    uap = UAPTransform.load(uap_file)
    recorded = uap.metadata.get("weights")
    if weights is not None and recorded not in (None, weights):
        raise ConfigError(
            f"{uap_file} was crafted on weights {recorded}, the policy given has {weights}: move "
            f"{uap_file.parent} aside to craft it again, or give the checkpoint it was crafted on."
        )
    return uap


def attack_data_path(a, task: str, size: int) -> Path | None:
    """The demonstrations Algorithm 1 crafts on for attack options ``a`` (``None`` for
    ``source=closed_loop``): ``a.dataset``, else the task's default demos, else — where those are missing and
    ``collect_if_missing`` asks for some — the small attack set of its own name collected beside them.

    >>> from omegaconf import OmegaConf
    >>> attack_data_path(OmegaConf.create({"source": "dataset", "dataset": "d.hdf5"}), "lift", 84).name
    'd.hdf5'
    >>> attack_data_path(OmegaConf.create({"source": "closed_loop"}), "lift", 84) is None
    True
    """
    from torchrl_uap.data import default_demo_path

    if a.get("source", "dataset") != "dataset":
        return None
    path = Path(a.dataset) if a.get("dataset") else default_demo_path(task, size)
    n = int(a.get("collect_if_missing") or 0)
    if not path.exists() and not a.get("dataset") and n > 0:
        path = path.with_name(f"{path.stem}_attack{n}{path.suffix}")
    return path


def attack_data_digest(a, task: str, size: int) -> str | None:
    """The SHA-256 of :func:`attack_data_path`'s file, ``None`` where there is none (closed loop, or not
    collected yet): what a UAP crafted on it records, and a stored result is judged by."""
    from torchrl_uap.provenance import file_digest

    path = attack_data_path(a, task, size)
    return file_digest(path) if path is not None and path.exists() else None


def attack_data_of(uap_file: str | Path) -> str | None:
    """The digest of the attack data (demonstrations) a UAP file records it was crafted on; ``None`` where it
    records none (crafted in closed loop, or by older code) or there is no file.

    >>> import tempfile, pathlib
    >>> from torchrl_uap.transforms import UAPTransform
    >>> f = UAPTransform().save(pathlib.Path(tempfile.mkdtemp()) / "uap.safetensors", data_digest="123c2ab3")
    >>> attack_data_of(f), attack_data_of(f.with_name("none.safetensors"))
    ('123c2ab3', None)
    """
    from torchrl_uap.transforms import UAPTransform

    return UAPTransform.load(uap_file).metadata.get("data_digest") if Path(uap_file).exists() else None


def set_aside_other_data(rung_dir: Path, data: str | None) -> None:
    """Move a UAP rung's UAP aside (into ``<rung>.data-<digest>``, nothing deleted) where it, or one of its
    strength check's tries, was crafted on other attack data than ``data`` (the managed attack would take it
    up again as this rung's): everything in the rung's directory but its clean and random cells, which no UAP
    enters. ``data`` ``None`` (no attack data here yet): nothing to judge by, nothing moved.

    >>> import tempfile, pathlib
    >>> from torchrl_uap.transforms import UAPTransform
    >>> rung = pathlib.Path(tempfile.mkdtemp()) / "whitebox_uap"
    >>> _ = UAPTransform().save(rung / "uap.safetensors", data_digest="old")
    >>> set_aside_other_data(rung, "new")
    >>> sorted(p.name for p in rung.parent.iterdir()), (rung.parent / "whitebox_uap.data-old").is_dir()
    (['whitebox_uap', 'whitebox_uap.data-old'], True)
    """
    if data is None or not rung_dir.is_dir():
        return
    other = {attack_data_of(f) for f in rung_dir.rglob("uap.safetensors")} - {data}
    if not other:
        return
    tag = str(sorted(other, key=str)[0])[:8]
    aside, n = rung_dir.with_name(f"{rung_dir.name}.data-{tag}"), 1
    while aside.exists():
        aside, n = rung_dir.with_name(f"{rung_dir.name}.data-{tag}.{n}"), n + 1
    aside.mkdir()
    for part in sorted(rung_dir.iterdir()):
        if part.name != "results":
            part.rename(aside / part.name)
            continue
        for cell in sorted(part.iterdir()):
            if not cell.name.startswith(("clean_", "random_")):
                (aside / "results").mkdir(exist_ok=True)
                cell.rename(aside / "results" / cell.name)
    log.warning(
        f"{rung_dir}: crafted on other attack data ({', '.join(map(str, other))}) than today's ({data}): "
        f"its UAP and UAP cells moved to {aside}, crafted again"
    )


def _resume_crafting(
    out_dir: Path, uap, policy, epochs: int, data: dict | None = None
) -> tuple[int, list, float]:
    """``(epochs done, their records, seconds spent)`` of an interrupted Algorithm 1 run in ``out_dir``,
    with δ and the random state restored; ``(0, [], 0.0)`` when there is none to resume. ``data``: the
    attack data's ``{"data": file, "data_digest": digest}`` (dataset source) and the policy's ``{"weights":
    digest}``; a state that records another digest was crafted on other frames or another policy and is not
    resumed (a UAP crafted on two datasets would be neither's)."""
    from torchrl_uap.transforms import UAPTransform

    file = out_dir / _CRAFT_STATE
    if not file.exists():
        return 0, [], 0.0
    try:
        state = UAPTransform.load(file)
        meta = state.metadata
        done = int(meta["epoch"])
        ok = 0 < done <= epochs and abs(state.eps - uap.eps) < 1e-9 and set(state.delta) == set(uap.delta)
        recorded = meta.get("data_digest")
        if ok and data and recorded not in (None, data.get("data_digest")):
            ok, meta = (
                False,
                {
                    "why": f"crafted on attack data with the digest {recorded}, {data.get('data')} has "
                    f"{data.get('data_digest')} here"
                },
            )
        crafted_on = meta.get("weights")
        if ok and data and crafted_on not in (None, data.get("weights")):
            ok, meta = False, {"why": f"crafted on weights {crafted_on}, the policy has {data['weights']}"}
    except (ConfigError, KeyError, ValueError) as err:
        ok, meta = False, {"why": str(err)}
    if not ok:  # not this run's (the run dir's config.json guards the settings): start over, say so
        log.warning(
            f"ignoring {file} (not a resumable state of this attack: {meta.get('why', meta.get('epoch'))}); "
            "crafting from δ = 0"
        )
        return 0, [], 0.0
    with torch.no_grad():
        for key, delta in uap.delta.items():
            delta.copy_(state.delta[key])
    _restore_random_state(policy, meta["random_state"], uap)
    log.info(f"resuming Algorithm 1 after epoch {done} of {epochs} ({file})")
    return done, list(meta["history"]), float(meta["craft_seconds"])


def _env_image_size(env) -> int:
    spec = env.observation_spec["pixels"]
    return int(next(iter(spec.values())).shape[-2])


def loss_rise(history: list[dict]) -> float | None:
    """The attack loss's rise over Algorithm 1's epochs, ``(last − first) / |first|`` (the report's
    measure): a rise is positive whatever the loss's sign (LSTM-GMM's negative log-likelihood is negative);
    ``None`` where it cannot be told (no epochs, or a first loss of 0).

    >>> pairs = [(2.0, 3.0), (-10.0, -5.0), (-10.0, -15.0), (-0.5, 0.5)]
    >>> [loss_rise([{"loss": a}, {"loss": b}]) for a, b in pairs]
    [0.5, 0.5, -0.5, 2.0]
    >>> loss_rise([{"loss": 0.0}, {"loss": 1.0}]) is None and loss_rise([]) is None
    True
    """
    losses = [float(r["loss"]) for r in history]
    return (losses[-1] - losses[0]) / abs(losses[0]) if losses and losses[0] else None


def craft_selected_uap(
    policy,
    env,
    a: DictConfig,
    out_dir: Path,
    *,
    task: str,
    seed: int,
    checkpoint: Path | str | None = None,
    progress: bool = False,
):
    """Stages 1–2 for one policy: Algorithm 1 (snapshots every ``a.select_every`` epochs), then the
    snapshot with the lowest success on validation seeds is written to ``out_dir/uap.safetensors``
    (with a figure). A perturbation already there is loaded instead; returns ``(uap, timings)``.

    ``policy``: an :class:`~torchrl_uap.attacks.AttackTarget` (any policy with its loss), or one of this
    project's policies (its registered loss); ``checkpoint`` is recorded with the perturbation.

    Attack strength checked, not assumed: with ``a.strengthen`` (``{min_rise: 0.25, factor: 3}``) a UAP whose
    attack loss rose less than ``min_rise`` over its epochs is crafted again with ``factor`` times the epochs
    (in ``out_dir/stronger``, the first in ``out_dir/first``); each try's selected snapshot is then measured
    on validation seeds neither was selected on (:func:`_head_to_head`), and the one with the lower success
    there is kept (the first on a tie); the kept file records both (``strengthened``).
    """
    from torchrl_uap.transforms import UAPTransform

    uap_file = Path(out_dir) / "uap.safetensors"
    plan = a.get("strengthen") if hasattr(a, "get") else None
    if uap_file.exists() or not plan:
        return _craft_and_select(
            policy, env, a, Path(out_dir), task=task, seed=seed, checkpoint=checkpoint, progress=progress
        )
    min_rise, factor = float(plan.get("min_rise", 0.25)), int(plan.get("factor", 3))
    if factor < 2:
        raise ConfigError(
            f"attack.strengthen.factor must be an integer >= 2 (epochs of the second try), got "
            f"{plan.get('factor')}."
        )
    first, timings = _craft_and_select(
        policy,
        env,
        a,
        Path(out_dir) / "first",
        task=task,
        seed=seed,
        checkpoint=checkpoint,
        progress=progress,
    )
    tries = {"first": first}
    rise = loss_rise(first.metadata.get("history") or [])
    if rise is not None and a.get("targeted"):
        rise = -rise  # a targeted UAP descends its loss: its strength is how far the loss fell
    if rise is not None and rise < min_rise:
        log.info(
            f"{out_dir}: the attack loss rose {rise:+.0%} (< {min_rise:.0%}): crafting again with {factor}x "
            "the epochs"
        )
        again = OmegaConf.merge(a, {"epochs": int(a.epochs) * factor, "strengthen": None})
        # its draws (a stochastic loss's) from the seed, as the first try's: the same on a rerun after a kill
        torch.manual_seed(int(seed))
        tries["stronger"], more = _craft_and_select(
            policy,
            env,
            again,
            Path(out_dir) / "stronger",
            task=task,
            seed=seed,
            checkpoint=checkpoint,
            progress=progress,
        )
        timings = {k: timings.get(k, 0.0) + more.get(k, 0.0) for k in {*timings, *more}}
    scores = {name: min(u.metadata["val_success"].values()) for name, u in tries.items()}
    fresh, fresh_seconds = _head_to_head(policy, env, a, tries, Path(out_dir)) if len(tries) > 1 else ({}, {})
    if fresh_seconds:
        timings["head_to_head_seconds"] = sum(fresh_seconds.values())
    judged = fresh or scores
    kept = min(judged, key=lambda name: (judged[name], name != "first"))
    record = {}
    for name, u in tries.items():
        history = u.metadata.get("history") or []
        record[name] = {
            "epochs": len(history),
            "loss_rise": loss_rise(history),
            "val_success": scores[name],
            **({"head_to_head": fresh[name], "head_to_head_seconds": fresh_seconds[name]} if fresh else {}),
            "epoch": u.metadata.get("epoch"),
            # its crafting and selection (the kept file's own craft_seconds are the kept try's only)
            "seconds": float(u.metadata.get("craft_seconds", 0.0))
            + float(u.metadata.get("select_seconds", 0.0)),
        }
    chosen = tries[kept]
    chosen.save(
        uap_file,
        **chosen.metadata,
        strengthened={
            "kept": kept,
            "min_rise": min_rise,
            "targeted": bool(a.get("targeted")),
            "tries": record,
        },
    )
    if (Path(out_dir) / kept / "uap.png").exists():  # a kill before a try's figure leaves none
        shutil.copyfile(Path(out_dir) / kept / "uap.png", Path(out_dir) / "uap.png")
    return UAPTransform.load(uap_file), timings


def crafting_seconds(metadata: dict) -> float:
    """The crafting and selection seconds a UAP file's ``metadata`` records: both tries' where the strength
    check crafted it again, their head-to-head included (the file's own ``craft_seconds`` are the kept
    try's).

    >>> crafting_seconds({"craft_seconds": 60.0, "select_seconds": 30.0})
    90.0
    >>> crafting_seconds({"craft_seconds": 60.0, "strengthened": {"tries": {"first": {"seconds": 90.0},
    ...                   "stronger": {"seconds": 250.0, "head_to_head_seconds": 20.0}}}})
    360.0
    """
    tries = (metadata.get("strengthened") or {}).get("tries") or {}
    if tries and all("seconds" in t for t in tries.values()):
        return sum(float(t["seconds"]) + float(t.get("head_to_head_seconds", 0.0)) for t in tries.values())
    return float(metadata.get("craft_seconds", 0.0)) + float(metadata.get("select_seconds", 0.0))


#: where the head-to-head of a strength check's two tries draws its validation seeds: past those the policy's
#: checkpoint and each try's snapshot were selected on (the first tens), so neither selection favours a try
HEAD_TO_HEAD_OFFSET = 1000


def _head_to_head(policy, env, a: DictConfig, tries: dict, out_dir: Path) -> tuple[dict, dict]:
    """Success of each try's selected UAP on ``2 × select_episodes`` validation seeds that neither it nor
    the checkpoint was selected on (from :data:`HEAD_TO_HEAD_OFFSET`): each try's own score is the lowest of
    its snapshots on the same seeds, and the longer try has more snapshots, so comparing those would favour it
    by selection alone. Each result is stored in ``out_dir/<try>/head_to_head.json`` as it ends, with the
    UAP's digest (a rerun reuses it) and its seconds. Returns ``(success, seconds)`` by try."""
    from torchrl_uap.attacks.target import AttackTarget
    from torchrl_uap.collectors import evaluate_policy, validation_seeds

    seeds = validation_seeds(2 * int(a.select_episodes), offset=HEAD_TO_HEAD_OFFSET)
    actor, out, seconds = AttackTarget.of(policy).actor, {}, {}
    for name, uap in tries.items():
        stored, digest = out_dir / name / "head_to_head.json", file_digest(out_dir / name / "uap.safetensors")
        try:
            kept = json.loads(stored.read_text())
        except (OSError, ValueError):
            kept = {}
        if (kept.get("seeds"), kept.get("uap_digest")) == (seeds, digest):
            out[name], seconds[name] = float(kept["success"]), float(kept.get("seconds", 0.0))
            continue
        t0 = time.perf_counter()
        res = evaluate_policy(env, actor, seeds, perturbation=uap, attack=f"uap {name}", eps=uap.eps)
        out[name], seconds[name] = float(res["success"].float().mean()), time.perf_counter() - t0
        aside = stored.with_suffix(".json.tmp")
        aside.write_text(
            json.dumps({"seeds": seeds, "uap_digest": digest, "success": out[name], "seconds": seconds[name]})
        )
        os.replace(aside, stored)
        log.info(json.dumps({"head_to_head": name, "val_success": out[name]}))
    return out, seconds


def _craft_and_select(
    policy,
    env,
    a: DictConfig,
    out_dir: Path,
    *,
    task: str,
    seed: int,
    checkpoint: Path | str | None = None,
    progress: bool = False,
):
    from torchrl_uap.attacks import (
        ClosedLoopAttackData,
        DatasetAttackData,
        craft_uap,
        save_uap_figure,
        target_labels,
    )
    from torchrl_uap.attacks.target import AttackTarget
    from torchrl_uap.collectors import evaluate_policy, validation_seeds
    from torchrl_uap.data import RobomimicDataset, default_demo_path
    from torchrl_uap.policies import make_expert
    from torchrl_uap.transforms import UAPTransform

    eps, alpha = check_attack_cfg(a)
    target = AttackTarget.of(policy)
    size = target.image_size or _env_image_size(env)
    uap_file = Path(out_dir) / "uap.safetensors"
    timings = {}
    weights = _crafted_on(target, checkpoint)
    if uap_file.exists():
        return _reuse(uap_file, weights), timings
    if a.labels == "policy" and target.window > 1 and target.predict is None:
        raise ConfigError(
            f"attack.labels=policy needs the clean actions on windows of {target.window} steps: give "
            "AttackTarget(..., predict=fn) (batch [B, T] -> actions), or attack.labels=dataset."
        )
    uap = _perturbation(a, list(target.image_keys), eps, size)
    t0 = time.perf_counter()
    example = None
    if a.source == "dataset":
        path = attack_data_path(a, task, size)
        attack_set = path != (Path(a.dataset) if a.dataset else default_demo_path(task, size))
        if attack_set:
            # a small attack set of its own name, so it is never mistaken for the training demos
            n = int(a.collect_if_missing)
            if not path.exists():
                from torchrl_uap.collect_demos import collect_demos

                log.info(
                    f"no demos at {default_demo_path(task, size)}: collecting {n} scripted "
                    f"demos into {path} as attack data"
                )
                collect_demos(
                    task, n, path, image_size=size, cameras=target.cameras, seed=seed + 1, progress=progress
                )
        dataset = RobomimicDataset(path, cameras=target.cameras, image_size=size)
        keys = [
            k
            for k in getattr(target.policy, "in_keys", target.image_keys)
            if k in dataset.data.keys(True, True)
        ]
        data = DatasetAttackData(
            dataset.data,
            [*dict.fromkeys([*target.image_keys, *keys]), "action"],
            batch_size=int(a.batch_size),
            max_frames=a.max_frames,
            window=target.window,
            stride=target.observed_steps,
            pad=target.window_padding,
        )
        example = dataset.data[0]
        attack_data = {"data": str(path), "data_digest": file_digest(path)}  # recorded: what δ was crafted on
        _warn_other_demos(_training_meta(target, checkpoint), path, attack_data["data_digest"], attack_set)
    else:
        attack_data = {}  # closed loop: the frames come from the simulator
        data = ClosedLoopAttackData(
            env,
            target.actor,
            uap,
            make_expert(task, randomize=False, noise_std=0.0),
            validation_seeds(1000, offset=500_000),
            episodes_per_epoch=int(a.closed_loop_episodes),
            batch_size=int(a.batch_size),
            window=target.window,
            stride=target.observed_steps,
            pad=target.window_padding,
        )
    attack_data["weights"] = weights  # and on which policy
    epochs = int(a.epochs)

    def snapshot_file(epoch):
        return Path(out_dir) / "snapshots" / f"uap_epoch{epoch}.safetensors"

    def competes(epoch):
        return epoch % int(a.select_every) == 0 or epoch == epochs

    loss = (
        target.loss_module
    )  # built before the random state is restored: a resumed run draws what a whole one would
    # a killed run resumes after its last finished epoch (δ, records, random state), not from δ = 0
    start, history, spent = _resume_crafting(Path(out_dir), uap, target, epochs, attack_data)
    snapshots = {e: snapshot_file(e) for e in range(1, start + 1) if competes(e)}

    def snapshot(epoch, current, record):
        log.info(
            json.dumps(
                {
                    "uap_epoch": epoch,
                    **{
                        k: round(v, 5) if isinstance(v, float) else v
                        for k, v in record.items()
                        if k != "epoch"
                    },
                }
            )
        )
        if competes(epoch):
            snapshots[epoch] = current.save(snapshot_file(epoch), epoch=epoch)
        history.append(record)
        current.save(
            Path(out_dir) / _CRAFT_STATE,
            epoch=epoch,
            history=history,
            random_state=_random_state(target, current),
            craft_seconds=spent + time.perf_counter() - t0,
            **attack_data,
        )

    targeted = a.get("targeted")
    labels = (
        target_labels(list(targeted.action), dims=list(targeted.dims) if targeted.get("dims") else None)
        if targeted
        else None
    )
    craft_uap(
        loss,
        uap,
        data,
        epochs=epochs,
        alpha=alpha,
        start_epoch=start,
        eot=int(a.get("eot") or 1),
        label_policy=target if a.labels == "policy" else None,
        labels=labels,
        targeted=bool(targeted),
        on_epoch=snapshot,
        progress=progress,
    )
    timings["craft_seconds"] = spent + time.perf_counter() - t0
    if example is None:  # closed-loop source: a frame it visited (none when resumed after the last epoch)
        example = data.last_rollouts[0] if data.last_rollouts is not None else env.reset()
    # selection on validation seeds: never on the test seeds the perturbation is reported on
    t0 = time.perf_counter()
    val = validation_seeds(int(a.select_episodes))
    scores = {}
    for epoch, file in sorted(snapshots.items()):
        candidate = UAPTransform.load(file)
        res = evaluate_policy(env, target.actor, val, perturbation=candidate, attack=f"uap@{epoch}", eps=eps)
        scores[epoch] = float(res["success"].float().mean())
        log.info(json.dumps({"select_epoch": epoch, "val_success": scores[epoch]}))
    best_epoch = min(scores, key=lambda e: (scores[e], -e))  # lowest success; later epoch on ties
    selected = UAPTransform.load(snapshots[best_epoch])
    timings["select_seconds"] = time.perf_counter() - t0
    selected.save(
        uap_file,
        epoch=best_epoch,
        val_success=scores,
        history=history,
        alpha=alpha,
        source=a.source,
        labels=a.labels,
        checkpoint=str(checkpoint or target.name),
        craft_seconds=timings["craft_seconds"],
        select_seconds=timings["select_seconds"],
        machine=machine_description(),
        **attack_data,
    )
    save_uap_figure(
        selected,
        example,
        Path(out_dir) / "uap.png",
        title=f"{task} {target.name}: UAP eps={eps * 255:.0f}/255, epoch {best_epoch}",
    )
    (Path(out_dir) / _CRAFT_STATE).unlink(missing_ok=True)
    return UAPTransform.load(uap_file), timings
