"""The report's claim lines: each paper claim judged by its stated criterion, with the numbers behind it."""

from __future__ import annotations

from torchrl_uap.study.report.claims import _claims
from torchrl_uap.study.report.stats import _Stat


def _wb(**entries):
    """White-box stats from ``algo_kind=(mean, complete)``."""
    out = {}
    for name, (value, complete) in entries.items():
        algo, kind = name.rsplit("_", 1)
        out[("lift", algo, kind)] = _Stat([value] * 3 if complete else [value], 3)
    return out


def _tr(pairs):
    return {("lift", att, tgt): _Stat([v] * 6, 6) for (att, tgt), v in pairs.items()}


def test_claims_judge_complete_entries_and_name_their_numbers():
    wb = _wb(
        bc_clean=(1.0, True),
        bc_random=(0.95, True),
        bc_uap=(0.0, True),
        dp_clean=(0.9, True),
        dp_random=(0.9, True),
        dp_uap=(0.3, True),
        ibc_clean=(0.4, True),
        ibc_random=(0.3, True),
        ibc_uap=(0.35, True),
    )
    tr = _tr(
        {
            ("bc", "bc"): 0.2,
            ("dp", "bc"): 0.6,
            ("ibc", "bc"): 0.95,
            ("random", "bc"): 1.0,
            ("dp", "dp"): 0.5,
            ("bc", "dp"): 0.4,
            ("ibc", "dp"): 0.85,
        }
    )
    text = "\n".join(_claims(["lift"], wb, tr))
    assert (
        "(a) white-box UAPs collapse BC, LSTM-GMM, DP, VQ-BeT (UAP ≤ half of clean): supported — "
        "Vanilla BC 1.00→0.00, DP 0.90→0.30" in text
    )
    assert "(b) random noise of the same ε hurts far less (its drop ≤ half the UAP's): supported" in text
    # DP's grey-box 0.50 is beaten by BC's black-box 0.40: not supported, and the line says which column held
    assert (
        "(c) grey-box is the strongest transfer (diagonal ≤ every black-box entry of its column): not "
        "supported, holds in 1 of 2 columns — Vanilla BC grey-box 0.20 ≤ black-box 0.60 (DP), DP grey-box "
        "0.50 > black-box 0.40 (Vanilla BC)"
    ) in text
    # black-box pairs losing ≥ 0.1 against clean: dp→bc (1.0→0.6), bc→dp (0.9→0.4); not ibc→bc, ibc→dp
    assert "(d) black-box UAPs transfer" in text and ": supported — 2 of 4 pairs;" in text
    assert "(e) IBC looks robust (smallest white-box drop in success of all algorithms): supported" in text


def test_grey_box_held_on_complete_entries_names_an_incomplete_black_box_entry_below_it():
    wb = _wb(dp_clean=(0.9, True), dp_uap=(0.1, True), vqbet_clean=(1.0, True), vqbet_uap=(0.4, True))
    tr = _tr({("dp", "dp"): 0.45, ("vqbet", "dp"): 0.88, ("vqbet", "vqbet"): 0.9, ("dp", "vqbet"): 1.0})
    # LSTM-GMM's UAP (its second seed not trained) is lower than DP's grey-box on the pairs run; BC's is not
    tr[("lift", "lstm_gmm", "dp")] = _Stat([0.2, 0.4], 4)
    tr[("lift", "bc", "dp")] = _Stat([0.9, 0.9], 4)
    tr[("lift", "lstm_gmm", "vqbet")] = _Stat([0.95], 4)
    text = "\n".join(_claims(["lift"], wb, tr))
    line = next(ln for ln in text.splitlines() if "(c) grey-box" in ln)
    assert line.startswith(
        "- (lift) (c) grey-box is the strongest transfer (diagonal ≤ every black-box entry of its "
        "column): supported, holds in 2 of 2 columns — DP grey-box 0.45 ≤ black-box 0.88 (VQ-BeT)"
    )
    assert line.endswith(
        "; incomplete black-box entries already below their column's grey-box: LSTM-GMM→DP 0.30(0.14) [2/4]"
    )
    # a column that does not hold needs no such caveat
    tr[("lift", "vqbet", "dp")] = _Stat([0.3] * 6, 6)
    line = next(ln for ln in "\n".join(_claims(["lift"], wb, tr)).splitlines() if "(c) grey-box" in ln)
    assert "not supported, holds in 1 of 2 columns" in line and "incomplete black-box entries" not in line


def test_incomplete_entries_are_named_not_judged():
    wb = _wb(bc_clean=(1.0, True), bc_random=(1.0, True), bc_uap=(0.0, False))
    text = "\n".join(_claims(["lift"], wb, {}))
    assert "(lift) incomplete entries, left out of the verdicts below: Table I Vanilla BC\n" in text
    assert "(a) white-box UAPs collapse BC, LSTM-GMM, DP, VQ-BeT (UAP ≤ half of clean): not measured" in text
    assert (
        "(c) grey-box is the strongest transfer (diagonal ≤ every black-box entry of its column): not "
        "measured"
        in text
        and "(d) black-box UAPs transfer" in text
        and "not measured;" in text
    )
    # a transfer entry with some of its pairs run, or none, is counted among the planned ones
    tr = {("lift", "bc", "bc"): _Stat([0.5], 2), ("lift", "random", "bc"): _Stat([0.9, 0.8], 2)}
    tr[("lift", "dp", "bc")] = _Stat([], 4)
    text = "\n".join(_claims(["lift"], wb, tr))
    assert (
        "(lift) incomplete entries, left out of the verdicts below: Table I Vanilla BC; Table II 2 of 3 "
        "planned entries\n" in text
    )
    # an algorithm of the plan with nothing run yet is named too (the verdicts are on the others)
    wb = _wb(bc_clean=(1.0, True), bc_random=(1.0, True), bc_uap=(0.0, True))
    wb[("lift", "dp", "clean")] = _Stat([], 3)
    line = next(ln for ln in "\n".join(_claims(["lift"], wb, {})).splitlines() if "(lift) incomplete" in ln)
    assert line == "- (lift) incomplete entries, left out of the verdicts below: Table I DP"


def _sweep_text(tmp_path, seeds, attacked=None):
    """The sweep section for ``seeds``; the ε = 8 cells exist for ``attacked`` (default: all of them)."""
    import json

    from torchrl_uap.study.report.tables import _sweep

    manifest = {
        "experiment": {"name": "eps_sweep", "eps255": [0, 8], "episodes": 20, "train_seeds": seeds},
        "profile": {"horizon": 200, "image_size": 84, "encoder": "small_cnn"},
        "train_seeds": [0, 1, 2],
        "algorithms": ["bc"],
    }
    (tmp_path / "lift" / "manifests").mkdir(parents=True)
    (tmp_path / "lift" / "manifests" / "eps_sweep.json").write_text(json.dumps(manifest))
    cells = {}
    for s in seeds:
        cells[("clean", None, "bc", s, 0.0, 20, 200)] = {"success": 1.0, "failed": 0}
    for s in seeds if attacked is None else attacked:
        cells[("bc", s, "bc", s, 8.0, 20, 200)] = {"success": 0.5 + 0.1 * s, "failed": 0}
    lines, _ = _sweep(tmp_path, ["lift"], {"lift": cells}, tmp_path)
    assert (tmp_path / "eps_sweep_lift.png").stat().st_size > 1000
    return "\n".join(lines)


