from __future__ import annotations

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest
import torch

from tests.conftest import SIZE
from torchrl_uap.data import RobomimicDataset, RobomimicWriter, episode_to_robomimic
from torchrl_uap.errors import DatasetFormatError


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    """Two demos written by the real collection command (Collector + expert + writer)."""
    from torchrl_uap.collect_demos import collect_demos

    out = tmp_path_factory.mktemp("demos") / "lift.hdf5"
    summary = collect_demos(
        "lift", 2, out, image_size=SIZE, horizon=120, seed=3, valid_fraction=0.5, progress=False
    )
    return out, summary


def _write(path, episodes, env_args=None):
    with RobomimicWriter(path, env_args or {"env_name": "Lift", "type": 1, "env_kwargs": {}}) as w:
        for ep in episodes:
            w.add_demo(episode_to_robomimic(ep), model_file="<mujoco/>")


def test_collecting_again_with_the_same_seed_writes_the_same_bytes(collected, tmp_path):
    """Demonstrations are a function of their command: a lost data/ directory comes back as it was."""
    import hashlib

    from torchrl_uap.collect_demos import collect_demos

    path, _ = collected
    again = tmp_path / "again.hdf5"
    collect_demos("lift", 2, again, image_size=SIZE, horizon=120, seed=3, valid_fraction=0.5, progress=False)
    assert hashlib.sha256(again.read_bytes()).digest() == hashlib.sha256(path.read_bytes()).digest()


def test_collection_writes_robomimic_layout(collected):
    path, summary = collected
    assert summary["demos"] == 2 and path.exists()
    assert not path.with_name(path.name + ".partial").exists()
    assert json.loads(path.with_suffix(".hdf5.json").read_text())["demos"] == 2
    with h5py.File(path) as f:
        data = f["data"]
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["env_name"] == "Lift" and env_args["type"] == 1
        assert env_args["env_kwargs"]["camera_names"] == ["agentview", "robot0_eye_in_hand"]
        total = 0
        for name in ("demo_0", "demo_1"):
            demo = data[name]
            n = int(demo.attrs["num_samples"])
            total += n
            assert "<mujoco" in demo.attrs["model_file"]
            assert demo["actions"].shape == (n, 7)
            assert demo["rewards"].shape == (n,) and demo["dones"].shape == (n,)
            assert demo["dones"][-1] == 1 and demo["rewards"][-1] == 1.0
            assert demo["states"].shape[0] == n
            for group in ("obs", "next_obs"):
                obs = demo[group]
                for cam in ("agentview_image", "robot0_eye_in_hand_image"):
                    assert obs[cam].dtype == np.uint8 and obs[cam].shape == (n, SIZE, SIZE, 3)
                    assert obs[cam].compression == "gzip" and obs[cam].chunks is not None
                assert obs["robot0_eef_pos"].shape == (n, 3)
                assert obs["robot0_eef_quat"].shape == (n, 4)
                assert obs["robot0_gripper_qpos"].shape == (n, 2)
                assert obs["object"].shape == (n, 10)
        assert int(data.attrs["total"]) == total
        assert [x.decode() for x in f["mask/train"][()]] == ["demo_0"]
        assert [x.decode() for x in f["mask/valid"][()]] == ["demo_1"]


def test_write_read_round_trip_is_exact(lift_episode, tmp_path):
    short = lift_episode[:7]
    path = tmp_path / "rt.hdf5"
    _write(path, [lift_episode, short])
    ds = RobomimicDataset(path, with_next_pixels=True, cache_dir=tmp_path / "cache")
    data = ds.data
    n = lift_episode.shape[0]
    assert data.shape == (n + 7,) and ds.num_episodes == 2
    assert data["pixels", "agentview"].dtype == torch.uint8
    for ep, part in ((lift_episode, data[:n]), (short, data[n:])):
        for key in [
            ("pixels", "agentview"),
            ("pixels", "robot0_eye_in_hand"),
            "state",
            "object",
            "action",
            "sim_state",
            ("next", "state"),
            ("next", "pixels", "agentview"),
            ("next", "reward"),
        ]:
            assert torch.equal(part[key], ep[key].to(part[key].dtype)), key
    assert torch.equal(data["next", "done"][:n], lift_episode["next", "done"])
    assert data["next", "done"][-1] and not data["next", "done"][n:-1].any()  # a cut demo still ends
    assert torch.equal(data["episode"], torch.tensor([0] * n + [1] * 7))
    assert torch.equal(data["step"][n:], torch.arange(7))


