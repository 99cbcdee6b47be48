"""The managed UAP attack on one policy: Algorithm 1 with δ snapshots, resumable after a kill, then the snapshot
with the lowest success on validation seeds kept (never the test seeds it is reported on).

:func:`craft_selected_uap` is what ``train_uap.py`` and the study run; :func:`~torchrl_uap.attacks.craft_uap` is
Algorithm 1 itself, for any ``LossModule``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch
from omegaconf import DictConfig

from torchrl_uap.errors import ConfigError
from torchrl_uap.provenance import file_digest, machine_description

__all__ = ["craft_selected_uap", "check_attack_cfg"]


def check_attack_cfg(a: DictConfig) -> tuple[float, float]:
    """``(eps, alpha)`` of an ``attack`` config group, after checking its choices."""
    from torchrl_uap.transforms.uap import _check_eps

    eps = _check_eps(a.eps)
    if a.source not in ("dataset", "closed_loop"):
        raise ConfigError(f"attack.source must be 'dataset' or 'closed_loop', got {a.source!r}.")
    if a.labels not in ("dataset", "policy"):
        raise ConfigError(f"attack.labels must be 'dataset' or 'policy', got {a.labels!r}.")
    return eps, (float(a.alpha) if a.alpha else eps / 8)


_CRAFT_STATE = "craft_state.safetensors"


def _random_state(policy) -> dict:
    """What Algorithm 1's next epoch draws from: torch's global generator (stochastic losses: DP's noise
    and timesteps, IBC's negatives; on a GPU, the current device's) and the policy's own (clean-policy
    labels of DP, VQ-BeT)."""
    import base64

    from tensordict import TensorDict

    states = {"torch": torch.get_rng_state(), "policy": policy.rollout_generator(TensorDict({}, [])).get_state()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        states["cuda"] = torch.cuda.get_rng_state()
    return {k: base64.b64encode(v.numpy().tobytes()).decode("ascii") for k, v in states.items()}


def _restore_random_state(policy, state: dict) -> None:
    import base64

    from tensordict import TensorDict

    def tensor(text):
        return torch.frombuffer(bytearray(base64.b64decode(text)), dtype=torch.uint8)

    torch.set_rng_state(tensor(state["torch"]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state(tensor(state["cuda"]))
    policy.rollout_generator(TensorDict({}, [])).set_state(tensor(state["policy"]))


def _resume_crafting(out_dir: Path, uap, policy, epochs: int, data: dict | None = None) -> tuple[int, list, float]:
    """``(epochs done, their records, seconds spent)`` of an interrupted Algorithm 1 run in ``out_dir``,
    with δ and the random state restored; ``(0, [], 0.0)`` when there is none to resume. ``data``: the attack
    data's ``{"data": file, "data_digest": digest}`` (dataset source); a state that records another digest was
    crafted on other frames and is not resumed (a UAP crafted on two datasets would be neither's)."""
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
        if ok and data and recorded not in (None, data["data_digest"]):
            ok, meta = False, {"why": f"crafted on attack data with the digest {recorded}, {data['data']} has "
                                      f"{data['data_digest']} here"}
    except (ConfigError, KeyError, ValueError) as err:
        ok, meta = False, {"why": str(err)}
    if not ok:  # not this run's (the run dir's config.json guards the settings): start over, say so
        print(f"ignoring {file} (not a resumable state of this attack: {meta.get('why', meta.get('epoch'))}); "
              "crafting from δ = 0")
        return 0, [], 0.0
    with torch.no_grad():
        for key, delta in uap.delta.items():
            delta.copy_(state.delta[key])
    _restore_random_state(policy, meta["random_state"])
    print(f"resuming Algorithm 1 after epoch {done} of {epochs} ({file})")
    return done, list(meta["history"]), float(meta["craft_seconds"])


def craft_selected_uap(policy, env, a: DictConfig, out_dir: Path, *, task: str, seed: int, checkpoint: Path,
                       progress: bool = False):
    """Stages 1–2 for one policy: Algorithm 1 (snapshots every ``a.select_every`` epochs), then the
    snapshot with the lowest success on validation seeds is written to ``out_dir/uap.safetensors``
    (with a figure). A perturbation already there is loaded instead; returns ``(uap, timings)``.
    """
    from torchrl_uap.attacks import ClosedLoopAttackData, DatasetAttackData, craft_uap, save_uap_figure
    from torchrl_uap.collectors import evaluate_policy, validation_seeds
    from torchrl_uap.data import RobomimicDataset, default_demo_path
    from torchrl_uap.policies import make_expert, make_loss
    from torchrl_uap.transforms import UAPTransform

    eps, alpha = check_attack_cfg(a)
    pcfg = policy.config
    uap_file = Path(out_dir) / "uap.safetensors"
    timings = {}
    if uap_file.exists():
        return UAPTransform.load(uap_file), timings
    uap = UAPTransform([("pixels", c) for c in pcfg.cameras], eps=eps, image_shape=(3, pcfg.image_size, pcfg.image_size))
    t0 = time.perf_counter()
    example = None
    if a.source == "dataset":
        path = Path(a.dataset) if a.dataset else default_demo_path(task, pcfg.image_size)
        if not path.exists() and not a.dataset and int(a.collect_if_missing) > 0:
            # a small attack set of its own name, so it is never mistaken for the training demos
            n = int(a.collect_if_missing)
            path = path.with_name(f"{path.stem}_attack{n}{path.suffix}")
            if not path.exists():
                from torchrl_uap.collect_demos import collect_demos

                print(f"no demos at {default_demo_path(task, pcfg.image_size)}: collecting {n} scripted "
                      f"demos into {path} as attack data")
                collect_demos(task, n, path, image_size=pcfg.image_size, cameras=pcfg.cameras, seed=seed + 1,
                              progress=progress)
        dataset = RobomimicDataset(path, cameras=pcfg.cameras, image_size=pcfg.image_size)
        data = DatasetAttackData(dataset.data, [*policy.in_keys, "action"], batch_size=int(a.batch_size),
                                 max_frames=a.max_frames, window=policy.window, stride=policy.observed_steps,
                                 pad=policy.window_padding)
        example = dataset.data[0]
        attack_data = {"data": str(path), "data_digest": file_digest(path)}  # recorded: what δ was crafted on
    else:
        attack_data = {}  # closed loop: the frames come from the simulator
        data = ClosedLoopAttackData(env, policy, uap, make_expert(task, randomize=False, noise_std=0.0),
                                    validation_seeds(1000, offset=500_000),
                                    episodes_per_epoch=int(a.closed_loop_episodes), batch_size=int(a.batch_size),
                                    window=policy.window, stride=policy.observed_steps, pad=policy.window_padding)
    epochs = int(a.epochs)

    def snapshot_file(epoch):
        return Path(out_dir) / "snapshots" / f"uap_epoch{epoch}.safetensors"

    def competes(epoch):
        return epoch % int(a.select_every) == 0 or epoch == epochs

    loss = make_loss(policy)  # built before the random state is restored: a resumed run draws what a whole one would
    # a killed run resumes after its last finished epoch (δ, records, random state), not from δ = 0
    start, history, spent = _resume_crafting(Path(out_dir), uap, policy, epochs, attack_data)
    snapshots = {e: snapshot_file(e) for e in range(1, start + 1) if competes(e)}

    def snapshot(epoch, current, record):
        print(json.dumps({"uap_epoch": epoch, **{k: round(v, 5) if isinstance(v, float) else v
                                                 for k, v in record.items() if k != "epoch"}}))
        if competes(epoch):
            snapshots[epoch] = current.save(snapshot_file(epoch), epoch=epoch)
        history.append(record)
        current.save(Path(out_dir) / _CRAFT_STATE, epoch=epoch, history=history, random_state=_random_state(policy),
                     craft_seconds=spent + time.perf_counter() - t0, **attack_data)

    craft_uap(loss, uap, data, epochs=epochs, alpha=alpha, start_epoch=start,
              label_policy=policy if a.labels == "policy" else None, on_epoch=snapshot, progress=progress)
    timings["craft_seconds"] = spent + time.perf_counter() - t0
    if example is None:  # closed-loop source: a frame it visited (none when resumed after the last epoch)
        example = data.last_rollouts[0] if data.last_rollouts is not None else env.reset()
    # selection on validation seeds: never on the test seeds the perturbation is reported on
    t0 = time.perf_counter()
    val = validation_seeds(int(a.select_episodes))
    scores = {}
    for epoch, file in sorted(snapshots.items()):
        candidate = UAPTransform.load(file)
        res = evaluate_policy(env, policy, val, perturbation=candidate, attack=f"uap@{epoch}", eps=eps)
        scores[epoch] = float(res["success"].float().mean())
        print(json.dumps({"select_epoch": epoch, "val_success": scores[epoch]}))
    best_epoch = min(scores, key=lambda e: (scores[e], -e))  # lowest success; later epoch on ties
    selected = UAPTransform.load(snapshots[best_epoch])
    timings["select_seconds"] = time.perf_counter() - t0
    selected.save(uap_file, epoch=best_epoch, val_success=scores, history=history, alpha=alpha, source=a.source,
                  labels=a.labels, checkpoint=str(checkpoint), craft_seconds=timings["craft_seconds"],
                  select_seconds=timings["select_seconds"], machine=machine_description(), **attack_data)
    save_uap_figure(selected, example, Path(out_dir) / "uap.png",
                    title=f"{task} {pcfg.name}: UAP eps={eps * 255:.0f}/255, epoch {best_epoch}")
    (Path(out_dir) / _CRAFT_STATE).unlink(missing_ok=True)
    return UAPTransform.load(uap_file), timings