def test_a_one_seed_sweep_states_no_std_and_binomial_error_bars(tmp_path):
    from torchrl_uap.study.report.figures import _error_bar

    text = _sweep_text(tmp_path, [0])
    assert "| Vanilla BC | 1.00 | 0.50 |" in text  # no "(0.00)": one seed has no spread
    assert "binomial standard error over its 20 episodes" in text and "2/2 cells run" in text
    assert "UAP crafted per ε; sweep seeds [0]; " in text and "training seeds [0, 1, 2]" in text
    assert _error_bar([0.5], 20) == (0.5, (0.25 / 20) ** 0.5) and _error_bar([1.0], 20) == (1.0, 0.0)
    assert _error_bar([0.5, 0.7], 20)[1] > 0.14  # seeds: their std


def test_a_three_seed_sweep_states_mean_std(tmp_path):
    text = _sweep_text(tmp_path, [0, 1, 2])
    assert "| Vanilla BC | 1.00(0.00) | 0.60(0.10) |" in text and "mean(std) over training seeds" in text
    assert "sweep seeds" not in text  # the sweep runs the study's seeds: said once


def test_a_sweep_point_with_seeds_missing_says_how_many_and_states_no_std_for_one(tmp_path):
    text = _sweep_text(tmp_path, [0, 1, 2], attacked=[0])
    assert "| Vanilla BC | 1.00(0.00) | 0.50 [1/3] |" in text and "open markers" in text
    text = _sweep_text(tmp_path / "two", [0, 1, 2], attacked=[0, 2])
    assert "| 0.60(0.14) [2/3] |" in text


def test_a_table_with_no_cell_run_has_no_figure_and_says_so(tmp_path):
    from torchrl_uap.study.report.tables import _sweep

    assert "![success vs eps](eps_sweep_lift.png)" in _sweep_text(tmp_path, [0])  # drawn: a cell has run
    lines, _ = _sweep(
        tmp_path, ["lift"], {"lift": {}}, tmp_path
    )  # e.g. a task whose checkpoints are training
    assert "(no cell of this table has run yet: no figure)" in lines and "0/2 cells run" in "\n".join(lines)
    assert not (tmp_path / "eps_sweep_lift.png").exists()  # the earlier, stale figure is gone too


def test_transfer_is_judged_against_clean_success_on_the_same_test_seeds():
    from torchrl_uap.collectors import test_seeds
    from torchrl_uap.study.report.load import _clean_on

    seeds = test_seeds(50)
    cells = {("clean", None, "bc", 0, 0.0, 50, 200): {"by_seed": {s: i >= 4 for i, s in enumerate(seeds)}}}
    # the first 10 test seeds of the 50-episode cell, each with its outcome (to redraw them with the cells
    # they pair)
    assert _clean_on(cells, "bc", 0, 10, 200) == {s: float(i >= 4) for i, s in enumerate(seeds[:10])}
    assert _clean_on(cells, "bc", 0, 60, 200) is None and _clean_on(cells, "bc", 1, 10, 200) is None
    assert _clean_on(cells, "bc", 0, 10, 400) is None  # another horizon is another experiment
    wb = _wb(
        bc_clean=(1.0, True),
        bc_random=(1.0, True),
        bc_uap=(0.0, True),
        dp_clean=(0.9, True),
        dp_random=(0.9, True),
        dp_uap=(0.3, True),
    )
    pairs = {("dp", "bc"): 0.6, ("bc", "dp"): 0.4}
    text = "\n".join(_claims(["lift"], wb, _tr(pairs)))
    assert ": supported — 2 of 2 pairs;" in text  # against the 50-episode clean entries 1.00 and 0.90
    text = "\n".join(_claims(["lift"], wb, _tr({**pairs, ("clean", "bc"): 0.65, ("clean", "dp"): 0.45})))
    assert ": not supported — 0 of 2 pairs;" in text  # those 10 seeds were harder: 0.65 → 0.6 is no loss


def test_the_sweep_judges_ibc_robustness_by_the_share_of_clean_success_kept():
    def sweep(curves, complete=True):
        return {
            ("lift", a, e): _Stat([v] * 3 if complete else [v], 3)
            for a, vs in curves.items()
            for e, v in zip([0.0, 4.0, 16.0], vs)
        }

    text = "\n".join(
        _claims(
            ["lift"], {}, {}, sweep({"bc": [1.0, 0.4, 0.0], "ibc": [0.5, 0.5, 0.2], "dp": [0.1, 0.1, 0.0]})
        )
    )
    # IBC keeps (1.0 + 0.4) / 2 of its clean success, BC (0.4 + 0) / 2; DP (clean 0.1) has nothing to lose
    assert (
        "(e, ε sweep) IBC is the most robust across budgets (largest mean share of clean success kept over "
        "ε > 0): supported — Vanilla BC 20% kept, ε½ 4, IBC 70% kept, ε½ 16"
    ) in text
    text = "\n".join(_claims(["lift"], {}, {}, sweep({"bc": [1.0, 1.0, 0.9], "ibc": [0.5, 0.5, 0.2]})))
    assert ": not supported — Vanilla BC 95% kept, ε½ >16, IBC 70% kept, ε½ 16" in text
    text = "\n".join(_claims(["lift"], {}, {}, sweep({"bc": [1.0, 0.4, 0.0], "ibc": [0.5, 0.5, 0.2]}, False)))
    assert (
        "(e, ε sweep) IBC is the most robust" in text
        and "not judged yet, 6 of 6 sweep entries incomplete" in text
    )
    only_clean = {
        k: v for k, v in sweep({"bc": [1.0, 0.4, 0.0], "ibc": [0.5, 0.5, 0.2]}).items() if k[2] == 0.0
    }
    assert "(largest mean share of clean success kept over ε > 0): not measured" in "\n".join(
        _claims(["lift"], {}, {}, only_clean)
    )  # a sweep of ε = 0 alone has nothing to compare


def test_black_box_transfer_is_compared_across_tasks_on_the_pairs_both_measured():
    def tr(task, pairs):
        return {(task, att, tgt): _Stat([v] * 6, 6) for (att, tgt), v in pairs.items()}

    wb = {
        (t, a, "clean"): _Stat([c] * 3, 3) for t in ("lift", "can") for a, c in (("bc", 1.0), ("vqbet", 0.8))
    }
    lift = tr("lift", {("bc", "vqbet"): 0.6, ("vqbet", "bc"): 0.5, ("dp", "bc"): 0.0})
    can = tr("can", {("bc", "vqbet"): 0.4, ("vqbet", "bc"): 0.0})
    text = "\n".join(_claims(["lift", "can"], wb, {**lift, **can}))
    # over the two pairs both tasks measured (not lift's dp→bc): lift (0.25 + 0.5) / 2, can (0.5 + 1.0) / 2
    assert (
        "(lift → can) (d, harder task) black-box UAPs transfer more on the harder task (mean share of the "
        "target's clean success lost, over the black-box pairs measured on both): supported — lift 38%, can "
        "75% over 2 pairs (Vanilla BC→VQ-BeT, VQ-BeT→Vanilla BC)"
    ) in text
    assert "(lift) (d) black-box UAPs transfer" in text and "see (d, harder task) below" in text
    text = "\n".join(_claims(["can", "lift"], wb, {**tr("lift", {("bc", "vqbet"): 0.2}), **can}))
    assert (
        "(lift → can) (d, harder task)" in text
        and ": not supported — lift 75%, can 50% over 1 pair (" in text
    )
    assert "did better than clean" not in text
    text = "\n".join(_claims(["lift", "can"], wb, {**tr("lift", {("bc", "vqbet"): 1.0}), **can}))
    # a black-box UAP that raised vqbet's success from 0.8 to 1.0 counts as a loss of -25%: the line says so
    assert (
        ": supported — lift -25%, can 50% over 1 pair (Vanilla BC→VQ-BeT); the target did better than clean "
        "in 1 (lift) and 0 (can) of them, counted as negative losses"
    ) in text
    text = "\n".join(_claims(["lift", "can"], wb, {**lift, **tr("can", {("dp", "vqbet"): 0.0})}))
    assert "over the black-box pairs measured on both): not measured" in text
    assert "needs another task's cells (not run here)" in "\n".join(_claims(["lift"], wb, lift))


