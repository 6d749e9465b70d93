"""Three-dimensional elliptic Fourier analysis of closed contours (METHOD.md section 2).

Kuhl and Giardina's elliptic Fourier analysis, applied to each coordinate of a closed 3D
polyline. The polyline is parametrised by its cumulative chord length ``s`` in ``[0, T)``
(``T`` the perimeter); with the normalised parameter ``t = s / T`` in ``[0, 1)``::

    x(t) = A0 + sum_{n=1..K} [a_n cos(2 pi n t) + b_n sin(2 pi n t)]
    y(t) = C0 + sum_{n=1..K} [c_n cos(2 pi n t) + d_n sin(2 pi n t)]
    z(t) = E0 + sum_{n=1..K} [e_n cos(2 pi n t) + f_n sin(2 pi n t)]

For a piecewise-linear contour the coefficients are closed-form (Kuhl & Giardina 1982,
eq. 6-7): with segment ``p`` ending at parameter ``s_p``, coordinate increment ``dx_p`` and
length ``ds_p``::

    a_n = T / (2 n^2 pi^2) sum_p (dx_p / ds_p) [cos(2 pi n s_p / T) - cos(2 pi n s_{p-1} / T)]
    b_n = T / (2 n^2 pi^2) sum_p (dx_p / ds_p) [sin(2 pi n s_p / T) - sin(2 pi n s_{p-1} / T)]

The x and y coefficients are exactly those of the planar method (``pyefd`` computes the same
a, b, c, d); the DC terms are the exact means of the polyline over its parameter.

Harmonics: at most ``m // 2`` for ``m`` distinct contour points (Nyquist). Truncation keeps
the smallest ``K`` whose cumulative power ``sum_{n<=K} (a^2+b^2+c^2+d^2+e^2+f^2)`` reaches
the requested fraction of the total power of all available harmonics.

References
----------
F. P. Kuhl and C. R. Giardina, "Elliptic Fourier features of a closed contour", Computer
Graphics and Image Processing 18(3):236-258, 1982.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .geometry import as_points

__all__ = ["MIN_POINTS", "EllipticFourier3D", "fit", "smooth_contour"]

#: Fewest distinct contour points accepted by :func:`fit` (METHOD.md section 2: fewer than
#: about eight points do not describe a closed curve well enough to smooth it).
MIN_POINTS = 8

# Segments shorter than this fraction of the perimeter are repeated points: dropped.
_DUPLICATE_FRACTION = 1e-12


@dataclass(frozen=True, eq=False)
class EllipticFourier3D:
    """A truncated 3D elliptic Fourier series of a closed contour.

    Attributes
    ----------
    dc : (3,) float ndarray
        Constant terms (A0, C0, E0) in mm: the mean of the input polyline over arc length.
    coefficients : (K, 6) float ndarray
        Per harmonic ``(a, b, c, d, e, f)`` in mm = (x cos, x sin, y cos, y sin, z cos, z sin).
    harmonics : (K,) int ndarray
        Harmonic numbers 1..K.
    power_fraction : float
        Power of the kept harmonics over the power of all harmonics up to Nyquist, in (0, 1].
    perimeter_mm : float
        Perimeter T of the input polyline (closing segment included).

    The parameter ``t`` in [0, 1) is the input polyline's arc length over its perimeter,
    ``t = 0`` at its first point; the series runs in the input's direction.
    """

    dc: np.ndarray
    coefficients: np.ndarray
    harmonics: np.ndarray
    power_fraction: float
    perimeter_mm: float

    def __post_init__(self) -> None:
        for name in ("dc", "coefficients", "harmonics"):
            getattr(self, name).setflags(write=False)

    @property
    def order(self) -> int:
        """Number of harmonics K."""
        return len(self.harmonics)

    def power_spectrum(self) -> np.ndarray:
        """Power ``a^2 + b^2 + c^2 + d^2 + e^2 + f^2`` of each kept harmonic, (K,) in mm^2."""
        return np.sum(self.coefficients**2, axis=1)

    def evaluate(self, t) -> np.ndarray:
        """Points of the reconstructed curve.

        Parameters
        ----------
        t : (n,) array_like of float
            Parameters in [0, 1) (values outside wrap around: the curve is periodic).

        Returns
        -------
        (n, 3) float ndarray of points in mm.
        """
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        if t.ndim != 1 or not np.all(np.isfinite(t)):
            raise InputError("evaluate: t must be a 1-D array of finite numbers")
        angle = 2.0 * np.pi * np.outer(t, self.harmonics)
        cos, sin = np.cos(angle), np.sin(angle)
        coefficients = self.coefficients
        return self.dc + cos @ coefficients[:, 0::2] + sin @ coefficients[:, 1::2]

    def arc_length_parameters(self, n: int) -> np.ndarray:
        """Parameters of ``n`` points equally spaced in arc length along the reconstruction.

        The first parameter is 0. The speed ``|dr/dt|`` is evaluated exactly on a dense
        uniform grid (inverse real FFT of the differentiated series), integrated by the
        cumulative trapezoid rule and the arc length inverted by linear interpolation; the
        grid is dense enough that consecutive arc lengths agree within about 1e-4 relative
        (well inside 1e-3 for ``n <= 1000``).

        Returns
        -------
        (n,) float ndarray, increasing, in [0, 1).
        """
        n = _positive_count(n, "n")
        grid_size = _dense_grid_size(self.order, n)
        speed = np.linalg.norm(self._dense_derivative(grid_size), axis=1)
        cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (speed + np.roll(speed, -1)))])
        if not cumulative[-1] > 0:
            raise InputError("the reconstructed contour has zero length: it cannot be resampled")
        grid_t = np.arange(grid_size + 1) / grid_size
        targets = np.arange(n) * (cumulative[-1] / n)
        return np.interp(targets, cumulative, grid_t)

    def resample(self, n: int) -> np.ndarray:
        """``n`` points equidistant in arc length along the reconstructed curve.

        Returns
        -------
        (n, 3) float ndarray in mm, closed (the first point is not repeated), starting at
        ``t = 0`` and running in the input's direction. Consecutive arc lengths are equal;
        chords are shorter where the curve bends.
        """
        return self.evaluate(self.arc_length_parameters(n))

    def length_mm(self) -> float:
        """Arc length of the reconstructed curve (periodic trapezoid rule, spectrally exact)."""
        grid_size = _dense_grid_size(self.order, 1)
        return float(np.linalg.norm(self._dense_derivative(grid_size), axis=1).mean())

    def _dense_derivative(self, grid_size: int) -> np.ndarray:
        """dr/dt at t = j / grid_size, j = 0..grid_size-1: (grid_size, 3) in mm."""
        # irfft(X)[j] = (1/N) sum_n X_n e^{2 pi i n j / N} (+ conjugates), so the series
        # sum_n [a cos + b sin] has X_n = (N / 2)(a_n - i b_n); d/dt multiplies by 2 pi i n.
        spectrum = np.zeros((grid_size // 2 + 1, 3), dtype=np.complex128)
        cos_terms, sin_terms = self.coefficients[:, 0::2], self.coefficients[:, 1::2]
        factor = (2j * np.pi * self.harmonics)[:, None] * (grid_size / 2.0)
        spectrum[self.harmonics] = factor * (cos_terms - 1j * sin_terms)
        return np.fft.irfft(spectrum, n=grid_size, axis=0)


def _positive_count(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _dense_grid_size(order: int, n: int) -> int:
    # The trapezoid and interpolation errors scale like (step * order)^2: 256 steps per
    # period of the highest harmonic keep them near 1e-5 of an output interval.
    wanted = max(16384, 256 * order, 64 * n)
    return 1 << int(np.ceil(np.log2(wanted)))


def _distinct_polyline(points: np.ndarray) -> np.ndarray:
    """Drop repeated consecutive points (and a repeated first point at the end)."""
    steps = np.linalg.norm(np.roll(points, -1, axis=0) - points, axis=1)
    perimeter = steps.sum()
    if not perimeter > 0:
        raise InputError("the contour has zero length (all its points coincide): draw a real contour")
    return points[steps > _DUPLICATE_FRACTION * perimeter]


def _powers(base: np.ndarray, count: int) -> np.ndarray:
    """``base ** k`` for k = 0..count-1 as (len(base), count), by cumulative products."""
    result = np.empty((len(base), count), dtype=np.complex128)
    result[:, 0] = 1.0
    result[:, 1:] = base[:, None]
    np.cumprod(result[:, 1:], axis=1, out=result[:, 1:])
    return result


def _harmonic_sums(phase: np.ndarray, weights: np.ndarray, order: int) -> np.ndarray:
    """``sum_p weights[c, p] exp(i n phase_p)`` for n = 1..order, as (c, order) complex.

    Blocked so the cost is about ``2 m sqrt(order)`` complex products and one matrix
    product instead of ``m * order`` exponentials: with ``n = q B + r`` (0 <= r < B),
    ``exp(i n phase) = exp(i B phase)^q exp(i phase)^r``. The rounding of the powers grows
    like ``sqrt(order)`` machine epsilons (about 1e-13 at order 1000).
    """
    block = max(2, int(np.ceil(np.sqrt(order + 1))))
    n_blocks = (order + block) // block
    inner = _powers(np.exp(1j * phase), block)  # (m, B)
    outer = _powers(np.exp(1j * block * phase), n_blocks)  # (m, Q)
    weighted = (weights[:, :, None] * outer[None]).transpose(0, 2, 1)  # (c, Q, m)
    sums = weighted @ inner  # sums[c, q, r]: harmonic q * B + r
    return sums.reshape(len(weights), -1)[:, 1 : order + 1]


def fit(points, *, harmonics: int | None = None, power: float = 0.9999) -> EllipticFourier3D:
    """Elliptic Fourier series of a closed 3D polyline (Kuhl & Giardina 1982, eq. 6-7).

    Parameters
    ----------
    points : (m, 3) array_like of float
        Ordered contour points in mm, closed implicitly (the segment from the last point
        back to the first is part of the contour; a repeated first point is dropped).
    harmonics : int, optional
        Number of harmonics K to keep (1 <= K <= m // 2). When None, all harmonics up to
        Nyquist are computed and truncated at the ``power`` threshold.
    power : float in (0, 1]
        Fraction of the total power the kept harmonics must reach (when ``harmonics`` is
        None). The paper's value is 0.9999.

    Returns
    -------
    EllipticFourier3D

    Raises
    ------
    InputError
        Fewer than :data:`MIN_POINTS` distinct points, zero length, a point visited twice,
        or an invalid ``harmonics`` / ``power``.
    """
    points = as_points(points, "contour points")
    if not (isinstance(power, (float, int)) and 0.0 < power <= 1.0):
        raise InputError(f"power must be a fraction in (0, 1], got {power!r}")
    distinct = _distinct_polyline(points)
    m = len(distinct)
    if m < MIN_POINTS:
        raise InputError(
            f"the contour has {m} distinct points; elliptic Fourier smoothing needs at least "
            f"{MIN_POINTS}: sample the contour more densely"
        )
    if len(np.unique(distinct, axis=0)) < m:
        raise InputError(
            "the contour passes through the same point twice (it overlaps itself): "
            "give a simple closed contour"
        )
    nyquist = m // 2
    if harmonics is not None:
        harmonics = _positive_count(harmonics, "harmonics")
        if harmonics > nyquist:
            raise InputError(
                f"harmonics={harmonics} exceeds the {nyquist} a contour of {m} points supports "
                "(m // 2): ask for fewer harmonics or sample the contour more densely"
            )

    deltas = np.roll(distinct, -1, axis=0) - distinct  # segment q: point q -> point q + 1
    lengths = np.linalg.norm(deltas, axis=1)
    perimeter = float(lengths.sum())
    start = np.concatenate([[0.0], np.cumsum(lengths[:-1])])  # arc length at each point
    slopes = deltas / lengths[:, None]  # (m, 3): dx_q / ds_q
    # Regrouping the sum by points: point j ends segment j - 1 and starts segment j.
    weights = (np.roll(slopes, 1, axis=0) - slopes).T  # (3, m)
    sums = _harmonic_sums(2.0 * np.pi * start / perimeter, weights, nyquist)  # (3, nyquist)
    n = np.arange(1, nyquist + 1)
    scale = perimeter / (2.0 * n**2 * np.pi**2)
    coefficients = np.empty((nyquist, 6))
    coefficients[:, 0::2] = (scale * sums.real).T
    coefficients[:, 1::2] = (scale * sums.imag).T

    spectrum = np.sum(coefficients**2, axis=1)
    cumulative = np.cumsum(spectrum)
    total = cumulative[-1]
    if harmonics is None:
        # The relative slack keeps power=1 from failing on the last bit of rounding.
        harmonics = int(np.searchsorted(cumulative, power * total * (1.0 - 1e-12))) + 1
        harmonics = min(harmonics, nyquist)
    fraction = float(cumulative[harmonics - 1] / total) if total > 0 else 1.0

    # Exact mean of the polyline over arc length: each segment contributes its midpoint.
    dc = np.sum((distinct + 0.5 * deltas) * lengths[:, None], axis=0) / perimeter
    return EllipticFourier3D(
        dc=dc,
        coefficients=np.ascontiguousarray(coefficients[:harmonics]),
        harmonics=n[:harmonics].copy(),
        power_fraction=fraction,
        perimeter_mm=perimeter,
    )


def smooth_contour(points, *, n_points: int = 100, power: float = 0.9999) -> np.ndarray:
    """Smooth a closed contour by truncated EFA and resample it equidistantly.

    Parameters
    ----------
    points : (m, 3) array_like of float
        Ordered closed contour in mm.
    n_points : int
        Number of output points.
    power : float in (0, 1]
        Power fraction kept (see :func:`fit`).

    Returns
    -------
    (n_points, 3) float ndarray: equidistant in arc length along the truncated series,
    closed (first point not repeated).
    """
    return fit(points, power=power).resample(n_points)
