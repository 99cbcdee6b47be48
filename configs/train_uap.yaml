# python train_uap.py                                  (embedded default: committed Lift BC checkpoint)
# python train_uap.py task=lift policy=bc attack.eps=0.0627 attack.source=closed_loop attack.labels=policy
defaults:
  - policy: bc
  - attack: uap            # configs/attack/uap.yaml: eps, epochs, source, labels, selection
  - _self_

task: lift
seed: 0                    # training seed of the attacked policy (selects its checkpoint)
image_size: 84
checkpoint: null           # default: <policies>/<task>_<policy>_<encoder>_seed<seed>/best, else checkpoints/<same>
policies: runs/policies    # where checkpoints are looked up (runs/policies/cpu_v2: the second study protocol's;
                           #   the committed checkpoints stand in only for the default)
policy_overrides: {}       # inference-time options of the checkpoint, e.g. +policy_overrides.ddim_eta=1.0 (DP)
target: null               # a policy of your own instead of a checkpoint: a factory returning an AttackTarget, e.g.
                           #   target={_target_:my_policies.make_target,weights:my.pt} (my_policies on PYTHONPATH)
eval:
  episodes: 50             # test seeds (disjoint from validation and training)
  horizon: 200
  clean: true              # evaluate the unattacked policy too (off in eps sweeps: it does not depend on eps)
  random: true             # also evaluate the uniform-noise baseline at the same eps
  keep_frames: 0           # keep the images of the first N clean and UAP episodes beside their results (videos)
out_dir: runs/uap/${task}_${policy.name}_seed${seed}_eps${attack.eps}_${attack.source}_${attack.labels}
num_threads: 2
device: auto               # the policy and the attack batches: cpu, cuda[:K] or auto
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