def test_a_task_with_a_second_seed_under_way_is_judged_again_on_its_first_seed(tmp_path):
    import json
    import re

    from torchrl_uap.collectors import test_seeds
    from torchrl_uap.study.report.claims import _first_seed_claims
    from torchrl_uap.study.report.tables import _transfer, _whitebox

    n, h, e = 10, 200, 16.0
    profile = {"horizon": h, "image_size": 32, "encoder": "small_cnn"}

    def cell(success):  # a stored cell: its mean and, for the paired clean reference, its test seeds
        return {
            "success": success,
            "failed": 0,
            "by_seed": {s: float(i < success * n) for i, s in enumerate(test_seeds(n))},
        }

    cells, seeds = {}, {"lift": [0], "can": [0, 1]}
    clean = {"lift": {"bc": 1.0, "vqbet": 0.8}, "can": {"bc": 1.0, "vqbet": 1.0}}
    black = {
        "lift": {("bc", "vqbet"): 0.6, ("vqbet", "bc"): 0.5},
        "can": {("bc", "vqbet"): 0.4, ("vqbet", "bc"): 0.0},
    }
    for t in seeds:
        for name in ("whitebox", "transfer"):
            (tmp_path / t / "manifests").mkdir(parents=True, exist_ok=True)
            (tmp_path / t / "manifests" / f"{name}.json").write_text(
                json.dumps(
                    {
                        "experiment": {"name": name, "eps255": e, "episodes": n},
                        "profile": profile,
                        "train_seeds": seeds[t],
                        "algorithms": ["bc", "vqbet"],
                    }
                )
            )
        cells[t] = {}
        for a, c in clean[t].items():
            cells[t].update(
                {
                    ("clean", None, a, 0, 0.0, n, h): cell(c),
                    ("random", None, a, 0, e, n, h): cell(c),
                    (a, 0, a, 0, e, n, h): cell(0.0),
                }
            )
        for (att, tgt), v in black[t].items():
            cells[t][(att, 0, tgt, 0, e, n, h)] = cell(v)
    cells["can"][("clean", None, "vqbet", 1, 0.0, n, h)] = cell(1.0)  # can's seed 1: one cell so far
    root, tasks = tmp_path, ["lift", "can"]
    wb, tr = _whitebox(root, tasks, cells)[1], _transfer(root, tasks, cells, None)[1]
    text = "\n".join(_first_seed_claims(root, tasks, cells, wb, tr))
    assert "(lift, seed 0 alone)" not in text.replace("(lift → can, seed 0 alone)", "")  # lift is complete
    assert (
        "- (can, seed 0 alone) (a) white-box UAPs collapse BC, LSTM-GMM, DP, VQ-BeT (UAP ≤ half of clean): "
        "supported — Vanilla BC 1.00→0.00, VQ-BeT 1.00→0.00"
    ) in text
    assert "- (can, seed 0 alone) (d) black-box UAPs transfer" in text and "more on harder tasks" not in text
    # lift (0.25 + 0.5) / 2 lost, can (0.6 + 1.0) / 2, both on seed 0
    assert (
        "- (lift → can, seed 0 alone) (d, harder task) black-box UAPs transfer more on the harder task (mean "
        "share of the target's clean success lost, over the black-box pairs measured on both): supported — "
        "lift 38%, can 80% over 2 pairs"
    ) in text
    # beside the paper's numbers, the incomplete can is judged on its first seed alone, and says so
    from torchrl_uap.study.report.claims import _against_paper
    from torchrl_uap.study.report.tables import _first_seed_entries

    incomplete, first = _first_seed_entries(root, tasks, cells, wb, tr)
    assert incomplete == ["can"] and sorted(first) == ["can", "lift"] and first["can"][0] == 0

    def beside(**alone):  # the table's rows, the paper's shares of redraws left out
        return re.sub(
            r" · \d+%(, one training seed)?", "", "\n".join(_against_paper(tasks, wb, tr, alone=alone))
        )

    assert "| can: paper | can: here |\n" in beside()  # on its complete entries: none yet
    assert (
        "| (a) white-box collapses BC, LSTM-GMM, DP, VQ-BeT | supported | supported | supported | not "
        "measured |" in beside()
    )
    assert "| can: paper | can: here (seed 0 alone) |\n" in beside(can=first["can"])
    assert (
        "| (a) white-box collapses BC, LSTM-GMM, DP, VQ-BeT | supported | supported | supported | supported |"
        in beside(can=first["can"])
    )
    assert (
        "| (d) more on the harder task | – | – | supported (20% → 44% over 16) | supported (38% → 80% over "
        "2) |" in beside(can=first["can"])
    )
    first["can"][1][("can", "vqbet", "uap")].values[:] = [0.9]  # can's VQ-BeT, seed 0, now holds: (a) differs
    assert "; (can, seed 0 alone) (a): paper supported, here not supported." in beside(can=first["can"])
    seeds["can"] = [0]  # a one-seed can: nothing to judge again
    (tmp_path / "can" / "manifests" / "whitebox.json").write_text(
        json.dumps(
            {
                "experiment": {"name": "whitebox", "eps255": e, "episodes": n},
                "profile": profile,
                "train_seeds": [0],
                "algorithms": ["bc", "vqbet"],
            }
        )
    )
    assert _first_seed_claims(root, tasks, cells, wb, tr) == []


