# python -m torchrl_uap.experiments.archive tasks=[lift] [action=restore]
# export: the study's cells (one JSON line each), manifests, UAPs and training records, small enough for git;
# restore: archived cells and UAPs back into the study root where their checkpoints are byte-identical.
defaults:
  - profile: cpu
  - _self_

action: export             # export | restore
tasks: [lift]
root: runs/study/${profile.name}
archive: docs/results/study/archive
policies: runs/policies    # where the study's checkpoints live (their training records are archived)

hydra:
  run:
    dir: ${root}/hydra
  job:
    chdir: false
  output_subdir: null
