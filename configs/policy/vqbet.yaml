# VQ-BeT (paper eq. 6): residual VQ-VAE over 5-step action chunks (2 codebooks of 16), then a causal GPT
# over per-camera + proprio + query tokens. CPU profile: 128-wide, 4-layer GPT (LeRobot: 512, 8).
# The first vqvae_steps optimizer steps train the VQ-VAE only (phase 1).
name: vqbet
encoder: small_cnn
crop: 76
num_keypoints: 32
feature_dim: 64
n_obs: 3
n_pred_tokens: 3
chunk: 5
n_action: 5
codebook_size: 16
num_quantizers: 2
latent_dim: 64
vqvae_hidden: 128
vqvae_steps: 1000
commitment_weight: 1.0
gpt_dim: 128
gpt_layers: 4
gpt_heads: 4
dropout: 0.1
temperature: 0.1
primary_weight: 5.0
secondary_weight: 0.5
offset_weight: 10000.0
focal_gamma: 2.0