def test_a_policy_below_min_clean_success_is_left_out_of_the_counts_and_named(tmp_path):
    import json

    from torchrl_uap.collectors import test_seeds
    from torchrl_uap.study.report.tables import _transfer, _whitebox

    def cell(success, episodes):
        return {
            "success": success,
            "failed": 0,
            "by_seed": {s: float(i < success * episodes) for i, s in enumerate(test_seeds(episodes))},
        }

    n, h, e = 10, 400, 16.0
    cells = {
        ("clean", None, "bc", 0, 0.0, n, h): cell(1.0, n),
        ("clean", None, "dp", 0, 0.0, n, h): cell(0.0, n),  # never does the task
        ("clean", None, "dp", 0, 0.0, 2 * n, h): cell(0.05, 2 * n),  # the most episodes: this one is read
        ("random", None, "bc", 0, e, n, h): cell(1.0, n),
        ("bc", 0, "bc", 0, e, n, h): cell(0.0, n),
        ("random", None, "bc", 0, e, 5, h): cell(0.8, 5),
    }

    def render(floor):
        for name, episodes in (("whitebox", n), ("transfer", 5)):
            (tmp_path / "square" / "manifests").mkdir(parents=True, exist_ok=True)
            (tmp_path / "square" / "manifests" / f"{name}.json").write_text(
                json.dumps(
                    {
                        "experiment": {"name": name, "eps255": e, "episodes": episodes},
                        "min_clean_success": floor,
                        "profile": {"horizon": h, "image_size": 84, "encoder": "small_cnn"},
                        "train_seeds": [0],
                        "algorithms": ["bc", "dp"],
                    }
                )
            )
        (wb_lines, wb), (tr_lines, tr) = (
            f(tmp_path, ["square"], {"square": cells}, None) for f in (_whitebox, _transfer)
        )
        return "\n".join(wb_lines + tr_lines + _claims(["square"], wb, tr)), wb, tr

    text, wb, tr = render(0.2)
    assert (
        "4/4 cells run; not attacked, nor used to attack (clean success below min_clean_success=0.2; their "
        "cells not counted): DP seed 0 (0.05)"
    ) in text
    assert "1/1 cells run; not attacked" in text  # transfer: random → BC; DP's column and row not planned
    assert wb[("square", "dp", "uap")].expected == 0 and tr[("square", "bc", "dp")].expected == 0
    assert (
        "(a) white-box UAPs collapse BC, LSTM-GMM, DP, VQ-BeT (UAP ≤ half of clean): supported — "
        "Vanilla BC 1.00→0.00 (LSTM-GMM, VQ-BeT not measured yet); below 0.2 clean success, nothing to "
        "collapse: DP 0.00" in text
    )  # Table I's 10-episode clean cell
    # without a floor (an older manifest) DP's attacked cells count as not run yet
    text, wb, _ = render(None)
    assert (
        "4/6 cells run" in text and "not attacked" not in text and wb[("square", "dp", "uap")].expected == 1
    )
    assert "(LSTM-GMM, VQ-BeT not measured yet)" in text  # (a)'s own rule: DP below 0.2 clean says nothing


def test_the_claims_state_the_sampling_noise_of_each_tables_cells(tmp_path):
    import json

    from torchrl_uap.study.report.load import _episodes

    for name, episodes in (("whitebox", 50), ("transfer", 10)):
        for task, extra in (("lift", 0), ("can", 5)):  # tasks that differ: the smaller count bounds the noise
            (tmp_path / task / "manifests").mkdir(parents=True, exist_ok=True)
            (tmp_path / task / "manifests" / f"{name}.json").write_text(
                json.dumps({"experiment": {"name": name, "episodes": episodes + extra}})
            )
    episodes = _episodes(tmp_path, ["lift", "can", "square"])  # square: no manifests, nothing to add
    assert episodes == {"Table I": 50, "Table II": 10}
    text = "\n".join(_claims(["lift"], {}, {}, episodes=episodes))
    assert (
        "binomial standard error of at most 0.5/√n: 0.07 for Table I's 50-episode cells, 0.16 for Table II's "
        "10-episode cells, before the mean over seeds or pairs"
    ) in text
    assert "binomial standard error" not in "\n".join(_claims(["lift"], {}, {}))


def test_table_one_is_set_beside_the_papers_own_numbers():
    from torchrl_uap.study.paper import PAPER_TABLE_I
    from torchrl_uap.study.report.tables import _beside_paper

    wb = _wb(bc_clean=(0.98, True), bc_uap=(0.0, True), ibc_clean=(0.5, False), ibc_uap=(0.2, False))
    wb[("lift", "dp", "clean")], wb[("lift", "dp", "uap")] = _Stat([0.12], 1), _Stat([], 0)  # below the floor
    text = "\n".join(_beside_paper(["lift", "square"], wb))  # square: nothing measured, no columns
    assert "| BC policy | lift: paper | lift: here |" in text
    assert "| Vanilla BC | 0.97(0.02) → 0.07(0.08) | 0.98(0.00) → 0.00(0.00) |" in text
    assert "| IBC | 0.76(0.10) → 0.69(0.10) | 0.50 [1/3] → 0.20 [1/3] |" in text
    assert "| DP | 1.00(0.00) → 0.47(0.34) | 0.12 → not attacked (clean below the floor) |" in text
    assert len(PAPER_TABLE_I) == 3 and all(len(v) == 5 for v in PAPER_TABLE_I.values())
    assert _beside_paper(["lift"], {}) == []  # no Table I yet: no section


def test_table_two_is_set_beside_the_papers_own_numbers():
    from torchrl_uap.study.report.tables import _transfer_beside_paper

    tr = _tr({("random", "bc"): 0.9, ("bc", "bc"): 0.1, ("dp", "bc"): 0.5, ("bc", "dp"): 0.6})
    tr[("lift", "clean", "bc")] = _Stat([1.0] * 3, 3)  # the reference row is not an attacker
    text = "\n".join(_transfer_beside_paper(["lift", "can"], tr))  # can: nothing measured, no table
    assert "### Table II beside the paper's — lift" in text and "— can" not in text
    assert "| attacker \\ target (paper · here) | Vanilla BC | DP |" in text
    assert "| Random | 1.00 · 0.90(0.00) | 1.00 · – |" in text
    assert "| Vanilla BC | 0.77 · 0.10(0.00) | 1.00 · 0.60(0.00) |" in text  # grey-box; then black-box on DP
    assert "| DP | 0.93 · 0.50(0.00) | 0.97 · – |" in text and "| Clean" not in text


def test_each_claim_is_judged_by_the_same_rule_on_the_papers_numbers_and_differing_verdicts_are_named():
    import re

    from torchrl_uap.study.report.claims import _against_paper

    wb = _wb(
        bc_clean=(1.0, True),
        bc_random=(0.95, True),
        bc_uap=(0.0, True),
        dp_clean=(0.9, True),
        dp_random=(0.9, True),
        dp_uap=(0.3, True),
    )
    tr = _tr(
        {("bc", "bc"): 0.2, ("dp", "bc"): 0.3, ("dp", "dp"): 0.5, ("bc", "dp"): 0.4}
    )  # both black-box pairs hurt
    text = "\n".join(_against_paper(["lift", "can"], wb, tr))  # can: nothing measured here, no columns
    # the paper's verdicts carry the share of redraws that keep them; these entries know no episodes: none
    # here
    text = re.sub(r" · (\d+)%", lambda m: " · N%" if m[1] != "100" else " · 100%", text)
    assert "| claim | lift: paper | lift: here |" in text and "can: paper" not in text
    # the paper's Lift DP, 1.00 → 0.47, is just inside "UAP ≤ half of clean": redraws of its 150 episodes
    # turn it
    assert "| (a) white-box collapses BC, LSTM-GMM, DP, VQ-BeT | supported · N% | supported |" in text
    # the paper's Lift LSTM-GMM loses 0.54 to random noise, more than half of the 0.95 its UAP takes
    assert "| (b) random noise hurts far less | not supported · N% | supported |" in text
    assert (
        "- (lift, paper) (b) random noise of the same ε hurts far less (its drop ≤ half the UAP's): not "
        "supported — Vanilla BC random 1.00, DP random 1.00, LSTM-GMM random 0.41, VQ-BeT random 1.00" in text
    )
    # of the paper's 20 black-box pairs on Lift only those onto LSTM-GMM lose 0.1 of its clean success, by far
    assert (
        "| (d) black-box UAPs transfer | not supported (4 of 20 pairs) · 100% | supported (2 of 2 pairs) |"
        in text
    )
    # no IBC here: not a difference; the paper's own (e) turns in a few redraws of its seeds (its DP's UAP
    # success, 0.47 ± 0.34 over seeds, drawn near 1 leaves DP a smaller drop than IBC's 0.07)
    assert "| (e) IBC looks robust | supported · N% | not measured |" in text
    assert (
        "Verdicts that differ ('not measured' on either side is not a difference): (lift) (b): paper not "
        "supported · N%, here supported; (lift) (d): paper not supported (4 of 20 pairs) · 100%, here "
        "supported (2 of 2 pairs)." in text
    )
    # (d) keeps its verdict in every redraw of the paper's and has no episodes to redraw here; (b) turns in
    # some
    assert (
        "Of these, firm on both sides (≥ 90% of redraws): (lift) (d); within the noise on at least one side: "
        "(lift) (b)." in text
    )
    assert "(d) more on the harder task" not in text  # one task: no pair of tasks
    assert _against_paper(["lift"], {}, {}) == []  # nothing measured: no section


