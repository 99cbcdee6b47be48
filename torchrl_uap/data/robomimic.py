"""Demonstrations in robomimic's HDF5 layout: a writer for our collections, a reader for any such file.

Layout (robomimic ``docs/datasets/overview``)::

    data                      attrs: total (int), env_args (JSON: env_name, type, env_kwargs)
    data/demo_N               attrs: num_samples, model_file (MuJoCo XML)
        actions   [T, A]      rewards [T]      dones [T]      states [T, S] (flattened MuJoCo state)
        obs/<key>  [T, ...]   next_obs/<key> [T, ...]
    mask/<filter>             optional lists of demo names (e.g. train, valid)

Image observations are ``<camera>_image`` uint8 ``[T, H, W, 3]``; proprio keys are
``robot0_eef_pos``, ``robot0_eef_quat``, ``robot0_gripper_qpos``; ``object`` is the privileged
object state. :class:`RobomimicWriter` writes such a file atomically (a ``.partial`` file renamed
on success); :class:`RobomimicDataset` turns one into a TensorDict replay buffer on memory-mapped
storage, in the key convention of :class:`~torchrl_uap.envs.RobosuiteEnv`.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import SliceSampler, TensorDictReplayBuffer, TensorStorage
from torchrl.data.replay_buffers import RandomSampler

from torchrl_uap.envs.robosuite_env import continuous_quats
from torchrl_uap.envs.tasks import DEFAULT_CAMERAS, PROPRIO_KEYS
from torchrl_uap.errors import DatasetFormatError

__all__ = [
    "RobomimicWriter",
    "RobomimicDataset",
    "read_demo",
    "read_actions",
    "image_key",
    "camera_of",
    "dataset_cache_dir",
    "episode_to_robomimic",
]

IMAGE_SUFFIX = "_image"
#: dataset-level compression for images: gzip is always available in h5py and ~3-5x on renders
IMAGE_COMPRESSION = dict(compression="gzip", compression_opts=4, shuffle=True)


def image_key(camera: str) -> str:
    """robomimic's observation key of a camera (``agentview`` → ``agentview_image``)."""
    return f"{camera}{IMAGE_SUFFIX}"


def camera_of(key: str) -> str:
    """Inverse of :func:`image_key`."""
    return key[: -len(IMAGE_SUFFIX)] if key.endswith(IMAGE_SUFFIX) else key


def dataset_cache_dir() -> Path:
    """Where memory-mapped copies of HDF5 datasets live (``$TORCHRL_UAP_CACHE/datasets``)."""
    root = os.environ.get("TORCHRL_UAP_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "torchrl_uap"
    )
    return Path(root) / "datasets"


# ---------------------------------------------------------------------------------------- writing
def episode_to_robomimic(episode: TensorDictBase) -> dict[str, np.ndarray | dict[str, np.ndarray]]:
    """Convert one unbatched-time episode from :class:`RobosuiteEnv` (shape ``[T]``) to robomimic arrays."""

    def obs_dict(td: TensorDictBase) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        state = td["state"].numpy()
        out[PROPRIO_KEYS[0]] = state[:, 0:3].astype(np.float64)
        out[PROPRIO_KEYS[1]] = state[:, 3:7].astype(np.float64)
        out[PROPRIO_KEYS[2]] = state[:, 7:9].astype(np.float64)
        out["object"] = td["object"].numpy().astype(np.float64)
        if "pixels" in td.keys():
            for cam, img in td["pixels"].items():
                out[image_key(cam)] = img.numpy()
        return out

    nxt = episode["next"]
    return {
        "actions": episode["action"].numpy().astype(np.float64),
        "rewards": nxt["reward"].reshape(-1).numpy().astype(np.float64),
        "dones": nxt["done"].reshape(-1).numpy().astype(np.int64),
        "states": episode["sim_state"].numpy().astype(np.float64),
        "obs": obs_dict(episode),
        "next_obs": obs_dict(nxt),
    }


