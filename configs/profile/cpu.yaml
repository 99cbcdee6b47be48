# What fits a 2-core CPU: small CNN encoders at 84 px, 200 / 300 / 400-step episodes on Lift / Can / Square.
name: cpu
encoder: small_cnn
image_size: 84
horizon: ${oc.select:profile.task_horizon.${task},200}   # steps per episode: the task's below
task_horizon:              # ~2× the scripted demos' mean length and ≥ 1.2× the longest (Lift 42 / 55 steps, Can 145 /
                           #   252, Square 192 mean): a policy as slow as the slowest demo can still succeed
  lift: 200
  can: 300
  square: 400
device: cpu                # networks on the CPU (auto/cuda: see profile/paper.yaml)
train:                     # experiment=train: train_policy overrides per algorithm (docs/results/lift_*.md)
  bc: [epochs=60, batch_size=64, eval.every=5, eval.episodes=10]
  lstm_gmm: [epochs=80, batch_size=16, eval.every=5, eval.episodes=10]
  ibc: [epochs=30, batch_size=64, eval.every=5, eval.episodes=10]
  dp: [epochs=240, batch_size=16, eval.every=20, eval.episodes=10]
  vqbet: [epochs=75, batch_size=16, eval.every=15, eval.episodes=10]
train_minutes:             # wall minutes per checkpoint (validation included, another worker beside it; the study's
                           #   first runs): what deadline=… goes by until a run of the algorithm has finished here
  bc: 60
  lstm_gmm: 80
  ibc: 50
  dp: 60
  vqbet: 25
craft_minutes:             # wall minutes per new UAP (crafting + selection, another worker beside it; first runs):
                           #   what deadline=… goes by until a UAP of the algorithm has been crafted here
  bc: 8
  lstm_gmm: 13
  ibc: 20
  dp: 22
  vqbet: 19
task_cost:                 # what the two fallbacks above (measured on Lift) are multiplied by on another task, until a
                           #   run / UAP of the algorithm has finished there: its demos' samples per epoch against
                           #   Lift's (docs/results/datasets.md; 200 scripted demos each)
  lift: 1.0
  can: 3.4
  square: 4.5