def test_stability_is_the_share_of_episode_redraws_that_keep_a_verdict():
    from torchrl_uap.study.report.verdicts import _judge, _stability

    def judged(uap):  # Vanilla BC alone, 50 episodes per seed: (a) asks UAP ≤ half of clean
        wb = {
            ("lift", "bc", k): _Stat([v] * 3, 3, [50] * 3)
            for k, v in (("clean", 0.8), ("random", 0.8), ("uap", uap))
        }
        return {k: f.share for k, f in _stability(["lift"], wb, {}, _judge(["lift"], wb, {})[1]).items()}

    assert judged(0.0)[("lift", "a")] == 1.0  # far inside the rule: no redraw turns it
    assert 0.3 < judged(0.4)[("lift", "a")] < 0.8  # on its edge: redraws fall on either side
    assert ("lift", "c") not in judged(0.0)  # not measured: nothing to keep
    assert judged(0.4) == judged(0.4)  # seeded: the same report each time

    def transferred(
        same, other
    ):  # one black-box pair onto Vanilla BC, and BC's clean reference on 10 test seeds
        tr = {
            ("lift", "clean", "bc"): _Stat([0.5], 1, [same]),
            ("lift", "dp", "bc"): _Stat([0.5], 1, [other]),
        }
        verdicts = _judge(["lift"], {}, tr)[1]
        assert verdicts[("lift", "d")] == "not supported (0 of 1 pairs)"
        return _stability(["lift"], {}, tr, verdicts)[("lift", "d")].share

    # the UAP changed no episode: redrawn on the same initial conditions the pair never loses 0.1 (a clean
    # success well above the floor: a redraw below it would leave the pair out)
    outcomes = {seed: float(seed % 4 != 0) for seed in range(10)}
    # (but in the rare draw of only its failing seeds, whose clean success falls below the floor: no pair)
    assert transferred(outcomes, dict(outcomes)) >= 0.99
    # drawn apart (only the episodes' number known), the same two rates often differ by 0.1
    assert transferred(10, 10) < 0.9
    # the claim lines end with their share, where there is one
    wb = {
        ("lift", "bc", k): _Stat([v] * 3, 3, [50] * 3)
        for k, v in (("clean", 0.8), ("random", 0.8), ("uap", 0.4))
    }
    lines = _claims(["lift"], wb, {}, firm=_stability(["lift"], wb, {}, _judge(["lift"], wb, {})[1]))
    assert any(
        line.startswith("- (lift) (a) ")
        and line.endswith(f"[kept in {judged(0.4)[('lift', 'a')]:.0%} of redraws]")
        for line in lines
    )
    assert any(line.startswith("- (lift) (c) ") and line.endswith(": not measured") for line in lines)
    assert (
        f"Verdicts within the noise of seeds and episodes (kept in fewer than 90% of redraws, judged by "
        "fewer than 50% of them, or resting on one training seed): "
        f"(lift) (a) {judged(0.4)[('lift', 'a')]:.0%}." in lines
    )
    # entries without their episodes (stored before they were recorded, or built by hand): nothing to redraw
    bare = _wb(bc_clean=(0.8, True), bc_random=(0.8, True), bc_uap=(0.4, True))
    assert _stability(["lift"], bare, {}, _judge(["lift"], bare, {})[1]) == {}


def test_the_redraws_resample_training_seeds_then_episodes():
    import numpy as np

    from torchrl_uap.study.report.stats import _redrawn, _stat
    from torchrl_uap.study.report.verdicts import _judge, _stability

    # Vanilla BC on three training seeds that disagree: the UAP halves seed 0 and 1, and leaves seed 2 as it
    # was
    episodes = {seed: 1.0 for seed in range(50)}
    cells = {}
    for s, uap in ((0, 0.0), (1, 0.0), (2, 1.0)):
        cells[("clean", None, "bc", s, 0.0, 50, 200)] = {"success": 1.0, "by_seed": episodes}
        cells[("random", None, "bc", s, 16.0, 50, 200)] = {"success": 1.0, "by_seed": episodes}
        cells[("bc", s, "bc", s, 16.0, 50, 200)] = {"success": uap, "by_seed": {k: uap for k in range(50)}}
    wb = {
        ("lift", "bc", g): _stat(cells, [k for k in cells if (k[0] == g if g != "uap" else k[0] == "bc")])
        for g in ("clean", "random", "uap")
    }
    assert wb[("lift", "bc", "uap")].seeds == [(("bc", 0),), (("bc", 1),), (("bc", 2),)]
    verdicts = _judge(["lift"], wb, {})[1]
    # the episodes alone leave every seed where it was: (a) (UAP 0.33 ≤ half of clean 1.0) never turns
    rng = np.random.default_rng(0)
    assert all(
        again[("lift", "bc", "uap")].mean == wb[("lift", "bc", "uap")].mean
        for again in (_redrawn(rng, wb, seeds=False)[0] for _ in range(20))
    )
    # seeds redrawn: three draws of seed 2 alone (or two of it) give a UAP that no longer halves success
    firm = _stability(["lift"], wb, {}, verdicts)[("lift", "a")].share
    assert 0.5 < firm < 0.9
    # a redrawn entry stays complete, and its seeds move together with the same seeds' clean entry
    again = _redrawn(np.random.default_rng(1), wb)[0]
    assert all(e.complete for e in again.values())
    assert again[("lift", "bc", "uap")].seeds == again[("lift", "bc", "clean")].seeds
    # a transferred UAP's value counts as often as its source's draws times its target's
    pair = {("dp", 1, "bc", 0, 16.0, 50, 200): {"success": 0.5, "by_seed": episodes}}
    assert _stat(pair, list(pair)).seeds == [(("bc", 0), ("dp", 1))]


def test_a_papers_mean_near_one_is_redrawn_around_itself_not_pulled_inwards():
    import numpy as np

    from torchrl_uap.study.report.stats import _redrawn

    # a paper cell of 3 seeds, 0.96 ± 0.06 over 150 episodes: its seeds' rates stay in [0, 1] and centred
    paper = {("square", "dp", "clean"): _Stat([0.96], 1, [150], spread=(3, 0.06))}
    rng = np.random.default_rng(0)
    means = [_redrawn(rng, paper)[0][("square", "dp", "clean")].mean for _ in range(4000)]
    assert abs(float(np.mean(means)) - 0.96) < 0.004
    assert 0.0 <= min(means) and max(means) <= 1.0
    # its seeds' spread is there: wider than 150 binomial episodes alone
    assert float(np.std(means)) > (0.96 * 0.04 / 150) ** 0.5 * 1.5


