"""The main job end to end, through its command line, at test size."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest
import torch
from tensordict import TensorDict

from tests.conftest import REPO, SIZE, compose, tiny_policy_overrides
from torchrl_uap.rundirs import file_digest
from torchrl_uap.training import train_policy
from torchrl_uap.transforms import UAPTransform


def test_train_uap_cli_end_to_end_and_resume(tiny_demos, tmp_path):
    run = tmp_path / "policy"
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1)))
    out = tmp_path / "uap"
    cmd = [
        sys.executable,
        "train_uap.py",
        f"checkpoint={run / 'best'}",
        f"image_size={SIZE}",
        f"attack.dataset={tiny_demos}",
        "attack.epochs=2",
        "attack.select_every=1",
        "attack.select_episodes=1",
        "eval.episodes=2",
        "eval.horizon=5",
        f"out_dir={out}",
        "progress=false",
    ]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "| uap | 16/255 | 2 |" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert [r["attack"] for r in summary["rows"]] == ["clean", "random", "uap"]
    uap = UAPTransform.load(out / "uap.safetensors")
    assert uap.linf() <= 16 / 255 + 1e-6 and uap.linf() > 0
    assert uap.metadata["epoch"] in (1, 2) and set(uap.metadata["val_success"]) == {"1", "2"}
    assert (out / "uap.png").stat().st_size > 1000
    res = TensorDict.load_memmap(out / "results" / "uap_n2_h5")
    assert res["seed"].tolist() == [1_000_000, 1_000_001]  # test seeds, not the validation ones
    assert torch.all(res["eps"] == summary["eps"])
    # a rerun of the same configuration (in this process: the command line ran above) recomputes nothing
    from torchrl_uap.experiments.train_uap import train_uap

    stamp = (out / "results" / "uap_n2_h5" / "COMPLETE").stat().st_mtime_ns
    assert train_uap(compose("train_uap", cmd[2:]))["rows"] == summary["rows"]
    assert (out / "results" / "uap_n2_h5" / "COMPLETE").stat().st_mtime_ns == stamp


def test_a_uap_crafted_on_other_demonstrations_than_its_policys_says_so(tiny_demos, tmp_path, caplog):
    import shutil

    from torchrl_uap.experiments.train_uap import train_uap

    run, other = tmp_path / "policy", tmp_path / "other.hdf5"
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1)))
    shutil.copy(tiny_demos, other)
    with open(other, "ab") as f:  # the same demonstrations collected again with other bytes
        f.write(b"\0")
    common = [f"checkpoint={run / 'best'}", f"image_size={SIZE}", "attack.epochs=1", "attack.select_every=1"]
    common += ["attack.select_episodes=1", "eval.episodes=1", "eval.horizon=2", "progress=false"]
    caplog.set_level("WARNING", logger="torchrl_uap.attacks.crafting")
    train_uap(compose("train_uap", [*common, f"attack.dataset={tiny_demos}", f"out_dir={tmp_path / 'same'}"]))
    assert "other demonstrations than its victim's" not in caplog.text
    train_uap(compose("train_uap", [*common, f"attack.dataset={other}", f"out_dir={tmp_path / 'other'}"]))
    assert f"the policy was trained on {file_digest(tiny_demos)}" in caplog.text
    crafted = UAPTransform.load(tmp_path / "other" / "uap.safetensors")
    assert crafted.metadata["data_digest"] == file_digest(other)


def test_train_uap_closed_loop_source_with_policy_labels(tiny_demos, tmp_path):
    from torchrl_uap.experiments.train_uap import train_uap

    run = tmp_path / "policy"
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1)))
    cfg = compose(
        "train_uap",
        [
            f"checkpoint={run / 'best'}",
            f"image_size={SIZE}",
            "attack.source=closed_loop",
            "attack.labels=policy",
            "attack.epochs=1",
            "attack.closed_loop_episodes=1",
            "attack.select_episodes=1",
            "eval.episodes=1",
            "eval.horizon=4",
            "eval.random=false",
            f"out_dir={tmp_path / 'uap'}",
            "progress=false",
        ],
    )
    summary = train_uap(cfg)
    assert [r["attack"] for r in summary["rows"]] == ["clean", "uap"]
    assert summary["source"] == "closed_loop" and summary["labels"] == "policy"


def _broken_checkpoints(root):
    """The committed checkpoint's config beside a truncated ``model.safetensors``, and beside a pickle of
    that name."""
    import pickle
    import shutil

    committed = REPO / "checkpoints" / "lift_bc_small_cnn_seed0"
    truncated, pickled = root / "truncated", root / "pickled"
    for path in (truncated, pickled):
        shutil.copytree(committed, path)
    data = (committed / "model.safetensors").read_bytes()
    (truncated / "model.safetensors").write_bytes(data[: len(data) // 2])
    (pickled / "model.safetensors").write_bytes(pickle.dumps({"weights": [1.0, 2.0]}))
    return truncated, pickled


def test_bad_input_ends_in_one_line_before_any_work(tmp_path):
    """Each bad option or file gives one ``error:`` line naming the fix, and nothing is crafted or written."""
    truncated, pickled = _broken_checkpoints(tmp_path)
    cases = {
        "attack.eps=2.0": "error: eps must be in (0, 1]",
        "eval.episodes=-1": "error: eval.episodes must be an integer >= 1, got -1",
        "attack.epochs=0": "error: attack.epochs must be an integer >= 1",
        "attack.source=somewhere": "error: attack.source must be one of dataset, closed_loop",
        "eval.random=maybe": "error: eval.random must be true or false",
        f"checkpoint={truncated}": f"error: {truncated / 'model.safetensors'} is not a readable safetensors "
        "file",
        f"checkpoint={pickled}": f"error: {pickled / 'model.safetensors'} is not a readable safetensors file",
    }
    procs = {}
    for i, arg in enumerate(cases):  # two at a time: each spends most of its few seconds importing torch
        procs[arg] = subprocess.Popen(
            [sys.executable, "train_uap.py", arg, f"out_dir={tmp_path / f'out{i}'}"],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        if len(procs) % 2 == 0 or i == len(cases) - 1:
            for proc in procs.values():
                proc.wait(timeout=300)
    for i, (arg, start) in enumerate(cases.items()):
        out, err = procs[arg].communicate()
        assert procs[arg].returncode == 2, (arg, err[-2000:])
        assert err.strip().splitlines() == [err.strip()] and err.startswith(start), (arg, err)
        assert (
            not (tmp_path / f"out{i}" / "snapshots").exists()
            and not (tmp_path / f"out{i}" / "results").exists()
        )


def test_train_policy_checks_its_options_first(tmp_path):
    proc = subprocess.run(
        [sys.executable, "train_policy.py", "steps=0", f"run_dir={tmp_path / 'run'}"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2
    assert (
        proc.stderr.strip()
        == "error: steps must be an integer >= 1 or null, got 0: e.g. steps=1 or steps=null."
    )
    assert not (tmp_path / "run" / "last").exists() and not (tmp_path / "run" / "train_config.json").exists()


@pytest.mark.parametrize("name", ["lstm_gmm", "ibc", "dp", "vqbet"])
def test_every_algorithm_trains_and_is_attacked_by_the_shared_loops(tiny_demos, tmp_path, name):
    from torchrl_uap.experiments.train_uap import train_uap
    from torchrl_uap.policies import load_policy

    run = tmp_path / "policy"
    summary = train_policy(
        compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1, policy=name))
    )
    assert summary["history"][0]["train_loss"] == summary["history"][0]["train_loss"]  # finite, not NaN
    assert load_policy(run / "best").algorithm == name
    cfg = compose(
        "train_uap",
        [
            f"policy={name}",
            f"checkpoint={run / 'best'}",
            f"image_size={SIZE}",
            f"attack.dataset={tiny_demos}",
            "attack.epochs=1",
            "attack.select_episodes=1",
            "eval.episodes=1",
            "eval.horizon=4",
            "eval.random=false",
            f"out_dir={tmp_path / 'uap'}",
            "progress=false",
        ]
        + (["+policy_overrides.ddim_eta=0.0"] if name == "dp" else []),
    )
    result = train_uap(cfg)
    assert result["policy"] == name and [r["attack"] for r in result["rows"]] == ["clean", "uap"]
    if name == "dp":  # inference-time options reach the loaded policy and key the result cells
        assert result["policy_overrides"] == {"ddim_eta": 0.0}
        identity = json.loads((tmp_path / "uap" / "results" / "clean_n1_h4" / "identity.json").read_text())
        assert identity["policy_overrides"] == {"ddim_eta": 0.0}
    assert 0 < UAPTransform.load(tmp_path / "uap" / "uap.safetensors").linf() <= 16 / 255 + 1e-6


class _Killed(Exception):
    """Stands for the machine stopping (SIGKILL) in the middle of an attack epoch."""


def test_a_killed_crafting_resumes_after_its_last_epoch_and_ends_where_a_whole_run_does(
    tiny_demos, tmp_path, monkeypatch
):
    import torchrl_uap.attacks.algorithm1 as algorithm1
    from torchrl_uap.attacks.crafting import craft_selected_uap
    from torchrl_uap.envs import RobosuiteEnv
    from torchrl_uap.policies import load_policy

    run = tmp_path / "policy"  # DP: a stochastic loss (global generator) and stochastic labels (the policy's)
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1, policy="dp")))
    attack = compose(
        "train_uap",
        [
            f"attack.dataset={tiny_demos}",
            "attack.epochs=3",
            "attack.select_every=2",
            "attack.select_episodes=1",
            "attack.labels=policy",
            "attack.batch_size=16",
        ],
    ).attack
    env = RobosuiteEnv("lift", image_size=SIZE, cameras=("agentview", "robot0_eye_in_hand"), horizon=4)
    calls, real = [0], algorithm1.accumulate_gradient

    def counted(*args, **kwargs):
        calls[0] += 1
        return real(*args, **kwargs)

    def craft(out):
        torch.manual_seed(0)  # as the study does before crafting
        calls[0] = 0
        return craft_selected_uap(
            load_policy(run / "best"), env, attack, out, task="lift", seed=0, checkpoint=run / "best"
        )[0]

    monkeypatch.setattr(algorithm1, "accumulate_gradient", counted)
    whole = craft(tmp_path / "whole")
    batches = whole.metadata["history"][0]["batches"]
    assert calls[0] == 3 * batches

    def killed_in_epoch_3(*args, **kwargs):
        if calls[0] == 2 * batches:  # the first batch of epoch 3
            raise _Killed
        return counted(*args, **kwargs)

    monkeypatch.setattr(algorithm1, "accumulate_gradient", killed_in_epoch_3)
    with pytest.raises(_Killed):
        craft(tmp_path / "resumed")
    out = tmp_path / "resumed"
    state = UAPTransform.load(out / "craft_state.safetensors").metadata
    assert state["epoch"] == 2 and state["data_digest"] == file_digest(tiny_demos)  # what δ was crafted on
    assert not (out / "uap.safetensors").exists()
    monkeypatch.setattr(algorithm1, "accumulate_gradient", counted)
    resumed = craft(out)
    assert calls[0] == batches  # only epoch 3 was run again
    assert all(torch.equal(d, resumed.delta[k]) for k, d in whole.delta.items())  # bit for bit
    for key in ("history", "val_success", "epoch", "data_digest", "weights"):
        assert resumed.metadata[key] == whole.metadata[key], key
    assert resumed.metadata["weights"] == file_digest(run / "best" / "model.safetensors")  # crafted on these
    assert not (out / "craft_state.safetensors").exists() and (out / "uap.png").exists()
    env.close()


def test_a_weak_uap_is_crafted_again_with_more_epochs_and_the_stronger_kept(tiny_demos, tmp_path):
    from torchrl_uap.attacks.crafting import craft_selected_uap
    from torchrl_uap.envs import RobosuiteEnv
    from torchrl_uap.policies import load_policy

    run = tmp_path / "policy"
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1)))
    env = RobosuiteEnv("lift", image_size=SIZE, cameras=("agentview", "robot0_eye_in_hand"), horizon=4)

    def craft(out, min_rise):
        attack = compose(
            "train_uap",
            [
                f"attack.dataset={tiny_demos}",
                "attack.epochs=1",
                "attack.select_episodes=2",
                f"attack.strengthen={{min_rise:{min_rise},factor:2}}",
            ],
        ).attack
        return craft_selected_uap(
            load_policy(run / "best"), env, attack, out, task="lift", seed=0, checkpoint=run / "best"
        )[0]

    weak = craft(tmp_path / "weak", 100.0)  # every rise is below 10000%: always crafted again
    info = weak.metadata["strengthened"]
    assert set(info["tries"]) == {"first", "stronger"} and info["tries"]["stronger"]["epochs"] == 2
    # kept by a head-to-head on validation seeds neither try was selected on, not by each try's own minimum
    from torchrl_uap.collectors import validation_seeds

    scores = {k: v["head_to_head"] for k, v in info["tries"].items()}
    assert info["kept"] == min(scores, key=lambda k: (scores[k], k != "first"))
    assert all("val_success" in v for v in info["tries"].values())
    stored = json.loads((tmp_path / "weak" / "stronger" / "head_to_head.json").read_text())
    assert stored["seeds"] == validation_seeds(4, offset=1000) and stored["success"] == scores["stronger"]
    from torchrl_uap.attacks.crafting import crafting_seconds

    h2h = [v["head_to_head_seconds"] for v in info["tries"].values()]
    assert all(t > 0 for t in h2h) and stored["seconds"] == info["tries"]["stronger"]["head_to_head_seconds"]
    assert crafting_seconds(weak.metadata) == pytest.approx(
        sum(v["seconds"] for v in info["tries"].values()) + sum(h2h)
    )
    kept = UAPTransform.load(tmp_path / "weak" / info["kept"] / "uap.safetensors")
    assert all(torch.equal(weak.delta[k], d) for k, d in kept.delta.items())
    assert (tmp_path / "weak" / "uap.png").exists()
    strong = craft(tmp_path / "strong", -100.0)  # no rise is below -10000%: the first try is kept
    assert set(strong.metadata["strengthened"]["tries"]) == {"first"}
    assert not (tmp_path / "strong" / "stronger").exists()
    env.close()


def test_a_state_that_is_not_this_attacks_is_ignored_with_a_note(tmp_path, caplog):
    from tests.conftest import tiny_policy
    from torchrl_uap.attacks.crafting import _random_state, _resume_crafting

    key = ("pixels", "agentview")
    uap = UAPTransform([key], eps=8 / 255, image_shape=(3, SIZE, SIZE))
    (tmp_path / "craft_state.safetensors").write_bytes(b"truncated")
    assert _resume_crafting(tmp_path, uap, tiny_policy(), epochs=3) == (0, [], 0.0)
    UAPTransform([key], eps=16 / 255, image_shape=(3, SIZE, SIZE)).save(
        tmp_path / "craft_state.safetensors", epoch=2
    )
    assert _resume_crafting(tmp_path, uap, tiny_policy(), epochs=3) == (0, [], 0.0)  # another ε
    # crafted on other attack data (demonstrations collected again, on another CPU): resuming would mix two
    # datasets
    data = {"data": "demos.hdf5", "data_digest": "0123456789abcdef"}

    def state(**crafted_on):  # a state of epoch 2, crafted on fedcba… (and what else is given)
        UAPTransform([key], eps=8 / 255, image_shape=(3, SIZE, SIZE)).save(
            tmp_path / "craft_state.safetensors",
            epoch=2,
            history=[],
            random_state=_random_state(tiny_policy()),
            craft_seconds=1.0,
            data="demos.hdf5",
            data_digest="fedcba9876543210",
            **crafted_on,
        )

    state()
    assert _resume_crafting(tmp_path, uap, tiny_policy(), epochs=3, data=data) == (0, [], 0.0)
    out = caplog.text  # warnings of torchrl_uap.attacks.crafting's logger
    assert out.count("crafting from δ = 0") == 3
    assert "the digest fedcba9876543210, demos.hdf5 has 0123456789abcdef" in out
    moved = {**data, "data_digest": "fedcba9876543210"}
    # crafted on another policy's weights (a checkpoint trained on since): not this policy's attack
    state(weights="a" * 16)
    assert _resume_crafting(tmp_path, uap, tiny_policy(), epochs=3, data={**moved, "weights": "b" * 16}) == (
        0,
        [],
        0.0,
    )
    assert "crafted on weights aaaaaaaaaaaaaaaa, the policy has bbbbbbbbbbbbbbbb" in caplog.text
    assert (
        _resume_crafting(tmp_path, uap, tiny_policy(), epochs=3, data={**moved, "weights": "a" * 16})[0] == 2
    )
    assert uap.linf() == 0


def test_a_uap_crafted_on_other_weights_is_refused_not_measured_as_this_policys(tmp_path):
    from torchrl_uap.attacks.crafting import _reuse
    from torchrl_uap.errors import ConfigError

    key = ("pixels", "agentview")
    file = UAPTransform([key], eps=8 / 255, image_shape=(3, SIZE, SIZE)).save(
        tmp_path / "uap" / "uap.safetensors", weights="a" * 16
    )
    assert _reuse(file, "a" * 16).metadata["weights"] == "a" * 16
    with pytest.raises(
        ConfigError, match=f"crafted on weights {'a' * 16}, the policy given has {'b' * 16}: move"
    ):
        _reuse(file, "b" * 16)
    older = UAPTransform([key], eps=8 / 255, image_shape=(3, SIZE, SIZE)).save(tmp_path / "old.safetensors")
    assert (
        "weights" not in _reuse(older, "b" * 16).metadata
    )  # saved before weights were recorded: taken as is


USER_MODULE = '''
"""A policy defined outside torchrl_uap: a plain TorchRL actor and TorchRL's own BCLoss."""
import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.objectives import BCLoss

