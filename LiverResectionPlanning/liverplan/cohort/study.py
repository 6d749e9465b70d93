"""Cohort statistics: parenchyma-sparing (PSR) versus anatomical (AR) plans (METHOD.md section 7).

The input is a *measurements table* in long form, one row per (case, method) and, for
per-tumour metrics, per tumour:

========  ======  ======  =========  ===========  ==========  ===============
case      method  tumour  margin_mm  resected_ml  remnant_ml  remnant_percent
========  ======  ======  =========  ===========  ==========  ===============
p01       PSR             .          212.4        1388.1      86.7
p01       PSR     1       8.2        .            .           .
p01       PSR     2       5.9        .            .           .
p01       AR              .          655.0        945.5       59.1
p01       AR      1       14.1       .            .           .
p01       AR      2       11.0       .            .           .
========  ======  ======  =========  ===========  ==========  ===============

(``.`` stands for an empty cell.) A row says which tumour it describes in the ``tumour``
column; rows of per-patient metrics leave it empty. Each metric is paired on the key
(case, tumour) over the rows where that metric has a value, so a patient with two tumours
contributes two margin pairs and one volume pair. :func:`plan_rows` writes rows in this form.

For each metric (``compare``): the mean and SD (ddof = 1) per method over the paired
observations, the Shapiro-Wilk test of the paired differences ``methods[0] - methods[1]``,
then the paired Student t-test when the differences look normal (Shapiro p >= alpha), else
the Wilcoxon signed-rank test in R's convention (:mod:`liverplan.cohort.stattests`: V = sum of the
positive ranks, exact or normal-approximation p, said in the result).

Effect sizes: Cohen's d_z = mean(d) / sd(d) for the paired t-test; for the Wilcoxon test the
matched-pairs rank-biserial correlation r = (W+ - W-) / (W+ + W-) (Kerby 2014), which lies in
[-1, 1] and has the sign of methods[0] - methods[1].

matplotlib (box plots) and pandas (DataFrame input) are optional: neither is imported until
used, and CSV files are read with the standard ``csv`` module.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
from scipy import stats

from ..errors import InputError
from .stattests import paired_t_test, signed_rank_test

__all__ = [
    "DEFAULT_METRICS",
    "METRIC_LABELS",
    "TUMOUR_COLUMN",
    "MetricComparison",
    "compare",
    "compare_with",
    "results_table_markdown",
    "write_results_csv",
    "write_results_markdown",
    "box_plots",
    "plan_rows",
    "write_table_csv",
    "read_table",
]

#: The paper's metrics (METHOD.md section 7), in reporting order.
DEFAULT_METRICS = ("margin_mm", "resected_ml", "remnant_ml", "remnant_percent")
#: Human-readable names of known metrics, for tables and figures.
METRIC_LABELS = {
    "margin_mm": "Safety margin (mm)",
    "resected_ml": "Resected volume (ml)",
    "remnant_ml": "Remnant volume (ml)",
    "remnant_percent": "Remnant (%)",
    "total_ml": "Total liver volume (ml)",
    "tumour_ml": "Tumour volume (ml)",
}
#: Column naming the tumour a per-tumour row describes (empty for per-patient rows).
TUMOUR_COLUMN = "tumour"
_MISSING = {"", "na", "nan", "n/a", "none", "null", "."}


@dataclass(frozen=True)
class MetricComparison:
    """Paired comparison of two methods on one metric.

    Attributes
    ----------
    metric : str
        Column name of the metric.
    n_pairs : int
        Number of (case, tumour) keys with a value for both methods.
    methods : (str, str)
        The compared methods; differences are ``methods[0] - methods[1]``.
    mean_by_method, sd_by_method : dict of str -> float
        Mean and sample SD (ddof = 1) per method over the paired observations.
    mean_difference, sd_difference : float
        Mean and SD (ddof = 1) of the paired differences.
    shapiro_w, shapiro_p : float
        Shapiro-Wilk W and p of the differences (NaN when the differences are constant).
    test : {"paired-t", "wilcoxon", "none"}
        "none" when every difference is zero (the methods agree on every pair).
    statistic : float
        t for "paired-t", V (R's sum of positive ranks) for "wilcoxon".
    df : float or None
        Degrees of freedom of the t-test (n_pairs - 1); None for Wilcoxon.
    p_value : float
        Two-sided p-value.
    p_method : {"t-distribution", "exact", "normal-approximation", "none"}
        How the p-value was obtained.
    effect_size : float
        Cohen's d_z (paired-t) or the matched-pairs rank-biserial correlation (wilcoxon).
    effect_size_name : {"cohen_dz", "rank_biserial", "none"}
    alpha : float
        Significance level used for the normality decision and for :attr:`significant`.
    per_tumour : bool
        True when the metric's rows are per tumour (paired on (case, tumour)).
    unpaired : tuple of (method, case, tumour)
        Observations without a partner in the other method (left out of every number).
    notes : tuple of str
        Anything the reader should know (ties, zeros, unpaired rows).
    """

    metric: str
    n_pairs: int
    methods: tuple[str, str]
    mean_by_method: dict[str, float]
    sd_by_method: dict[str, float]
    mean_difference: float
    sd_difference: float
    shapiro_w: float
    shapiro_p: float
    test: str
    statistic: float
    df: float | None
    p_value: float
    p_method: str
    effect_size: float
    effect_size_name: str
    alpha: float
    per_tumour: bool = False
    unpaired: tuple = field(default_factory=tuple)
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def normal(self) -> bool:
        """True when Shapiro-Wilk did not reject normality of the differences at alpha."""
        return bool(np.isfinite(self.shapiro_p) and self.shapiro_p >= self.alpha)

    @property
    def significant(self) -> bool:
        """True when the test rejects equality of the methods at alpha."""
        return bool(np.isfinite(self.p_value) and self.p_value < self.alpha)


# ----------------------------------------------------------------------------- tables


def read_table(table) -> list[dict]:
    """Rows of a measurements table as a list of dicts.

    ``table`` is a CSV file path (read with the ``csv`` module), a pandas DataFrame (its
    records) or an iterable of mappings (column -> value).
    """
    if isinstance(table, (str, os.PathLike)):
        path = Path(table)
        if not path.is_file():
            raise InputError(f"measurements table {path} does not exist")
        with open(path, newline="", encoding="utf-8-sig") as handle:
            reader = csv.DictReader(handle)
            if not reader.fieldnames:
                raise InputError(f"measurements table {path} is empty: it needs a header row")
            return [dict(row) for row in reader]
    if hasattr(table, "to_dict") and hasattr(table, "columns"):
        return list(table.to_dict(orient="records"))
    try:
        rows = [dict(row) for row in table]
    except (TypeError, ValueError) as exc:
        raise InputError(f"table: expected a CSV path, a DataFrame or row dicts ({exc})") from None
    return rows


def _text(value) -> str:
    """A key cell as text: empty for missing; 1.0 (pandas' float columns) reads as "1"."""
    if value is None:
        return ""
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        if value.is_integer():
            return str(int(value))
    if isinstance(value, np.floating | np.integer):
        return _text(value.item())
    return str(value).strip()


def _number(value, metric: str, row_number: int) -> float | None:
    if value is None or (isinstance(value, str) and value.strip().lower() in _MISSING):
        return None
    if isinstance(value, bool):
        raise InputError(f"row {row_number}: {metric} is a boolean, expected a number")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"row {row_number}: {metric} = {value!r} is not a number") from None
    if math.isnan(number):
        return None
    if not math.isfinite(number):
        raise InputError(f"row {row_number}: {metric} is infinite: fix the measurement")
    return number


def _methods_of(rows, method_column, methods) -> tuple[str, str]:
    if methods is not None:
        methods = tuple(str(m) for m in methods)
        if len(methods) != 2 or methods[0] == methods[1]:
            raise InputError(f"methods: give two different method names, got {methods}")
        return methods
    found = sorted({_text(row.get(method_column)) for row in rows} - {""})
    if len(found) != 2:
        raise InputError(
            f"the table has {len(found)} methods in column {method_column!r} ({', '.join(found) or 'none'}):"
            " pass methods=(first, second) to choose the two to compare"
        )
    return found[0], found[1]


def _paired(rows, metric, *, pair, method_column, tumour_column, methods):
    """Paired values of one metric: (keys, (n, 2) values, unpaired observations)."""
    values = {method: {} for method in methods}
    for number, row in enumerate(rows, start=2):  # row 1 of a CSV file is its header
        value = _number(row.get(metric), metric, number)
        method = _text(row.get(method_column))
        if value is None or method not in values:
            continue
        case = _text(row.get(pair))
        if not case:
            raise InputError(f"row {number}: {metric} has a value but column {pair!r} is empty")
        key = (case, _text(row.get(tumour_column)))
        if key in values[method]:
            where = f"tumour {key[1]}" if key[1] else f"a per-patient row (empty {tumour_column!r})"
            raise InputError(
                f"row {number}: a second {metric} for case {case}, method {method}, {where}:"
                f" give each tumour its own {tumour_column!r} value"
            )
        values[method][key] = value
    for method, by_key in values.items():
        per_patient = {case for case, tumour in by_key if not tumour}
        per_tumour = {case for case, tumour in by_key if tumour}
        mixed = sorted(per_patient & per_tumour)
        if mixed:
            raise InputError(
                f"{metric} of case {mixed[0]} ({method}) is given both per patient (empty"
                f" {tumour_column!r}) and per tumour: keep one kind of row for this metric"
            )
    first, second = (values[m] for m in methods)
    keys = sorted(set(first) & set(second))
    unpaired = tuple(
        sorted(
            (m, *key)
            for m, own, other in ((methods[0], first, second), (methods[1], second, first))
            for key in own
            if key not in other
        )
    )
    pairs = np.array([[first[key], second[key]] for key in keys], dtype=np.float64).reshape(-1, 2)
    return keys, pairs, unpaired


def _prepare(table, pair, method_column, metrics, methods):
    """Rows, metric names and the two methods of a table, checked."""
    rows = read_table(table)
    if not rows:
        raise InputError("the measurements table has no rows")
    columns = set().union(*(row.keys() for row in rows))
    if metrics is None:
        metrics = [m for m in DEFAULT_METRICS if m in columns] or list(DEFAULT_METRICS)
    metrics = [metrics] if isinstance(metrics, str) else list(metrics)
    missing = [c for c in (pair, method_column, *metrics) if c not in columns]
    if missing:
        known = ", ".join(sorted(map(str, columns)))
        raise InputError(
            f"the table has no column {', '.join(missing)} (columns: {known}): pass metrics= etc."
        )
    return rows, metrics, _methods_of(rows, method_column, methods)


def compare(
    table,
    *,
    pair: str = "case",
    method_column: str = "method",
    metrics: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    alpha: float = 0.05,
    tumour_column: str = TUMOUR_COLUMN,
) -> list[MetricComparison]:
    """Paired comparison of two planning methods, metric by metric (METHOD.md section 7).

    Parameters
    ----------
    table : path, pandas.DataFrame or iterable of dict
        The measurements table (module docstring: long form, one row per case and method,
        per-tumour rows naming their tumour in ``tumour_column``).
    pair : str
        Column identifying the patient (the pairing unit).
    method_column : str
        Column naming the planning method of each row.
    metrics : sequence of str, optional
        Metric columns to compare. Default: those of :data:`DEFAULT_METRICS` that the table
        has (a metric named explicitly but absent is an error).
    methods : (str, str), optional
        The two methods; differences are ``methods[0] - methods[1]``. Default: the two method
        names of the table, sorted (so "AR" - "PSR").
    alpha : float in (0, 1)
        Significance level of the Shapiro-Wilk decision and of ``significant``.
    tumour_column : str
        Column naming the tumour of a per-tumour row.

    Returns
    -------
    list of MetricComparison, in the order of ``metrics``.

    Raises
    ------
    InputError
        Unknown columns, duplicate rows, not exactly two methods, or fewer than 3 pairs for
        a metric (Shapiro-Wilk needs 3).
    """
    if not 0.0 < alpha < 1.0:
        raise InputError(f"alpha must be in (0, 1), got {alpha}")
    rows, metrics, methods = _prepare(table, pair, method_column, metrics, methods)
    options = {"pair": pair, "method_column": method_column, "tumour_column": tumour_column, "methods": methods}
    return [_compare_metric(rows, metric, alpha=alpha, **options) for metric in metrics]


def compare_with(table, reference: str = "PSR", **options) -> dict[str, list[MetricComparison]]:
    """:func:`compare` of every other method of the table with ``reference``.

    A cohort planned by :mod:`liverplan.cohort.batch` has PSR, AR (vascular territories) and
    AR-Couinaud (Couinaud segments) rows: this compares PSR with both anatomical plans.
    Returns other method -> comparisons (differences are other - reference); ``options``
    are those of :func:`compare` (not ``methods``).
    """
    rows = read_table(table)
    column = options.get("method_column", "method")
    others = sorted({_text(row.get(column)) for row in rows} - {"", reference})
    if not others or reference not in {_text(row.get(column)) for row in rows}:
        raise InputError(f"the table needs {reference!r} rows and rows of another method to compare with")
    return {other: compare(rows, methods=(other, reference), **options) for other in others}


def _compare_metric(rows, metric, *, alpha, **options) -> MetricComparison:
    keys, values, unpaired = _paired(rows, metric, **options)
    methods, n = options["methods"], len(keys)
    if n < 3:
        raise InputError(f"{metric}: only {n} paired observations of {' and '.join(methods)}; at least 3 are needed")
    notes = [f"{len(unpaired)} observation(s) without a partner left out"] if unpaired else []
    d = values[:, 0] - values[:, 1]
    mean_d, sd_d = float(np.mean(d)), float(np.std(d, ddof=1))
    if np.ptp(d) == 0.0:
        w, p_w = math.nan, math.nan
        notes.append("every pair differs by the same amount: normality cannot be tested")
    else:
        w, p_w = (float(x) for x in stats.shapiro(d))
    common = {
        "metric": metric,
        "n_pairs": n,
        "methods": methods,
        "mean_by_method": {m: float(np.mean(values[:, i])) for i, m in enumerate(methods)},
        "sd_by_method": {m: float(np.std(values[:, i], ddof=1)) for i, m in enumerate(methods)},
        "mean_difference": mean_d,
        "sd_difference": sd_d,
        "shapiro_w": w,
        "shapiro_p": p_w,
        "alpha": alpha,
        "per_tumour": any(tumour for _, tumour in keys),
        "unpaired": unpaired,
    }
    if np.all(d == 0.0):
        notes.append(f"{methods[0]} and {methods[1]} agree on every pair: no test")
        test = ("none", math.nan, None, math.nan, "none", math.nan, "none")
    elif np.isfinite(p_w) and p_w >= alpha:
        t, df, p = paired_t_test(d)
        test = ("paired-t", t, df, p, "t-distribution", mean_d / sd_d, "cohen_dz")
    else:
        result = signed_rank_test(d)
        if result.zeros:
            notes.append(f"{n - result.n} zero difference(s) dropped from the signed-rank test")
        if result.ties:
            notes.append("tied differences: normal approximation")
        test = ("wilcoxon", result.V, None, result.p_value, result.p_method, result.rank_biserial,
                "rank_biserial")  # fmt: skip
    names = ("test", "statistic", "df", "p_value", "p_method", "effect_size", "effect_size_name")
    return MetricComparison(**common, **dict(zip(names, test, strict=True)), notes=tuple(notes))


# ----------------------------------------------------------------------------- measurements


def plan_rows(case: str, method: str, volumetry, margins: Iterable = ()) -> list[dict]:
    """Rows of the measurements table for one plan of one case.

    Parameters
    ----------
    case, method : str
        Patient identifier and planning method ("PSR", "AR", ...).
    volumetry : object with ``resected_ml``, ``remnant_ml``, ``total_ml``, ``remnant_percent``
        A :class:`liverplan.stages.volumetry.Volumetry`.
    margins : iterable of objects with ``min_mm``
        :class:`liverplan.stages.margins.Margin` per tumour, in tumour order (tumour 1, 2, ...).

    Returns
    -------
    list of dict: one per-patient row (empty ``tumour``) then one row per tumour.
    """
    patient = {"case": str(case), "method": str(method), TUMOUR_COLUMN: "", "margin_mm": ""}
    for name in ("resected_ml", "remnant_ml", "total_ml", "remnant_percent"):
        patient[name] = float(getattr(volumetry, name))
    rows = [patient]
    for index, margin in enumerate(margins, start=1):
        row = {key: "" for key in patient}
        row.update({"case": str(case), "method": str(method), TUMOUR_COLUMN: str(index)})
        row["margin_mm"] = float(margin.min_mm)
        rows.append(row)
    return rows


def write_table_csv(rows: Iterable[Mapping], path) -> Path:
    """Write measurement rows as a CSV file (atomically); columns in first-seen order."""
    from ..cases.io import atomic_path

    rows = [dict(row) for row in rows]
    columns = list(dict.fromkeys(key for row in rows for key in row))
    with atomic_path(path) as temporary, open(temporary, "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, restval="")
        writer.writeheader()
        writer.writerows(rows)
    return Path(path)


# ----------------------------------------------------------------------------- reports


def _label(metric: str) -> str:
    return METRIC_LABELS.get(metric, metric)


def _p_text(p: float) -> str:
    if not np.isfinite(p):
        return "-"
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def results_table_markdown(comparisons: Sequence[MetricComparison], *, digits: int = 1) -> str:
    """A paper-style results table (Markdown): mean ± SD per method, normality, test, p, effect.

    Parameters
    ----------
    comparisons : sequence of MetricComparison
        From :func:`compare` (all on the same two methods).
    digits : int
        Decimals of means and SDs.
    """
    if not comparisons:
        raise InputError("no comparison to tabulate")
    first, second = comparisons[0].methods
    header = (
        f"| Metric | n | {first} (mean ± SD) | {second} (mean ± SD) | {first} - {second} (mean ± SD) |"
        " Shapiro-Wilk W (p) | Test | Statistic | p | Effect size |"
    )
    lines = [header, "|---|---:|---:|---:|---:|---:|---|---:|---:|---:|"]
    for c in comparisons:
        mean_sd = [f"{c.mean_by_method[m]:.{digits}f} ± {c.sd_by_method[m]:.{digits}f}" for m in c.methods]
        difference = f"{c.mean_difference:.{digits}f} ± {c.sd_difference:.{digits}f}"
        shapiro = "-" if not np.isfinite(c.shapiro_w) else f"{c.shapiro_w:.3f} ({_p_text(c.shapiro_p)})"
        if c.test == "paired-t":
            test, statistic, effect = "paired t", f"t({c.df:.0f}) = {c.statistic:.2f}", f"d_z = {c.effect_size:.2f}"
        elif c.test == "wilcoxon":
            test, statistic, effect = "Wilcoxon signed-rank", f"V = {c.statistic:g}", f"r_rb = {c.effect_size:.2f}"
        else:
            test, statistic, effect = "none", "-", "-"
        p = _p_text(c.p_value) + (" (exact)" if c.p_method == "exact" else "")
        p += " *" if c.significant else ""
        n = f"{c.n_pairs}" + (" tumours" if c.per_tumour else "")
        lines.append(
            f"| {_label(c.metric)} | {n} | {mean_sd[0]} | {mean_sd[1]} | {difference} | {shapiro} |"
            f" {test} | {statistic} | {p} | {effect} |"
        )
    alpha = comparisons[0].alpha
    lines.append("")
    lines.append(
        f"Paired t-test when Shapiro-Wilk p >= {alpha:g}, else Wilcoxon signed-rank (V = sum of positive ranks,"
        f" as R reports it). d_z: Cohen's d of the differences; r_rb: matched-pairs rank-biserial correlation."
        f" * p < {alpha:g}."
    )
    return "\n".join(lines) + "\n"


def write_results_csv(comparisons: Sequence[MetricComparison], path) -> Path:
    """Write comparisons as a CSV file (full precision, atomically); differences are a - b.

    Columns: the fields of :class:`MetricComparison`, with ``methods``, ``mean_by_method``
    and ``sd_by_method`` spread into ``method_a``, ``mean_a``, ``sd_a``, ``method_b``, ...
    """
    if not comparisons:
        raise InputError("no comparison to write")
    rows = []
    for c in comparisons:
        row = {"metric": c.metric, "n_pairs": c.n_pairs, "per_tumour": c.per_tumour}
        for side, method in zip("ab", c.methods, strict=True):
            row.update({f"method_{side}": method, f"mean_{side}": c.mean_by_method[method]})
            row[f"sd_{side}"] = c.sd_by_method[method]
        skip = {"metric", "n_pairs", "per_tumour", "methods", "mean_by_method", "sd_by_method", "unpaired"}
        row.update({f.name: getattr(c, f.name) for f in fields(c) if f.name not in skip})
        row.update({"df": "" if c.df is None else c.df, "significant": c.significant})
        row["notes"] = "; ".join(c.notes)
        rows.append(row)
    return write_table_csv(rows, path)


def write_results_markdown(comparisons: Sequence[MetricComparison], path, *, digits: int = 1) -> Path:
    """Write :func:`results_table_markdown` to a file (atomically)."""
    from ..cases.io import write_text

    return write_text(path, results_table_markdown(comparisons, digits=digits))


def box_plots(
    table,
    out_dir,
    *,
    pair: str = "case",
    method_column: str = "method",
    metrics: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    comparisons: Sequence[MetricComparison] | None = None,
    tumour_column: str = TUMOUR_COLUMN,
    dpi: int = 120,
) -> list[Path]:
    """One PNG box plot per metric, both methods side by side, paired observations joined.

    Needs matplotlib (imported here, with the Agg canvas only: no window and no change of
    the caller's pyplot backend). The boxes show the paired observations that
    :func:`compare` uses; with ``comparisons`` the test and p-value are written in the title.

    Returns
    -------
    list of Path: ``out_dir / "box_<metric>.png"``, in the order of ``metrics``.
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise InputError("box plots need matplotlib: pip install 'liverplan[study]'") from None
    from ..cases.io import atomic_path

    rows, metrics, methods = _prepare(table, pair, method_column, metrics, methods)
    options = {"pair": pair, "method_column": method_column, "tumour_column": tumour_column, "methods": methods}
    by_metric = {c.metric: c for c in comparisons or ()}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for metric in metrics:
        _, values, _ = _paired(rows, metric, **options)
        if len(values) == 0:
            raise InputError(f"{metric}: no case has a value for both {methods[0]} and {methods[1]}")
        figure = Figure(figsize=(4.0, 4.5), dpi=dpi)
        FigureCanvasAgg(figure)
        axes = figure.add_subplot(1, 1, 1)
        # Every observation is drawn as a point, so the boxes draw no separate outliers.
        axes.boxplot([values[:, 0], values[:, 1]], widths=0.5, showmeans=True, showfliers=False)
        axes.set_xticks([1, 2], labels=list(methods))
        # Thin lines join the two plans of one patient (or tumour): the pairing is the point.
        axes.plot(
            np.array([[1.0], [2.0]]).repeat(len(values), axis=1), values.T, color="0.6", lw=0.7, zorder=1
        )
        positions = np.repeat([1.0, 2.0], len(values))
        axes.scatter(positions, values.T.ravel(), s=12, color="tab:blue", zorder=2)
        axes.set_ylabel(_label(metric))
        title = f"{methods[0]} vs {methods[1]}, n = {len(values)}"
        if metric in by_metric:
            c = by_metric[metric]
            name = {"paired-t": "paired t", "wilcoxon": "Wilcoxon"}.get(c.test, c.test)
            title += f"\n{name}, p = {_p_text(c.p_value)}"
        axes.set_title(title, fontsize=10)
        axes.grid(axis="y", alpha=0.3)
        figure.tight_layout()
        path = out_dir / f"box_{metric}.png"
        with atomic_path(path) as temporary:
            figure.savefig(temporary, format="png")
        paths.append(path)
    return paths
