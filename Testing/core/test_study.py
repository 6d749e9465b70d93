"""Cohort statistics: paired tests equal scipy.stats, R's V, pairing of per-tumour rows, figures."""

from __future__ import annotations

import csv
import itertools
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from liverplan import InputError, study
from liverplan.cohort.stattests import paired_t_test, signed_rank_test


def _long_rows(first, second, *, metric="resected_ml", methods=("AR", "PSR")):
    """Measurement rows of one per-patient metric: case i has first[i] and second[i]."""
    rows = []
    for index, (a, b) in enumerate(zip(first, second, strict=True)):
        rows.append({"case": f"p{index:02d}", "method": methods[0], "tumour": "", metric: a})
        rows.append({"case": f"p{index:02d}", "method": methods[1], "tumour": "", metric: b})
    return rows


def _normal_pairs(n=15, seed=3):
    rng = np.random.default_rng(seed)
    second = rng.normal(300.0, 60.0, n)
    return second + rng.normal(40.0, 25.0, n), second


# ----------------------------------------------------------------------------- the tests themselves


def test_hand_computed_signed_rank_v_and_exact_p():
    # d = 1.5, -0.5, 3, 2, -4, 6: ranks of |d| are 2, 1, 4, 3, 5, 6, so V = 2 + 4 + 3 + 6 = 15
    # and W- = 1 + 5 = 6. Under the null every sign pattern of the ranks 1..6 has probability
    # 1/64; the sums <= 6 (mirror of >= 15) are {}, 1, 2, 3, 12, 4, 13, 5, 14, 23, 6, 15,
    # 24, 123: 14 patterns, so the two-sided p is 2 * 14 / 64 = 0.4375 (R: V = 15, p = 0.4375).
    result = signed_rank_test([1.5, -0.5, 3.0, 2.0, -4.0, 6.0])
    assert result.V == 15.0
    assert result.n == 6
    assert result.p_method == "exact"
    assert result.p_value == pytest.approx(28 / 64, abs=1e-15)
    assert result.scipy_statistic == 6.0
    assert result.rank_biserial == pytest.approx((15 - 6) / 21)