from torchrl_uap.attacks import AttackTarget

CAMERAS = [("pixels", "agentview"), ("pixels", "robot0_eye_in_hand")]


def make_target(size: int = 32, action_dim: int = 7, loss: str = "bc"):
    torch.manual_seed(0)
    side = (size - 8) // 4 + 1
    net = torch.nn.Sequential(torch.nn.Conv2d(6, 4, 8, 4), torch.nn.Flatten(-3),
                              torch.nn.Linear(4 * side * side, action_dim))
    both = TensorDictModule(lambda a, b: torch.cat([a, b], -3), in_keys=CAMERAS, out_keys=["both"])
    actor = TensorDictSequential(both, TensorDictModule(net, in_keys=["both"], out_keys=["action"]))
    if loss == "bc":
        return AttackTarget(actor, BCLoss(actor, loss_function="l2"), name="my_policy")
    return AttackTarget(actor, lambda td: td.select(), name="my_policy")  # a "loss" with no loss_* entry


def not_a_target():
    return torch.nn.Linear(2, 2)
'''


def test_train_uap_attacks_a_policy_defined_outside_the_package_from_the_command_line(tiny_demos, tmp_path):
    import os

    (tmp_path / "my_policies.py").write_text(USER_MODULE)
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    out = tmp_path / "uap"
    cmd = [
        sys.executable,
        "train_uap.py",
        "target={_target_:my_policies.make_target,size:32}",
        f"image_size={SIZE}",
        f"attack.dataset={tiny_demos}",
        "attack.epochs=1",
        "attack.select_episodes=1",
        "eval.episodes=1",
        "eval.horizon=4",
        f"out_dir={out}",
        "progress=false",
    ]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "| uap | 16/255 | 1 |" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert (
        summary["policy"] == "my_policy"
        and summary["checkpoint"] is None
        and len(summary["policy_digest"]) == 16
    )
    assert [r["attack"] for r in summary["rows"]] == ["clean", "random", "uap"]
    # a factory that returns something else, and one that is not importable: one line each, before any work
    for target, says in (
        ("{_target_:my_policies.not_a_target}", "returned a Linear, not an AttackTarget"),
        ("{_target_:nowhere.make}", "is its module on PYTHONPATH?"),
    ):
        bad = subprocess.run(
            [*cmd[:2], f"target={target}", *cmd[3:]],
            cwd=REPO,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert bad.returncode == 2 and says in bad.stderr and len(bad.stderr.strip().splitlines()) == 1, (
            bad.stderr
        )


def test_a_policy_that_cannot_be_attacked_is_refused_in_one_line_before_any_work(tmp_path, monkeypatch):
    import importlib

    from torchrl_uap.attacks import AttackTarget, attack_policy
    from torchrl_uap.errors import ConfigError

    (tmp_path / "my_policies.py").write_text(USER_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    mine = importlib.import_module("my_policies")
    good = mine.make_target()
    missing = AttackTarget(good.policy, good.loss, image_keys=[("pixels", "frontview")])
    opts = [f"image_size={SIZE}", "eval.horizon=4", "eval.episodes=1", "attack.epochs=1"]
    for target, says in (
        (mine.make_target(action_dim=3), "the policy's action has shape (3,); the env takes 7"),
        (mine.make_target(loss="none"), "not a TensorDict with 'loss_*' entries"),
        (missing, "which the env does not give"),
    ):
        with pytest.raises(ConfigError, match=re.escape(says)):
            attack_policy(target, "lift", tmp_path / "out", opts)
        assert not (tmp_path / "out" / "uap.safetensors").exists()
    with pytest.raises(ConfigError, match="no 'pixels', <camera>|reads no"):
        AttackTarget(torch.nn.Linear(2, 2))


def test_checkpoints_are_looked_up_under_the_policies_option(tmp_path, monkeypatch):
    from torchrl_uap.errors import ConfigError
    from torchrl_uap.experiments.train_uap import resolve_checkpoint

    monkeypatch.chdir(tmp_path)
    assert resolve_checkpoint(compose("train_uap", [])).name == "lift_bc_small_cnn_seed0"  # the committed one
    with pytest.raises(ConfigError, match=r"run_dir=runs/policies/cpu_v2/lift_bc_small_cnn_seed0"):
        resolve_checkpoint(compose("train_uap", ["policies=runs/policies/cpu_v2"]))  # never the committed one
    run = tmp_path / "runs" / "policies" / "cpu_v2" / "lift_bc_small_cnn_seed0" / "best"
    run.mkdir(parents=True)
    (run / "config.json").write_text("{}")
    assert resolve_checkpoint(compose("ladder", ["policies=runs/policies/cpu_v2"])) == run.relative_to(
        tmp_path
    )
    assert resolve_checkpoint(compose("defences", ["policies=runs/policies/cpu_v2"])) == run.relative_to(
        tmp_path
    )