def test_replay_of_stored_states_reproduces_success(collected):
    from torchrl_uap.envs import RobosuiteEnv

    path, _ = collected
    env = RobosuiteEnv("lift", cameras=(), horizon=500)
    with h5py.File(path) as f:
        demo = f["data/demo_0"]
        states, actions = demo["states"][()], demo["actions"][()]
    td = env.reset_to_state(states[0])
    np.testing.assert_allclose(td["sim_state"].numpy()[1:], states[0][1:])
    for a in actions:
        td["action"] = torch.as_tensor(a, dtype=torch.float32)
        td = env.step(td)["next"]
    assert td["success"].item()
    env.close()


@pytest.mark.parametrize("task", ["can", "square"])
def test_replay_reproduces_success_on_harder_tasks(task, tmp_path):
    """A demo of each task, collected without cameras (replay needs only states and actions)."""
    from torchrl_uap.collect_demos import collect_demos
    from torchrl_uap.envs import RobosuiteEnv

    path = tmp_path / f"{task}.hdf5"
    collect_demos(task, 1, path, cameras=(), seed=4, valid_fraction=0.0, progress=False)
    with h5py.File(path) as f:
        demo = f["data/demo_0"]
        states, actions = demo["states"][()], demo["actions"][()]
        assert "agentview_image" not in demo["obs"]
    env = RobosuiteEnv(task, cameras=(), horizon=1000)
    td = env.reset_to_state(states[0])
    for a in actions:
        td["action"] = torch.as_tensor(a, dtype=torch.float32)
        td = env.step(td)["next"]
    assert td["success"].item()
    env.close()


def test_sampling_frames_and_slices(collected, tmp_path):
    path, _ = collected
    frames = RobomimicDataset(path, batch_size=16, cache_dir=tmp_path)
    batch = frames.sample()
    assert batch["pixels", "agentview"].shape == (16, SIZE, SIZE, 3)
    slices = RobomimicDataset(path, batch_size=20, slice_len=10, cache_dir=tmp_path)
    batch = slices.sample().view(-1, 10)
    assert (batch["episode"] == batch["episode"][:, :1]).all()  # a window never crosses demos
    assert (batch["step"].diff(dim=1) == 1).all()


def test_memmap_cache_is_reused_and_invalidated(collected, tmp_path):
    path, _ = collected
    first = RobomimicDataset(path, cache_dir=tmp_path)
    marker = first.memmap_path / "COMPLETE"
    stamp = marker.stat().st_mtime_ns
    again = RobomimicDataset(path, cache_dir=tmp_path)
    assert again.memmap_path == first.memmap_path and marker.stat().st_mtime_ns == stamp
    train = RobomimicDataset(path, cache_dir=tmp_path, filter_key="train")
    assert train.num_episodes == 1 and train.memmap_path != first.memmap_path


def test_interrupted_collection_leaves_no_complete_file(lift_episode, tmp_path):
    path = tmp_path / "killed.hdf5"
    partial = path.with_name(path.name + ".partial")
    with pytest.raises(KeyboardInterrupt):
        with RobomimicWriter(path, {"env_name": "Lift"}) as w:
            w.add_demo(episode_to_robomimic(lift_episode))
            raise KeyboardInterrupt
    assert not path.exists() and partial.exists()
    with pytest.raises(DatasetFormatError):
        RobomimicDataset(path)  # the final name is absent: nothing looks complete
    with h5py.File(partial, "a") as f:  # a demo cut off mid-write has no 'complete' flag
        f["data"].create_group("demo_1").create_dataset("actions", data=np.zeros((3, 7)))
    with RobomimicWriter(path, {"env_name": "Lift"}, resume=True) as w:
        assert w.num_demos == 1
        w.add_demo(episode_to_robomimic(lift_episode[:5]))
    assert path.exists() and not partial.exists()
    with h5py.File(path) as f:
        assert sorted(f["data"].keys()) == ["demo_0", "demo_1"]
        assert f["data/demo_1/actions"].shape == (5, 7)


