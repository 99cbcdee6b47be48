from __future__ import annotations

import json

import pytest

from tests.conftest import compose, tiny_policy_overrides
from torchrl_uap.errors import ConfigError
from torchrl_uap.policies import load_policy
from torchrl_uap.training import train_policy


def test_trains_checkpoints_and_resumes_after_a_kill(tiny_demos, tmp_path, caplog):
    caplog.set_level("INFO", logger="torchrl_uap.training")
    run = tmp_path / "run"
    first = train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1)))
    assert [h["epoch"] for h in first["history"]] == [1]
    for sub in ("best", "final", "last"):
        assert (run / sub).is_dir()
    assert (run / "logs" / "scalars" / "train_loss.csv").exists()  # torchrl CSV logger
    # "killed" after epoch 1: the rerun with more epochs continues from there, not from scratch
    second = train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=2)))
    assert "resuming" in caplog.text
    assert [h["epoch"] for h in second["history"]] == [1, 2]
    assert second["history"][0] == first["history"][0]
    policy = load_policy(run / "best")
    meta = policy.checkpoint_meta
    assert meta["epoch"] in (1, 2) and meta["val_seeds"][0] >= 2_000_000  # selected on validation seeds
    assert json.loads((run / "summary.json").read_text())["epochs"] == 2


def test_a_budget_in_gradient_steps_cuts_the_last_epoch_and_validates_by_steps(tiny_demos, tmp_path):
    run = tmp_path / "run"
    per_epoch = train_policy(
        compose("train_policy", tiny_policy_overrides(tiny_demos, tmp_path / "probe", epochs=1))
    )
    n = per_epoch["steps_per_epoch"]
    overrides = tiny_policy_overrides(tiny_demos, run, epochs=1) + [
        f"steps={2 * n + 1}",
        f"eval.every_steps={n + 1}",
    ]
    summary = train_policy(compose("train_policy", overrides))
    history = summary["history"]
    assert summary["steps"] == 2 * n + 1 and summary["epochs"] == 3  # epochs=1 is overridden by the budget
    assert [h["step"] for h in history] == [n, 2 * n, 2 * n + 1]
    # validation after the epoch that crosses step n + 1 (the second) and after the last, not after the first
    assert ["val_success" in h for h in history] == [False, True, True]
    assert load_policy(run / "best").checkpoint_meta["step"] in (2 * n, 2 * n + 1)
    # the budget raised after a partial last epoch: the run goes on from step 2n + 1, full passes then the
    # rest
    more = train_policy(
        compose("train_policy", [*overrides[:-2], f"steps={4 * n}", f"eval.every_steps={n + 1}"])
    )
    assert [h["step"] for h in more["history"]] == [n, 2 * n, 2 * n + 1, 3 * n + 1, 4 * n]
    assert more["steps"] == 4 * n and more["epochs"] == 5
    # and cut below what was done: nothing more is trained, the summary says where the run stands
    cut = train_policy(compose("train_policy", [*overrides[:-2], f"steps={n}", f"eval.every_steps={n + 1}"]))
    assert len(cut["history"]) == 5 and cut["steps"] == 4 * n


def test_resume_refuses_a_different_configuration(tiny_demos, tmp_path):
    run = tmp_path / "run"
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1)))
    overrides = tiny_policy_overrides(tiny_demos, run, epochs=2) + ["lr=0.1"]
    with pytest.raises(ConfigError, match="with different settings \\(lr\\)"):
        train_policy(compose("train_policy", overrides))
    # a run copied into another directory goes on there: where it lives is not a setting of it
    import shutil

    moved = tmp_path / "moved"
    shutil.copytree(run, moved)
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, moved, epochs=2)))
    assert [h["epoch"] for h in json.loads((moved / "summary.json").read_text())["history"]] == [1, 2]


