"""The study built on the library: the paper's Tables I–II and Fig. 2 as resumable cells (white-box, ε sweep,
grey-/black-box transfer), the training jobs of its checkpoints, the archive kept in git and the report.

Entry points: ``python -m torchrl_uap.study.run experiment=whitebox task=lift`` (and ``experiment=train``,
``eps_sweep``, ``transfer``), ``python -m torchrl_uap.study.report``, ``python -m torchrl_uap.study.archive``.
"""
