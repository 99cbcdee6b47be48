"""robomimic 0.3.0 policies as attack targets, and robomimic's own trainer on this project's demonstrations.

- :func:`train_config`: the overrides of robomimic's ``config_factory("bc")`` that train BC or BC-RNN-GMM on a
  demonstrations file of :mod:`torchrl_uap.collect_demos` (the robomimic layout) with
  ``python -m robomimic.scripts.train --config <file>``.
- :func:`load_checkpoint`: a robomimic ``.pth`` read with ``torch.load(weights_only=True)`` — never unpickling
  code; a file that needs more is refused in one line.
- :func:`check_version`: a file another robomimic version wrote (an algorithm or config options 0.3.0 does not
  have) is refused in one line.
- :func:`make_target`: the checkpoint rebuilt by robomimic's own factory (``algo_factory`` + ``deserialize``)
  as an
  :class:`~torchrl_uap.attacks.AttackTarget` whose loss is robomimic's training loss
  (``_compute_losses(_forward_training(batch))["action_loss"]``) and whose actions are ``algo.get_action``.

Keys: ``("pixels", cam)`` (float CHW in [0, 1], what robomimic's networks read after its own ``process_obs``)
is ``"<cam>_image"``; ``"state"`` (eef position 3, quaternion 4, gripper 2) is ``robot0_eef_pos`` /
``robot0_eef_quat`` / ``robot0_gripper_qpos``.

robomimic is an optional dependency: ``pip install --no-deps robomimic==0.3.0 psutil tensorboardX protobuf``
(its ``egl_probe`` is only needed for robomimic's own rollouts, which this project does with its own env).
"""

from __future__ import annotations

import contextlib
import re

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.objectives import LossModule

from torchrl_uap.errors import ConfigError

__all__ = [
    "train_config",
    "load_checkpoint",
    "check_version",
    "build_algo",
    "RobomimicActor",
    "RobomimicLoss",
    "make_target",
]

PROPRIO = {"robot0_eef_pos": slice(0, 3), "robot0_eef_quat": slice(3, 7), "robot0_gripper_qpos": slice(7, 9)}
NEEDED = ("model", "config", "algo_name", "shape_metadata")


def _robomimic():
    try:
        import robomimic  # noqa: F401
    except ImportError:
        raise ConfigError(
            "robomimic is not installed: pip install --no-deps robomimic==0.3.0 psutil tensorboardX protobuf"
        ) from None
    if robomimic.__version__ != "0.3.0":
        raise ConfigError(
            f"robomimic {robomimic.__version__} is installed; this reads robomimic 0.3.0's checkpoints: "
            "pip install --no-deps robomimic==0.3.0"
        )


