"""Fold checks and the local fold repair of structured (u, v) grids.

A grid is an array ``(n1, n2, k)`` (see :mod:`liverplan.kernels.grids`); a cell is folded
when fewer than three of its corner Jacobians have the boundary's orientation. The repair
moves interior vertices of folded cells (Freitag & Plassmann, Int. J. Numer. Meth. Eng.
2000) where the discrete Winslow equations fold themselves, at a slit-like notch.
"""

from __future__ import annotations

import numpy as np

__all__ = ["orientation", "folded_mask", "corner_jacobians", "repair_folds"]


def orientation(flat: np.ndarray) -> float:
    """+1.0 when the boundary of the grid (n1, n2, k >= 2) runs counter-clockwise, else -1.0."""
    boundary = flat[..., :2]
    x, y = np.concatenate([boundary[:-1, 0], boundary[-1, :-1], boundary[:0:-1, -1], boundary[0, :0:-1]]).T
    return 1.0 if np.dot(x, np.roll(y, -1)) >= np.dot(np.roll(x, -1), y) else -1.0


def folded_mask(flat: np.ndarray, sign: float) -> np.ndarray:
    """(n1 - 1, n2 - 1) bool: the folded cells of a grid of that orientation.

    See :func:`liverplan.kernels.grids.folded_cells`.

    The corners of :func:`corner_jacobians`; the edges along u and along v are each one
    difference of the grid, shared by the cells on either side.
    """
    x, y = flat[..., 0], flat[..., 1]
    if sign < 0:
        x, y = y, x  # swapping the coordinates reverses every cross product
    ux, uy = x[1:] - x[:-1], y[1:] - y[:-1]  # (n1 - 1, n2): ab, and dc one column on
    vx, vy = x[:, 1:] - x[:, :-1], y[:, 1:] - y[:, :-1]  # (n1, n2 - 1): ad, and bc one row on
    abx, aby, dcx, dcy = ux[:, :-1], uy[:, :-1], ux[:, 1:], uy[:, 1:]
    adx, ady, bcx, bcy = vx[:-1], vy[:-1], vx[1:], vy[1:]
    positive = (abx * ady > aby * adx).view(np.int8)
    positive += abx * bcy > aby * bcx
    positive += dcx * bcy > dcy * bcx
    positive += dcx * ady > dcy * adx
    return positive < 3


def corner_jacobians(flat: np.ndarray, sign: float) -> np.ndarray:
    """Corner cross products (..., n1 - 1, n2 - 1, 4) of every cell of (..., n1, n2, k) grids, signed."""
    x, y = flat[..., 0], flat[..., 1]
    abx, aby = x[..., 1:, :-1] - x[..., :-1, :-1], y[..., 1:, :-1] - y[..., :-1, :-1]
    adx, ady = x[..., :-1, 1:] - x[..., :-1, :-1], y[..., :-1, 1:] - y[..., :-1, :-1]
    bcx, bcy = x[..., 1:, 1:] - x[..., 1:, :-1], y[..., 1:, 1:] - y[..., 1:, :-1]
    dcx, dcy = x[..., 1:, 1:] - x[..., :-1, 1:], y[..., 1:, 1:] - y[..., :-1, 1:]
    corners = [abx * ady - aby * adx, abx * bcy - aby * bcx, dcx * bcy - dcy * bcx, dcx * ady - dcy * adx]
    return sign * np.stack(corners, axis=-1)


#: Rounds of the fold repair, and pattern-search steps per colour and round (one was as
#: good as four on the benchmark's real contours, in a quarter of the time; the fallback
#: of :func:`liverplan.kernels.grids.untangle` takes four).
REPAIR_ROUNDS = 18
PATTERN_STEPS = 1
#: The repair's candidate moves of a vertex: 8 directions on rings of shrinking radius,
#: in units of the local grid step.
_PATTERN = (
    np.array([1.2, 0.6, 0.3, 0.15, 0.075, 0.03, 0.01])[:, None, None]
    * np.stack([np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)], axis=1)[None]
).reshape(-1, 2)