def test_a_run_records_its_demonstrations_and_resumes_only_on_them(tiny_demos, tmp_path):
    import shutil

    from torchrl_uap.provenance import file_digest

    run, demos = tmp_path / "run", tmp_path / "demos.hdf5"
    shutil.copy(tiny_demos, demos)
    digest = file_digest(demos)
    summary = train_policy(compose("train_policy", tiny_policy_overrides(demos, run, epochs=1)))
    state = json.loads((run / "last" / "state.json").read_text())["info"]
    assert summary["data_digest"] == state["data_digest"] == digest
    assert load_policy(run / "best").checkpoint_meta["data_digest"] == digest
    assert load_policy(run / "final").checkpoint_meta["data_digest"] == digest
    with open(demos, "ab") as f:  # the file changed under the run (collected again, other bytes)
        f.write(b"\0")
    with pytest.raises(ConfigError, match=f"of digest {digest}, which has the digest .* put those"):
        train_policy(compose("train_policy", tiny_policy_overrides(demos, run, epochs=2)))
    assert len(json.loads((run / "last" / "state.json").read_text())["info"]["history"]) == 1
    # moved on to them deliberately (the archive's other_demos=true records it): resumed, recorded from then
    moved = [{"until_epoch": 1, "data": str(demos), "digest": digest}]
    (run / "demos_history.json").write_text(json.dumps(moved))
    again = train_policy(compose("train_policy", tiny_policy_overrides(demos, run, epochs=2)))
    assert len(again["history"]) == 2 and again["data_digest"] == file_digest(demos) != digest


def test_one_process_at_a_time_trains_a_run_directory(tiny_demos, tmp_path):
    from torchrl_uap.rundirs import CellLock

    run = tmp_path / "run"
    with CellLock(run / "training") as mine:  # a live process (this one) is training it
        assert mine
        with pytest.raises(ConfigError, match="is being trained by another process"):
            train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1)))
        assert not (run / "last").exists()
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1)))
    assert not (run / "training.lock").exists()  # released when done


def test_a_trained_policy_without_its_training_state_is_not_trained_again(tiny_demos, tmp_path):
    import shutil

    run = tmp_path / "run"
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1)))
    shutil.rmtree(run / "last")  # as an archive restores a finished checkpoint: best/, summary.json
    before = (run / "best" / "model.safetensors").read_bytes()
    with pytest.raises(ConfigError, match="without the training state"):
        train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=2)))
    assert (run / "best" / "model.safetensors").read_bytes() == before


def test_image_reliance_is_not_drowned_by_a_stochastic_loss():
    from tests.conftest import image_batch, tiny_policy
    from torchrl_uap.policies import make_loss
    from torchrl_uap.training import image_reliance

    policy = tiny_policy("dp")
    loss = make_loss(policy.train())
    batch = image_batch(6, window=policy.window)
    for key in [k for k in batch.keys(True, True) if isinstance(k, tuple) and k[0] == "pixels"]:
        batch.set(key, batch.get(key)[:1].expand_as(batch.get(key)).clone())  # every sample: the same images
    # shuffling identical images changes nothing; with fresh diffusion steps and noise per call the
    # difference would be pure noise
    assert image_reliance(loss, batch) == 0.0
    assert image_reliance(loss, image_batch(6, window=policy.window)) != 0.0  # different images: it moves


@pytest.mark.parametrize("policy", ["bc", "lstm_gmm", "dp"])  # the three kinds of sampler
def test_the_same_command_trains_the_same_bytes_even_across_a_kill(tiny_demos, tmp_path, policy):
    """One thread on one machine type: a checkpoint is a function of its command (what lets an archived
    study's cells be restored after retraining, see ``torchrl_uap/study/archive.py``), resumed or not."""
    from torchrl_uap.rundirs import file_digest

    def train(run, epochs):
        overrides = tiny_policy_overrides(tiny_demos, run, epochs=epochs, policy=policy) + ["num_threads=1"]
        train_policy(compose("train_policy", overrides))
        return file_digest(run / "final" / "model.safetensors")

    straight, again = train(tmp_path / "a", 2), train(tmp_path / "b", 2)
    train(tmp_path / "c", 1)  # "killed" after epoch 1, then the same command resumed
    resumed = train(tmp_path / "c", 2)
    assert (straight, again) == (resumed, resumed)