def test_the_earlier_protocols_verdicts_are_set_beside_these_with_what_changed(tmp_path):
    import json
    import shutil

    from torchrl_uap.resources import study_archive
    from torchrl_uap.study.report.earlier import against_earlier, earlier_entries

    earlier = study_archive()  # the first CPU protocol's archived Lift cells
    now = tmp_path / "now"
    shutil.copytree(earlier / "lift" / "manifests", now / "lift" / "manifests")
    for file in (now / "lift" / "manifests").glob("*.json"):
        manifest = json.loads(file.read_text())
        manifest["profile"]["horizon"] = 400
        file.write_text(json.dumps(manifest))
    wb, tr, sw, _ = earlier_entries(earlier, ["lift"], tmp_path / "none")
    page = "\n".join(against_earlier(now, earlier, ["lift"], wb, tr, None))
    assert "| lift | (b) random noise hurts far less | supported · 100% | supported · 100% | no |" in page
    assert "Why, in numbers" not in page and "`profile.horizon` 200 → 400" in page
    # BC's UAP no longer collapses it (every seed's attacked success as high as its clean): (a) turns
    bc_clean = wb[("lift", "bc", "clean")]
    wb[("lift", "bc", "uap")] = _Stat(
        list(bc_clean.values), bc_clean.expected, bc_clean.episodes, bc_clean.seeds
    )
    page = "\n".join(against_earlier(now, earlier, ["lift"], wb, tr, None))
    row = next(line for line in page.splitlines() if line.startswith("| lift | (a)"))
    assert "| supported · " in row and "| not supported" in row and row.endswith(" |") and "yes" in row
    assert "- (lift, earlier) (a)" in page and "- (lift) (a)" in page  # the numbers behind both
    # and the reason where the profile records one (verdict_changes), marked where the change is not firm
    from torchrl_uap.study.report.stats import _Firmness

    why = {"lift": {"a": "its seeds retrained", "b": "noise crafted otherwise"}}
    firm = {("lift", c): _Firmness(1.0, 200, 200) for c in "abcde"}  # this side's verdicts all kept
    page = "\n".join(against_earlier(now, earlier, ["lift"], wb, tr, firm, reasons=why))
    assert "| yes, within the noise |" in page  # (a): the earlier side's verdict was not firm
    assert "- (lift) (a) why it changed (a change within the noise or on part of the plan): its seeds" in page
    # a firm change: (b), once noise hurts as much as each policy's UAP
    moved = {
        **wb,
        **{("lift", a, "random"): wb[("lift", a, "uap")] for a in ("lstm_gmm", "ibc", "dp", "vqbet")},
    }
    moved[("lift", "bc", "random")] = earlier_entries(earlier, ["lift"], tmp_path / "none")[0][
        ("lift", "bc", "uap")
    ]
    page = "\n".join(against_earlier(now, earlier, ["lift"], moved, tr, firm, reasons=why))
    assert (
        "| lift | (b) random noise hurts far less | supported · 100% | not supported · 100% | **yes** |"
        in page
    )
    assert "- (lift) (b) why it changed: noise crafted otherwise" in page
    page = "\n".join(against_earlier(now, earlier, ["lift"], moved, tr, firm))  # none recorded: said so
    assert "- (lift) (b) why it changed: no reason is recorded yet (`verdict_changes` in the profile)" in page
    # while this study's plan has entries still to run, a change is on part of the plan, never firm
    wb[("lift", "dp", "uap")] = _Stat([], 3)
    page = "\n".join(against_earlier(now, earlier, ["lift"], wb, tr, None))
    row = next(line for line in page.splitlines() if line.startswith("| lift | (a)"))
    assert row.endswith("| yes, on part of the plan |")
    assert "- (lift) incomplete entries, left out of the verdicts below: Table I DP" in page
    # the earlier ε sweep's form of (e) is set beside this one's
    page = "\n".join(against_earlier(now, earlier, ["lift"], wb, tr, None, sw))
    assert "| lift | (e) IBC keeps the most on the ε sweep | " in page
    # and where it changed (every other algorithm's swept UAPs now take everything), both judgements' numbers
    swept = {
        k: _Stat([0.0] * len(v.values), v.expected) if k[1] != "ibc" and k[2] > 0 else v
        for k, v in sw.items()
    }
    page = "\n".join(against_earlier(now, earlier, ["lift"], wb, tr, None, swept))
    assert (
        "- (lift, earlier) (e, ε sweep) IBC is the most robust" in page and "- (lift) (e, ε sweep) " in page
    )


def _cells(algo, values, kind="clean", eps=0.0, episodes=None):
    """Stored cells of ``algo``'s training seeds: ``{seed: success}`` (a white-box UAP for ``kind="uap"``),
    with 50 test episodes each (``episodes``: their outcomes, else all alike)."""

    def key(s):
        return ("clean", None, algo, s, 0.0, 50, 400) if kind == "clean" else (algo, s, algo, s, eps, 50, 400)

    return {
        key(s): {"success": v, "by_seed": episodes(s) if episodes else {k: v for k in range(50)}}
        for s, v in values.items()
    }


def test_a_clean_success_is_set_against_its_uap_over_the_same_policies():
    from torchrl_uap.study.report.stats import _stat
    from torchrl_uap.study.report.verdicts import _task_claims

    # seed 2 fell below the clean floor and was not attacked: (a) compares seeds 0 and 1 with their own clean
    clean, uap = _cells("bc", {0: 1.0, 1: 1.0, 2: 0.1}), _cells("bc", {0: 0.45, 1: 0.45}, "uap", 16.0)
    wb = {
        ("lift", "bc", "clean"): _stat(clean, list(clean)),
        ("lift", "bc", "random"): _stat(clean, list(clean)[:2]),
        ("lift", "bc", "uap"): _stat(uap, list(uap)),
    }
    lines, _, short = _task_claims("lift", wb, {})
    assert short["a"] == "supported"  # 0.45 ≤ half of 1.00; against the 3-seed mean 0.70 it would not be
    assert any("Vanilla BC 1.00→0.45" in line for line in lines)
    # each attacked policy weighted as often as the entry holds it: a grey-box entry holds seed 0 twice
    from torchrl_uap.study.report.stats import _paired_mean

    reference = _Stat([1.0, 0.0], 2, None, [(("bc", 0),), (("bc", 1),)])
    grey = _Stat([0.0] * 3, 3, None, [(("bc", 0), ("bc", 1)), (("bc", 0), ("bc", 2)), (("bc", 1), ("bc", 0))])
    assert _paired_mean(reference, grey) == 2 / 3


def test_the_rules_hold_at_their_thresholds_and_leave_out_targets_with_nothing_to_lose():
    from torchrl_uap.study.report.verdicts import _task_claims

    wb = _wb(
        bc_clean=(0.3, True), bc_random=(0.3, True), bc_uap=(0.2, True),
        ibc_clean=(0.4, True), ibc_random=(0.4, True), ibc_uap=(0.3, True),
        dp_clean=(0.9, True), dp_random=(0.9, True), dp_uap=(0.7, True),
    )  # fmt: skip
    # a drop of exactly 0.1 is one (0.3 − 0.2 < 0.1 in floating point); the black-box pair loses 0.9 → 0.8
    tr = _tr({("clean", "dp"): 0.9, ("bc", "dp"): 0.8, ("dp", "dp"): 0.5})
    _, _, short = _task_claims("lift", wb, tr)
    assert short["b"] == "supported"  # BC is hurt by 0.1 and random noise does not hurt it
    assert short["d"] == "supported (1 of 1 pairs)"
    # (e) as the paper words it: IBC loses 0.10, the least (relative to clean, DP's 22% is less than its 25%)
    assert short["e"] == "supported"
    # a target of 0.15 clean success has nothing to lose: no column of (c), no pair of (d)
    low = _tr({("clean", "bc"): 0.15, ("dp", "bc"): 0.1, ("bc", "bc"): 0.1})
    _, _, short = _task_claims("lift", wb, low)
    assert (short["c"], short["d"]) == ("not measured", "not measured")