def test_exact_null_distribution_matches_enumeration():
    # Brute force over all 2^n sign patterns: an oracle independent of the recurrence.
    n = 9
    sums = np.array([sum(r for r, s in zip(range(1, n + 1), signs, strict=True) if s)
                     for signs in itertools.product((0, 1), repeat=n)])  # fmt: skip
    d = np.arange(1, n + 1, dtype=float) * np.array([1, -1, 1, 1, -1, 1, 1, 1, -1])
    result = signed_rank_test(d)
    v = result.V
    lower, upper = np.mean(sums <= v), np.mean(sums >= v)
    assert result.p_value == pytest.approx(min(1.0, 2 * min(lower, upper)), rel=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_signed_rank_exact_equals_scipy(seed):
    d = np.random.default_rng(seed).normal(0.4, 1.0, 14)
    ours = signed_rank_test(d)
    theirs = stats.wilcoxon(d, method="exact")
    assert ours.p_method == "exact"
    # scipy's two-sided statistic is min(W+, W-); R's V is W+.
    assert theirs.statistic == pytest.approx(min(ours.V, 14 * 15 / 2 - ours.V))
    assert ours.p_value == pytest.approx(theirs.pvalue, rel=1e-10)
    assert ours.V == pytest.approx(np.sum(stats.rankdata(np.abs(d))[d > 0]))


def test_signed_rank_with_ties_and_zeros_equals_scipy_normal_approximation():
    d = np.array([1.0, 1.0, -2.0, 3.0, 3.0, 3.0, 4.0, 0.0, 5.0, -1.0, 2.0, 6.0, 0.0, 7.0])
    ours = signed_rank_test(d)
    theirs = stats.wilcoxon(d, zero_method="wilcox", correction=True, method="asymptotic")
    assert (ours.ties, ours.zeros, ours.n) == (True, True, 12)
    assert ours.p_method == "normal-approximation"
    assert ours.scipy_statistic == pytest.approx(theirs.statistic)
    assert ours.p_value == pytest.approx(theirs.pvalue, rel=1e-12)
    assert abs(ours.z) == pytest.approx(abs(theirs.zstatistic), rel=1e-12)
    with pytest.raises(InputError, match="exact"):
        signed_rank_test(d, exact=True)


def test_large_sample_uses_normal_approximation_like_r():
    d = np.random.default_rng(5).normal(0.2, 1.0, 60)
    ours = signed_rank_test(d)
    theirs = stats.wilcoxon(d, correction=True, method="asymptotic")
    assert ours.p_method == "normal-approximation"
    assert ours.p_value == pytest.approx(theirs.pvalue, rel=1e-12)


def test_paired_t_equals_scipy():
    first, second = _normal_pairs()
    t, df, p = paired_t_test(first - second)
    reference = stats.ttest_rel(first, second)
    assert t == pytest.approx(reference.statistic, rel=1e-12)
    assert p == pytest.approx(reference.pvalue, rel=1e-10)
    assert df == len(first) - 1


# ----------------------------------------------------------------------------- compare


def test_compare_normal_differences_give_paired_t_equal_to_scipy():
    first, second = _normal_pairs()
    (result,) = study.compare(_long_rows(first, second), metrics=["resected_ml"])
    d = first - second
    w, p_w = stats.shapiro(d)
    assert result.shapiro_w == pytest.approx(w, rel=1e-12)
    assert result.shapiro_p == pytest.approx(p_w, rel=1e-12)
    assert p_w >= 0.05 and result.normal
    assert result.test == "paired-t"
    reference = stats.ttest_rel(first, second)
    assert result.statistic == pytest.approx(reference.statistic, rel=1e-12)
    assert result.p_value == pytest.approx(reference.pvalue, rel=1e-10)
    assert result.df == len(d) - 1
    assert result.effect_size_name == "cohen_dz"
    assert result.effect_size == pytest.approx(d.mean() / d.std(ddof=1))
    assert result.methods == ("AR", "PSR")
    assert result.mean_by_method["AR"] == pytest.approx(first.mean())
    assert result.sd_by_method["PSR"] == pytest.approx(second.std(ddof=1))
    assert result.n_pairs == len(d) and not result.per_tumour


def test_compare_skewed_differences_give_wilcoxon():
    rng = np.random.default_rng(11)
    second = rng.normal(10.0, 1.0, 16)
    first = second + rng.exponential(1.0, 16) ** 3  # strongly skewed differences
    (result,) = study.compare(_long_rows(first, second, metric="margin_mm"), metrics=("margin_mm",))
    d = first - second
    assert stats.shapiro(d).pvalue < 0.05
    assert result.test == "wilcoxon" and not result.normal
    assert result.statistic == pytest.approx(np.sum(stats.rankdata(np.abs(d))[d > 0]))
    assert result.p_value == pytest.approx(stats.wilcoxon(first, second, method="exact").pvalue, rel=1e-10)
    assert result.p_method == "exact" and result.df is None
    assert result.effect_size_name == "rank_biserial" and result.effect_size == pytest.approx(1.0)


def test_method_order_sets_the_sign_of_differences():
    first, second = _normal_pairs()
    default = study.compare(_long_rows(first, second), metrics=["resected_ml"])[0]
    reverse = study.compare(_long_rows(first, second), metrics=["resected_ml"], methods=("PSR", "AR"))[0]
    assert default.methods == ("AR", "PSR") and reverse.methods == ("PSR", "AR")
    assert reverse.mean_difference == pytest.approx(-default.mean_difference)
    assert reverse.statistic == pytest.approx(-default.statistic)
    assert reverse.p_value == pytest.approx(default.p_value)


def _two_tumour_rows():
    """Six patients, p02 with two tumours; margins per tumour, volumes per patient."""
    margins = {"p00": [(4.0, 2.0)], "p01": [(6.0, 3.5)], "p02": [(9.0, 1.0), (12.0, 2.5)],
               "p03": [(5.0, 5.5)], "p04": [(7.5, 2.0)], "p05": [(3.0, 1.0)]}  # fmt: skip
    rows = []
    for number, (case, tumours) in enumerate(margins.items()):
        for method, side in (("AR", 0), ("PSR", 1)):
            resected = 600.0 + 10 * number if method == "AR" else 200.0 + number**2
            rows.append(
                {"case": case, "method": method, "tumour": "", "margin_mm": "", "resected_ml": resected}
            )
            for index, pair in enumerate(tumours, start=1):
                rows.append({"case": case, "method": method, "tumour": index, "margin_mm": pair[side],
                             "resected_ml": ""})  # fmt: skip
    return rows, margins


def test_patient_with_two_tumours_pairs_margins_per_tumour_and_volumes_per_patient(tmp_path):
    rows, margins = _two_tumour_rows()
    path = tmp_path / "measurements.csv"
    study.write_table_csv(rows, path)
    for table in (rows, path):
        margin, volume = study.compare(table, metrics=("margin_mm", "resected_ml"))
        expected = np.array([pair for tumours in margins.values() for pair in tumours])
        assert margin.n_pairs == 7 and margin.per_tumour
        assert volume.n_pairs == 6 and not volume.per_tumour
        assert margin.mean_by_method["AR"] == pytest.approx(expected[:, 0].mean())
        assert margin.mean_difference == pytest.approx(np.mean(expected[:, 0] - expected[:, 1]))


def test_dataframe_input_equals_row_input():
    pandas = pytest.importorskip("pandas")
    rows, _ = _two_tumour_rows()
    frame = pandas.DataFrame(rows).replace("", np.nan)  # pandas reads tumour 1 as 1.0 here
    from_rows = study.compare(rows, metrics=("margin_mm", "resected_ml"))
    from_frame = study.compare(frame, metrics=("margin_mm", "resected_ml"))
    for a, b in zip(from_rows, from_frame, strict=True):
        assert (a.n_pairs, a.test) == (b.n_pairs, b.test)
        assert a.p_value == pytest.approx(b.p_value, rel=1e-12)


def test_unpaired_rows_are_left_out_and_reported():
    first, second = _normal_pairs(n=8)
    rows = _long_rows(first, second)
    rows.append({"case": "p99", "method": "AR", "tumour": "", "resected_ml": 1.0})
    (result,) = study.compare(rows, metrics=["resected_ml"])
    assert result.n_pairs == 8
    assert result.unpaired == (("AR", "p99", ""),)
    assert any("without a partner" in note for note in result.notes)


def test_identical_methods_give_no_test():
    values = [1.0, 2.0, 3.0, 4.0]
    (result,) = study.compare(_long_rows(values, values), metrics=["resected_ml"])
    assert result.test == "none" and math.isnan(result.p_value) and not result.significant


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda rows: rows.append(dict(rows[0])), "second resected_ml"),
        (lambda rows: rows.append({"case": "p00", "method": "AR", "tumour": "1", "resected_ml": 3.0}), "both per patient"),
        (lambda rows: rows[0].update(resected_ml="12,5"), "not a number"),
        (lambda rows: rows.append({"case": "p00", "method": "XR", "tumour": "", "resected_ml": 3.0}), "3 methods"),
        (lambda rows: rows.__delitem__(slice(4, None)), "at least 3"),
    ],
)  # fmt: skip
def test_bad_tables_are_refused_with_a_message(edit, message):
    first, second = _normal_pairs(n=6)
    rows = _long_rows(first, second)
    edit(rows)
    with pytest.raises(InputError, match=message):
        study.compare(rows, metrics=["resected_ml"])


