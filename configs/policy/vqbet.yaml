# VQ-BeT (paper eq. 6): residual VQ-VAE over 5-step action chunks (2 codebooks of 16), then a causal GPT
# over per-camera + proprio + query tokens. CPU profile: 128-wide, 4-layer GPT (LeRobot: 512, 8).
# The first vqvae_steps optimizer steps train the VQ-VAE only (phase 1).
# Every option and its default: the config dataclass (torchrl_uap/policies/vqbet.py); list here only what
# a profile changes, e.g. policy.encoder=resnet18 (the paper profile).
defaults:
  - /policy_defaults@_here_: vqbet
  - _self_

name: vqbet