def train_config(
    data: str,
    output_dir: str,
    name: str,
    *,
    rnn: bool = False,
    batch_size: int = 16,
    epochs: int = 1,
    steps_per_epoch: int = 100,
    crop: int | None = None,
    rnn_hidden: int = 1000,
) -> dict:
    """Overrides of robomimic's ``config_factory("bc")`` (write them as JSON for ``robomimic.scripts.train
    --config``): BC (``rnn=False``) or BC-RNN-GMM (robomimic's image recipe: 10-step windows, a 2-layer
    LSTM of ``rnn_hidden`` units — 1000 in its image configs, 400 in its low-dim ones — 5 modes) on
    ``data``'s two cameras and the robot's proprioception (not the privileged object state), ShallowConv
    encoders with a spatial softmax (robomimic's ResNet18 reduces a 32 px image to one feature), training only
    (robomimic's own rollouts need its env; this project rolls out in its own). ``output_dir`` must be
    absolute (robomimic resolves a relative one against its package).

    >>> cfg = train_config("/data/lift_84px.hdf5", "/runs/robomimic", "bc_lift", rnn=True)
    >>> cfg["algo"]["rnn"]["horizon"], cfg["train"]["seq_length"]
    (10, 10)
    """
    from pathlib import Path

    if not Path(output_dir).is_absolute():
        raise ConfigError(
            f"output_dir={output_dir} must be absolute (robomimic puts a relative one inside its package)."
        )
    cfg = {
        "algo_name": "bc",  # BC-RNN-GMM is robomimic's "bc" with rnn and gmm enabled
        "experiment": {
            "name": name,
            "validate": False,
            "logging": {"terminal_output_to_txt": False, "log_tb": False, "log_wandb": False},
            "save": {"enabled": True, "every_n_epochs": epochs, "on_best_rollout_success_rate": False},
            "epoch_every_n_steps": steps_per_epoch,
            "render_video": False,
            "rollout": {"enabled": False},
        },
        "train": {
            "data": str(data),
            "output_dir": str(output_dir),
            "hdf5_filter_key": "train",
            "seq_length": 1,
            "cuda": False,
            "batch_size": batch_size,
            "num_epochs": epochs,
        },
        "observation": {
            "modalities": {
                "obs": {"low_dim": list(PROPRIO), "rgb": ["agentview_image", "robot0_eye_in_hand_image"]}
            },
            "encoder": {
                "rgb": {
                    "core_kwargs": {
                        "backbone_class": "ShallowConv",
                        "pool_class": "SpatialSoftmax",
                        "pool_kwargs": {"num_kp": 32},
                        "feature_dimension": 64,
                    }
                }
            },
        },
    }
    if crop:
        cfg["observation"]["encoder"]["rgb"]["obs_randomizer_class"] = "CropRandomizer"
        cfg["observation"]["encoder"]["rgb"]["obs_randomizer_kwargs"] = {
            "crop_height": crop,
            "crop_width": crop,
            "num_crops": 1,
            "pos_enc": False,
        }
    if rnn:
        cfg["train"]["seq_length"] = 10
        cfg["algo"] = {
            "actor_layer_dims": [],
            "gmm": {
                "enabled": True,
                "num_modes": 5,
                "min_std": 1e-4,
                "std_activation": "softplus",
                "low_noise_eval": True,
            },
            "rnn": {
                "enabled": True,
                "horizon": 10,
                "hidden_dim": int(rnn_hidden),
                "rnn_type": "LSTM",
                "num_layers": 2,
                "open_loop": False,
            },
        }
    return cfg


