# python train_uap.py                                  (embedded default: committed Lift BC checkpoint)
# python train_uap.py task=lift policy=bc attack.eps=0.0627 attack.source=closed_loop attack.labels=policy
defaults:
  - policy: bc
  - _self_

task: lift
seed: 0                    # training seed of the attacked policy (selects its checkpoint)
image_size: 84
checkpoint: null           # default: runs/policies/<task>_<policy>_<encoder>_seed<seed>/best, else checkpoints/<same>
attack:
  eps: 0.0627              # 16/255, in [0, 1] pixel space, for every algorithm
  alpha: null              # step size; default eps / 8
  epochs: 10
  source: dataset          # dataset (demos, as the paper) | closed_loop (states the attacked policy reaches)
  labels: dataset          # dataset (demo/expert actions) | policy (the clean policy's own actions)
  batch_size: 256
  max_frames: null         # dataset source: use only the first N frames
  dataset: null            # default: data/demos/<task>_<image_size>px.hdf5
  collect_if_missing: 50   # no dataset: collect this many demos into data/demos/<task>_<size>px_attack<N>.hdf5 (0: fail)
  closed_loop_episodes: 5  # closed_loop source: rollouts per epoch
  select_every: 5          # δ snapshots every N epochs (and the last) compete on validation seeds
  select_episodes: 10
eval:
  episodes: 50             # test seeds (disjoint from validation and training)
  horizon: 200
  clean: true              # evaluate the unattacked policy too (off in eps sweeps: it does not depend on eps)
  random: true             # also evaluate the uniform-noise baseline at the same eps
out_dir: runs/uap/${task}_${policy.name}_seed${seed}_eps${attack.eps}_${attack.source}_${attack.labels}
num_threads: 2
progress: true

hydra:
  sweep:                   # python train_uap.py -m attack.eps=0.0157,0.0314 (one out_dir per cell)
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  run:
    dir: ${out_dir}/hydra
  job:
    chdir: false
  output_subdir: null
