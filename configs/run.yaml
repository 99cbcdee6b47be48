# The study runner (Tables I–II, Fig. 2), resumable cell by cell:
#   python -m torchrl_uap.study.run experiment=whitebox task=lift
#   python -m torchrl_uap.study.run experiment=eps_sweep task=lift workers=2
#   python -m torchrl_uap.study.run -m experiment=whitebox,eps_sweep,transfer task=lift   (Hydra multirun)
#   python -m torchrl_uap.study.report task=lift                                           (tables, plots, video)
defaults:
  - experiment: whitebox   # configs/experiment/{whitebox,eps_sweep,transfer}.yaml
  - profile: cpu           # configs/profile/{cpu,paper}.yaml: encoder, image size, horizon
  - attack: uap            # Algorithm 1 settings (eps is set per cell)
  - _self_

task: lift
algorithms: [bc, lstm_gmm, ibc, dp, vqbet]
train_seeds: ${oc.select:profile.task_train_seeds.${task},[0,1,2]}
                           # checkpoints runs/policies/<task>_<algo>_<encoder>_seed<k>/best (train_policy.py); three
                           #   seeds as the paper, or the profile's task_train_seeds for the task
root: runs/study/${profile.name}
policies: ${oc.select:profile.policies,runs/policies}   # the checkpoints (profile.policies where it has its own)
attack:
  strengthen: ${oc.select:profile.strengthen,null}      # the profile's attack-strength check (configs/attack/uap.yaml)
strengthen_eps255: [16]    # the UAPs that check applies to: Table I's, at 16/255 (the ε sweep's other points, whose loss
                           #   rises little at a small ε, are crafted once); null: every ε
policy_overrides:          # inference-time options per algorithm, part of every cell's identity
  dp: {ddim_eta: 1.0}      # every DP seed on stochastic DDIM (Lift seed 0 was saved with the old default 0);
                           # the full sampler: +policy_overrides.dp.inference=ddpm (docs/results/lift_dp_vqbet.md)
min_clean_success: 0.2     # a policy seed whose clean success (its stored clean cell with the most episodes) is below
                           #   this is not attacked, nor used to attack: its random / UAP cells are skipped, with why,
                           #   and the report leaves them out of its counts (the claims' own 0.2 rule); null: run all
widen_below_floor: true    # false: an algorithm whose first training seed's clean success is below min_clean_success
                           #   keeps that one seed: its other seeds are neither trained nor run (skipped, with why), and
                           #   the report counts it at one seed (a CPU budget's rule; the paper trains every seed)
video_episodes: 1          # clean and white-box cells keep the images of their first N episodes (report videos)
dry_run: false             # true: write the manifest, list every cell as done / to run / skipped, render the report
                           #   (experiment=train: list every checkpoint as done / to run; nothing trained)
workers: 1                 # processes sharing the study (cell claims); the same command run twice also works
wait: true                 # false: return when only cells / training jobs another worker holds are left
                           #   (listed as busy), instead of waiting for them: workers that go on to the next experiment
max_new: null              # N: return after N new cells (experiment=train: N new checkpoints); a worker that reruns
                           #   its experiments after each (docs/results/study_worker.sh) takes new checkpoints' cells first
deadline: null             # ISO 8601 time (e.g. 2026-12-15T06:20:00+00:00): start no training job (no UAP) that the
                           #   finished runs (UAPs) of its algorithm say would end after it, and no cell after it
                           #   (when the machine will stop: work in flight then is lost)
num_threads: 1             # torch threads per worker
report: true               # render the report of this task after the run (torchrl_uap/study/report/)
report_dir: ${root}/${task}/report
progress: false

hydra:
  sweep:
    dir: outputs/study/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  run:
    dir: ${root}/${task}/hydra
  job:
    chdir: false
  output_subdir: null
