# Implicit BC (paper eq. 4): energy MLP + derivative-free optimiser. CPU profile: small CNN per
# camera, 256 InfoNCE negatives (Diffusion Policy's IBC: 1024), 1024 DFO samples, 3 iterations.
name: ibc
encoder: small_cnn
crop: 76
num_keypoints: 32
feature_dim: 64
hidden: [256, 256, 256]
dropout: 0.0
train_negatives: 256
dfo_samples: 1024
dfo_iters: 3
dfo_sigma: 0.33
dfo_shrink: 0.5
dfo_select: best
