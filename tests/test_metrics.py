"""Continual-coordination metrics against hand-computed matrices (FACTS 4, the paper's App. D.1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from concordctl.evaluation import (all_metrics, average, forgetting, forward_transfer, max_forgetting_per_teammate,
                                   wilcoxon_mark, wilcoxon_test)

# row i = teammate i, column t = after training on task t (1-based in the comments)
P3 = np.array([[10.0, 4.0, 2.0],
               [6.0, 12.0, 8.0],
               [3.0, 5.0, 9.0]])


def test_three_teammates_by_hand():
    # average: last column (P_1(3) + P_2(3) + P_3(3)) / 3 = (2 + 8 + 9) / 3
    assert average(P3) == pytest.approx(19 / 3)
    # forgetting: ((P_1(3) - P_1(1)) + (P_2(3) - P_2(2))) / 2 = ((2 - 10) + (8 - 12)) / 2 = -6
    assert forgetting(P3) == pytest.approx(-6.0)
    # forward transfer: (P_2(1) + P_3(2)) / 2 = (6 + 5) / 2
    assert forward_transfer(P3) == pytest.approx(5.5)
    # max forgetting: row 1 max(10, 4, 2) - 2 = 8; row 2 max(12, 8) - 8 = 4; row 3 9 - 9 = 0
    np.testing.assert_allclose(max_forgetting_per_teammate(P3), [8.0, 4.0, 0.0])
    assert all_metrics(P3) == pytest.approx({"average": 19 / 3, "forgetting": -6.0, "forward_transfer": 5.5})


def test_four_teammates_peak_after_the_diagonal():
    P = np.array([[5.0, 9.0, 7.0, 6.0],     # learned further after its own task: peak 9 at t = 2
                  [1.0, 8.0, 8.0, 2.0],
                  [0.0, 3.0, 4.0, 4.0],
                  [2.0, 2.0, 3.0, 10.0]])
    # average (6 + 2 + 4 + 10) / 4 = 5.5
    assert average(P) == pytest.approx(5.5)
    # forgetting ((6 - 5) + (2 - 8) + (4 - 4)) / 3 = -5 / 3 (row 1 gained, row 2 forgot)
    assert forgetting(P) == pytest.approx(-5 / 3)
    # forward transfer (P_2(1) + P_3(2) + P_4(3)) / 3 = (1 + 3 + 3) / 3
    assert forward_transfer(P) == pytest.approx(7 / 3)
    # max forgetting: 9 - 6 = 3 (not the diagonal 5 - 6), 8 - 2 = 6, 4 - 4 = 0, 0
    np.testing.assert_allclose(max_forgetting_per_teammate(P), [3.0, 6.0, 0.0, 0.0])


def test_one_teammate():
    P = [[7.0]]
    assert average(P) == 7.0
    assert math.isnan(forgetting(P)) and math.isnan(forward_transfer(P))
    assert all_metrics(P) == {"average": 7.0, "forgetting": None, "forward_transfer": None}
    np.testing.assert_allclose(max_forgetting_per_teammate(P), [0.0])


def test_single_checkpoint_multitask_matrix():
    # Oracle trains on all teammates at once: one checkpoint, only the average is defined
    P = [[1.0], [2.0], [6.0]]
    assert all_metrics(P) == {"average": 3.0, "forgetting": None, "forward_transfer": None}
    assert np.isnan(max_forgetting_per_teammate(P)).all()


def test_missing_cells_only_void_the_metrics_that_need_them():
    P = P3.copy()
    P[0, 0] = np.nan                      # P_1(1): forgetting needs it, the others do not
    assert all_metrics(P) == pytest.approx({"average": 19 / 3, "forgetting": None, "forward_transfer": 5.5})
    P = P3.copy()
    P[1, 0] = np.nan                      # P_2(1): forward transfer only
    m = all_metrics(P)
    assert m["forward_transfer"] is None and m["forgetting"] == pytest.approx(-6.0)
    P = [[10.0, 4.0, None], [6.0, 12.0, None], [3.0, 5.0, None]]   # no final checkpoint (JSON nulls)
    assert all_metrics(P) == {"average": None, "forgetting": None, "forward_transfer": 5.5}
    mf = max_forgetting_per_teammate(P)
    assert np.isnan(mf).all()


def test_plasticity_is_the_mean_of_the_diagonal():
    from concordctl.evaluation import plasticity

    assert plasticity(P3) == pytest.approx((P3[0, 0] + P3[1, 1] + P3[2, 2]) / 3)
    assert plasticity([[7.0]]) == 7.0
    assert math.isnan(plasticity([[1.0], [2.0], [6.0]]))  # one multi-task checkpoint: no diagonal
    P = P3.copy()
    P[2, 2] = np.nan
    assert math.isnan(plasticity(P))
    P = P3.copy()
    P[2, 0] = np.nan  # off the diagonal: not needed
    assert plasticity(P) == pytest.approx(plasticity(P3))


def test_bad_shape():
    with pytest.raises(ValueError):
        average([1.0, 2.0])
    with pytest.raises(ValueError):
        average(np.zeros((0, 0)))


def test_wilcoxon_marks():
    ref = [10.0, 11.0, 12.0, 13.0, 14.0]
    # 5 vs 5 fully separated: z = 2.61, p = 0.009
    mark, p = wilcoxon_test([1.0, 2.0, 3.0, 4.0, 5.0], ref)
    assert mark == "-" and p == pytest.approx(0.00902, abs=1e-4)
    assert wilcoxon_mark([20.0, 21.0, 22.0, 23.0, 24.0], ref) == "+"
    assert wilcoxon_mark([1.0, 2.0, 3.0, 4.0, 5.0], ref, higher_is_better=False) == "+"
    # 3 vs 3 fully separated: rank sum 6 vs expected 10.5, sd sqrt(3*3*7/12) -> z = -1.964, p = 0.0495 < 0.05
    mark, p = wilcoxon_test([1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
    assert mark == "-" and p == pytest.approx(0.04953, abs=1e-4)
    assert wilcoxon_mark([1.0, 2.0, 3.0], [4.0, 5.0, 6.0], level=0.01) == "~"
    # overlapping samples, the reference against itself, and nothing to test
    assert wilcoxon_mark([1.0, 5.0, 3.0], [2.0, 4.0, 6.0]) == "~"
    assert wilcoxon_mark(ref, ref) == "~"
    assert wilcoxon_test([], ref) == ("~", pytest.approx(float("nan"), nan_ok=True))
    assert wilcoxon_mark([float("nan"), None], ref) == "~"
