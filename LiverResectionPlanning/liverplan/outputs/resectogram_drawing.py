"""Drawing resectograms: numpy rasters of the (u, v) maps, their marks and the report's figure.

The room of pixels for :mod:`liverplan.outputs.resectogram` (which computes the maps): a map
resampled bilinearly (:func:`sample`) into an RGB image in the margin map's colour steps, pale
outside the liver with its edge black; rings round the vessel crossings, a cross at the smallest
margin, text by VTK's FreeType renderer (no OpenGL needed); the figure of the report with one
panel per quantity and its legend; PNG bytes of an image.
"""

from __future__ import annotations

import numpy as np
import vtkmodules.vtkInteractionStyle  # noqa: F401  (its object-factory overrides)
import vtkmodules.vtkRenderingFreeType  # noqa: F401  (its object-factory overrides)
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (its object-factory overrides)
from scipy import ndimage
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonDataModel import vtkImageData
from vtkmodules.vtkIOImage import vtkPNGWriter
from vtkmodules.vtkRenderingCore import vtkTextProperty, vtkTextRenderer

from ..stages.margins import margin_colours

__all__ = ["png_bytes", "sample"]


def sample(values: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a ``(n_u, n_v)`` map at parameters ``u``, ``v`` (arrays)."""
    n_u, n_v = values.shape
    coordinates = np.stack([np.asarray(u) * (n_u - 1), np.asarray(v) * (n_v - 1)])
    return ndimage.map_coordinates(values, coordinates, order=1, mode="nearest")


# ---- drawing (numpy rasters; text by VTK's FreeType renderer, which needs no OpenGL) ----

_TITLES = {"tumour": "nearest tumour", "portal": "portal vein", "hepatic": "hepatic veins"}
_BLACK, _WHITE, _GREY = np.array([0, 0, 0]), np.array([255, 255, 255]), np.array([120, 120, 120])


def _band_colours(threshold_mm: float, uncertainty_mm: float) -> np.ndarray:
    """(4, 3) uint8: inside, below the threshold, in the band, above (the margin map's)."""
    colours = margin_colours(threshold_mm, uncertainty_mm)
    return np.array([[round(255 * c) for c in colours[b]] for b in ("inside", "below", "band", "above")], np.uint8)


def _bands(values: np.ndarray, threshold_mm: float, uncertainty_mm: float) -> np.ndarray:
    return (values >= 0).astype(np.int64) + (values >= threshold_mm) + (values >= threshold_mm + uncertainty_mm)


def _map_image(rg, quantity: str, size: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, size)
    uu, vv = np.meshgrid(t, t[::-1])  # row 0 is v = 1
    values = rg.tumour_mm if quantity == "tumour" else rg.vessel_mm[quantity]
    shown = sample(values, uu.ravel(), vv.ravel()).reshape(size, size)
    liver = sample(rg.liver_mm, uu.ravel(), vv.ravel()).reshape(size, size)
    rgb = _band_colours(rg.threshold_mm, rg.uncertainty_mm)[_bands(shown, rg.threshold_mm, rg.uncertainty_mm)]
    rgb = rgb.astype(np.float64)
    outside = liver > 0
    rgb[outside] = 0.3 * rgb[outside] + 0.7 * 255.0
    edge = np.zeros((size, size), bool)
    across = outside[:, 1:] != outside[:, :-1]
    down = outside[1:, :] != outside[:-1, :]
    edge[:, 1:] |= across
    edge[:, :-1] |= across
    edge[1:, :] |= down
    edge[:-1, :] |= down
    rgb[edge] = 0.0
    image = rgb.round().astype(np.uint8)

    def pixel(uv):
        return float(uv[0]) * (size - 1), (1.0 - float(uv[1])) * (size - 1)

    if quantity == "tumour":
        x, y = pixel(rg.min_uv)
        _cross(image, x, y, max(5, size // 40))
        _paste(image, _label(f"{rg.min_margin_mm:.1f} mm", 12), x + 10, y - 22)
    else:
        for crossing in (c for c in rg.crossings if c.vessel == quantity):
            x, y = pixel(crossing.uv)
            _ring(image, x, y, max(5, size // 40))
            _paste(image, _label(f"{crossing.calibre_mm:.1f}", 11), x + 11, y - 7)
    return image


def _ring(image: np.ndarray, x: float, y: float, radius: float) -> None:
    _stamp(image, x, y, radius + 3, lambda dx, dy: np.abs(np.hypot(dx, dy) - radius))


def _cross(image: np.ndarray, x: float, y: float, radius: float) -> None:
    def distance(dx, dy):
        along = np.minimum(np.abs(dx - dy), np.abs(dx + dy)) / np.sqrt(2.0)
        return np.where(np.maximum(np.abs(dx), np.abs(dy)) <= radius, along, np.inf)

    _stamp(image, x, y, radius + 3, distance)


def _stamp(image: np.ndarray, x: float, y: float, reach: float, distance) -> None:
    """Draw a black shape with a white halo: pixels within 1.1 px (2.3 px) of a curve."""
    h, w = image.shape[:2]
    rows = np.arange(max(0, int(y - reach)), min(h, int(y + reach) + 2))
    cols = np.arange(max(0, int(x - reach)), min(w, int(x + reach) + 2))
    if not len(rows) or not len(cols):
        return
    d = distance(cols[None, :] - x, rows[:, None] - y)
    block = image[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    block[d <= 2.3] = _WHITE
    block[d <= 1.1] = _BLACK


def _text(string: str, size_px: int, rgb=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(h, w, 4) float RGBA (alpha in [0, 1]) of a line of text, top row first."""
    prop = vtkTextProperty()
    prop.SetFontSize(int(size_px))
    prop.SetColor(*rgb)
    prop.SetFontFamilyToArial()
    renderer = vtkTextRenderer()
    image = vtkImageData()
    extent = [0, 0]
    if not renderer.RenderString(prop, string, image, extent, 72):
        return np.zeros((1, 1, 4))
    nx, ny, _ = image.GetDimensions()
    pixels = numpy_support.vtk_to_numpy(image.GetPointData().GetScalars()).reshape(ny, nx, -1)
    pixels = pixels[: max(extent[1], 1), : max(extent[0], 1)][::-1].astype(np.float64)
    pixels[..., 3] /= 255.0
    return pixels


def _label(string: str, size_px: int) -> np.ndarray:
    """Text on a translucent white box, legible over any colour of the map."""
    text = _text(string, size_px)
    box = np.zeros((text.shape[0] + 2, text.shape[1] + 4, 4))
    box[..., :3], box[..., 3] = 255.0, 0.75
    inner = box[1:-1, 2:-2]
    alpha = text[..., 3:4]
    inner[..., :3] = inner[..., :3] * (1 - alpha) + text[..., :3] * alpha
    inner[..., 3] = np.maximum(inner[..., 3], text[..., 3])
    return box


def _paste(canvas: np.ndarray, rgba: np.ndarray, x: float, y: float) -> None:
    """Alpha-blend ``rgba`` onto the canvas with its top-left corner at (x, y), clipped."""
    h, w = canvas.shape[:2]
    x0, y0 = int(round(x)), int(round(y))
    x0, y0 = min(max(x0, 0), max(w - rgba.shape[1], 0)), min(max(y0, 0), max(h - rgba.shape[0], 0))
    block = canvas[y0 : y0 + rgba.shape[0], x0 : x0 + rgba.shape[1]]
    part = rgba[: block.shape[0], : block.shape[1]]
    alpha = part[..., 3:4]
    block[...] = np.round(block * (1.0 - alpha) + part[..., :3] * alpha).astype(np.uint8)


def _figure_png(rg, panel: int) -> bytes:
    quantities = ["tumour", *rg.vessel_mm]
    gap, left, top = 24, 22, 26
    legend_top = top + panel + 24
    width = max(left + len(quantities) * (panel + gap), 700)  # the legend's width
    height = legend_top + 58
    canvas = np.full((height, width, 3), 255, np.uint8)
    for k, quantity in enumerate(quantities):
        x = left + k * (panel + gap)
        canvas[top - 1 : top + panel + 1, x - 1 : x + panel + 1] = _GREY
        canvas[top : top + panel, x : x + panel] = _map_image(rg, quantity, panel)
        _paste(canvas, _text(_TITLES.get(quantity, quantity), 14), x, 4)
        _paste(canvas, _text("u", 12), x + panel // 2, top + panel + 3)
        _paste(canvas, _text("v", 12), x - 14, top + panel // 2 - 6)
    threshold, band = rg.threshold_mm, rg.threshold_mm + rg.uncertainty_mm
    labels = ("inside (< 0 mm)", f"0 to {threshold:g} mm", f"{threshold:g} to {band:g} mm", f"{band:g} mm or more")
    x = left
    for colour, label in zip(_band_colours(rg.threshold_mm, rg.uncertainty_mm), labels):
        canvas[legend_top - 1 : legend_top + 15, x - 1 : x + 29] = _GREY
        canvas[legend_top : legend_top + 14, x : x + 28] = colour
        text = _text(label, 12)
        _paste(canvas, text, x + 34, legend_top)
        x += 34 + text.shape[1] + 22
    row = legend_top + 30
    _ring(canvas, left + 8, row + 7, 6)
    _paste(canvas, _text("vessel crossing (calibre, mm)", 12), left + 20, row)
    _cross(canvas, left + 238, row + 7, 6)
    _paste(canvas, _text("smallest margin", 12), left + 250, row)
    canvas[row + 6 : row + 9, left + 380 : left + 404] = _BLACK
    _paste(canvas, _text("edge of the liver (pale: outside it)", 12), left + 410, row)
    return png_bytes(canvas)


def png_bytes(rgb: np.ndarray) -> bytes:
    """PNG of an (h, w, 3) uint8 image whose row 0 is the top."""
    h, w = rgb.shape[:2]
    image = vtkImageData()
    image.SetDimensions(w, h, 1)
    scalars = numpy_support.numpy_to_vtk(np.ascontiguousarray(rgb[::-1]).reshape(-1, 3), deep=True)
    image.GetPointData().SetScalars(scalars)
    writer = vtkPNGWriter()
    writer.SetInputData(image)
    writer.WriteToMemoryOn()
    writer.Write()
    return numpy_support.vtk_to_numpy(writer.GetResult()).tobytes()