def test_missing_column_is_refused():
    first, second = _normal_pairs(n=6)
    with pytest.raises(InputError, match="no column remnant_ml"):
        study.compare(_long_rows(first, second), metrics=["remnant_ml"])
    with pytest.raises(InputError, match="does not exist"):
        study.compare("/nonexistent/table.csv")


# ----------------------------------------------------------------------------- outputs


def test_results_table_and_csv(tmp_path):
    rows, _ = _two_tumour_rows()
    comparisons = study.compare(rows, metrics=("margin_mm", "resected_ml"))
    markdown = study.results_table_markdown(comparisons)
    lines = markdown.splitlines()
    assert lines[0].startswith("| Metric | n | AR (mean ± SD) | PSR (mean ± SD) |")
    assert "Safety margin (mm)" in lines[2] and "7 tumours" in lines[2]
    assert "Resected volume (ml)" in lines[3]
    path = study.write_results_csv(comparisons, tmp_path / "results.csv")
    with open(path, newline="") as handle:
        written = list(csv.DictReader(handle))
    assert [row["metric"] for row in written] == ["margin_mm", "resected_ml"]
    for row, comparison in zip(written, comparisons, strict=True):
        assert float(row["p_value"]) == comparison.p_value  # full precision round trip
        assert float(row["mean_a"]) == comparison.mean_by_method["AR"]
        assert row["test"] == comparison.test


