"""3D elliptic Fourier analysis: against pyefd, analytic curves and invariants."""

from __future__ import annotations

import numpy as np
import pyefd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from liverplan import efa
from liverplan.errors import InputError


def star_contour(m: int = 240, seed: int = 0) -> np.ndarray:
    """A planar, irregularly sampled, wiggly closed contour in the xy plane (m, 2)."""
    rng = np.random.default_rng(seed)
    angle = np.sort(rng.uniform(0.0, 2.0 * np.pi, m))
    radius = 50.0 + 8.0 * np.sin(3 * angle) + 3.0 * np.cos(7 * angle) + rng.normal(0.0, 0.5, m)
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle)]) + (12.0, -30.0)


def rotation(axis, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def speed(series: efa.EllipticFourier3D, t: np.ndarray) -> np.ndarray:
    """|dr/dt| from the coefficients, written out independently of the library."""
    n = series.harmonics.astype(np.float64)
    angle = 2 * np.pi * np.outer(t, n)
    cos_part, sin_part = series.coefficients[:, 0::2], series.coefficients[:, 1::2]
    derivative = (-np.sin(angle) * (2 * np.pi * n)) @ cos_part + (np.cos(angle) * (2 * np.pi * n)) @ sin_part
    return np.linalg.norm(derivative, axis=1)


def arc_lengths(series: efa.EllipticFourier3D, t: np.ndarray, pieces: int = 2) -> np.ndarray:
    """Arc length between consecutive parameters (cyclic): composite 20-point Gauss-Legendre."""
    nodes, weights = np.polynomial.legendre.leggauss(20)
    end = np.append(t[1:], t[0] + 1.0)
    cuts = t[:, None] + (end - t)[:, None] * np.linspace(0.0, 1.0, pieces + 1)  # (n, pieces + 1)
    low, half = cuts[:, :-1], 0.5 * np.diff(cuts, axis=1)
    samples = (low + half)[..., None] + half[..., None] * nodes  # (n, pieces, 20)
    values = speed(series, samples.ravel()).reshape(samples.shape)
    return np.sum((values @ weights) * half, axis=1)


def test_planar_contour_matches_pyefd():
    xy = star_contour()
    points = np.column_stack([xy, np.zeros(len(xy))])
    order = len(xy) // 2
    series = efa.fit(points, harmonics=order)
    expected = pyefd.elliptic_fourier_descriptors(xy, order=order, normalize=False)
    # pyefd's columns are (a, b, c, d) = (x cos, x sin, y cos, y sin).
    np.testing.assert_allclose(series.coefficients[:, :4], expected, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(series.coefficients[:, 4:], 0.0)
    np.testing.assert_allclose(series.dc[:2], pyefd.calculate_dc_coefficients(xy), rtol=0, atol=1e-10)
    assert series.dc[2] == 0.0
    np.testing.assert_array_equal(series.harmonics, np.arange(1, order + 1))
    assert series.perimeter_mm == pytest.approx(np.linalg.norm(np.roll(xy, -1, 0) - xy, axis=1).sum())


@settings(max_examples=25, deadline=None)
@given(m=st.integers(min_value=8, max_value=300), seed=st.integers(min_value=0, max_value=2**31))
def test_any_planar_star_contour_matches_pyefd(m, seed):
    xy = star_contour(m, seed=seed)
    series = efa.fit(np.column_stack([xy, np.zeros(m)]), harmonics=m // 2)
    expected = pyefd.elliptic_fourier_descriptors(xy, order=m // 2)
    np.testing.assert_allclose(series.coefficients[:, :4], expected, rtol=0, atol=1e-10)


def test_tilted_planar_contour_rotates_pyefd_coefficients():
    xy = star_contour(seed=3)
    turn = rotation((1.0, 2.0, -0.5), 0.8)
    shift = np.array([100.0, -50.0, 25.0])
    points = np.column_stack([xy, np.zeros(len(xy))]) @ turn.T + shift
    series = efa.fit(points, harmonics=40)
    planar = pyefd.elliptic_fourier_descriptors(xy, order=40)
    zeros = np.zeros(40)
    cos_vectors = np.column_stack([planar[:, 0], planar[:, 2], zeros]) @ turn.T
    sin_vectors = np.column_stack([planar[:, 1], planar[:, 3], zeros]) @ turn.T
    np.testing.assert_allclose(series.coefficients[:, 0::2], cos_vectors, atol=1e-10)
    np.testing.assert_allclose(series.coefficients[:, 1::2], sin_vectors, atol=1e-10)
    dc_planar = np.append(pyefd.calculate_dc_coefficients(xy), 0.0)
    np.testing.assert_allclose(series.dc, turn @ dc_planar + shift, atol=1e-10)


def test_tilted_circle_needs_one_harmonic():
    angle = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    turn = rotation((0.3, -1.0, 0.7), 1.1)
    centre = np.array([-20.0, 35.0, 80.0])
    circle = 40.0 * np.column_stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)]) @ turn.T + centre
    series = efa.fit(circle, power=0.9999)
    assert series.order == 1
    assert series.power_fraction >= 0.9999
    rebuilt = series.resample(64)
    radii = np.linalg.norm(rebuilt - centre, axis=1)
    # The first harmonic of a regular 200-gon inscribed in a radius-40 circle.
    assert np.ptp(radii) < 1e-9
    assert radii.mean() == pytest.approx(40.0, rel=1e-3)
    normal = turn @ np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose((rebuilt - centre) @ normal, 0.0, atol=1e-9)


def test_eccentric_ellipse_reconstruction_within_half_percent_of_perimeter():
    angle = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    ellipse = np.column_stack([90.0 * np.cos(angle), 15.0 * np.sin(angle), 10.0 * np.sin(angle)])
    series = efa.fit(ellipse, power=0.9999)
    # Arc length, not the ellipse's angle, is the parameter: more than one harmonic is needed.
    assert series.order > 1
    dense_truth = np.column_stack(
        [90.0 * np.cos(t := np.linspace(0, 2 * np.pi, 200_000)), 15.0 * np.sin(t), 10.0 * np.sin(t)]
    )
    distance = cKDTree(dense_truth).query(series.resample(500))[0]
    assert distance.max() < 0.005 * series.perimeter_mm


@pytest.mark.parametrize("n", [10, 100, 1000])
def test_resample_is_equidistant_in_arc_length(n):
    xy = star_contour(400, seed=5)
    z = 10.0 * np.sin(np.arctan2(xy[:, 1] + 30.0, xy[:, 0] - 12.0) * 5)
    series = efa.fit(np.column_stack([xy, z]), power=0.99999)
    assert series.order > 10
    parameters = series.arc_length_parameters(n)
    assert parameters[0] == 0.0 and np.all(np.diff(parameters) > 0) and parameters[-1] < 1.0
    pieces = arc_lengths(series, parameters, pieces=max(2, 400 // n))
    assert np.ptp(pieces) / pieces.mean() < 1e-3
    assert pieces.sum() == pytest.approx(series.length_mm(), rel=1e-9)
    np.testing.assert_allclose(series.resample(n), series.evaluate(parameters), atol=1e-12)
    assert series.resample(n).shape == (n, 3)


def test_resampled_arc_length_matches_quadrature_length():
    xy = star_contour(300, seed=2)
    series = efa.fit(np.column_stack([xy, 0.3 * xy[:, 0]]))
    quadrature = arc_lengths(series, np.linspace(0, 1, 50, endpoint=False)).sum()
    assert series.length_mm() == pytest.approx(quadrature, rel=1e-9)


def test_power_truncation_rule():
    xy = star_contour(seed=7)
    points = np.column_stack([xy, np.zeros(len(xy))])
    full = efa.fit(points, harmonics=len(xy) // 2)
    cumulative = np.cumsum(full.power_spectrum()) / full.power_spectrum().sum()
    for power in (0.9, 0.999, 0.9999):
        series = efa.fit(points, power=power)
        expected = int(np.argmax(cumulative >= power)) + 1
        assert series.order == expected
        assert series.power_fraction == pytest.approx(cumulative[expected - 1])
        np.testing.assert_allclose(series.coefficients, full.coefficients[:expected], atol=1e-12)
    assert efa.fit(points, power=1.0).order <= len(xy) // 2


def test_power_spectrum_does_not_depend_on_the_starting_point():
    xy = star_contour(seed=9)
    points = np.column_stack([xy, 0.2 * xy[:, 1]])
    one = efa.fit(points, harmonics=60)
    other = efa.fit(np.roll(points, 37, axis=0), harmonics=60)
    np.testing.assert_allclose(one.power_spectrum(), other.power_spectrum(), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(one.dc, other.dc, atol=1e-10)


def test_translation_changes_only_the_constant_terms():
    xy = star_contour(seed=4)
    points = np.column_stack([xy, np.sin(xy[:, 0] / 10)])
    one, moved = efa.fit(points), efa.fit(points + (5.0, -7.0, 300.0))
    np.testing.assert_allclose(moved.coefficients, one.coefficients, atol=1e-9)
    np.testing.assert_allclose(moved.dc - one.dc, (5.0, -7.0, 300.0), atol=1e-9)


def test_repeated_first_point_and_duplicates_are_ignored():
    xy = star_contour(seed=1)
    points = np.column_stack([xy, np.zeros(len(xy))])
    padded = np.vstack([points[:10], points[9:10], points[10:], points[:1]])
    np.testing.assert_allclose(
        efa.fit(padded, harmonics=30).coefficients, efa.fit(points, harmonics=30).coefficients, atol=1e-10
    )


def test_smooth_contour_is_fit_then_resample():
    xy = star_contour(seed=6)
    points = np.column_stack([xy, np.zeros(len(xy))])
    smooth = efa.smooth_contour(points, n_points=50, power=0.999)
    np.testing.assert_allclose(smooth, efa.fit(points, power=0.999).resample(50))
    assert smooth.shape == (50, 3)


def test_evaluate_is_periodic_and_starts_near_the_first_point():
    xy = star_contour(seed=8)
    series = efa.fit(np.column_stack([xy, np.zeros(len(xy))]), harmonics=len(xy) // 2)
    np.testing.assert_allclose(series.evaluate([0.25]), series.evaluate([1.25]), atol=1e-9)
    # The full series of a polyline converges to it (slowly at its corners).
    assert np.linalg.norm(series.evaluate([0.0])[0, :2] - xy[0]) < 1.0
    with pytest.raises(ValueError):
        series.coefficients[0, 0] = 1.0  # results are read-only


@pytest.mark.parametrize(
    ("points", "options", "message"),
    [
        (np.zeros((5, 3)) + np.arange(5)[:, None], {}, "needs at least 8"),
        (np.ones((20, 3)), {}, "zero length"),
        (np.full((20, 3), np.nan), {}, "NaN or infinite"),
        (np.zeros((20, 2)), {}, "expected an (n, 3) array"),
        (None, {"harmonics": 11}, "exceeds the 10"),
        (None, {"harmonics": 0}, "positive integer"),
        (None, {"power": 0.0}, "power must be a fraction"),
        (None, {"power": 1.5}, "power must be a fraction"),
    ],
)
def test_errors_say_what_to_change(points, options, message):
    if points is None:
        angle = np.linspace(0, 2 * np.pi, 20, endpoint=False)
        points = np.column_stack([np.cos(angle), np.sin(angle), np.zeros(20)])
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        efa.fit(points, **options)


def test_self_overlapping_contour_is_an_error():
    angle = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    circle = np.column_stack([np.cos(angle), np.sin(angle), np.zeros(20)])
    twice = np.vstack([circle, circle])
    with pytest.raises(InputError, match="same point twice"):
        efa.fit(twice)


def test_resample_needs_a_positive_count():
    angle = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    series = efa.fit(np.column_stack([np.cos(angle), np.sin(angle), np.zeros(20)]))
    with pytest.raises(InputError, match="positive integer"):
        series.resample(0)