def _foreign_file(path, *, size=(20, 24), n=6):
    """A file shaped like a real robomimic one we did not write: one camera, no next_obs, no states."""
    with h5py.File(path, "w") as f:
        demo = f.create_group("data/demo_0")
        demo.attrs["num_samples"] = n
        demo.create_dataset("actions", data=np.random.rand(n, 7))
        obs = demo.create_group("obs")
        obs.create_dataset("agentview_image", data=np.random.randint(0, 255, (n, *size, 3), dtype=np.uint8))
        obs.create_dataset("robot0_eef_pos", data=np.random.rand(n, 3))
        obs.create_dataset("robot0_eef_quat", data=np.tile([0.0, 1.0, 0.0, 0.0], (n, 1)))
        obs.create_dataset("robot0_gripper_qpos", data=np.random.rand(n, 2))
        f["data"].attrs["total"] = n
        f["data"].attrs["env_args"] = json.dumps({"env_name": "Lift", "type": 1, "env_kwargs": {}})


def test_reads_foreign_layouts(tmp_path):
    path = tmp_path / "foreign.hdf5"
    _foreign_file(path)
    ds = RobomimicDataset(path, cameras=("agentview",), cache_dir=tmp_path / "c")
    data = ds.data
    assert data["pixels", "agentview"].shape == (6, 20, 24, 3)
    assert torch.equal(data["next", "state"][:-1], data["state"][1:])  # next built from obs
    assert "object" not in data.keys()
    with pytest.raises(DatasetFormatError, match="robot0_eye_in_hand_image"):
        RobomimicDataset(path, cache_dir=tmp_path / "c2")  # default asks for the wrist camera too


def _one_line(excinfo):
    assert "\n" not in str(excinfo.value)
    return str(excinfo.value)


def test_reader_errors_are_clear(tmp_path):
    not_h5 = tmp_path / "notes.hdf5"
    not_h5.write_text("hello")
    with pytest.raises(DatasetFormatError, match="not an HDF5 file") as e:
        RobomimicDataset(not_h5)
    _one_line(e)
    with pytest.raises(DatasetFormatError, match="does not exist") as e:
        RobomimicDataset(tmp_path / "missing.hdf5")
    _one_line(e)
    with pytest.raises(DatasetFormatError, match=r"collect_demos task=can n=200 image_size=84 out=") as e:
        RobomimicDataset(tmp_path / "can_84px.hdf5")  # collect_demos' own name: the command that writes it
    _one_line(e)
    no_data = tmp_path / "nodata.hdf5"
    with h5py.File(no_data, "w") as f:
        f.create_group("stuff")
    with pytest.raises(DatasetFormatError, match="no 'data' group") as e:
        RobomimicDataset(no_data)
    _one_line(e)
    path = tmp_path / "f.hdf5"
    _foreign_file(path)
    with pytest.raises(DatasetFormatError, match="20x24 but 84x84 was requested") as e:
        RobomimicDataset(path, cameras=("agentview",), image_size=84, cache_dir=tmp_path / "c")
    _one_line(e)
    with pytest.raises(DatasetFormatError, match="no filter key mask/train") as e:
        RobomimicDataset(path, cameras=("agentview",), filter_key="train", cache_dir=tmp_path / "c")
    _one_line(e)
    with h5py.File(path, "a") as f:
        del f["data/demo_0/obs/robot0_eef_pos"]
    with pytest.raises(DatasetFormatError, match="missing 'robot0_eef_pos'") as e:
        RobomimicDataset(path, cameras=("agentview",), cache_dir=tmp_path / "c")
    _one_line(e)
    with h5py.File(path, "a") as f:
        f["data/demo_0/obs/robot0_eef_pos"] = np.zeros((6, 3))
        del f["data/demo_0/obs/agentview_image"]
        f["data/demo_0/obs/agentview_image"] = np.zeros((6, 20, 24), dtype=np.float32)
    with pytest.raises(DatasetFormatError, match=r"must be uint8 \[T, H, W, 3\]") as e:
        RobomimicDataset(path, cameras=("agentview",), cache_dir=tmp_path / "c")
    _one_line(e)
    assert not list((tmp_path / "c").glob("*.tmp*"))  # failed conversions leave nothing behind


def test_cli_bad_task_is_one_line(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "torchrl_uap.collect_demos",
            "task=stack",
            "n=1",
            f"out={tmp_path / 'x.hdf5'}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("error: unknown task 'stack'")
    assert "Traceback" not in proc.stderr