def test_a_kill_while_the_state_replaces_the_last_one_resumes_from_the_new_state(
    tiny_demos, tmp_path, monkeypatch, caplog
):
    """Killed between moving epoch 1's state aside and putting epoch 2's in place: the rerun takes epoch 2's,
    whole, rather than starting over (or from epoch 1)."""
    import torchrl_uap.rundirs as rundirs
    from torchrl_uap.rundirs import file_digest

    def command(run):
        return tiny_policy_overrides(tiny_demos, run, epochs=2) + ["num_threads=1"]

    train_policy(compose("train_policy", command(tmp_path / "a")))
    real, moved = rundirs.os.replace, []

    def replace(src, dst):
        if str(src).endswith("last.new"):
            moved.append(src)
            if len(moved) == 2:  # epoch 2's state, once epoch 1's is aside
                raise KeyboardInterrupt
        real(src, dst)

    monkeypatch.setattr(rundirs.os, "replace", replace)
    with pytest.raises(KeyboardInterrupt):
        train_policy(compose("train_policy", command(tmp_path / "b")))
    monkeypatch.undo()
    run = tmp_path / "b"
    assert not (run / "last").exists() and (run / "last.old").exists()  # neither in its place
    with caplog.at_level("INFO"):
        resumed = train_policy(compose("train_policy", command(run)))
    assert "resuming" in caplog.text and "after epoch 2" in caplog.text
    assert len(resumed["history"]) == 2 and not (run / "last.old").exists()
    # epoch 2's state, not epoch 1's put back (``final`` was written before the kill either way)
    assert file_digest(run / "last" / "state.safetensors") == file_digest(
        tmp_path / "a" / "last" / "state.safetensors"
    )


def test_an_unreadable_training_state_is_one_line_naming_the_fix(tiny_demos, tmp_path):
    run = tmp_path / "run"
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1)))
    state = run / "last" / "state.safetensors"
    state.write_bytes(state.read_bytes()[:100])  # truncated, as by a full disk
    with pytest.raises(
        ConfigError,
        match=r"the training state in .* is unreadable .*: move .* aside to train from "
        r"scratch",
    ):
        train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=2)))
    assert (run / "best" / "model.safetensors").exists()  # nothing lost


