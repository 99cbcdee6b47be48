"""docs/results/recipe_search.sh: a plan's train_policy runs, a finished one skipped or taken on to a larger
budget."""

from __future__ import annotations

import shutil

import pytest

from tests.conftest import run_frozen_script


@pytest.mark.skipif(shutil.which("git") is None or shutil.which("bash") is None, reason="needs git and bash")
def test_a_finished_run_is_skipped_unless_a_later_line_gives_it_a_larger_budget(tmp_path):
    # a fake train_policy.py: records its call and finishes at its budget (summary.json, as train_policy's)
    body = (
        "import json, os, sys\n"
        "args = dict(a.split('=', 1) for a in sys.argv[1:])\n"
        "line = '{} ' + args['run_dir'] + ' ' + args.get('steps', '-')\n"
        "open(os.environ['CALLS'], 'a').write(line + '\\n')\n"
        "os.makedirs(args['run_dir'], exist_ok=True)\n"
        "done = {{'steps': int(args['steps'])}} if 'steps' in args else {{}}\n"
        "json.dump(done, open(os.path.join(args['run_dir'], 'summary.json'), 'w'))\n"
    )
    plan = tmp_path / "test.plan"
    plan.write_text(
        "# a comment\n"
        "a  task=lift steps=10 eval.every_steps=5\n"
        "a  task=lift steps=30 eval.every_steps=5\n"  # the same run taken on
        "a  task=lift steps=20 eval.every_steps=5\n"  # already past it: skipped
        "b  task=lift epochs=3\n"  # finished before, a budget in epochs: skipped
    )
    calls = run_frozen_script(
        tmp_path, "recipe_search.sh", "train_policy", body, [str(plan)], ["runs/recipes/b/summary.json"]
    )
    assert calls == ["committed runs/recipes/a 10", "committed runs/recipes/a 30"]
    log = (tmp_path / "repo" / "runs" / "logs" / "recipe_search_test.log").read_text()
    assert "ON a: finished at 10 steps, taken on to 30" in log
    assert log.count("DONE a") == 1 and "DONE b" in log
