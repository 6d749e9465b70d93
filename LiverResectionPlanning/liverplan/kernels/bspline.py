"""Numerical kernels of tensor-product splines: bases, knots and least squares.

Shared by :mod:`liverplan.stages.filling` (interpolating boundary curves) and
:mod:`liverplan.stages.surface` (tensor-product least squares), with the checks of
their inputs (integer pairs, parameter arrays, grids). Every function works on whole
parameter arrays at once: a basis matrix has one row per parameter and one column per
basis function, so a curve is ``B @ control_points`` and a tensor-product surface is
``Bu @ C @ Bv.T`` per coordinate.

References: L. Piegl and W. Tiller, *The NURBS Book*, 2nd ed., Springer 1997 (cited as
"NURBS Book"), sections 9.2.1 (chord-length parameters, de Boor's knot averaging) and
9.4.1 (knots for least-squares approximation).
"""

from __future__ import annotations

from contextlib import contextmanager
from functools import lru_cache

import numpy as np
from scipy.interpolate import BSpline
from scipy.special import comb

from ..errors import InputError

__all__ = [
    "chord_length_params",
    "averaging_knots",
    "approximation_knots",
    "bezier_knots",
    "bernstein_matrix",
    "basis_matrix",
    "validate_knots",
    "full_rank_lstsq",
    "full_rank_pinv",
    "bernstein_fit_basis",
    "separable_lstsq",
    "int_pair",
    "evaluation_params",
    "grid_and_params",
    "single_threaded_blas",
    "interpolate_grid",
    "sample_interpolants",
]

_BLAS_CONTROLLER = []


@contextmanager
def single_threaded_blas():
    """Run the enclosed BLAS/LAPACK calls on one thread (threadpoolctl), then restore the count.

    For the small matrices of the surface fits (a few thousand rows, tens of columns), a
    multithreaded OpenBLAS spends more time starting and synchronising threads than
    computing, worst when the cores are busy (the full NURBS least squares was 8.7x
    slower on a loaded 2-core machine, docs/performance.md). The limit is process-wide
    while the block runs, and the user's environment (OPENBLAS_NUM_THREADS...) is left
    alone. The library scan runs once; entering the block costs a few microseconds.
    Without threadpoolctl (a Python that lacks it, e.g. an application's bundled one) the
    block runs unlimited.
    """
    if not _BLAS_CONTROLLER:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:
            _BLAS_CONTROLLER.append(None)
        else:
            _BLAS_CONTROLLER.append(ThreadpoolController())
    if _BLAS_CONTROLLER[0] is None:
        yield
        return
    with _BLAS_CONTROLLER[0].limit(limits=1, user_api="blas"):
        yield


def chord_length_params(points, *, closed: bool = False) -> np.ndarray:
    """Normalised cumulative chord length of a polyline (NURBS Book eq. 9.5).

    Parameters
    ----------
    points : (n, d) ndarray of float
        Ordered points (millimetres).
    closed : bool
        Include the closing segment from the last point back to the first; the result
        then has ``n + 1`` entries (the last, 1.0, belongs to the repeated first point).

    Returns
    -------
    (n,) or (n + 1,) float64 ndarray, increasing from 0.0 to 1.0.

    Raises
    ------
    InputError
        If two consecutive points coincide (a zero-length chord gives a singular
        interpolation system).
    """
    points = np.asarray(points, dtype=np.float64)
    if closed:
        points = np.concatenate([points, points[:1]])
    chords = np.linalg.norm(np.diff(points, axis=0), axis=1)
    total = chords.sum()
    if not total > 0 or np.any(chords <= 1e-12 * total):
        raise InputError(
            "the curve has repeated consecutive points (zero-length segments): remove duplicates first"
        )
    params = np.concatenate([[0.0], np.cumsum(chords)]) / total
    params[-1] = 1.0
    return params