def test_the_episodes_are_redrawn_within_each_drawn_policy():
    import numpy as np

    from torchrl_uap.study.report.stats import _redrawn, _stat

    def outcomes(s):
        return {k: float((k + s) % 3 != 0) for k in range(50)}

    clean = _cells("bc", {0: 0.66, 1: 0.66}, episodes=outcomes)
    uap = _cells("bc", {0: 0.66, 1: 0.66}, "uap", 16.0, episodes=outcomes)  # the UAP changed nothing
    wb = {("lift", "bc", "clean"): _stat(clean, list(clean)), ("lift", "bc", "uap"): _stat(uap, list(uap))}
    rng, twice = np.random.default_rng(0), 0
    for _ in range(30):
        again = _redrawn(rng, wb)[0]
        c, u = again[("lift", "bc", "clean")], again[("lift", "bc", "uap")]
        assert c.values == u.values  # the same policy's cells on the same initial conditions move together
        if c.seeds[0] == c.seeds[1]:  # one seed drawn twice: two draws of its episodes, not one copied
            twice += 1
            assert c.values[0] != c.values[1]
    assert twice > 0


def test_a_redraw_that_leaves_an_entry_no_value_does_not_judge_what_reads_it():
    import collections

    import numpy as np

    from torchrl_uap.study.report.stats import _redrawn, _stat

    clean = _cells("bc", {0: 1.0, 1: 1.0, 2: 1.0})
    grey = {("bc", i, "bc", j, 16.0, 10, 400): {"success": 0.1 * (i + j), "by_seed": None} for i in range(3)
            for j in range(3) if i != j}  # fmt: skip
    wb = {("lift", "bc", "clean"): _stat(clean, list(clean))}
    tr = {("lift", "bc", "bc"): _stat(grey, list(grey))}
    rng, alone = np.random.default_rng(0), 0
    for _ in range(100):  # 1 in 9 seed draws of 3 seeds draws one seed alone: no grey-box pair is left
        lost: set = set()
        again_wb, again_tr = _redrawn(rng, wb, tr, lost=lost)
        counts = collections.Counter(p[0][1] for p in again_wb[("lift", "bc", "clean")].seeds)
        pairs = collections.Counter(p for p in again_tr[("lift", "bc", "bc")].seeds)
        assert all(n == counts[p[0][1]] * counts[p[1][1]] for p, n in pairs.items())  # the product rule
        if len(counts) == 1:  # not its values once each (which would make it look firmer): empty, and lost
            alone += 1
            assert again_tr[("lift", "bc", "bc")].values == [] and lost == {(1, ("lift", "bc", "bc"))}
        else:
            assert lost == set()
    assert alone > 0
    # a one-seed entry among three-seed ones (an ε sweep of seed 0): a draw without seed 0 empties it,
    # and the others are drawn as before, not only among the draws that hold seed 0
    one = {("lift", "bc", 16.0): _stat(clean, list(clean)[:1])}
    held = 0
    for _ in range(300):
        lost = set()
        _redrawn(rng, wb, {}, one, lost=lost)
        held += (2, ("lift", "bc", 16.0)) not in lost
    assert 0.55 < held / 300 < 0.85  # seed 0 is drawn in 1 − (2/3)³ = 70% of draws


def test_a_draw_without_a_grey_box_pair_leaves_out_only_the_verdicts_that_read_it():
    from torchrl_uap.study.report.stats import _stat
    from torchrl_uap.study.report.verdicts import _judge, _stability

    # five algorithms of two seeds each: a draw with one seed of an algorithm empties its grey-box entry,
    # which only (c) reads; (d) reads the black-box pairs and the clean references, never emptied
    algos = ["bc", "lstm_gmm", "ibc", "dp", "vqbet"]
    wb, tr = {}, {}
    for a in algos:
        clean = _cells(a, {0: 0.9, 1: 0.9})
        uap = _cells(a, {0: 0.1, 1: 0.1}, "uap", 16.0)
        wb[("lift", a, "clean")], wb[("lift", a, "uap")] = _stat(clean, list(clean)), _stat(uap, list(uap))
        wb[("lift", a, "random")] = _stat(clean, list(clean))
        tr[("lift", "clean", a)] = _stat(clean, list(clean))
        for att in algos:
            pairs = [(i, j) for i in range(2) for j in range(2) if att != a or i != j]
            hit = 6 if att == a else 10
            cells = {(att, i, a, j, 16.0, 20, 400): {"success": hit / 20, "by_seed": {k: float(k < hit)
                     for k in range(20)}} for i, j in pairs}  # fmt: skip
            tr[("lift", att, a)] = _stat(cells, list(cells))
    verdicts = _judge(["lift"], wb, tr)[1]
    assert verdicts[("lift", "c")].startswith("supported") and verdicts[("lift", "d")].startswith("supported")
    firm = _stability(["lift"], wb, tr, verdicts, draws=100)
    assert firm[("lift", "d")].judged == firm[("lift", "a")].judged == 100  # every draw judges them
    c = firm[("lift", "c")]  # both seeds drawn for all five in (1/2)^5 of the draws
    assert c.judged < 20 and not c.firm and f"of the {c.judged} of 100 redraws" in c.kept()
    lines = _claims(["lift"], wb, tr, firm=firm)
    assert any(
        line.startswith("- (lift) (d) ") and line.endswith("[kept in 100% of redraws; 2 training seeds]")
        for line in lines
    )  # two seeds: said with the share
    assert f"(lift) (c) 100% of {c.judged}" in lines[-2]  # not firm: too few redraws can judge it


def test_the_sweep_verdict_has_its_firmness():
    from torchrl_uap.study.report.verdicts import _judge, _stability

    def sweep(curves):
        return {
            ("lift", a, e): _Stat([v], 1, [{k: float(k < 50 * v) for k in range(50)}], [((a, 0),)])
            for a, vs in curves.items()
            for e, v in zip([0.0, 4.0, 16.0], vs)
        }

    sw = sweep({"bc": [1.0, 0.4, 0.0], "ibc": [0.5, 0.5, 0.2]})
    verdicts = _judge(["lift"], {}, {}, sw)[1]
    assert verdicts[("lift", "e, ε sweep")] == "supported"
    firm = _stability(["lift"], {}, {}, verdicts, sw)
    assert firm[("lift", "e, ε sweep")].share > 0.9  # IBC keeps 70%, BC 20%: far from the edge
    assert not firm[("lift", "e, ε sweep")].firm  # but on one training seed: its episodes' noise alone
    lines = _claims(["lift"], {}, {}, sw, firm=firm)
    assert any(
        "(e, ε sweep)" in line and line.endswith("of redraws; one training seed: its episodes' noise only]")
        for line in lines
    )
    two = {k: _Stat(v.values * 2, 2, v.episodes * 2, [((k[1], 0),), ((k[1], 1),)]) for k, v in sw.items()}
    firm = _stability(["lift"], {}, {}, _judge(["lift"], {}, {}, two)[1], two)
    assert firm[("lift", "e, ε sweep")].firm and firm[("lift", "e, ε sweep")].seeds == 2


