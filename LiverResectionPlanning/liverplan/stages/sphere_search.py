"""The surrogate search of the automatic proposals (METHOD.md 8, docs/algorithms.md,
"Automatic proposals").

A candidate sphere for a tumour group with centre ``c`` is ``P_E = c + (rho(u) + h0 + h) u``
(``rho(u)``: the exact first exit of the ray from the liver mesh, so P_E is outside the
liver) with the smallest radius keeping the margin. Its cost is the liver volume inside the
ball counted on blocks of 2, 4 or 8 mm of the liver mask with a linear ramp across the
sphere (continuous in P_E and R). The search: a seeded Fibonacci lattice of directions,
then Nelder-Mead from the best well-separated ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import SimpleITK as sitk
from vtkmodules.vtkCommonCore import mutable
from vtkmodules.vtkCommonDataModel import vtkStaticCellLocator

from ..cases.case import LIVER_VALUE, Case
from ..errors import InputError

__all__ = ["LiverField", "GroupSearch", "group_search", "search_spheres", "trade_off"]

#: Edge of the smallest surrogate blocks (mm).
SURROGATE_SPACING_MM = 2.0
#: Clearance kept between the sphere and a tumour it does not resect (mm).
OTHER_TUMOUR_CLEARANCE_MM = 1.0
_DIRECTIONS = 128
_STARTS = 3


def _fibonacci_directions(count: int, seed: int) -> np.ndarray:
    """Near-uniform unit vectors (a Fibonacci lattice, rotated by a seeded random rotation)."""
    index = np.arange(count) + 0.5
    z = 1.0 - 2.0 * index / count
    angle = np.pi * (1.0 + np.sqrt(5.0)) * index
    ring = np.sqrt(1.0 - z * z)
    directions = np.column_stack([ring * np.cos(angle), ring * np.sin(angle), z])
    rotation, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return directions @ rotation.T


class Blocks:
    """Liver voxels merged into blocks of ``factor`` voxels: centres (LPS mm), liver volume (ml)."""

    def __init__(self, label: sitk.Image, edge_mm: float) -> None:
        from scipy.spatial import cKDTree

        spacing = np.array(label.GetSpacing())
        factor = np.maximum(1, np.rint(edge_mm / spacing)).astype(int)
        # Block averages of the liver mask (the partial volume of each block), in C++.
        shrunk = sitk.BinShrink(sitk.Cast(label >= LIVER_VALUE, sitk.sitkFloat32), [int(f) for f in factor])
        fraction = sitk.GetArrayViewFromImage(shrunk)
        k, j, i = np.nonzero(fraction)
        direction = np.array(shrunk.GetDirection()).reshape(3, 3)
        self.points = np.column_stack([i, j, k]) @ (direction * np.array(shrunk.GetSpacing())).T + np.array(
            shrunk.GetOrigin()
        )
        self.weights_ml = fraction[k, j, i].astype(np.float64) * float(np.prod(spacing * factor)) / 1000.0
        self.ramp_mm = float(np.max(spacing * factor))
        self.tree = cKDTree(self.points)

    def ball_ml(self, p_external, radius) -> float:
        """Liver volume inside the ball: each block weighted by a linear ramp across the sphere
        (one block wide), so the surrogate is continuous in the centre and the radius."""
        rows = self.tree.query_ball_point(p_external, radius + 0.5 * self.ramp_mm)
        if not rows:
            return 0.0
        rows = np.asarray(rows)
        offset = self.points[rows] - p_external
        distance = np.sqrt(np.einsum("ij,ij->i", offset, offset))
        inside = np.clip((radius - distance) / self.ramp_mm + 0.5, 0.0, 1.0)
        return float(inside @ self.weights_ml[rows])


class LiverField:
    """The liver for the search: exact ray exits on the mesh, block clouds of several sizes."""

    def __init__(self, case: Case, label: sitk.Image) -> None:
        # The static cell locator returns the first crossing along a line (the fastest of
        # VTK's locators for this).
        self.tree = vtkStaticCellLocator()
        self.tree.SetDataSet(case.liver)
        self.tree.BuildLocator()
        bounds = np.array(case.liver.GetBounds()).reshape(3, 2)
        self.reach = 2.0 * float(np.linalg.norm(bounds[:, 1] - bounds[:, 0]))
        self.label = label
        self.levels: dict[float, Blocks] = {}

    def blocks(self, radius_mm: float) -> Blocks:
        """Blocks of 2, 4 or 8 mm: a ball of this radius holds at most ~15,000 of them."""
        edge = SURROGATE_SPACING_MM
        while edge < 8.0 and 4.0 / 3.0 * np.pi * radius_mm**3 / edge**3 > 15_000:
            edge *= 2.0
        if edge not in self.levels:
            self.levels[edge] = Blocks(self.label, edge)
        return self.levels[edge]

    def exits(self, centre: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Distance from ``centre`` along each unit direction to the first liver-surface crossing."""
        result = np.full(len(directions), np.nan)
        fraction, hit, parametric, sub_id = mutable(0.0), [0.0] * 3, [0.0] * 3, mutable(0)
        for row, direction in enumerate(directions):
            if self.tree.IntersectWithLine(centre, centre + self.reach * direction, 0.0, fraction, hit, parametric, sub_id):
                result[row] = float(fraction) * self.reach
        return result