def averaging_knots(params, degree: int) -> np.ndarray:
    """Clamped knot vector for interpolation by de Boor's averaging (NURBS Book eq. 9.8).

    ``u_{j+p} = (1/p) sum_{i=j}^{j+p-1} t_i`` for ``j = 1 .. n-p``, with ``p + 1`` knots at
    each end. The resulting collocation matrix is non-singular and banded
    (Schoenberg-Whitney condition holds by construction).

    Parameters
    ----------
    params : (n + 1,) float ndarray
        Increasing data parameters in [0, 1] (first 0, last 1).
    degree : int
        Spline degree p (1 <= p <= n).

    Returns
    -------
    (n + p + 2,) float64 ndarray
    """
    params = np.asarray(params, dtype=np.float64)
    # Windows of p consecutive parameters starting at t_1 .. t_{n-p}.
    interior = _window_means(params, degree)[1 : len(params) - degree]
    return np.concatenate([np.zeros(degree + 1), interior, np.ones(degree + 1)])


def _window_means(values: np.ndarray, width: int) -> np.ndarray:
    """Means of every run of ``width`` consecutive values (length len(values) - width + 1)."""
    cumulative = np.concatenate([[0.0], np.cumsum(values)])
    return (cumulative[width:] - cumulative[:-width]) / width


def approximation_knots(params, n_control: int, degree: int) -> np.ndarray:
    """Clamped knot vector for least-squares approximation (NURBS Book eq. 9.68-9.69).

    With ``m + 1`` data parameters and ``n + 1 = n_control`` control points,
    ``d = (m + 1) / (n - p + 1)`` and, for ``j = 1 .. n - p``, ``i = int(j d)``,
    ``alpha = j d - i``, ``u_{p+j} = (1 - alpha) t_{i-1} + alpha t_i``. Every knot span then
    holds at least one parameter, so the least-squares system has full rank.

    Parameters
    ----------
    params : (m + 1,) float ndarray
        Increasing data parameters in [0, 1].
    n_control : int
        Number of control points (``degree + 1 <= n_control <= m + 1``).
    degree : int

    Returns
    -------
    (n_control + degree + 1,) float64 ndarray
    """
    params = np.asarray(params, dtype=np.float64)
    n = n_control - 1
    ratio = len(params) / (n - degree + 1)
    j = np.arange(1, n - degree + 1)
    i = np.floor(j * ratio).astype(np.int64)
    alpha = j * ratio - i
    interior = (1.0 - alpha) * params[i - 1] + alpha * params[np.minimum(i, len(params) - 1)]
    return np.concatenate([np.zeros(degree + 1), interior, np.ones(degree + 1)])


def bezier_knots(degree: int) -> np.ndarray:
    """The knot vector of a Bezier segment of the given degree: p + 1 zeros, p + 1 ones."""
    return np.concatenate([np.zeros(degree + 1), np.ones(degree + 1)])


def bernstein_matrix(params, degree: int, *, derivative: int = 0) -> np.ndarray:
    """Bernstein basis ``B_i^p(t) = C(p, i) t^i (1 - t)^(p - i)`` (or a derivative) at every t.

    Derivatives use ``d/dt B_i^p = p (B_{i-1}^{p-1} - B_i^{p-1})`` (NURBS Book eq. 1.9).

    Parameters
    ----------
    params : (n,) float ndarray in [0, 1]
    degree : int
        p >= 0.
    derivative : int
        Order of the derivative (0, 1 or 2).

    Returns
    -------
    (n, p + 1) float64 ndarray
    """
    params = np.asarray(params, dtype=np.float64).reshape(-1)
    if derivative == 0:
        index = np.arange(degree + 1)
        # Integer powers keep 0**0 == 1 at the ends, so B(0) and B(1) are exact unit rows.
        return comb(degree, index) * params[:, None] ** index * (1.0 - params[:, None]) ** (degree - index)
    if degree < derivative:
        return np.zeros((len(params), degree + 1))
    lower = bernstein_matrix(params, degree - 1, derivative=derivative - 1)
    padded = np.pad(lower, ((0, 0), (1, 1)))
    return degree * (padded[:, :-1] - padded[:, 1:])