class RobomimicWriter:
    """Write demonstrations into a robomimic-layout HDF5 file, atomically.

    Demos go to ``<path>.partial``; :meth:`close` (or leaving the ``with`` block without an
    error) writes ``data.attrs["total"]`` and renames the file to ``path``. A collection that is
    killed leaves only the ``.partial`` file, which never looks like a finished dataset; with
    ``resume=True`` a later writer continues it from its last complete demo.

    Args:
        path: final file name.
        env_args: robomimic ``env_args`` (see :meth:`RobosuiteEnv.env_args`).
        resume: continue an existing ``.partial`` file instead of starting over.
        chunk_frames: HDF5 chunk length (frames) of image datasets.

    Examples:
        >>> import numpy as np, tempfile, os
        >>> path = os.path.join(tempfile.mkdtemp(), "demo.hdf5")
        >>> ep = {"actions": np.zeros((2, 7)), "rewards": np.zeros(2), "dones": np.array([0, 1]),
        ...       "states": np.zeros((2, 5)), "obs": {"robot0_eef_pos": np.zeros((2, 3))},
        ...       "next_obs": {"robot0_eef_pos": np.zeros((2, 3))}}
        >>> with RobomimicWriter(path, {"env_name": "Lift", "type": 1, "env_kwargs": {}}) as w:
        ...     name = w.add_demo(ep, model_file="<mujoco/>")
        >>> import h5py
        >>> with h5py.File(path) as f:
        ...     int(f["data"].attrs["total"]), int(f["data/demo_0"].attrs["num_samples"])
        (2, 2)
    """

    def __init__(
        self, path: str | os.PathLike, env_args: dict, *, resume: bool = False, chunk_frames: int = 16
    ):
        import h5py

        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + ".partial")
        self.chunk_frames = int(chunk_frames)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = None
        if resume and self.partial.exists():
            try:
                self._file = h5py.File(self.partial, "a")
                self._drop_incomplete()
            except OSError:  # killed mid-write: the partial file is unreadable, start over
                self._file = None
        if self._file is None:
            self._file = h5py.File(self.partial, "w")
            self._file.create_group("data")
        self._file["data"].attrs["env_args"] = json.dumps(env_args)

    def _drop_incomplete(self) -> None:
        data = self._file["data"]
        for name in list(data.keys()):
            if not data[name].attrs.get("complete", False):
                del data[name]

    @property
    def num_demos(self) -> int:
        return len(self._file["data"].keys())

    @property
    def num_samples(self) -> int:
        return int(sum(int(g.attrs["num_samples"]) for g in self._file["data"].values()))

    def add_demo(self, episode: dict, *, model_file: str = "", attrs: dict | None = None) -> str:
        """Append one demo (arrays as returned by :func:`episode_to_robomimic`); returns its name."""
        data = self._file["data"]
        name = f"demo_{self.num_demos}"
        while name in data:
            name = f"demo_{int(name.split('_')[1]) + 1}"
        grp = data.create_group(name)
        n = len(episode["actions"])
        for key in ("actions", "rewards", "dones", "states"):
            grp.create_dataset(key, data=np.asarray(episode[key]))
        for group_name in ("obs", "next_obs"):
            sub = grp.create_group(group_name)
            for key, value in episode[group_name].items():
                value = np.asarray(value)
                if key.endswith(IMAGE_SUFFIX):
                    chunks = (min(self.chunk_frames, len(value)), *value.shape[1:])
                    sub.create_dataset(key, data=value, chunks=chunks, **IMAGE_COMPRESSION)
                else:
                    sub.create_dataset(key, data=value)
        grp.attrs["num_samples"] = n
        grp.attrs["model_file"] = model_file
        for k, v in (attrs or {}).items():
            grp.attrs[k] = v
        grp.attrs["complete"] = True  # written last: a demo without it is dropped on resume
        self._file.flush()
        return name

    def set_mask(self, name: str, demos: Sequence[str]) -> None:
        """Write a filter key (``mask/<name>``: demo names), as robomimic's ``train``/``valid`` splits."""
        mask = self._file.require_group("mask")
        if name in mask:
            del mask[name]
        mask.create_dataset(name, data=np.array([d.encode() for d in demos], dtype="S"))

    def close(self) -> Path:
        """Finalise: write ``total`` and atomically move the file to its final name."""
        if self._file is None:
            return self.path
        self._file["data"].attrs["total"] = self.num_samples
        self._file.close()
        self._file = None
        os.replace(self.partial, self.path)
        return self.path

    def abort(self) -> None:
        """Close without finalising (the ``.partial`` file stays, resumable)."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> RobomimicWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


# ---------------------------------------------------------------------------------------- reading
def require_demos(path: str | Path) -> Path:
    """``path``, or a one-line error naming the ``collect_demos`` command that writes it, where it is missing.

    >>> require_demos("/nowhere/can_84px.hdf5")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    torchrl_uap.errors.DatasetFormatError: ... `python -m torchrl_uap.collect_demos task=can n=200 ...`.
    """
    path = Path(path)
    if not path.exists():
        import re
        import shlex

        from torchrl_uap.envs.tasks import TASKS

        named = re.fullmatch(r"(\w+?)_(\d+)px\.hdf5", path.name)  # collect_demos' default name
        how = (
            f"python -m torchrl_uap.collect_demos task={named[1]} n=200 image_size={named[2]} "
            f"out={shlex.quote(str(path))}"
            if named and named[1] in TASKS
            else "python -m torchrl_uap.collect_demos task=<task> out=<file>"
        )
        raise DatasetFormatError(f"dataset {path} does not exist: collect it with `{how}`.")
    return path


def _open_h5(path: Path):
    import h5py

    require_demos(path)
    if not h5py.is_hdf5(path):
        raise DatasetFormatError(f"{path} is not an HDF5 file: expected a robomimic-layout .hdf5 dataset.")
    f = h5py.File(path, "r")
    if "data" not in f or not hasattr(f["data"], "keys"):
        f.close()
        raise DatasetFormatError(f"{path} has no 'data' group: not a robomimic-layout dataset.")
    return f


def _demo_names(f, path: Path, filter_key: str | None) -> list[str]:
    if filter_key is not None:
        if "mask" not in f or filter_key not in f["mask"]:
            have = sorted(f["mask"].keys()) if "mask" in f else []
            raise DatasetFormatError(f"{path} has no filter key mask/{filter_key}: available {have}.")
        names = [n.decode() if isinstance(n, bytes) else str(n) for n in f["mask"][filter_key][()]]
    else:
        names = list(f["data"].keys())
    names = sorted(names, key=lambda n: (len(n), n))  # demo_2 before demo_10
    if not names:
        raise DatasetFormatError(f"{path} contains no demos under 'data'.")
    return names


def read_actions(
    path: str | os.PathLike, *, filter_key: str | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """The actions ``[N, A]`` of a robomimic-layout file and each frame's demo index ``[N]``, without
    reading any image (``filter_key``: only the demos of ``mask/<filter_key>``)."""
    path = Path(path)
    with _open_h5(path) as f:
        names = _demo_names(f, path, filter_key)
        actions = [
            torch.as_tensor(
                np.asarray(_require(f["data"][n], "actions", f"{path}:data/{n}")), dtype=torch.float32
            )
            for n in names
        ]
    episode = torch.cat([torch.full((len(a),), i, dtype=torch.long) for i, a in enumerate(actions)])
    return torch.cat(actions), episode


def _require(group, key: str, where: str):
    if key not in group:
        raise DatasetFormatError(f"{where} is missing '{key}' (has {sorted(group.keys())}).")
    return group[key]


def read_demo(
    grp,
    *,
    where: str,
    cameras: Sequence[str],
    image_size: tuple[int, int] | None,
    with_next_pixels: bool,
) -> TensorDict:
    """Read one ``data/demo_N`` group into a ``[T]`` TensorDict in the env's key convention."""
    actions = np.asarray(_require(grp, "actions", where)[()])
    if actions.ndim != 2:
        raise DatasetFormatError(f"{where}/actions must be [T, action_dim], got shape {actions.shape}.")
    n = len(actions)
    obs = _require(grp, "obs", where)

    def flat(group, key, gwhere):
        value = np.asarray(_require(group, key, gwhere)[()])
        if len(value) != n:
            raise DatasetFormatError(f"{gwhere}/{key} has {len(value)} steps but actions has {n}.")
        return value.reshape(n, -1)

    def images(group, gwhere):
        out = {}
        for cam in cameras:
            key = image_key(cam)
            value = np.asarray(_require(group, key, gwhere)[()])
            if value.dtype != np.uint8 or value.ndim != 4 or value.shape[-1] != 3:
                raise DatasetFormatError(
                    f"{gwhere}/{key} must be uint8 [T, H, W, 3], got {value.dtype} {tuple(value.shape)}."
                )
            if len(value) != n:
                raise DatasetFormatError(f"{gwhere}/{key} has {len(value)} steps but actions has {n}.")
            if image_size is not None and tuple(value.shape[1:3]) != tuple(image_size):
                raise DatasetFormatError(
                    f"{gwhere}/{key} is {value.shape[1]}x{value.shape[2]} but "
                    f"{image_size[0]}x{image_size[1]} was requested: pass the dataset's image_size or "
                    "re-collect at that size."
                )
            out[cam] = torch.from_numpy(value)
        return out

    def proprio(group, gwhere):
        parts = [flat(group, key, gwhere) for key in PROPRIO_KEYS]
        parts[1] = continuous_quats(parts[1])  # same sign convention as the env
        return torch.from_numpy(np.concatenate(parts, -1).astype(np.float32))

    td = {"state": proprio(obs, f"{where}/obs"), "action": torch.from_numpy(actions.astype(np.float32))}
    if "object" in obs:
        td["object"] = torch.from_numpy(flat(obs, "object", f"{where}/obs").astype(np.float32))
    if cameras:
        td["pixels"] = images(obs, f"{where}/obs")
    if "states" in grp:
        td["sim_state"] = torch.from_numpy(np.asarray(grp["states"][()], dtype=np.float64).reshape(n, -1))
    rewards = flat(grp, "rewards", where).reshape(n, 1) if "rewards" in grp else np.zeros((n, 1))
    dones = flat(grp, "dones", where).reshape(n, 1).astype(bool) if "dones" in grp else np.zeros((n, 1), bool)
    dones[-1] = True  # the last step ends the demo, whatever the file says
    nxt: dict = {
        "reward": torch.from_numpy(rewards.astype(np.float32)),
        "done": torch.from_numpy(dones),
        "terminated": torch.from_numpy(dones.copy()),
    }
    if "next_obs" in grp:
        next_obs = grp["next_obs"]
        nxt["state"] = proprio(next_obs, f"{where}/next_obs")
        if cameras and with_next_pixels:
            nxt["pixels"] = images(next_obs, f"{where}/next_obs")
    else:  # some files only store obs: next is the following frame, the last one repeated
        shift = torch.cat([torch.arange(1, n), torch.tensor([n - 1])])
        nxt["state"] = td["state"][shift]
        if cameras and with_next_pixels:
            nxt["pixels"] = {k: v[shift] for k, v in td["pixels"].items()}
    td["next"] = nxt
    return TensorDict(td, batch_size=[n])


