"""``python -m torchrl_uap.study.report``: the report's Hydra command
(:func:`~torchrl_uap.study.report.render.main`)."""

from torchrl_uap.study.report import render

if __name__ == "__main__":
    render.main()