def basis_matrix(params, knots, degree: int, *, derivative: int = 0) -> np.ndarray:
    """B-spline basis functions ``N_{i,p}(t)`` (or a derivative) at every parameter.

    Evaluated through scipy's de Boor recursion with identity coefficients, so each
    column is one basis function. At ``t = 1`` the last non-empty span is used (the value
    is the limit from the left, as for a clamped curve's end point).

    Parameters
    ----------
    params : (n,) float ndarray in [knots[0], knots[-1]]
    knots : (n_control + p + 1,) float ndarray, clamped
    degree : int
    derivative : int

    Returns
    -------
    (n, n_control) float64 ndarray
    """
    knots = np.asarray(knots, dtype=np.float64)
    n_control = len(knots) - degree - 1
    spline = BSpline(knots, np.eye(n_control), degree, extrapolate=True)
    return spline(np.asarray(params, dtype=np.float64).reshape(-1), nu=derivative)


def validate_knots(knots, degree: int, n_control: int, name: str = "knots") -> np.ndarray:
    """Check a clamped knot vector on [0, 1] and return it as a read-only float64 array."""
    try:
        knots = np.array(knots, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a sequence of numbers ({exc})") from None
    expected = n_control + degree + 1
    if len(knots) != expected:
        raise InputError(
            f"{name}: {n_control} control points of degree {degree} need {expected} knots, got {len(knots)}"
        )
    if not np.all(np.isfinite(knots)) or np.any(np.diff(knots) < 0):
        raise InputError(f"{name}: knots must be finite and non-decreasing")
    if np.any(knots[: degree + 1] != 0.0) or np.any(knots[-degree - 1 :] != 1.0):
        raise InputError(f"{name}: the knot vector must be clamped on [0, 1] ({degree + 1} zeros and ones)")
    interior = knots[degree + 1 : -degree - 1]
    if len(interior) and np.max(np.unique(interior, return_counts=True)[1]) > degree:
        raise InputError(
            f"{name}: an interior knot repeats more than {degree} times (the surface would tear)"
        )
    knots.setflags(write=False)
    return knots


def full_rank_lstsq(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Least-squares solution of ``matrix @ x = rhs`` (SVD, never the normal equations).

    Raises
    ------
    InputError
        If ``matrix`` does not have full column rank: some control point is not determined
        by the data (parameters repeated, or more control points than distinct parameters).
    """
    solution, _, rank, _ = np.linalg.lstsq(matrix, rhs, rcond=None)
    if rank < matrix.shape[1]:
        raise InputError(
            "the grid parameters do not determine every control point (rank-deficient least squares): "
            "use distinct parameters or fewer control points"
        )
    return solution


def full_rank_pinv(matrix: np.ndarray) -> np.ndarray:
    """Pseudo-inverse (n, m) of an (m, n) matrix of full column rank, from its SVD.

    The rank test is that of :func:`full_rank_lstsq` (``numpy.linalg.lstsq`` with
    ``rcond=None``: singular values above ``max(m, n) * eps`` times the largest).

    Raises
    ------
    InputError
        If ``matrix`` does not have full column rank (see :func:`full_rank_lstsq`).
    """
    left, singular, right = np.linalg.svd(matrix, full_matrices=False)
    if np.count_nonzero(singular > max(matrix.shape) * np.finfo(float).eps * singular[0]) < matrix.shape[1]:
        raise InputError(
            "the grid parameters do not determine every control point (rank-deficient least squares): "
            "use distinct parameters or fewer control points"
        )
    return (right.T / singular) @ left.T


@lru_cache(maxsize=32)
def bernstein_fit_basis(params: bytes, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Bernstein matrix (n, p + 1) at parameters given as float64 bytes, and its pseudo-inverse.

    Both read-only and cached: a least-squares Bezier fit at the same parameters (a filled
    grid's are uniform) is then two small matrix products.
    """
    basis = bernstein_matrix(np.frombuffer(params), degree)
    inverse = full_rank_pinv(basis)
    basis.setflags(write=False)
    inverse.setflags(write=False)
    return basis, inverse


def separable_lstsq(points: np.ndarray, bu: np.ndarray, bv: np.ndarray) -> np.ndarray:
    """Tensor-product least squares ``C = pinv(Bu) G pinv(Bv)^T`` per coordinate.

    Parameters
    ----------
    points : (n1, n2, 3) float ndarray
        Data ``G``.
    bu, bv : (n1, n_u) and (n2, n_v) float ndarrays
        Basis matrices of the rows and columns.

    Returns
    -------
    (n_u, n_v, 3) float64 ndarray
        The minimiser of ``sum_kl |G_kl - sum_ij bu_ki C_ij bv_lj|^2``, computed as two
        least-squares solves (rows, then columns).
    """
    n1, n2 = points.shape[:2]
    n_u, n_v = bu.shape[1], bv.shape[1]
    along_v = full_rank_lstsq(bu, points.reshape(n1, n2 * 3)).reshape(n_u, n2, 3)
    rhs = along_v.transpose(1, 0, 2).reshape(n2, n_u * 3)
    return full_rank_lstsq(bv, rhs).reshape(n_v, n_u, 3).transpose(1, 0, 2)


def int_pair(value, name: str, *, minimum: int) -> tuple[int, int]:
    """Validate a pair of integers such as a grid shape, a resolution or a degree."""
    try:
        first, second = value
        pair = (int(first), int(second))
        exact = float(first) == pair[0] and float(second) == pair[1]
    except (TypeError, ValueError):
        raise InputError(f"{name} must be two integers, got {value!r}") from None
    if not exact or min(pair) < minimum:
        raise InputError(f"{name} must be two integers of at least {minimum}, got {value!r}")
    return pair


def evaluation_params(u, v, *, grid: bool) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """Surface parameters as flat arrays in [0, 1], and the shape of the evaluation.

    Pointwise (``grid=False``): u and v broadcast together and the shape is theirs.
    ``grid=True``: 1-D u and v, shape ``(len(u), len(v))``. Values up to 1e-12 outside
    [0, 1] (rounding) are clipped; others are an error.
    """
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    if grid:
        if u.ndim > 1 or v.ndim > 1:
            raise InputError("grid evaluation takes 1-D arrays of u and v")
        u, v = u.reshape(-1), v.reshape(-1)
        shape = (len(u), len(v))
    else:
        try:
            u, v = np.broadcast_arrays(u, v)
        except ValueError:
            raise InputError(f"u and v of shapes {u.shape} and {v.shape} do not broadcast together") from None
        shape = u.shape
        u, v = u.reshape(-1), v.reshape(-1)
    for label, t in (("u", u), ("v", v)):
        if t.size and (not np.all(np.isfinite(t)) or t.min() < -1e-12 or t.max() > 1.0 + 1e-12):
            raise InputError(f"surface parameter {label} must be finite and in [0, 1]")
    return np.clip(u, 0.0, 1.0), np.clip(v, 0.0, 1.0), shape


def grid_and_params(grid, params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid points (n1, n2, 3) and their parameters u (n1,), v (n2,) for a fit.

    ``grid`` is an array or an object with ``points``, ``u`` and ``v`` (a
    :class:`liverplan.stages.filling.FilledGrid`); explicit ``params`` win, then the grid's own,
    then uniform parameters.
    """
    if params is None and all(hasattr(grid, name) for name in ("points", "u", "v")):
        params = (grid.u, grid.v)
    try:
        points = np.array(getattr(grid, "points", grid), dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"grid: expected an (n1, n2, 3) array of numbers ({exc})") from None
    if points.ndim != 3 or points.shape[2] != 3:
        raise InputError(f"grid: expected an (n1, n2, 3) array of points, got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise InputError("grid: contains NaN or infinite coordinates")
    n1, n2 = points.shape[:2]
    if params is None:
        return points, np.linspace(0.0, 1.0, n1), np.linspace(0.0, 1.0, n2)
    try:
        u, v = (np.asarray(t, dtype=np.float64).reshape(-1) for t in params)
    except (TypeError, ValueError):
        raise InputError("params must be a pair (u, v) of parameter arrays") from None
    if len(u) != n1 or len(v) != n2:
        raise InputError(
            f"params: need {n1} u and {n2} v values for a {n1} x {n2} grid, got {len(u)} and {len(v)}"
        )
    for label, t in (("u", u), ("v", v)):
        if not np.all(np.isfinite(t)) or t.min() < 0.0 or t.max() > 1.0:
            raise InputError(f"params: {label} values must be finite numbers in [0, 1]")
    return points, u, v


def interpolate_grid(grid: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Tensor-product cubic-spline interpolation of a grid at uniform parameters onto ``shape``.

    ``grid`` (n1, n2, k) holds samples at ``u_i = i / (n1 - 1)``, ``v_j = j / (n2 - 1)``;
    the result (shape[0], shape[1], k) is the interpolating (not-a-knot) spline surface
    through them, sampled at the uniform parameters of ``shape``: two matrix products
    with matrices cached per pair of sizes.
    """
    first, second = (_interpolation_matrix(c, f) for c, f in zip(grid.shape[:2], shape))
    n1, n2, k = grid.shape
    along_first = (first @ grid.reshape(n1, n2 * k)).reshape(shape[0], n2, k)
    return np.matmul(second, along_first)


@lru_cache(maxsize=32)
def _interpolation_matrix(coarse: int, fine: int) -> np.ndarray:
    """(fine, coarse) matrix taking ``coarse`` uniform samples to their interpolating spline at ``fine`` ones."""
    from scipy.interpolate import make_interp_spline

    knots = np.linspace(0.0, 1.0, coarse)
    matrix = make_interp_spline(knots, np.eye(coarse), k=min(3, coarse - 1))(np.linspace(0.0, 1.0, fine))
    matrix.setflags(write=False)
    return matrix


def sample_interpolants(curves: list[np.ndarray], counts: tuple[int, ...], *, degree: int = 3) -> list:
    """Interpolating B-splines of several polylines, each sampled at uniform parameters.

    Every polyline gets the curve of :func:`liverplan.stages.filling.bspline_curve`:
    chord-length parameters (eq. 9.5), a clamped knot vector by de Boor's averaging
    (eq. 9.8), collocation at the parameters (NURBS Book section 9.2.1). All curves are
    solved together: their basis functions come from one vectorised Cox-de Boor
    recursion (NURBS Book algorithm A2.2) over every parameter of every curve, their
    collocation systems form one block-diagonal solve, and every sample is one row of a
    single evaluation matrix (a few numpy calls whatever the number of curves).

    Parameters
    ----------
    curves : list of (n_k, d) float ndarrays
        Ordered points of each curve (no repeated consecutive points), each
        ``n_k >= degree + 1``.
    counts : tuple of int
        Sample counts: each curve is sampled at ``linspace(0, 1, count)`` for each count.
    degree : int
        Spline degree p >= 1.

    Returns
    -------
    list (one per curve) of lists (one per count) of (count, d) float64 ndarrays
        The first and last sample of every curve are its end points exactly.
    """
    sizes = np.array([len(c) for c in curves])
    if sizes.min() < degree + 1:
        raise InputError(f"sample_interpolants: every curve needs {degree + 1} points for degree {degree}")
    number = len(curves)
    points = np.concatenate(curves)
    starts = np.concatenate([[0], np.cumsum(sizes)])
    # Chord-length parameters of every curve at once (eq. 9.5).
    chords = np.linalg.norm(np.diff(points, axis=0), axis=1)
    chords[starts[1:-1] - 1] = 0.0  # the step from one curve to the next is no chord
    totals = np.add.reduceat(chords, starts[:-1])
    if np.any(
        chords[np.delete(np.arange(len(chords)), starts[1:-1] - 1)] <= 1e-12 * np.repeat(totals, sizes - 1)
    ):
        raise InputError(
            "a curve has repeated consecutive points (zero-length segments): remove duplicates first"
        )
    arc = np.concatenate([[0.0], np.cumsum(chords)])
    curve_of_point = np.repeat(np.arange(number), sizes)
    params = (arc - arc[starts[:-1]][curve_of_point]) / totals[curve_of_point]
    params[starts[1:] - 1] = 1.0
    # Averaging knots (eq. 9.8), curve k shifted onto [2k, 2k + 1] of one concatenated
    # knot vector, so one search finds every span.
    shift = 2.0 * np.arange(number)
    means = np.concatenate([[0.0], np.cumsum(params + shift[curve_of_point])])
    window = (means[degree:] - means[:-degree]) / degree  # mean of params[i .. i + degree - 1]
    knots = np.concatenate(
        [
            np.concatenate(
                [np.full(degree + 1, a), window[start + 1 : stop - degree], np.full(degree + 1, a + 1.0)]
            )
            for a, start, stop in zip(shift, starts[:-1], starts[1:])
        ]
    )
    knot_start = starts[:-1] + np.arange(number) * (degree + 1)
    samples = np.concatenate([np.linspace(0.0, 1.0, count) for count in counts])
    curve_of_row = np.concatenate([curve_of_point, np.repeat(np.arange(number), len(samples))])
    t = np.concatenate([params, np.tile(samples, number)]) + shift[curve_of_row]
    first, values = _basis_rows(
        t, knots, degree, knot_start[curve_of_row], knot_start[curve_of_row] + sizes[curve_of_row]
    )
    # Curve k's control points are the padded block k: one batched solve of every
    # collocation system (identity rows and columns pad the smaller ones).
    width = int(sizes.max())
    local = (first - knot_start[curve_of_row])[:, None] + np.arange(degree + 1)
    local_row = np.concatenate(
        [np.arange(len(params)) - starts[curve_of_point], np.tile(np.arange(len(samples)), number)]
    )
    collocation = np.zeros((number, width, width))
    collocation[:] = np.eye(width)
    rows = len(params)
    collocation[curve_of_point, local_row[:rows], :] = 0.0
    np.add.at(collocation, (curve_of_point[:, None], local_row[:rows, None], local[:rows]), values[:rows])
    rhs = np.zeros((number, width, points.shape[1]))
    rhs[curve_of_point, local_row[:rows]] = points
    control = np.linalg.solve(collocation, rhs)
    evaluation = np.zeros((number, len(samples), width))
    evaluation[curve_of_row[rows:, None], local_row[rows:, None], local[rows:]] = values[rows:]
    sampled = np.matmul(evaluation, control)
    ends = np.cumsum(counts)[:-1]
    result = []
    for curve, values_k in zip(curves, sampled):
        parts = np.split(values_k, ends)
        for part in parts:
            part[0], part[-1] = curve[0], curve[-1]
        result.append(parts)
    return result


def _basis_rows(t, knots, degree, first_knot, stop_span):
    """Non-zero B-spline basis values at each parameter (NURBS Book algorithm A2.2, vectorised).

    ``t`` (m,) parameters, ``knots`` the knot vector(s), ``first_knot`` (m,) the index of
    each parameter's own first knot and ``stop_span`` (m,) that index plus its number of
    control points. Returns the index (in ``knots``, relative to ``first_knot`` it is the
    first control point) of the first non-zero function, minus ``first_knot`` plus
    ``first_knot``, i.e. ``span - degree``, and the (m, degree + 1) values.
    """
    span = np.searchsorted(knots, t, side="right") - 1
    # The end parameter of a clamped curve belongs to its last non-empty span.
    span = np.clip(span, first_knot + degree, stop_span - 1)
    values = np.zeros((len(t), degree + 1))
    values[:, 0] = 1.0
    left = np.empty((len(t), degree + 1))
    right = np.empty((len(t), degree + 1))
    for j in range(1, degree + 1):
        left[:, j] = t - knots[span + 1 - j]
        right[:, j] = knots[span + j] - t
        saved = np.zeros(len(t))
        for r in range(j):
            temp = values[:, r] / (right[:, r + 1] + left[:, j - r])
            values[:, r] = saved + right[:, r + 1] * temp
            saved = left[:, j - r] * temp
        values[:, j] = saved
    return span - degree, values