def load_checkpoint(path) -> dict:
    """The checkpoint dict, loaded without unpickling code (``torch.load(weights_only=True)``), or a one-line
    :class:`~torchrl_uap.errors.ConfigError`."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except (
        Exception
    ) as e:  # pickle.UnpicklingError: "... Unsupported global: GLOBAL numpy.core.multiarray.scalar ..."
        m = re.search(r"GLOBAL ([\w.]+)", str(e))
        what = f"it references {m.group(1)}" if m else f"{type(e).__name__}: {str(e).splitlines()[0]}"
        raise ConfigError(
            f"{path} cannot be read without unpickling code ({what}): save it as plain data "
            "(tensors, dicts, lists, strings, numbers), as robomimic 0.3.0's trainer does."
        ) from None
    missing = [k for k in NEEDED if not (isinstance(ckpt, dict) and k in ckpt)]
    if missing:
        raise ConfigError(
            f"{path} is not a robomimic checkpoint (no {', '.join(missing)}): give a .pth that "
            "robomimic.scripts.train wrote (models/model_epoch_<N>.pth)."
        )
    return ckpt


def check_version(ckpt: dict, path="the checkpoint") -> None:
    """Refuse, in one line, a checkpoint that another robomimic version wrote: an algorithm robomimic 0.3.0
    does not have, or config options it does not know or lacks (robomimic rebuilds a saved config from the
    file alone, so such a file would fail later, deep inside its factory, or build another network)."""
    import json

    _robomimic()
    from robomimic.config import config_factory, get_all_registered_configs

    retrain = (
        "; load it with the robomimic version that wrote it, or retrain it with robomimic 0.3.0 "
        "(docs/guide.md, robomimic policies)."
    )
    name = ckpt["algo_name"]
    if name not in get_all_registered_configs():
        raise ConfigError(
            f"{path} holds a {name!r} policy, an algorithm robomimic 0.3.0 does not have: another "
            f"robomimic version wrote it{retrain}"
        )
    try:
        saved = json.loads(ckpt["config"])
    except (TypeError, ValueError):
        raise ConfigError(f"{path}'s config is not the JSON robomimic writes{retrain}") from None
    default = json.loads(config_factory(name).dump())
    extra, missing = [], []
    for section, options in default.items():
        if not isinstance(options, dict):
            continue
        mine = saved.get(section)
        if not isinstance(mine, dict):
            missing.append(section)
            continue
        extra += [f"{section}.{k}" for k in mine if k not in options]
        missing += [f"{section}.{k}" for k in options if k not in mine]
    extra += [k for k in saved if k not in default]
    if extra or missing:
        what = "; ".join(
            part
            for part in (
                f"options robomimic 0.3.0 does not know: {', '.join(sorted(extra)[:4])}" if extra else "",
                f"options it needs and the file lacks: {', '.join(sorted(missing)[:4])}" if missing else "",
            )
            if part
        )
        raise ConfigError(f"{path} was written by another robomimic version ({what}){retrain}")


def build_algo(ckpt: dict, device="cpu", path="the checkpoint"):
    """robomimic's factory on the weights_only dict (of a file :func:`check_version` accepts): the Algo, in
    evaluation mode (BN running stats, centre crops)."""
    check_version(ckpt, path)
    import robomimic.utils.file_utils as FileUtils
    import robomimic.utils.obs_utils as ObsUtils
    from robomimic.algo import algo_factory

    config, _ = FileUtils.config_from_checkpoint(
        ckpt_dict=ckpt
    )  # json.loads of ckpt["config"] into config_factory
    ObsUtils.initialize_obs_utils_with_config(config)  # NB: process-global key -> modality table
    shape = ckpt["shape_metadata"]
    algo = algo_factory(
        ckpt["algo_name"],
        config,
        obs_key_shapes=shape["all_shapes"],
        ac_dim=shape["ac_dim"],
        device=torch.device(device),
    )
    algo.deserialize(ckpt["model"])
    algo.set_eval()
    return algo


def _low_noise_off(algo):
    """GMM heads in eval mode with low_noise_eval replace the learned std by 1e-4 (NLL ~1e7): the training
    loss needs the learned std, so switch it off for the loss (everything else stays in evaluation mode)."""
    nets = [m for m in algo.nets.modules() if hasattr(m, "low_noise_eval")]

    @contextlib.contextmanager
    def ctx():
        saved = [m.low_noise_eval for m in nets]
        for m in nets:
            m.low_noise_eval = False
        try:
            yield
        finally:
            for m, s in zip(nets, saved):
                m.low_noise_eval = s

    return ctx()


def obs_dict(td: TensorDictBase, algo, stats=None) -> dict:
    """robomimic's processed obs dict from a torchrl-uap TensorDict (images already float CHW in [0, 1])."""
    keys = algo.obs_key_shapes.keys()
    out = {}
    for k in keys:
        if k.endswith("_image"):
            out[k] = td.get(("pixels", k[: -len("_image")]))
        elif k in PROPRIO:
            out[k] = td.get("state")[..., PROPRIO[k]].float()
        elif k == "object":  # privileged object state (config_factory("bc")'s default low_dim lists it)
            out[k] = td.get("object").float()
        else:
            raise ConfigError(
                f"the robomimic policy reads {k!r}, which RobosuiteEnv does not give: train it on "
                f"{sorted(PROPRIO)} and the camera images."
            )
    if stats is not None:  # low-dim normalisation (robomimic 0.3.0 writes it only for low-dim obs that work)
        import robomimic.utils.obs_utils as ObsUtils

        out = ObsUtils.normalize_obs(out, obs_normalization_stats=stats)
    return out


