from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase

from tests.conftest import SIZE, tiny_policy
from torchrl_uap.collectors import evaluate_policy, summarize, test_seeds, validation_seeds
from torchrl_uap.envs import RobosuiteEnv
from torchrl_uap.transforms import UAPTransform


def test_seed_splits_are_disjoint():
    assert not set(test_seeds(5000)) & set(validation_seeds(5000))
    assert test_seeds(3) == test_seeds(3)
    for n, offset in ((1_000_001, 0), (2, 999_999), (1, -1)):  # past a split's span it would meet the next
        with pytest.raises(ValueError, match="at most 1000000 seeds per split"):
            test_seeds(n, offset)


class CountingPolicy(TensorDictModuleBase):
    """Wraps a policy and counts its calls (one per control step is the contract)."""

    def __init__(self, policy):
        super().__init__()
        self.policy, self.calls = policy, 0
        self.in_keys, self.out_keys = policy.in_keys, policy.out_keys

    def forward(self, td):
        self.calls += 1
        return self.policy(td)


class CountingEnv(RobosuiteEnv):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.steps = 0

    def _step(self, td):
        self.steps += 1
        return super()._step(td)


def test_results_format_and_one_call_per_step(tmp_path):
    env = CountingEnv("lift", image_size=SIZE, horizon=6)
    policy = CountingPolicy(tiny_policy())
    uap = UAPTransform(eps=4 / 255)
    res = evaluate_policy(
        env, policy, [11, 12, 13], perturbation=uap, attack="uap", eps=4 / 255, out=tmp_path / "r"
    )
    assert res["seed"].tolist() == [11, 12, 13]
    assert res["length"].tolist() == [6, 6, 6]
    # exactly one policy call per control step the collector ran (it may run a few steps past the
    # last requested episode, which are discarded), and no extra call on a dummy input
    assert policy.calls == env.steps >= int(res["length"].sum())
    back = TensorDict.load_memmap(tmp_path / "r")
    assert back.get_non_tensor("attack") == "uap" and torch.equal(back["seed"], res["seed"])
    from torchrl_uap.provenance import machine_description

    assert (
        back.get_non_tensor("machine") == machine_description() and " cores, torch " in machine_description()
    )
    s = summarize(back)
    assert s["episodes"] == 3 and s["success"] == 0.0 and abs(s["eps"] - 4 / 255) < 1e-9
    # the caller's transform was cloned, not attached: it can still be used elsewhere
    assert uap.parent is None
    env.close()


class FailOnSeed(TensorDictModuleBase):
    """A policy whose ``step``-th call in the episode of ``seed`` raises, as a MuJoCo instability would."""

    def __init__(self, policy, seed, step=2):
        super().__init__()
        self.policy, self.seed, self.step, self.t = policy, seed, step, 0
        self.in_keys, self.out_keys = policy.in_keys, policy.out_keys

    def forward(self, td):
        self.t = 0 if bool(td["is_init"].reshape(-1)[0]) else self.t + 1
        if int(td["episode_seed"].reshape(-1)[0]) == self.seed and self.t == self.step:
            raise FloatingPointError("simulated instability")
        return self.policy(td)


def test_an_exception_fails_only_its_episode_and_is_recorded(tmp_path):
    env = RobosuiteEnv("lift", image_size=SIZE, horizon=5)
    res = evaluate_policy(
        env, FailOnSeed(tiny_policy(), seed=22), [21, 22, 23], out=tmp_path / "r", keep_frames=2
    )
    assert res["seed"].tolist() == [21, 22, 23]
    assert res["failed"].tolist() == [False, True, False]
    assert res["length"].tolist() == [5, 0, 5] and not bool(res["success"][1])
    back = TensorDict.load_memmap(tmp_path / "r")
    assert back.get_non_tensor("errors") == {"22": "FloatingPointError: simulated instability"}
    assert summarize(back)["failed"] == 1
    # the first two episodes' images were kept (the failed one has none): uint8 HWC per camera
    from torchrl_uap.collectors import load_frames

    frames = load_frames(tmp_path / "r")
    assert list(frames) == [21]
    cam = frames[21]["pixels", "agentview"]
    assert cam.dtype == torch.uint8 and tuple(cam.shape) == (5, SIZE, SIZE, 3)
    import pytest

    with pytest.raises(RuntimeError, match="every episode failed"):
        evaluate_policy(env, FailOnSeed(tiny_policy(), seed=22, step=0), [22])
    env.close()


