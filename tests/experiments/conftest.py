from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import SIZE

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def tiny_demos(tmp_path_factory):
    from torchrl_uap.collect_demos import collect_demos

    out = tmp_path_factory.mktemp("demos") / f"lift_{SIZE}px.hdf5"
    collect_demos("lift", 4, out, image_size=SIZE, horizon=120, seed=5, valid_fraction=0.25, progress=False)
    return out


def compose(config_name: str, overrides: list[str]):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        return hydra_compose(config_name=config_name, overrides=overrides)


def tiny_policy_overrides(data, run_dir, epochs, policy="bc"):
    from tests.conftest import TINY

    sizes = [f"policy.{k}={list(v) if isinstance(v, tuple) else v}".replace(" ", "") for k, v in TINY[policy].items()]
    return [
        f"policy={policy}", f"data={data}", f"image_size={SIZE}", "policy.crop=28", "policy.feature_dim=16",
        "policy.num_keypoints=8", *sizes, f"epochs={epochs}", "eval.every=1", "eval.episodes=1", "eval.horizon=5",
        "batch_size=16", f"run_dir={run_dir}", "progress=false",
    ]