class RobomimicDataset(TensorDictReplayBuffer):
    """A robomimic-layout HDF5 file as a TorchRL replay buffer on memory-mapped storage.

    The file is converted once (demo by demo, so memory stays bounded) into a memory-mapped
    TensorDict under :func:`dataset_cache_dir`, keyed by the file's path, size, mtime and the
    reading options; later loads map it directly. Images stay uint8 ``[H, W, 3]``.

    Keys follow :class:`~torchrl_uap.envs.RobosuiteEnv`: ``("pixels", camera)``, ``"state"``,
    ``"object"``, ``"sim_state"``, ``"action"``, ``("next", "reward" | "done" | "terminated" |
    "state")`` (and ``("next", "pixels", ...)`` with ``with_next_pixels``), plus ``"episode"``
    (demo index) and ``"step"`` (time index in the demo).

    Args:
        path: the ``.hdf5`` file (ours or a real robomimic one).
        batch_size: samples per :meth:`sample`.
        slice_len: if set, sample windows of this many consecutive steps of one demo
            (:class:`~torchrl.data.SliceSampler` over ``"episode"``) instead of single frames.
        cameras: which cameras to load (``()`` for low-dim only).
        image_size: ``(H, W)`` the caller expects; a file at another size is an error.
        filter_key: only demos listed in ``mask/<filter_key>`` (e.g. ``"train"``).
        with_next_pixels: also store next-step images (doubles image storage).
        cache_dir: where to keep the memory-mapped copy.

    Examples:
        >>> ds = RobomimicDataset("demos/lift.hdf5", batch_size=32)  # doctest: +SKIP
        >>> ds.sample()["pixels", "agentview"].dtype                  # doctest: +SKIP
        torch.uint8
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        batch_size: int | None = None,
        slice_len: int | None = None,
        cameras: Sequence[str] = DEFAULT_CAMERAS,
        image_size: int | Sequence[int] | None = None,
        filter_key: str | None = None,
        with_next_pixels: bool = False,
        cache_dir: str | os.PathLike | None = None,
        sampler=None,
    ):
        self.path = Path(path)
        self.cameras = tuple(cameras)
        if isinstance(image_size, int):
            image_size = (image_size, image_size)
        self.image_size = tuple(image_size) if image_size is not None else None
        self.filter_key = filter_key
        self.with_next_pixels = bool(with_next_pixels)
        f = _open_h5(self.path)
        try:
            self.env_args = json.loads(f["data"].attrs["env_args"]) if "env_args" in f["data"].attrs else {}
            self.demo_names = _demo_names(f, self.path, filter_key)
        finally:
            f.close()
        root = Path(cache_dir) if cache_dir is not None else dataset_cache_dir()
        self.memmap_path = root / self._cache_name()
        storage_td = self._load_or_build()
        if sampler is None:
            sampler = (
                SliceSampler(slice_len=slice_len, traj_key="episode", strict_length=False)
                if slice_len is not None
                else RandomSampler()
            )
        super().__init__(storage=TensorStorage(storage_td), sampler=sampler, batch_size=batch_size)

    def _cache_name(self) -> str:
        st = self.path.stat()
        key = json.dumps(
            [
                str(self.path.resolve()),
                st.st_size,
                st.st_mtime_ns,
                self.cameras,
                self.image_size,
                self.filter_key,
                self.with_next_pixels,
                2,
            ],
        )
        return f"{self.path.stem}-{hashlib.sha1(key.encode()).hexdigest()[:16]}"

    def _load_or_build(self) -> TensorDictBase:
        done_marker = self.memmap_path / "COMPLETE"
        if done_marker.exists():
            return TensorDict.load_memmap(self.memmap_path)
        tmp = self.memmap_path.with_name(self.memmap_path.name + f".tmp{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        f = _open_h5(self.path)
        try:
            lengths = []
            for name in self.demo_names:
                grp = _require(f["data"], name, f"{self.path}:data")
                lengths.append(len(_require(grp, "actions", f"{self.path}:data/{name}")))
            total = int(sum(lengths))
            storage = None
            start = 0
            for idx, (name, n) in enumerate(zip(self.demo_names, lengths)):
                demo = read_demo(
                    f["data"][name],
                    where=f"{self.path}:data/{name}",
                    cameras=self.cameras,
                    image_size=self.image_size,
                    with_next_pixels=self.with_next_pixels,
                )
                demo["episode"] = torch.full((n,), idx, dtype=torch.int64)
                demo["step"] = torch.arange(n, dtype=torch.int64)
                if storage is None:
                    storage = demo[0].expand(total).memmap_like(tmp)  # allocate [total] on disk
                elif set(demo.keys(True, True)) != set(storage.keys(True, True)):
                    raise DatasetFormatError(
                        f"{self.path}:data/{name} has keys {sorted(map(str, demo.keys(True, True)))}, "
                        f"unlike the first demo: every demo must store the same observations."
                    )
                storage[start : start + n] = demo
                start += n
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        finally:
            f.close()
        (tmp / "COMPLETE").write_text(json.dumps({"demos": len(self.demo_names), "frames": total}))
        # a cache, rebuilt from the file if a kill leaves none: no rundirs.replace_dir, whose one ``.new`` two
        # processes building it at once (each its own ``.tmp<pid>``) would contend for
        shutil.rmtree(self.memmap_path, ignore_errors=True)
        os.replace(tmp, self.memmap_path)
        return TensorDict.load_memmap(self.memmap_path)

    @property
    def data(self) -> TensorDictBase:
        """The whole memory-mapped TensorDict ``[num_frames]``."""
        return self._storage._storage

    @property
    def num_episodes(self) -> int:
        return len(self.demo_names)
