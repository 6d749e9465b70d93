"""Structured-grid kernels of the filling: the coarse Winslow solve, the spline transfer, BLAS threads.

Oracles: grids that solve the Winslow equations exactly (affine images of the square),
the discrete equations evaluated by an independent stencil, polynomials that a cubic
spline reproduces exactly, and the boundary curves a grid must keep bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from liverplan import bspline, grids


def affine_grid(shape, corner, edge_u, edge_v):
    """The uniform grid of a parallelogram: x(u, v) = corner + u edge_u + v edge_v, (n1, n2, 2)."""
    u = np.linspace(0.0, 1.0, shape[0])[:, None, None]
    v = np.linspace(0.0, 1.0, shape[1])[None, :, None]
    return np.asarray(corner, float) + u * np.asarray(edge_u, float) + v * np.asarray(edge_v, float)


def bumped(grid, amplitude):
    """The grid with its interior moved by a smooth bump that vanishes on the boundary."""
    n1, n2 = grid.shape[:2]
    u = np.linspace(0.0, 1.0, n1)[:, None]
    v = np.linspace(0.0, 1.0, n2)[None, :]
    bump = np.sin(np.pi * u) * np.sin(np.pi * v)
    moved = grid.copy()
    moved[..., 0] += amplitude * bump * np.cos(3 * u + v)
    moved[..., 1] += amplitude * bump * np.sin(u - 2 * v)
    return moved


def winslow_residual(grid) -> np.ndarray:
    """``a x_uu - 2 b x_uv + c x_vv`` at the interior points (central differences, unit steps),
    over ``(a + c)`` times the squared local step: 0 for the discrete Winslow grid."""
    x = grid[..., :2]
    x_u = 0.5 * (x[2:, 1:-1] - x[:-2, 1:-1])
    x_v = 0.5 * (x[1:-1, 2:] - x[1:-1, :-2])
    x_uu = x[2:, 1:-1] - 2 * x[1:-1, 1:-1] + x[:-2, 1:-1]
    x_vv = x[1:-1, 2:] - 2 * x[1:-1, 1:-1] + x[1:-1, :-2]
    x_uv = 0.25 * (x[2:, 2:] - x[2:, :-2] - x[:-2, 2:] + x[:-2, :-2])
    a = (x_v**2).sum(-1, keepdims=True)
    b = (x_u * x_v).sum(-1, keepdims=True)
    c = (x_u**2).sum(-1, keepdims=True)
    return (a * x_uu - 2 * b * x_uv + c * x_vv) / ((a + c) * np.sqrt(a + c))


def dented_boundary(shape):
    """Boundary curves (c0, c1, d0, d1) of a kidney-shaped domain dented in the middle of c0.

    The polar curve ``r(t) = 50 (1 + 0.3 cos 2t - 0.45 exp(-(dt / 0.5)^2))``, ``dt`` the
    angle from pi/2, split
    at t = pi/4 + k pi/2 into the four sides (sampled uniformly in t); its Coons patch
    folds at the dent.
    """

    def curve(t):
        dent = np.angle(np.exp(1j * (t - np.pi / 2)))  # periodic distance to the dent's centre
        r = 50.0 * (1.0 + 0.3 * np.cos(2 * t) - 0.45 * np.exp(-((dent / 0.5) ** 2)))
        return np.stack([r * np.cos(t), r * np.sin(t)], axis=1)

    n1, n2 = shape
    t0, t1, t2, t3 = (np.pi / 4 + k * np.pi / 2 for k in range(4))
    c0 = curve(np.linspace(t0, t1, n1))
    d1 = curve(np.linspace(t1, t2, n2))
    c1 = curve(np.linspace(t3, t2, n1))
    d0 = curve(np.linspace(t0 + 2 * np.pi, t3, n2))
    # The sides share their corners exactly (as fill_contour's boundary curves do).
    d0[0], d0[-1], d1[0], d1[-1] = c0[0], c1[0], c0[-1], c1[-1]
    return c0, c1, d0, d1


# ---------------------------------------------------------------- winslow_solve


@pytest.mark.parametrize("shape", [(13, 13), (9, 13), (3, 7)])
def test_winslow_solve_recovers_an_affine_grid_from_any_start(shape):
    # Every linear map satisfies x_uu = x_uv = x_vv = 0, so the uniform parallelogram
    # grid is the discrete Winslow solution with its own boundary.
    exact = affine_grid(shape, (10.0, -4.0), (60.0, 15.0), (-20.0, 45.0))
    solved = grids.winslow_solve(bumped(exact, 8.0), tolerance=1e-10)
    np.testing.assert_allclose(solved, exact, atol=1e-8)


def test_winslow_solve_satisfies_the_discrete_equations_and_keeps_the_boundary():
    start = grids.coons(*dented_boundary((13, 13)))
    assert grids.folded_cells(start) > 0  # the oracle case: a Coons patch that folds
    solved = grids.winslow_solve(start)
    np.testing.assert_array_equal(grids.ring(solved), grids.ring(start))
    assert np.abs(winslow_residual(solved)).max() < 1e-3
    assert np.abs(winslow_residual(start)).max() > 0.1
    assert grids.folded_cells(solved) == 0


def test_winslow_solve_does_not_depend_on_its_start():
    # The coarse grid is the solution of the equations, not a state of an iteration: two
    # different starts with the same boundary end at the same grid.
    start = grids.coons(*dented_boundary((13, 13)))
    extent = np.ptp(start.reshape(-1, 2), axis=0).max()
    first = grids.winslow_solve(start)
    second = grids.winslow_solve(bumped(start, 5.0))
    assert np.abs(first - second).max() < 1e-3 * extent


def test_winslow_solve_carries_a_height_as_a_harmonic_function():
    # A third coordinate follows the same frozen equations: a height that is linear on
    # the boundary of an affine grid stays linear (exactly representable), and a flat
    # (zero) height stays flat.
    planar = affine_grid((11, 12), (0.0, 0.0), (40.0, 5.0), (10.0, 30.0))
    u = np.linspace(0.0, 1.0, 11)[:, None, None]
    v = np.linspace(0.0, 1.0, 12)[None, :, None]
    height = 3.0 + 2.0 * u - 5.0 * v
    start = np.concatenate([bumped(planar, 4.0), np.where(grids_interior(11, 12), 0.0, height)], axis=-1)
    solved = grids.winslow_solve(start, tolerance=1e-10)
    np.testing.assert_allclose(solved[..., 2:], height, atol=1e-8)
    flat = np.concatenate([bumped(planar, 4.0), np.zeros((11, 12, 1))], axis=-1)
    assert np.abs(grids.winslow_solve(flat)[..., 2]).max() < 1e-12


def grids_interior(n1, n2):
    inside = np.zeros((n1, n2, 1), dtype=bool)
    inside[1:-1, 1:-1] = True
    return inside


# ---------------------------------------------------------------- untangle


@pytest.mark.parametrize("shape", [(50, 50), (37, 44), (13, 13), (8, 30)])
def test_untangle_keeps_the_boundary_curves_exactly_and_folds_no_cell(shape):
    flat = grids.untangle(dented_boundary, shape)
    c0, c1, d0, d1 = dented_boundary(shape)
    np.testing.assert_array_equal(flat[:, 0], c0)
    np.testing.assert_array_equal(flat[:, -1], c1)
    np.testing.assert_array_equal(flat[0, :], d0)
    np.testing.assert_array_equal(flat[-1, :], d1)
    assert grids.folded_cells(grids.coons(c0, c1, d0, d1)) > 0
    assert grids.folded_cells(flat) == 0


def test_untangle_of_a_convex_affine_boundary_is_the_affine_grid():
    exact = affine_grid((50, 40), (5.0, 5.0), (80.0, 0.0), (30.0, 50.0))

    def boundary_of(shape):
        grid = affine_grid(shape, (5.0, 5.0), (80.0, 0.0), (30.0, 50.0))
        return grid[:, 0], grid[:, -1], grid[0, :], grid[-1, :]

    np.testing.assert_allclose(grids.untangle(boundary_of, (50, 40)), exact, atol=1e-9)


# ---------------------------------------------------------------- interpolate_grid, BLAS


def test_interpolate_grid_reproduces_bicubic_polynomials():
    def polynomial(shape):
        u = np.linspace(0.0, 1.0, shape[0])[:, None]
        v = np.linspace(0.0, 1.0, shape[1])[None, :]
        return np.stack([1 + u**3 - 2 * u * v**2, v**3 + 0.5 * u**2 * v - u], axis=-1)

    np.testing.assert_allclose(
        bspline.interpolate_grid(polynomial((13, 9)), (50, 47)), polynomial((50, 47)), atol=1e-12
    )
    # The samples themselves are kept (13 -> 25 puts every second fine point on a coarse one).
    coarse = np.random.default_rng(3).normal(size=(13, 13, 2))
    np.testing.assert_allclose(bspline.interpolate_grid(coarse, (25, 25))[::2, ::2], coarse, atol=1e-12)


def test_single_threaded_blas_limits_inside_and_restores_after():
    threadpoolctl = pytest.importorskip("threadpoolctl")

    def blas_threads():
        return [
            entry["num_threads"] for entry in threadpoolctl.threadpool_info() if entry["user_api"] == "blas"
        ]

    before = blas_threads()
    assert before, "numpy's BLAS is visible to threadpoolctl"
    with bspline.single_threaded_blas():
        assert blas_threads() == [1] * len(before)
        with bspline.single_threaded_blas():  # nested blocks restore the outer limit
            pass
        assert blas_threads() == [1] * len(before)
    assert blas_threads() == before


def test_single_threaded_blas_runs_unlimited_without_threadpoolctl(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "threadpoolctl", None)  # "import threadpoolctl" fails
    monkeypatch.setattr(bspline, "_BLAS_CONTROLLER", [])
    with bspline.single_threaded_blas():
        solved = np.linalg.solve(np.eye(3) * 2.0, np.ones(3))
    np.testing.assert_array_equal(solved, 0.5)
    assert bspline._BLAS_CONTROLLER == [None]