class RobomimicActor(TensorDictModuleBase):
    """One control step: ``td`` (unbatched or [B]) -> ``"action"`` via ``algo.get_action`` (an RNN keeps its
    state inside the Algo and re-initialises it every ``rnn.horizon`` steps, as robomimic rolls out;
    ``reset`` clears it)."""

    def __init__(self, algo, stats=None):
        super().__init__()
        self.algo, self.stats = algo, stats
        self.module = algo.nets  # parameters visible to the project (digest, eval())
        self.in_keys = (
            [("pixels", k[:-6]) for k in algo.obs_key_shapes if k.endswith("_image")]
            + ["state"]
            + (["object"] if "object" in algo.obs_key_shapes else [])
        )
        self.out_keys = ["action"]

    def reset(self):
        self.algo.reset()

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        flat = td.reshape(-1) if td.batch_dims else td.unsqueeze(0)
        was = self.algo.nets.training
        self.algo.nets.eval()  # get_action asserts evaluation mode
        try:
            action = self.algo.get_action(obs_dict(flat, self.algo, self.stats))
        finally:
            self.algo.nets.train(was)
        td.set("action", action.reshape(*td.batch_size, -1))
        return td


class RobomimicLoss(LossModule):
    """robomimic's own training loss: ``_compute_losses(_forward_training(batch))["action_loss"]`` (BC:
    l2/l1/cos weights of the config; BC-RNN-GMM: NLL of the action sequence) on frames [B] or windows [B,
    T]."""

    def __init__(self, algo, stats=None):
        super().__init__()
        self.algo, self.stats = algo, stats
        self.nets = algo.nets
        self.rnn = hasattr(algo, "_rnn_horizon")

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        if self.rnn and td.batch_dims != 2:
            raise ConfigError(f"a BC-RNN loss needs windows [B, T], got batch {tuple(td.batch_size)}.")
        batch = {
            "obs": obs_dict(td, self.algo, self.stats),
            "goal_obs": None,
            "actions": td.get("action").float(),
        }
        with _low_noise_off(self.algo):
            losses = self.algo._compute_losses(self.algo._forward_training(batch), batch)
        out = TensorDict({"loss_action": losses["action_loss"]}, [])
        for k, v in losses.items():
            if k != "action_loss":
                out.set(k, v.detach())
        return out


def make_target(checkpoint: str, device: str = "cpu", name: str | None = None):
    """The :class:`~torchrl_uap.attacks.AttackTarget` of a robomimic checkpoint — from the command line,
    ``train_uap.py target={_target_:torchrl_uap.interop.robomimic.make_target,checkpoint:<.pth>}
    out_dir=...``."""
    from torchrl_uap.attacks import AttackTarget

    ckpt = load_checkpoint(checkpoint)
    algo = build_algo(ckpt, device, path=checkpoint)
    stats = ckpt.get("obs_normalization_stats")
    if stats is not None:
        import numpy as np

        stats = {k: {s: np.asarray(v) for s, v in d.items()} for k, d in stats.items()}
    actor = RobomimicActor(algo, stats)
    images = [k for k in actor.in_keys if isinstance(k, tuple)]
    size = int(ckpt["shape_metadata"]["all_shapes"][images[0][1] + "_image"][-1])
    window = int(algo.algo_config.rnn.horizon) if getattr(algo, "_rnn_horizon", None) else 1
    return AttackTarget(
        actor,
        RobomimicLoss(algo, stats),
        image_keys=images,
        image_size=size,
        window=window,
        window_padding=(0, window - 1),
        # its rollout zeroes the RNN state every rnn.horizon steps (robomimic's RolloutPolicy cadence)
        resets_every=window if window > 1 else None,
        reset=actor.reset,  # robomimic pads sequence ends
        name=name or ("robomimic_bc_rnn_gmm" if window > 1 else "robomimic_bc"),
    )
