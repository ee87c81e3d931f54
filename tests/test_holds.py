"""README What holds as one family: Holm's correction against its formula, and the family read
from the committed results."""

from pathlib import Path

import pytest

from matsm.experiments import holds


def test_holm_adjusts_step_down_and_keeps_the_order():
    """p = 0.01, 0.04, 0.03, 0.005 (k = 4): sorted 0.005, 0.01, 0.03, 0.04 adjust to
    4 x 0.005 = 0.02, 3 x 0.01 = 0.03, 2 x 0.03 = 0.06, max(0.06, 0.04) = 0.06, returned in the
    order given."""
    assert holds.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holds.holm([0.9, 0.4]) == pytest.approx([0.9, 0.8]) and holds.holm([]) == []  # 2 x 0.4, then max(0.8, 0.9)


def test_the_family_is_every_claim_of_what_holds_and_holm_only_undecides():
    """Twenty claims: Table 1's four, Table 2's seven budgets, Table 3's four, Table 4's four
    ablations, box bumper's one; a claim undecided before the correction stays so, and one
    decided after it was decided before."""
    result = holds.run(Path(__file__).resolve().parents[1])
    names = [c["claim"] for c in result["claims"]]
    assert result["k"] == 20 == len(set(names))
    assert sum(n.startswith("Table 2") for n in names) == 7 and sum(n.startswith("Table 1") for n in names) == 4
    for c in result["claims"]:
        assert c["p_holm"] >= c["p"]
        if c["verdict"] == "undecided":
            assert c["after_holm"] == "undecided"
        assert c["after_holm"] in (c["verdict"], "undecided")


def test_holds_refuses_a_tree_without_the_results_in_one_line_and_writes_nothing(tmp_path, capsys):
    from matsm.cli import main

    assert main(["holds", "--root", str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "results under" in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()
