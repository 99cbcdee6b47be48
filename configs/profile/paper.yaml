# The paper's scale: ResNet-18 encoders (train them with `train_policy.py policy.encoder=resnet18`, 200 demos),
# robomimic/Diffusion Policy evaluation horizon (400 steps for the proficient-human tasks), 84 px.
# Square needs longer than the CPU profile's 200 steps; use with a GPU machine or a SLURM launcher.
name: paper
encoder: resnet18
image_size: 84
horizon: 400
device: cuda               # networks on the GPU (fails with a one-line error where torch sees none); sim on CPU
train:                     # experiment=train recipes sized for a GPU — starting points, not run on the CPU machine:
                           # robomimic's image BC-RNN trains 600 epochs at batch 16; Diffusion Policy's image
                           # configs thousands of epochs at batch 64 with the 256/512/1024 U-Net.
  bc: [epochs=600, batch_size=64, eval.every=50, eval.episodes=50]
  lstm_gmm: [epochs=600, batch_size=16, eval.every=50, eval.episodes=50]
  ibc: [epochs=600, batch_size=64, eval.every=50, eval.episodes=50]
  dp: [epochs=3000, batch_size=64, eval.every=100, eval.episodes=50, "policy.down_dims=[256,512,1024]", policy.step_embed_dim=256]
  vqbet: [epochs=600, batch_size=64, eval.every=50, eval.episodes=50, policy.gpt_dim=512, policy.gpt_layers=8, policy.gpt_heads=8]
