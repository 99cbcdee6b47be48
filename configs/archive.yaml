# python -m torchrl_uap.study.archive tasks=[lift] [action=restore]
# export: the study's cells (one JSON line each), manifests, UAPs, finished checkpoints and their training records,
#         unfinished training runs (up to carry_mb) and UAPs still being crafted;
# restore: archived checkpoints back where none is trained, carried runs and crafts where their demonstrations have
#          the digest they record, then cells and UAPs where their inputs are byte-identical.
defaults:
  - profile: cpu
  - _self_

action: export             # export | restore
tasks: [lift]
root: runs/study/${profile.name}
archive: ${oc.select:profile.archive,docs/results/study/archive}   # the profile's own (profile=cpu_v2: its own)
policies: ${oc.select:profile.policies,runs/policies}
                           # where the study's checkpoints live (archived with their training records);
                           #   profile.policies where the profile has its own
carry_mb: 0                # unfinished training runs up to this size (MB) are carried in the archive (training/); 0:
                           #   none, so re-rendering adds no training state to git (raise it before a machine stops)
weights_mb: 25             # a finished checkpoint whose weights exceed this size (MB) is archived by its digest only:
                           #   its cells stay evidence about those weights; a machine without them trains it again

other_demos: false         # restore: resume a carried run on demonstrations whose bytes differ from those it began on
                           #   (collected again on another kind of CPU), recorded in its demos_history.json;
                           #   false: such a run starts afresh

hydra:
  run:
    dir: ${root}/hydra
  job:
    chdir: false
  output_subdir: null
