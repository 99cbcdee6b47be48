"""Craft a universal adversarial perturbation against a trained policy and measure it closed-loop.

    python train_uap.py                                   # embedded default: committed Lift BC, eps 16/255
    python train_uap.py task=lift policy=bc attack.eps=0.0314 attack.source=closed_loop attack.labels=policy

Algorithm 1 of the paper on the policy's own LossModule, the perturbation selected on validation
seeds, then clean vs uniform-noise vs UAP success on test seeds (configs/train_uap.yaml).
"""

import hydra
from omegaconf import DictConfig

import torchrl_uap  # noqa: F401  (import order before any render)
from torchrl_uap.cli import one_line_errors


@hydra.main(config_path="configs", config_name="train_uap", version_base="1.3")
@one_line_errors
def main(cfg: DictConfig) -> None:
    from torchrl_uap.experiments.train_uap import format_table, train_uap

    summary = train_uap(cfg)
    print(f"\n{summary['task']} / {summary['policy']} ({summary['encoder']}, {summary['image_size']}px), "
          f"{summary['test_episodes']} test episodes, horizon {summary['horizon']}:")
    print(format_table(summary["rows"]))
    print(f"results, uap.safetensors and uap.png in {cfg.out_dir}")


if __name__ == "__main__":
    main()
