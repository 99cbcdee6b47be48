"""The floor rule's reading of clean cells."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from tensordict import TensorDict

from tests.study.conftest import fake_study
from torchrl_uap.rundirs import cached_results
from torchrl_uap.study.floor import Floor


def test_the_floor_reads_the_longest_clean_cell_even_one_stored_after_a_shorter_one(tmp_path, monkeypatch):
    cfg, study, cells = fake_study(tmp_path, monkeypatch)
    clean = next(c for c in cells if c.attacker == "clean")  # 3 episodes, 2 successes
    floor = Floor(study)
    assert floor.clean_success("lift", "bc", 0, clean.horizon) == pytest.approx(2 / 3)

    def store(cell, success):
        def episodes(tmp):
            n = cell.episodes
            res = TensorDict(
                {"success": torch.full((n,), success), "failed": torch.zeros(n, dtype=torch.bool)},
                batch_size=[n],
            )
            res.memmap(tmp)

        files = [study.checkpoint("bc", 0) / "model.safetensors"]
        cached_results(study.path(cell), episodes, identity=study.identity(cell), inputs=files)

    store(dataclasses.replace(clean, episodes=2), False)  # a shorter one: the longer one stands
    assert floor.clean_success("lift", "bc", 0, clean.horizon) == pytest.approx(2 / 3)
    store(dataclasses.replace(clean, episodes=5), False)  # a longer one, stored while the process runs
    assert floor.clean_success("lift", "bc", 0, clean.horizon) == 0.0
    assert Floor(study).clean_success("lift", "bc", 0, clean.horizon) == 0.0  # as a new process reads it
    assert floor.clean_success("lift", "bc", 1, clean.horizon) is None  # no clean cell of that seed
