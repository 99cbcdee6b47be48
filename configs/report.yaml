# python -m torchrl_uap.study.report tasks=[lift,can,square] out_dir=docs/results/study
# Renders tables, plots, videos and perturbation images from stored study cells (nothing is re-run).
defaults:
  - profile: cpu
  - _self_

tasks: [lift]
root: runs/study/${profile.name}
out_dir: ${root}/report
policies: ${oc.select:profile.policies,runs/policies}
                           # the study's checkpoints (their training records: the report's checkpoint table);
                           #   profile.policies where the profile has its own
carry_mb: 0                # unfinished training runs up to this size (MB) are carried in the archive (training/); 0:
                           #   none, so re-rendering adds no training state to git (raise it before a machine stops)
weights_mb: 25             # finished checkpoints' weights above this size (MB) are archived by their digest only
earlier: ${oc.select:profile.earlier,null}   # a study root or archive of an earlier protocol: its verdicts beside
                           #   these, what changed and why (profile=cpu_v2: the first CPU protocol's archive)
targets: ${oc.select:profile.clean_targets,null}   # {task: {algorithm: least mean clean success}}: Table I's clean
                           #   success set against them (profile=cpu_v2: the protocol's fidelity targets)
missed_targets: ${oc.select:profile.missed_targets,null}   # {task: {algorithm: why}}: a missed target's reason
verdict_changes: ${oc.select:profile.verdict_changes,null}   # {task: {claim: why}} (claims a-e): why a verdict
                           #   changed from the earlier protocol's, beneath its numbers
earlier_policies: runs/policies   # the checkpoints of an earlier study *root* (an archive carries its own records)
archive: ${out_dir}/archive   # the rendered results, exported for git (null: none); render from it with root=<archive>

hydra:
  run:
    dir: outputs/report/${now:%Y-%m-%d_%H-%M-%S}   # not under root: rendering from an archive leaves it as it was
  job:
    chdir: false
    name: report           # the log file: outputs/report/<time>/report.log
  output_subdir: null