def test_adversarial_training_keeps_its_shared_delta_across_a_kill_and_noise_is_its_control(
    tiny_demos, tmp_path
):
    from safetensors.torch import load_file

    eps = 8 / 255
    adv = [f"adversarial={{kind:uap,eps:{eps}}}"]
    run = tmp_path / "uat"
    first = train_policy(compose("train_policy", [*tiny_policy_overrides(tiny_demos, run, epochs=1), *adv]))
    linf = first["history"][-1]["adversarial_linf"]
    assert 0 < linf <= eps + 1e-6
    delta = {
        k: v for k, v in load_file(str(run / "last" / "state.safetensors")).items() if k.startswith("extra.")
    }
    assert len(delta) == 2 and max(float(v.abs().max()) for v in delta.values()) == pytest.approx(
        linf, abs=1e-6
    )
    # a resumed run restores that very δ with the weights (what the loop's load_training_state(extra=) does)
    import torch

    from torchrl_uap.policies import make_loss
    from torchrl_uap.training import AdversarialBatches
    from torchrl_uap.training_state import load_training_state

    policy = load_policy(run / "final", eval_mode=False)
    loss = make_loss(policy)
    restored = AdversarialBatches(loss, policy, kind="uap", eps=eps)
    assert restored.uap.linf() == 0
    load_training_state(
        run / "last", model=policy, optimizer=torch.optim.AdamW(loss.parameters()), extra=restored.uap
    )
    assert all(torch.equal(p, delta[f"extra.{n}"]) for n, p in restored.uap.state_dict().items())
    again = train_policy(compose("train_policy", [*tiny_policy_overrides(tiny_demos, run, epochs=2), *adv]))
    assert again["history"][-1]["epoch"] == 2 and 0 < again["history"][-1]["adversarial_linf"] <= eps + 1e-6
    from torchrl_uap.policies.checkpoint import read_checkpoint_config

    assert read_checkpoint_config(run / "best")["meta"]["adversarial"]["kind"] == "uap"
    noise = train_policy(
        compose(
            "train_policy",
            [
                *tiny_policy_overrides(tiny_demos, tmp_path / "noise", epochs=1),
                f"adversarial={{kind:noise,eps:{eps}}}",
            ],
        )
    )
    assert "adversarial_linf" not in noise["history"][-1]
    from torchrl_uap.training_state import save_training_state

    optimizer = torch.optim.AdamW(loss.parameters())
    plain = save_training_state(tmp_path / "plain" / "last", model=policy, optimizer=optimizer, info={})
    with pytest.raises(ConfigError, match="holds no adversarial-training perturbation"):  # no δ in it
        load_training_state(plain, model=policy, optimizer=optimizer, extra=restored.uap)
    for bad, says in (
        ("{kind:pgd,eps:0.03}", "adversarial.kind must be one of uap, noise"),
        ("{kind:uap,eps:2}", "eps must be in"),
        ("{kind:uap,eps:0.03,alpah:0.01}", r"adversarial.alpah: unknown"),
        ("{kind:noise,eps:0.03,alpha:0.01}", r"uniform noise takes none"),
    ):
        with pytest.raises(ConfigError, match=says):
            train_policy(
                compose(
                    "train_policy",
                    [*tiny_policy_overrides(tiny_demos, tmp_path / "bad", epochs=1), f"adversarial={bad}"],
                )
            )


def _tiny_training(name: str, n: int):
    """A tiny policy of ``name`` in train mode, its loss module, and ``n`` frames or windows to train on."""
    import torch

    from tests.conftest import image_batch, tiny_policy
    from torchrl_uap.policies import make_loss

    torch.manual_seed(0)
    policy = tiny_policy(name)
    policy.fit_stats(image_batch(32))
    policy.train()
    batch = image_batch(n, window=policy.window) if policy.window > 1 else image_batch(n)
    return policy, make_loss(policy), batch


@pytest.mark.parametrize("name", ["bc", "lstm_gmm", "ibc", "dp", "vqbet"])
def test_adversarial_training_steps_every_algorithms_loss_on_its_own_batches(name):
    # frames or windows as each trains on: δ takes its ascent step and the policy one step on the result
    import torch

    from torchrl_uap.training import AdversarialBatches, optimizer_step

    policy, loss, batch = _tiny_training(name, 2)
    adv = AdversarialBatches(loss, policy, kind="uap", eps=8 / 255)
    value, _ = optimizer_step(loss, torch.optim.AdamW(loss.parameters(), lr=1e-3), policy, adv(batch))
    assert 0 < adv.uap.linf() <= 8 / 255 + 1e-6 and torch.isfinite(torch.as_tensor(value))