def test_the_crafting_table_shows_both_tries_of_a_strength_check_and_their_time():
    from torchrl_uap.attacks.crafting import crafting_seconds
    from torchrl_uap.study.report.tables import _strength

    tries = {
        "first": {"epochs": 10, "loss_rise": 0.12, "val_success": 0.4, "head_to_head": 0.5, "seconds": 600.0},
        "stronger": {
            "epochs": 30,
            "loss_rise": 0.4,
            "val_success": 0.1,
            "head_to_head": 0.2,
            "seconds": 1800.0,
        },
    }
    meta = {
        "craft_seconds": 1700.0,
        "select_seconds": 100.0,
        "strengthened": {"kept": "stronger", "min_rise": 0.25, "tries": tries},
    }
    assert _strength(meta) == "first 10 ep, +12%, 0.50 · stronger 30 ep, +40%, 0.20 → stronger"
    assert crafting_seconds(meta) == 2400.0  # both tries, not the kept one's alone
    once = {
        "strengthened": {
            "kept": "first",
            "min_rise": 0.25,
            "tries": {"first": {**tries["first"], "loss_rise": 0.3}},
        }
    }
    assert _strength(once) == "rose 30% ≥ 25%: once" and _strength({}) == "–"
    targeted = {"strengthened": {**once["strengthened"], "targeted": True}}
    targeted["strengthened"]["tries"] = {"first": {**tries["first"], "loss_rise": -0.3}}
    assert _strength(targeted) == "fell 30% ≥ 25%: once"  # a targeted UAP descends its loss


def test_clean_success_is_set_against_the_protocols_targets_with_a_missed_ones_reason_and_curves(tmp_path):
    import json

    from torchrl_uap.study.report.tables import _targets

    (tmp_path / "lift" / "manifests").mkdir(parents=True)
    manifest = {"algorithms": ["bc", "dp", "ibc", "vqbet"], "train_seeds": [0, 1]}
    manifest["profile"] = {"encoder": "x"}
    (tmp_path / "lift" / "manifests" / "whitebox.json").write_text(json.dumps(manifest))
    policies = tmp_path / "policies"
    runs = [("dp", 0, [0.4, 0.7]), ("dp", 1, [0.5, 0.6]), ("bc", 0, [1.0, 0.95]), ("dp", 5, [0.1, 0.1])]
    for algo, seed, curve in runs:  # seed 5 is not the study's: left out
        run = policies / f"lift_{algo}_x_seed{seed}"
        run.mkdir(parents=True)
        history = [{"epoch": i + 1, "step": 2500 * (i + 1), "val_success": v} for i, v in enumerate(curve)]
        run.joinpath("summary.json").write_text(
            json.dumps({"epochs": 2, "best_val_success": max(curve), "history": history})
        )
    wb = {
        ("lift", "bc", "clean"): _Stat([0.98, 0.96], 2),  # met
        ("lift", "dp", "clean"): _Stat([0.70, 0.60], 2),  # missed, with its reason
        ("lift", "ibc", "clean"): _Stat([0.80], 2),  # one seed of two: not judged yet
        ("lift", "vqbet", "clean"): _Stat([0.5, 0.4], 2),  # missed, no reason given
        ("lift", "bc", "uap"): _Stat([0.0, 0.0], 2),
    }
    targets = {"lift": {"bc": 0.9, "dp": 0.9, "ibc": 0.75}}
    text = "\n".join(_targets(tmp_path, ["lift"], wb, policies, targets, {"lift": {"dp": "Too few steps."}}))
    assert "| lift | Vanilla BC | ≥ 0.90 | 0.97(0.01) | 1.00 | met |" in text
    assert "| lift | DP | ≥ 0.90 | 0.65(0.07) | 0.70, 0.60 | **missed** |" in text
    assert "| lift | IBC | ≥ 0.75 | 0.80 [1/2] | – | not yet judged (1 of 2 seeds; above so far) |" in text
    assert "| lift | VQ-BeT | – | 0.45(0.07) | – | no target: reported |" in text  # no target for it
    assert (
        "- lift, DP: 0.65 against ≥ 0.90. Too few steps. Validation curves (success on the validation seeds "
        "at each gradient step): seed 0: 0.40@2.5k, 0.70@5k; seed 1: 0.50@2.5k, 0.60@5k." in text
    )
    targets["lift"]["vqbet"] = 0.9
    text = "\n".join(_targets(tmp_path, ["lift"], wb, policies, targets))
    assert "- lift, VQ-BeT: 0.45 against ≥ 0.90. No reason is recorded yet" in text
    assert _targets(tmp_path, ["lift"], wb, policies, None) == []  # a profile without targets: no section


def test_a_transferred_uaps_cells_are_stale_once_its_source_is_retrained(tmp_path):
    import json

    from torchrl_uap.rundirs import file_digest
    from torchrl_uap.study.report.load import drop_stale

    policies = tmp_path / "policies"
    for run in ("lift_bc_x_seed0", "lift_dp_x_seed0"):
        (policies / run / "best").mkdir(parents=True)
        (policies / run / "best" / "model.safetensors").write_bytes(run.encode())
    uap = tmp_path / "study" / "lift" / "uaps" / "dp_x_seed0_eps16"
    uap.mkdir(parents=True)
    (uap / "uap.safetensors").write_bytes(b"delta")
    source = policies / "lift_dp_x_seed0" / "best"
    (uap / "config.json").write_text(
        json.dumps({"checkpoint": str(source), "weights": file_digest(source / "model.safetensors")})
    )
    target = policies / "lift_bc_x_seed0" / "best" / "model.safetensors"
    inputs = {
        str(target): file_digest(target),
        str(uap / "uap.safetensors"): file_digest(uap / "uap.safetensors"),
    }
    cells = {
        ("dp", 0, "bc", 0): {"inputs": inputs},
        ("clean", None, "bc", 0): {"inputs": {str(target): inputs[str(target)]}},
    }
    assert drop_stale(dict(cells), tmp_path / "study", "lift", policies) == 0
    (source / "model.safetensors").write_bytes(b"retrained")  # the source's weights change, its UAP does not
    left = dict(cells)
    assert drop_stale(left, tmp_path / "study", "lift", policies) == 1
    assert list(left) == [("clean", None, "bc", 0)]  # the target's own cells stand


def test_a_verdict_reads_the_entries_its_rule_judges():
    from torchrl_uap.study.report.verdicts import _reads

    a, c = _reads(("lift", "a")), _reads(("lift", "c"))
    # (a) judges BC, LSTM-GMM, DP and VQ-BeT by their clean and UAP entries: a draw that empties IBC's or a
    # random entry still judges it
    assert a(0, ("lift", "bc", "uap")) and a(0, ("lift", "dp", "clean"))
    assert not a(0, ("lift", "ibc", "uap")) and not a(0, ("lift", "bc", "random"))
    assert not a(1, ("lift", "bc", "bc")) and not a(0, ("can", "bc", "uap"))
    assert c(1, ("lift", "bc", "bc")) and c(0, ("lift", "ibc", "uap"))