def test_box_plot_png_is_produced_and_not_blank(tmp_path):
    pytest.importorskip("matplotlib")
    from matplotlib import image

    rows, _ = _two_tumour_rows()
    comparisons = study.compare(rows, metrics=("margin_mm", "resected_ml"))
    paths = study.box_plots(
        rows, tmp_path / "figures", metrics=("margin_mm", "resected_ml"), comparisons=comparisons
    )
    assert [p.name for p in paths] == ["box_margin_mm.png", "box_resected_ml.png"]
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        pixels = image.imread(path)[..., :3]
        assert pixels.shape[0] > 200 and pixels.shape[1] > 200
        assert pixels.std() > 0.05  # not a blank canvas
        # The two methods' boxes are drawn: dark (black box outlines) and blue (points) pixels exist.
        assert np.any(pixels.sum(axis=-1) < 0.3)
        assert np.any((pixels[..., 2] > 0.5) & (pixels[..., 0] < 0.3))


def test_import_needs_neither_matplotlib_nor_pandas():
    code = (
        "import sys, liverplan.cohort.study; assert 'matplotlib' not in sys.modules and 'pandas' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_plan_rows_round_trip_through_compare():
    class Volumes:
        def __init__(self, resected, total):
            self.resected_ml, self.total_ml = resected, total
            self.remnant_ml = total - resected
            self.remnant_percent = 100 * self.remnant_ml / total

    class Margin:
        def __init__(self, value):
            self.min_mm = value

    rows = []
    for index in range(5):
        rows += study.plan_rows(f"c{index}", "AR", Volumes(500 + 7 * index**2, 1500), [Margin(10.0 + index)])
        rows += study.plan_rows(
            f"c{index}", "PSR", Volumes(200 + index, 1500), [Margin(5.0), Margin(6.0 + index)]
        )
    margin, remnant = study.compare(rows, metrics=("margin_mm", "remnant_percent"))
    assert margin.n_pairs == 5  # tumour 2 of PSR has no AR partner
    assert len(margin.unpaired) == 5
    assert remnant.n_pairs == 5


def test_compare_with_pairs_psr_with_each_anatomical_plan(tmp_path):
    rng = np.random.default_rng(3)
    rows = []
    for case in range(6):
        for method, offset in (("PSR", 0.0), ("AR", 300.0), ("AR-Couinaud", 250.0)):
            rows.append({"case": f"p{case}", "method": method, "tumour": "",
                         "resected_ml": 100.0 + offset + rng.normal(0, 20)})
    found = study.compare_with(rows, "PSR", metrics=["resected_ml"])
    assert set(found) == {"AR", "AR-Couinaud"}
    for other, comparisons in found.items():
        assert comparisons[0].methods == (other, "PSR")
        expected = study.compare(rows, methods=(other, "PSR"), metrics=["resected_ml"])[0]
        assert comparisons[0].mean_difference == pytest.approx(expected.mean_difference)
        assert comparisons[0].mean_difference > 200
    with pytest.raises(InputError, match="'PSR' rows"):
        study.compare_with([r for r in rows if r["method"] != "PSR"], "PSR")
    # The command line writes one folder per anatomical plan.
    table = study.write_table_csv(rows, tmp_path / "measurements.csv")
    from liverplan.cli import main

    assert main(["study", str(table), "--out", str(tmp_path / "study")]) == 0
    assert (tmp_path / "study" / "AR_vs_PSR" / "results.md").is_file()
    assert (tmp_path / "study" / "AR-Couinaud_vs_PSR" / "box_resected_ml.png").is_file()