def test_the_ascent_step_leaves_the_policys_gradients_and_the_noise_control_is_bounded_and_fresh():
    import torch

    from tests.conftest import image_batch, tiny_policy
    from torchrl_uap.policies import make_loss
    from torchrl_uap.policies.encoders import to_float_chw
    from torchrl_uap.training import AdversarialBatches

    torch.manual_seed(0)
    policy = tiny_policy("bc")
    policy.fit_stats(image_batch(32))
    loss = make_loss(policy)
    batch, eps = image_batch(4), 8 / 255
    for p in loss.parameters():
        p.grad = None
    perturbed = AdversarialBatches(loss, policy, kind="uap", eps=eps)(batch)
    assert all(p.grad is None for p in loss.parameters())  # δ's step touches no parameter's gradient
    noise = AdversarialBatches(loss, policy, kind="noise", eps=eps)
    one, two = noise(batch), noise(batch)
    for key in policy.image_keys:
        clean = to_float_chw(batch.get(key))
        moved = one.get(key) - clean
        assert float(moved.abs().max()) <= eps + 1e-6 and float(moved.abs().mean()) > eps / 4
        assert 0 <= float(one.get(key).min()) and float(one.get(key).max()) <= 1
        assert not torch.equal(one.get(key), two.get(key))  # drawn anew each step
        assert not torch.equal(moved[0], moved[1])  # and per image
        assert 0 < float((perturbed.get(key) - clean).abs().max()) <= eps + 1e-6


def test_adversarial_training_waits_for_the_phase_whose_loss_reads_images():
    # VQ-BeT's first phase trains the action VQ-VAE alone: no gradient reaches the images (autograd raised),
    # and a second forward pass would update its codebooks twice a step
    import torch

    from tests.conftest import image_batch, tiny_policy
    from torchrl_uap.policies import make_loss
    from torchrl_uap.training import AdversarialBatches

    policy = tiny_policy("vqbet", vqvae_steps=1).train()
    adv = AdversarialBatches(make_loss(policy), policy, kind="uap", eps=8 / 255)
    batch = image_batch(2, window=policy.window)
    before = {k: v.clone() for k, v in policy.rvq.state_dict().items()}
    out = adv(batch)
    assert not policy.trains_on_images and adv.uap.linf() == 0
    assert all(torch.equal(out.get(k), batch.get(k)) for k in policy.image_keys)
    assert all(torch.equal(v, before[k]) for k, v in policy.rvq.state_dict().items())
    policy.on_train_step()  # phase 2: the heads read the images
    out = adv(batch)
    assert policy.trains_on_images and 0 < adv.uap.linf() <= 8 / 255 + 1e-6
    assert not torch.equal(out.get(policy.image_keys[0]), batch.get(policy.image_keys[0]))