class KilledAtSeed(TensorDictModuleBase):
    """A policy whose process is killed (``KeyboardInterrupt``: no episode catches it) in ``seed``'s
    episode."""

    def __init__(self, policy, seed):
        super().__init__()
        self.policy, self.seed = policy, seed
        self.in_keys, self.out_keys = policy.in_keys, policy.out_keys

    def forward(self, td):
        if int(td["episode_seed"].reshape(-1)[0]) == self.seed:
            raise KeyboardInterrupt
        return self.policy(td)


def test_a_killed_evaluation_runs_only_the_episodes_it_lacks_and_gives_the_uninterrupted_results(tmp_path):
    from torchrl_uap.collectors import load_frames
    from torchrl_uap.transforms import RandomPerturbation

    env = CountingEnv("lift", image_size=SIZE, horizon=4)
    policy, noise, seeds = tiny_policy(), RandomPerturbation(eps=8 / 255), [31, 32, 33]
    whole = evaluate_policy(env, policy, seeds, perturbation=noise, out=tmp_path / "whole", keep_frames=2)
    out = tmp_path / "cell"
    with pytest.raises(KeyboardInterrupt):
        evaluate_policy(
            env, KilledAtSeed(policy, 33), seeds, perturbation=noise, out=out, keep_frames=2, resume=True
        )
    assert sorted(p.name for p in (out / "episodes").glob("*.json")) == ["0.json", "1.json"]
    counting, env.steps = CountingPolicy(policy), 0
    res = evaluate_policy(env, counting, seeds, perturbation=noise, out=out, keep_frames=2, resume=True)
    assert counting.calls == env.steps < 2 * 4  # only seed 33's episode ran again
    for key in ("seed", "success", "length", "return", "failed"):
        assert torch.equal(res[key], whole[key]), key
    kept, again = load_frames(tmp_path / "whole"), load_frames(out)  # the first two episodes' images, kept
    assert list(again) == [31, 32] and all(
        torch.equal(kept[s]["pixels", "agentview"], again[s]["pixels", "agentview"]) for s in again
    )
    assert not (out / "episodes").exists()  # the journal goes once the results are written
    with pytest.raises(ValueError, match="needs out="):
        evaluate_policy(env, policy, seeds, resume=True)
    env.close()


def test_a_resumed_evaluation_runs_a_failed_episode_again_and_never_takes_all_failed_for_a_result(tmp_path):
    env = RobosuiteEnv("lift", image_size=SIZE, horizon=3)
    for _ in range(2):  # the rerun fails as the first did: nothing of the first is taken for a result
        with pytest.raises(RuntimeError, match="every episode failed"):
            evaluate_policy(
                env, FailOnSeed(tiny_policy(), seed=22, step=0), [22], out=tmp_path / "r", resume=True
            )
    assert not list((tmp_path / "r" / "episodes").glob("*.json"))
    policy = tiny_policy()
    with pytest.raises(KeyboardInterrupt):  # 21 finished, 22 failed, then a kill in 23
        evaluate_policy(
            env, KilledAtSeed(FailOnSeed(policy, seed=22), 23), [21, 22, 23], out=tmp_path / "s", resume=True
        )
    assert sorted(p.name for p in (tmp_path / "s" / "episodes").glob("*.json")) == ["0.json"]
    res = evaluate_policy(
        env, policy, [21, 22, 23], out=tmp_path / "s", resume=True
    )  # 22 works now: run again
    assert res["failed"].tolist() == [False, False, False] and res["length"].tolist() == [3, 3, 3]
    env.close()
