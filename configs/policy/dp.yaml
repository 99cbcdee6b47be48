# Diffusion Policy, CNN U-Net (paper eq. 5). CPU profile: small CNN per camera, U-Net widths 64/128/256
# (Chi et al.: 256/512/1024), DDIM with 10 steps in closed loop (inference=ddpm: all 100 steps).
name: dp
encoder: small_cnn
crop: 76
num_keypoints: 32
feature_dim: 64
horizon: 16
n_obs: 2
n_action: 8
down_dims: [64, 128, 256]
kernel_size: 5
n_groups: 8
step_embed_dim: 128
train_timesteps: 100
inference: ddim
inference_steps: 10
ddim_eta: 1.0              # DDIM noise, 1: DDPM-like stochastic steps (Lift seed 0, same 20 seeds: 0.70 vs 0.25
                           # for deterministic 0, Chi et al.'s choice; docs/results/lift_dp_vqbet.md)
use_ema: true
ema_power: 0.75
ema_max_decay: 0.9999
