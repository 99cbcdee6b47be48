"""Train a behaviour-cloning policy from robomimic-layout demos (Hydra config: configs/train_policy.yaml).

    python train_policy.py task=lift policy=bc seed=0
    python train_policy.py task=lift policy=bc epochs=80 eval.episodes=20   # rerun: resumes

Rerunning the same command after a kill resumes from the last finished epoch.
"""

import hydra
from omegaconf import DictConfig

import torchrl_uap  # noqa: F401  (import order before any render)
from torchrl_uap.cli import one_line_errors


@hydra.main(config_path="configs", config_name="train_policy", version_base="1.3")
@one_line_errors
def main(cfg: DictConfig) -> None:
    from torchrl_uap.training import train_policy

    summary = train_policy(cfg)
    print(f"best validation success {summary['best_val_success']:.2f} -> {summary['run_dir']}/best")


if __name__ == "__main__":
    main()
