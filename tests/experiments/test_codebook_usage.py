"""VQ-BeT codebook usage over the training windows of a real (tiny) dataset."""

from __future__ import annotations

import pytest

from tests.conftest import compose, tiny_policy_overrides
from torchrl_uap.errors import ConfigError, DatasetFormatError
from torchrl_uap.experiments.codebook_usage import codebook_usage, main
from torchrl_uap.training import train_policy


def test_codebook_usage_counts_codes_over_every_padded_window(tiny_demos, tmp_path, capsys):
    from torchrl_uap.data import read_actions
    from torchrl_uap.data.windows import window_index
    from torchrl_uap.policies import load_policy

    run = tmp_path / "vqbet"
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1, policy="vqbet")))
    usage = codebook_usage(run / "best")  # the dataset recorded in the checkpoint
    policy = load_policy(run / "best")
    _, episode = read_actions(tiny_demos, filter_key="train")
    assert usage["windows"] == len(window_index(episode, policy.window, 1, policy.window_padding)) > 0
    assert 1 <= usage["primary_codes"] <= usage["codebook_size"] and 1 <= usage["secondary_codes"] <= 16
    assert max(usage["primary_codes"], usage["secondary_codes"]) <= usage["code_pairs"] <= usage["windows"]
    main([str(run / "best"), "--data", str(tiny_demos)])
    assert '"code_pairs": ' in capsys.readouterr().out
    with pytest.raises(DatasetFormatError, match="no filter key mask/nope"):
        codebook_usage(run / "best", filter_key="nope")


def test_codebook_usage_refuses_other_algorithms(tiny_demos, tmp_path, capsys):
    run = tmp_path / "bc"
    train_policy(compose("train_policy", tiny_policy_overrides(tiny_demos, run, epochs=1)))
    with pytest.raises(ConfigError, match="needs a vqbet one"):
        codebook_usage(run / "best")
    with pytest.raises(SystemExit) as exit_info:
        main([str(run / "best")])
    assert exit_info.value.code == 2 and capsys.readouterr().err.startswith("error: ")
