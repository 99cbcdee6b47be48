# Diffusion Policy, CNN U-Net (paper eq. 5). CPU profile: small CNN per camera, U-Net widths 64/128/256
# (Chi et al.: 256/512/1024), DDIM with 10 steps in closed loop (inference=ddpm: all 100 steps).
# Every option and its default: the config dataclass (torchrl_uap/policies/dp.py); list here only what
# a profile changes, e.g. policy.encoder=resnet18 (the paper profile).
defaults:
  - /policy_defaults@_here_: dp
  - _self_

name: dp