def repair_folds(
    flat: np.ndarray, rounds: int = REPAIR_ROUNDS, *, pattern_steps: int = PATTERN_STEPS
) -> np.ndarray:
    """Move the interior vertices of folded cells until no cell folds (vectorised search).

    Local optimisation-based untangling (Freitag & Plassmann, Int. J. Numer. Meth. Eng.
    2000): each vertex is placed where the worst of its four cells is best, measured by
    the cell's second-smallest corner Jacobian (positive exactly when the cell is simple
    and oriented, see :func:`folded_mask`). The vertices of folded cells (and, in the
    second and third of every three rounds, one or two rings of their neighbours: a fold
    squeezed between fixed vertices needs room made around it) are moved together, one
    of four colours ``(i % 2, j % 2)`` at a time (two vertices of a colour share no cell,
    so their moves are independent), each to the best of a pattern of candidate positions
    around it: the mean of its four neighbours and points on rings of shrinking radius.
    Moves are only kept when they improve; the least folded state is returned; the
    boundary and further coordinates (a height) stay. ``pattern_steps``: pattern-search
    steps per colour and round.
    """
    flat = flat.copy()
    sign = orientation(flat)
    n1, n2 = flat.shape[:2]
    best, best_folds = flat.copy(), n1 * n2
    offsets = np.arange(-1, 2)
    for round_index in range(rounds):
        folded = folded_mask(flat, sign)
        folds = int(np.count_nonzero(folded))
        if folds < best_folds:
            best, best_folds = flat.copy(), folds
        if not folds:
            break
        touched = _dilate_cells(folded, 1 + round_index % 3)
        touched[[0, -1], :] = False
        touched[:, [0, -1]] = False  # boundary vertices stay on the contour
        for pi, pj in ((0, 0), (1, 1), (0, 1), (1, 0)):
            i, j = np.nonzero(touched[pi::2, pj::2])
            if len(i) == 0:
                continue
            i, j = 2 * i + pi, 2 * j + pj
            rows = i[:, None, None] + offsets[None, :, None]
            columns = j[:, None, None] + offsets[None, None, :]
            flat[i, j, :2] = _best_positions(flat[rows, columns, :2], sign, pattern_steps)
    if np.count_nonzero(folded_mask(flat, sign)) < best_folds:
        return flat
    return best


def _best_positions(patch: np.ndarray, sign: float, steps: int) -> np.ndarray:
    """New centres of 3 x 3 vertex patches (m, 3, 3, 2) after ``steps`` pattern-search steps.

    Candidates of a step: the current centre, the mean of its four neighbours, and the
    centre plus ``_PATTERN`` scaled by the local step. The score of a position is the
    smallest, over the four cells around the centre, of the cell's second-smallest corner
    Jacobian; the current centre wins ties, so a vertex only moves when its worst cell
    improves. Every corner Jacobian is the cross product of two cell edges, affine in the
    centre (where both edges end at it, its cross product with itself vanishes), so the
    Jacobians are evaluated at the centre and for unit moves along x and y only, and
    every candidate costs one small matrix product.
    """
    centre = patch[:, 1, 1].copy()
    step = 0.5 * (
        np.linalg.norm(patch[:, 2, 1] - patch[:, 0, 1], axis=1)
        + np.linalg.norm(patch[:, 1, 2] - patch[:, 1, 0], axis=1)
    )
    neighbours = 0.25 * (patch[:, 0, 1] + patch[:, 2, 1] + patch[:, 1, 0] + patch[:, 1, 2])
    moved = np.broadcast_to(patch[:, None], (len(patch), 3, 3, 3, 2)).copy()
    moved[:, 1, 1, 1, 0] += 1.0
    moved[:, 2, 1, 1, 1] += 1.0
    jacobians = corner_jacobians(moved, sign).reshape(len(patch), 3, 16)
    at_centre = jacobians[:, 0]  # (m, 16): 4 cells x 4 corners
    slopes = jacobians[:, 1:] - at_centre[:, None]  # (m, 2, 16): change per unit move in x, y
    pattern = step[:, None, None] * _PATTERN[None]  # (m, C, 2)
    start = patch[:, 1, 1]
    for _ in range(steps):
        candidates = np.concatenate([centre[:, None], neighbours[:, None], centre[:, None] + pattern], axis=1)
        shift = candidates - start[:, None]
        values = (
            at_centre[:, None] + shift[..., :1] * slopes[:, None, 0] + shift[..., 1:] * slopes[:, None, 1]
        )
        score = _second_smallest(values.reshape(values.shape[:2] + (4, 4))).min(axis=-1)  # (m, C + 2)
        best = np.argmax(score, axis=1)  # the first maximum: the current centre on ties
        centre = candidates[np.arange(len(patch)), best]
    return centre


def _second_smallest(values: np.ndarray) -> np.ndarray:
    """The second-smallest of the 4 values along the last axis (a sorting network, no sort)."""
    a, b, c, d = values[..., 0], values[..., 1], values[..., 2], values[..., 3]
    low_ab, low_cd = np.minimum(a, b), np.minimum(c, d)
    return np.minimum(np.maximum(low_ab, low_cd), np.minimum(np.maximum(a, b), np.maximum(c, d)))


def _dilate_cells(cells: np.ndarray, grow: int) -> np.ndarray:
    """Vertices (n1, n2) within ``grow - 1`` vertex rings of the given cells (n1 - 1, n2 - 1)."""
    n1, n2 = cells.shape[0] + 1, cells.shape[1] + 1
    vertices = np.zeros((n1, n2), dtype=bool)
    for a in (0, 1):
        for b in (0, 1):
            vertices[a : n1 - 1 + a, b : n2 - 1 + b] |= cells
    for _ in range(grow - 1):
        grown = vertices.copy()
        grown[1:] |= vertices[:-1]
        grown[:-1] |= vertices[1:]
        grown[:, 1:] |= vertices[:, :-1]
        grown[:, :-1] |= vertices[:, 1:]
        vertices = grown
    return vertices