@dataclass
class GroupSearch:
    """Everything one group's surrogate search needs."""

    field: LiverField
    centre: np.ndarray
    tumour_points: np.ndarray
    others: list
    clearance_mm: float
    blocks: Blocks = None

    def sphere(self, direction: np.ndarray, height: float, margin: float):
        direction = direction / np.linalg.norm(direction)
        exit_mm = self.field.exits(self.centre, direction[None])[0]
        if not np.isfinite(exit_mm):
            return None
        p_external = self.centre + (exit_mm + self.clearance_mm + max(height, 0.0)) * direction
        radius = float(np.max(np.linalg.norm(self.tumour_points - p_external, axis=1))) + margin
        return p_external, radius

    def cost(self, direction, height, margin) -> float:
        sphere = self.sphere(direction, height, margin)
        if sphere is None:
            return np.inf
        p_external, radius = sphere
        volume = self.blocks.ball_ml(p_external, radius)
        # Other tumours: the sphere must stay clear of them (a smooth penalty keeps the
        # simplex moving towards feasible spheres).
        penalty = 0.0
        for other in self.others:
            distance = np.linalg.norm(other - p_external, axis=1)
            overlap = max(0.0, radius + OTHER_TUMOUR_CLEARANCE_MM - float(distance.min()))
            penalty += overlap
        return volume * (1.0 + penalty) + 100.0 * penalty

    def feasible(self, p_external, radius) -> bool:
        return all(
            float(np.linalg.norm(other - p_external, axis=1).min()) >= radius + OTHER_TUMOUR_CLEARANCE_MM
            for other in self.others
        )


def _tangent_frame(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.eye(3)[int(np.argmin(np.abs(direction)))]
    first = np.cross(direction, helper)
    first /= np.linalg.norm(first)
    return first, np.cross(direction, first)


def search_spheres(search: GroupSearch, margin: float, seed: int, start_directions=None):
    """Global search of (direction, height): a lattice of directions, then Nelder-Mead from
    the best well-separated ones (or from ``start_directions`` only). Returns
    ``[(cost, P_E, R)]``, best first."""
    from scipy.optimize import minimize

    spread = float(np.max(np.linalg.norm(search.tumour_points - search.centre, axis=1)))
    if start_directions is None:
        directions = _fibonacci_directions(_DIRECTIONS, seed)
        exits = search.field.exits(search.centre, directions)
        finite = np.isfinite(exits)
        if not finite.any():
            raise InputError("the tumours are not inside the liver surface: no ray from them leaves the liver")
        if search.blocks is None:
            search.blocks = search.field.blocks(float(np.nanmin(exits)) + 2.0 * spread + margin)
        costs = np.full(len(directions), np.inf)
        # Rays much longer than the shortest way out cannot give the smallest ball.
        for row in np.flatnonzero(finite & (exits <= np.nanmin(exits) + 1.5 * spread + margin + 40.0)):
            costs[row] = search.cost(directions[row], 0.0, margin)
        order = np.argsort(costs)
        starts: list[np.ndarray] = []
        for row in order:
            if not np.isfinite(costs[row]) or len(starts) == _STARTS:
                break
            if all(np.dot(directions[row], s) < np.cos(np.radians(25.0)) for s in starts):
                starts.append(directions[row])
    else:
        starts = [np.asarray(d, dtype=np.float64) / np.linalg.norm(d) for d in start_directions]
    results = []
    for base in starts:
        first, second = _tangent_frame(base)

        def objective(x, base=base, first=first, second=second):
            return search.cost(base + x[0] * first + x[1] * second, x[2] * 10.0, margin)

        found = minimize(
            objective, np.zeros(3), method="Nelder-Mead",
            options={"initial_simplex": np.array([[0, 0, 0], [0.12, 0, 0], [0, 0.12, 0], [0, 0, 0.3]]),
                     "xatol": 2e-3, "fatol": 1e-3, "maxfev": 70},
        )
        x = found.x
        direction = base + x[0] * first + x[1] * second
        sphere = search.sphere(direction, x[2] * 10.0, margin)
        if sphere is not None:
            results.append((float(found.fun), sphere[0], sphere[1]))
    results.sort(key=lambda item: item[0])
    return results


def trade_off(search: GroupSearch, margins, seed, direction, known) -> tuple:
    """Best sphere per margin, refined from the target's direction (surrogate volumes);
    ``known`` maps the target margin to its search result."""
    rows = []
    for margin in sorted(set(float(m) for m in margins)):
        found = known[margin] if margin in known else search_spheres(search, margin, seed, start_directions=[direction])
        feasible = [r for r in found if search.feasible(r[1], r[2])]
        if feasible:
            _, p_external, radius = feasible[0]
            volume = search.blocks.ball_ml(p_external, radius)
            rows.append({"margin_mm": margin, "predicted_resected_ml": round(volume, 3), "radius_mm": round(radius, 3)})
        else:
            rows.append({"margin_mm": margin, "predicted_resected_ml": None, "radius_mm": None})
    return tuple(rows)


def group_search(case: Case, field_: LiverField, group, margin: float, seed: int = 0):
    """The surrogate search for one tumour group: its ``GroupSearch`` and the feasible optima
    ``[(cost, P_E, R)]``, best first (no full pipeline)."""
    from ..kernels.geometry import centre_of_mass, enclosed_volume_mm3, points_of

    tumours = [case.tumours[i] for i in group]
    volumes = np.array([max(enclosed_volume_mm3(t), 1e-9) for t in tumours])
    centre = volumes @ np.array([centre_of_mass(t) for t in tumours]) / volumes.sum()
    others = [points_of(case.tumours[i]) for i in range(len(case.tumours)) if i not in group]
    search = GroupSearch(field_, centre, np.vstack([points_of(t) for t in tumours]), others, clearance_mm=0.25)
    return search, [r for r in search_spheres(search, margin, seed) if search.feasible(r[1], r[2])]
