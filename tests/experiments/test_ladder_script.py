"""docs/results/ladder.sh: every trained policy's ladder run with the committed code, not edits."""

from __future__ import annotations

import shutil

import pytest

from tests.conftest import run_frozen_script

needs_git_and_bash = pytest.mark.skipif(
    shutil.which("git") is None or shutil.which("bash") is None, reason="needs git and bash"
)


def ladder_script(tmp_path, check: str, argv: str = "2:3") -> tuple[list[str], str]:
    """Run ladder.sh on Lift with a fake ladder (it appends ``committed|edited`` and its arguments ``argv``, a
    slice, to the calls: by default ``policy=<algo>``) and ``check`` as the protocol check
    (torchrl_uap.study.training), BC's checkpoint directory on disk; the calls and the ladder's log."""
    write = f"open(os.environ['CALLS'], 'a').write('{{}} ' + ' '.join(sys.argv[{argv}]) + '\\n')\n"
    body = "import os, sys\n" + write
    best = "runs/policies/cpu_v2/lift_bc_small_cnn_seed0/best/config.json"
    calls = run_frozen_script(
        tmp_path,
        "ladder.sh",
        "torchrl_uap.experiments.ladder",
        body,
        ["lift"],
        [best],
        others={"torchrl_uap.study.training": check},
    )
    return calls, (tmp_path / "repo" / "runs" / "logs" / "ladder.log").read_text()


@needs_git_and_bash
def test_the_ladder_script_runs_the_committed_code_not_the_checkouts_edits(tmp_path):
    # the protocol's check: only BC's checkpoint is the profile's finished job
    check = (
        "import os, sys\n"
        "assert sys.argv[2:] == ['0', 'profile=cpu_v2', 'task=lift'], sys.argv\n"
        "open(os.environ['CALLS'], 'a').write(f'check {sys.argv[1]}\\n')\n"
        "if sys.argv[1] != 'bc':\n"
        "    sys.exit(print(f'error: {sys.argv[1]} has not finished its budget', file=sys.stderr) or 2)\n"
        "print('runs/policies/cpu_v2/lift_bc_small_cnn_seed0/best')\n"
    )
    calls, log = ladder_script(tmp_path, check)
    # one command per pass (white-box first, then each other rung) for bc; the others are skipped with why
    assert [c for c in calls if not c.startswith("check")] == ["committed policy=bc"] * 9
    # a policy that passed the check is not asked again; one that did not is asked at every pass
    assert calls.count("check bc") == 1 and calls.count("check dp") == 9
    assert log.count("SKIP lift dp: dp has not finished its budget") == 9


@needs_git_and_bash
def test_the_ladder_script_attacks_nothing_where_the_frozen_code_has_no_protocol_check(tmp_path):
    # an older commit's torchrl_uap.study.training: importable, no command (prints nothing, exits 0)
    calls, log = ladder_script(tmp_path, "X = 1\n")
    assert calls == []
    assert "SKIP lift bc: the code of " in log and "has no protocol check" in log


@needs_git_and_bash
def test_passes_picks_the_passes_the_ladder_script_runs(tmp_path, monkeypatch):
    check = "print('runs/policies/cpu_v2/lift_bc_small_cnn_seed0/best')\n"  # every policy is the protocol's
    monkeypatch.setenv("PASSES", "pgd,fgsm")
    calls, _ = ladder_script(tmp_path, check, argv="2:5:2")  # policy=<algo> rungs=[<rung>]
    # in the script's order, every algorithm's call of a pass before the next pass
    algos = ["bc", "lstm_gmm", "ibc", "dp", "vqbet"]
    assert calls == [f"committed policy={a} rungs=[{r}]" for r in ("fgsm", "pgd") for a in algos]