def test_a_learning_rate_schedule_spans_the_budget_and_resumes_where_it_stopped(
    tiny_demos, tmp_path, monkeypatch
):
    import torchrl_uap.training_state as training_state
    from torchrl_uap.rundirs import file_digest

    def command(run, *extra):
        return tiny_policy_overrides(tiny_demos, run, epochs=2) + ["num_threads=1", *extra]

    schedule = "lr_schedule={name:cosine,warmup_steps:3}"
    straight = train_policy(compose("train_policy", command(tmp_path / "a", schedule)))
    rates = [r["lr"] for r in straight["history"]]
    assert 0.0 < rates[0] < 3e-4 and rates[1] == pytest.approx(0.0, abs=1e-12)  # 0 at the budget's end

    save = training_state.save_training_state

    def killed_after_epoch_1(*args, **kwargs):
        save(*args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(training_state, "save_training_state", killed_after_epoch_1)
    with pytest.raises(KeyboardInterrupt):
        train_policy(compose("train_policy", command(tmp_path / "b", schedule)))
    monkeypatch.setattr(training_state, "save_training_state", save)
    resumed = train_policy(compose("train_policy", command(tmp_path / "b", schedule)))  # the same command
    assert [r["lr"] for r in resumed["history"]] == rates
    weights = [file_digest(tmp_path / run / "final" / "model.safetensors") for run in "ab"]
    assert weights[0] == weights[1]
    train_policy(compose("train_policy", command(tmp_path / "c")))
    assert file_digest(tmp_path / "c" / "final" / "model.safetensors") != weights[0]  # the schedule acted
    with pytest.raises(ConfigError, match="lr_schedule.name must be one of"):
        train_policy(compose("train_policy", command(tmp_path / "d", "lr_schedule={name:cosin}")))
    with pytest.raises(ConfigError, match="lr_schedule.warmup: unknown"):
        train_policy(compose("train_policy", command(tmp_path / "d", "lr_schedule={name:cosine,warmup:5}")))
    longer = [o if not o.startswith("epochs=") else "epochs=3" for o in command(tmp_path / "a", schedule)]
    with pytest.raises(ConfigError, match="its learning-rate schedule spans .* would reshape it"):
        train_policy(compose("train_policy", longer))  # a budget changed mid-schedule


@pytest.mark.parametrize("name", ["bc", "lstm_gmm", "ibc", "dp", "vqbet"])
def test_a_bf16_step_tracks_the_float32_one_and_keeps_float32_weights(name):
    # the same weights, batch and loss draws: bfloat16 autocast changes the loss by rounding only, and the
    # weights' gradients point the same way
    import torch

    from torchrl_uap.training import optimizer_step

    policy, loss, batch = _tiny_training(name, 8)
    start = {k: v.clone() for k, v in policy.state_dict().items()}
    optimizer = torch.optim.SGD(loss.parameters(), lr=0.0)  # a step that leaves the weights as they are
    values, grads = [], []
    for precision in (None, "bf16"):
        policy.load_state_dict(start)
        torch.manual_seed(1)
        value, _ = optimizer_step(loss, optimizer, policy, batch, precision=precision)
        values.append(float(value))
        grads.append(torch.cat([p.grad.flatten() for p in loss.parameters() if p.grad is not None]))
    assert all(p.dtype == torch.float32 for p in policy.parameters())
    assert values[1] != values[0]  # autocast acted
    assert values[1] == pytest.approx(values[0], rel=0.05, abs=1e-3)
    assert torch.nn.functional.cosine_similarity(grads[0], grads[1], dim=0) > 0.95


def test_precision_is_checked_first_and_a_run_resumes_only_at_its_own(tiny_demos, tmp_path):
    run = tmp_path / "run"
    with pytest.raises(ConfigError, match="precision='fp16': leave it out for float32"):
        train_policy(
            compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1) + ["precision=fp16"])
        )
    assert not run.exists()  # refused before the run's folder is made
    summary = train_policy(
        compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1) + ["precision=bf16"])
    )
    assert summary["epochs"] == 1
    with pytest.raises(ConfigError, match="precision"):  # the same run in float32 would mix the two
        train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=2)))


def test_under_bf16_autocast_what_rounding_would_spoil_stays_float32():
    # LSTM-GMM's mixture parameters, VQ-BeT's codebook (its codes the ones evaluation decodes) and the focal
    # loss's probabilities
    import torch

    from tests.conftest import image_batch, tiny_policy
    from torchrl_uap.losses.vqbet import focal_loss

    torch.manual_seed(0)
    gmm = tiny_policy("lstm_gmm")
    with torch.autocast("cpu", dtype=torch.bfloat16):
        means, stds, logits = gmm._mixture_params(torch.randn(4, gmm.head.in_features))
    assert {means.dtype, stds.dtype, logits.dtype} == {torch.float32}
    vq = tiny_policy("vqbet")
    vq.fit_stats(image_batch(32))
    chunks = vq.chunks(torch.rand(3, vq.window, vq.config.action_dim) * 2 - 1)
    plain = vq.quantize(chunks)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        cast = vq.quantize(chunks)
        decoded = vq.decode_codes(cast[1])
    assert cast[0].dtype == decoded.dtype == torch.float32
    assert torch.equal(cast[1], plain[1]) and torch.allclose(cast[0], plain[0])
    sure = torch.tensor([[12.0, 0.0, 0.0]])  # p_y ≈ 0.99999: (1 − p_y)² is tiny, not 0
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert 0 < float(focal_loss(sure, torch.tensor([0]))) < 1e-8
