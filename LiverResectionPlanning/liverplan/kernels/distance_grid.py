"""A precomputed grid of proven distance bounds and signs around a closed triangle surface.

The liver, tumours and vessels of a case do not change while a surgeon edits a plan, but
every re-evaluation asks, for tens of thousands of resection-surface vertices, which of
them can be near one of those surfaces. :class:`BoundGrid` answers with one vectorised
gather per query: a lower bound of the unsigned distance, and the sign (inside/outside)
wherever it is proven, from values stored once at the nodes of a regular grid.

Proof of the bound (docs/algorithms.md, "Safety margins"). Nodes ``n_ijk = origin + s (i,
j, k)``; the voxel of a node is the cube of side ``s`` centred on it. The surface is
sampled so that every point ``q`` of a triangle lies within ``delta`` of a sample
(:func:`surface_samples`), and the voxels holding a sample are marked. A sample lies
within ``sqrt(3) s / 2`` of its voxel's node, so for every node ``n``

    d(n) = min_q |n - q| >= E(n) - sqrt(3) s / 2 - delta,

with ``E(n)`` the Euclidean distance from ``n`` to the nearest marked node
(SimpleITK's ``SignedMaurerDistanceMap``: exact Euclidean distances between node centres,
Maurer, Qi and Raghavan 2003; about 17 times faster on liver-case-a than ``scipy.ndimage.distance_transform_edt``,
which the tests compare it with). The grid stores ``G(n)``, that right-hand side
less a rounding guard, and for any point ``p``, as distances are 1-Lipschitz,

    d(p) >= G(n) - |p - n|    for every node n;

:meth:`BoundGrid.lower` takes the nearest node (points off the grid take the clamped node,
which is still a node). Signs: a segment from ``n`` shorter than ``d(n)`` does not meet
the surface, so 6-neighbours ``n, m`` with ``G(n) > s`` have one sign, every connected
set of such nodes has one sign (one exact evaluation each, VTK's), and a point ``p`` with
``G(n) > |p - n|`` has the sign of its node ``n``.

:func:`nearest_vertices_lower` is the other precomputed bound: each vertex's own corner
bound (:func:`vertex_corner_bounds`) instead of the mesh's largest.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from scipy import ndimage

__all__ = ["BoundGrid", "BoxBounds", "surface_samples", "nearest_marked_distances", "vertex_corner_bounds", "nearest_vertices_lower"]

log = logging.getLogger(__name__)

#: Finest node spacing (mm) and the node budget that coarsens it for large surfaces.
MIN_SPACING_MM = 0.5
MAX_NODES = 2_000_000
#: Padding (mm) around the surface's box: the reach of the bounds a re-evaluation needs
#: (a margin map's threshold plus its band, a skirt's edges); beyond it, the distance
#: to the box bounds the distance.
PAD_MM = 25.0
#: Subtracted from every stored bound: covers float32 rounding and the EDT's (mm).
ROUNDING_GUARD_MM = 1e-3


def surface_samples(points: np.ndarray, triangles: np.ndarray, delta: float) -> np.ndarray:
    """Points on the triangles such that every point of every triangle lies within
    ``delta`` (mm) of one of them.

    A triangle with longest edge ``L`` is split into ``m^2`` copies of itself scaled by
    ``1 / m`` (barycentric grid of step ``1 / m``), with ``m = ceil(L / (sqrt(3) delta))``;
    every point of a triangle is within ``L / sqrt(3)`` of one of its corners (the
    circumradius, at most ``L / sqrt(3)``, when the triangle is acute, else ``L / 2``), so
    within ``delta`` of a grid point. Returns (k, 3) samples, the corners included.
    """
    a, b, c = (points[triangles[:, k]] for k in range(3))
    longest = np.maximum(np.maximum(np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1)),
                         np.linalg.norm(a - c, axis=1))
    steps = np.maximum(1, np.ceil(longest / (np.sqrt(3.0) * delta))).astype(np.int64)
    found = [points]
    for m in np.unique(steps):
        mine = np.flatnonzero(steps == m)
        i, j = np.meshgrid(np.arange(m + 1), np.arange(m + 1), indexing="ij")
        keep = i + j <= m
        u, v = i[keep] / m, j[keep] / m  # (g,) barycentric weights of b and c
        corner, eu, ev = a[mine], b[mine] - a[mine], c[mine] - a[mine]
        grid = corner[:, None, :] + u[None, :, None] * eu[:, None, :] + v[None, :, None] * ev[:, None, :]
        found.append(grid.reshape(-1, 3))
    return np.concatenate(found)


class BoundGrid:
    """Proven lower bounds of the unsigned distance to a closed surface, and its sign,
    at the nodes of a regular grid (module docstring: the proof).

    Parameters
    ----------
    points : (v, 3) float ndarray
        The surface's vertices, mm.
    triangles : (t, 3) int ndarray
    signs_of : callable
        ``signs_of(points (k, 3)) -> (k,)`` exact signed distances (negative inside): used
        once per connected set of nodes far from the surface.

    Attributes
    ----------
    origin : (3,) float ndarray
        Position of node (0, 0, 0), mm.
    spacing_mm : float
    bound : (nx, ny, nz) float32 ndarray
        ``G(n)``: at most the distance of node n to the surface (mm, 0 near it).
    sign : (nx, ny, nz) int8 ndarray
        +1 outside, -1 inside where proven, 0 elsewhere.
    build_seconds : float
        Time the construction took (paid once per surface).
    """

    def __init__(self, points: np.ndarray, triangles: np.ndarray, signs_of) -> None:
        start = time.perf_counter()
        low, high = points.min(axis=0), points.max(axis=0)
        extent = high - low
        spacing = max(MIN_SPACING_MM, float(np.cbrt(np.prod(extent + 2 * PAD_MM) / MAX_NODES)))
        self.spacing_mm = spacing
        self.low, self.high = low, high
        self.origin = low - PAD_MM
        shape = np.floor((extent + 2 * PAD_MM) / spacing).astype(np.int64) + 1
        delta = 0.5 * spacing
        samples = surface_samples(points, triangles, delta)
        nodes = np.rint((samples - self.origin) / spacing).astype(np.int64)
        edt = nearest_marked_distances(tuple(shape), nodes, spacing)
        slack = 0.5 * np.sqrt(3.0) * spacing + delta + ROUNDING_GUARD_MM
        self.bound = np.maximum(edt - slack, 0.0).astype(np.float32)
        del edt
        # Signs: connected sets of nodes farther than a step from the surface.
        free = self.bound > spacing
        labels, count = ndimage.label(free)
        self.sign = np.zeros(tuple(shape), np.int8)
        if count:
            flat = labels.ravel()
            order = np.flatnonzero(flat)
            first = order[np.unique(flat[order], return_index=True)[1]]
            probes = self.origin + spacing * np.stack(np.unravel_index(first, tuple(shape)), axis=1)
            probe_sign = np.where(np.asarray(signs_of(probes)) < 0, -1, 1).astype(np.int8)
            by_label = np.zeros(count + 1, np.int8)
            by_label[flat[first]] = probe_sign
            self.sign = by_label[labels]
        self.shape = tuple(int(n) for n in shape)
        self.build_seconds = time.perf_counter() - start
        log.debug("bound grid %s at %.2f mm: %.0f ms", self.shape, spacing, 1000 * self.build_seconds)

    def _nodes(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat index of each point's nearest node (clamped to the grid) and its distance."""
        index = np.rint((points - self.origin) / self.spacing_mm).astype(np.int64)
        np.clip(index, 0, np.asarray(self.shape) - 1, out=index)
        offset = points - (self.origin + self.spacing_mm * index)
        gap = np.sqrt(np.einsum("ij,ij->i", offset, offset))
        flat = (index[:, 0] * self.shape[1] + index[:, 1]) * self.shape[2] + index[:, 2]
        return flat, gap

    def lower(self, points: np.ndarray) -> np.ndarray:
        """(n,) float ndarray: ``max(0, G(n) - |p - n|)`` at each point's nearest node, a
        lower bound of its unsigned distance to the surface (mm), or the distance to the
        surface's box when that is larger (points off the grid)."""
        flat, gap = self._nodes(points)
        outside = np.maximum(np.maximum(self.low - points, points - self.high), 0.0)
        box = np.sqrt(np.einsum("ij,ij->i", outside, outside))
        return np.maximum(self.bound.ravel()[flat] - gap, box)

    def lower_and_sign(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The lower bounds of :meth:`lower` and the sign of each point where proven
        (+1 outside, -1 inside, 0 unknown: within about a node of the surface)."""
        flat, gap = self._nodes(points)
        bound = self.bound.ravel()[flat].astype(np.float64)
        sign = np.where(bound > gap, self.sign.ravel()[flat], 0).astype(np.int8)
        return np.maximum(bound - gap, 0.0), sign


def nearest_marked_distances(shape: tuple[int, int, int], marked: np.ndarray, spacing: float) -> np.ndarray:
    """Distance (mm, float32 ``shape``) from every node of a grid of step ``spacing`` to the
    nearest of the ``marked`` nodes ((k, 3) indices): SimpleITK's signed Maurer distance
    map of the marked set, whose outside values are exactly that distance (the nearest
    marked node of an unmarked one is on the set's boundary); marked nodes get 0."""
    import SimpleITK as sitk

    mask = np.zeros(shape, np.uint8)
    mask[marked[:, 0], marked[:, 1], marked[:, 2]] = 1
    image = sitk.GetImageFromArray(mask)  # isotropic spacing: the axis order does not matter
    image.SetSpacing((float(spacing),) * 3)
    del mask
    signed = sitk.SignedMaurerDistanceMap(
        image, insideIsPositive=False, squaredDistance=False, useImageSpacing=True, backgroundValue=0.0
    )
    return np.maximum(sitk.GetArrayFromImage(signed), np.float32(0.0))


class BoxBounds:
    """The bounds of :class:`BoundGrid` from a surface's
    box alone: the distance to the box, and "outside" for the points outside it."""

    def __init__(self, low: np.ndarray, high: np.ndarray) -> None:
        self.low, self.high = low, high

    def lower(self, points: np.ndarray) -> np.ndarray:
        outside = np.maximum(np.maximum(self.low - points, points - self.high), 0.0)
        return np.sqrt(np.einsum("ij,ij->i", outside, outside))

    def lower_and_sign(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lower = self.lower(points)
        return lower, (lower > 0).astype(np.int8)


def vertex_corner_bounds(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Per vertex (v,), the largest corner bound ``h_T`` of the triangles around it (mm):
    every point of a triangle lies within ``h_T = min(circumradius, longest edge)`` of one
    of its corners (``liverplan.kernels.distance._corner_bound``, the mesh's largest)."""
    a, b, c = (points[triangles[:, k]] for k in range(3))
    ab, bc, ca = (np.linalg.norm(u, axis=1) for u in (b - a, c - b, a - c))
    twice_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        circumradius = np.where(twice_area > 0, ab * bc * ca / (2.0 * twice_area), np.inf)
    own = np.minimum(circumradius, np.maximum(np.maximum(ab, bc), ca)) * (1 + 1e-9)
    slack = np.zeros(len(points))
    for k in range(3):
        np.maximum.at(slack, triangles[:, k], own)
    return slack


#: Nearest vertices whose own triangles bound a point's distance (:func:`nearest_vertices_lower`).
NEAREST_VERTICES = 8


def nearest_vertices_lower(tree, vertex_slack: np.ndarray, corner_bound: float, points: np.ndarray, *,
                           beyond: float = np.inf) -> np.ndarray:
    """A lower bound of the unsigned distance of points to a mesh from their
    ``NEAREST_VERTICES`` nearest vertices' own triangles (mm).

    The closest point ``q`` lies in a triangle ``T`` with a corner ``v`` within ``h_T`` of
    it, so ``d >= |p - v| - h_v`` with ``h_v`` the largest ``h_T`` around ``v``
    (``vertex_slack``, (v + 1,), 0 last for the KD-tree's "no vertex"); over the nearest
    vertices ``v_1..v_k`` that is ``min_i (|p - v_i| - h_{v_i})``, and every other vertex is
    at least as far as ``v_k``, so ``d >= min(min_i (|p - v_i| - h_{v_i}), |p - v_k| - h)``
    with ``h = corner_bound`` (the largest). Never below ``d_v - h``, but capped at
    ``beyond`` (the distance is then at least ``beyond``); tighter where the triangles
    near ``p`` are smaller than the largest (vessels: median ``h_T`` a quarter of the
    largest on liver-case-a), for about four times a nearest-vertex query.
    """
    vertices = len(vertex_slack) - 1
    count = min(NEAREST_VERTICES, vertices)
    reach = beyond + corner_bound if np.isfinite(beyond) else np.inf
    gap, index = tree.query(points, k=count, distance_upper_bound=reach)
    gap, index = gap.reshape(len(points), count), index.reshape(len(points), count)
    lower = np.min(gap - vertex_slack[index], axis=1)  # a missing vertex: inf
    # Vertices beyond the last one found (none when those are all of them), or beyond the
    # reach when fewer were found.
    found_all = np.isfinite(gap[:, -1])
    last = gap[:, -1] if count < vertices else np.where(found_all, np.inf, reach)
    lower = np.minimum(lower, np.where(found_all, last, reach) - corner_bound)
    return np.minimum(lower, beyond)
