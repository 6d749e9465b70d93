"""liverplan.outputs.report and liverplan.outputs.render: self-contained HTML, numbers, renders, no-GL fallback."""

from __future__ import annotations

import base64
import dataclasses
import io
import json
import re
import xml.etree.ElementTree as ElementTree
from html.parser import HTMLParser

import numpy as np
import pytest
from matplotlib import colors as mcolors
from matplotlib import image as mimage
from vtk.util import numpy_support

from liverplan import (
    InputError,
    LiverPlanError,
    ResectionPlan,
    phantom,
    plan_resection,
    render,
    report,
    report_tables,
)

VOID = {"meta", "img", "br", "hr", "link", "input", "source", "col", "area", "base", "wbr", "rect", "line"}

# Hue windows (degrees) of the margin map's colours, wide enough for shading and the
# translucent liver in front; the other structures' hues lie outside all three.
HUES = {"below": (-20.0, 15.0), "band": (40.0, 72.0), "above": (95.0, 145.0)}


class Page(HTMLParser):
    """Tags, attributes, numeric cells and text of a report, with a tag-balance check."""

    def __init__(self) -> None:
        super().__init__()
        self.attributes: list[tuple[str, dict]] = []
        self.stack: list[str] = []
        self.unbalanced: list[str] = []
        self.cells: dict[str, tuple[str, str]] = {}
        self.text: list[str] = []
        self.scripts: dict[str, str] = {}
        self._cell: tuple[str, str] | None = None
        self._script: str | None = None

    def handle_starttag(self, tag, attrs):
        attributes = dict(attrs)
        self.attributes.append((tag, attributes))
        if tag not in VOID:
            self.stack.append(tag)
        if tag == "td" and "data-key" in attributes:
            self._cell = (attributes["data-key"], attributes["data-value"])
        if tag == "script":
            self._script = attributes.get("id", "")

    def handle_startendtag(self, tag, attrs):
        self.attributes.append((tag, dict(attrs)))

    def handle_endtag(self, tag):
        if tag in VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.unbalanced.append(tag)
        else:
            self.stack.pop()
        self._cell = None
        self._script = None

    def handle_data(self, data):
        if self._script is not None:
            self.scripts[self._script] = self.scripts.get(self._script, "") + data
            return
        self.text.append(data)
        if self._cell is not None:
            key, value = self._cell
            self.cells[key] = (value, data)


def parse(text: str) -> Page:
    page = Page()
    page.feed(text)
    page.close()
    assert page.unbalanced == [] and page.stack == [], (page.unbalanced, page.stack)
    return page


def decode_png(data: bytes) -> np.ndarray:
    """(h, w, 3) floats in [0, 1], decoded by matplotlib (not by VTK, which wrote it)."""
    pixels = mimage.imread(io.BytesIO(data), format="png")
    return pixels[..., :3]


def hue_fraction(pixels: np.ndarray, band: str) -> float:
    """Fraction of pixels that are saturated and of the hue of a margin-map band."""
    hsv = mcolors.rgb_to_hsv(np.clip(pixels, 0, 1))
    hue = hsv[..., 0] * 360.0
    hue = np.where(hue > 180.0, hue - 360.0, hue)
    low, high = HUES[band]
    return float(np.mean((hsv[..., 1] > 0.4) & (hsv[..., 2] > 0.2) & (hue >= low) & (hue <= high)))


def distances(plan) -> np.ndarray:
    return numpy_support.vtk_to_numpy(plan.surface_mesh.GetPointData().GetArray(render.DISTANCE_ARRAY))


def banded(values: np.ndarray, threshold_mm: float, uncertainty_mm: float = 5.0) -> np.ndarray:
    return np.where(
        values < threshold_mm, "below", np.where(values < threshold_mm + uncertainty_mm, "band", "above")
    )


def with_threshold(plan, threshold_mm: float):
    return dataclasses.replace(
        plan, parameters=dataclasses.replace(plan.parameters, margin_threshold_mm=threshold_mm)
    )


@pytest.fixture(scope="module")
def case():
    return phantom.ellipsoid_case(
        semi_axes_mm=(60, 45, 40),
        tumours=(((22.0, -8.0, 6.0), 9.0),),
        spacing_mm=(1.5, 1.5, 1.5),
        resolution=128,
    )


@pytest.fixture(scope="module")
def plan(case):
    return plan_resection(case, mesh_resolution=(80, 80), placement="paper")  # a resection large enough to see


@pytest.fixture(scope="module")
def gl():
    if not render.opengl_available():
        pytest.skip("no OpenGL library for offscreen rendering here (EGL / OSMesa): render checks skipped")
    return render.opengl_backend()


@pytest.fixture(scope="module")
def rendered_report(plan, case, gl, tmp_path_factory):
    path = report.write_report(plan, case, tmp_path_factory.mktemp("report") / "report.html", size=(320, 240))
    return path.read_text(encoding="utf-8")


def test_report_tables_carry_the_summary_numbers(plan, case, tmp_path):
    path = report.write_report(plan, case, tmp_path / "out" / "report.html", render=False)
    assert path == tmp_path / "out" / "report.html" and path.is_file()
    assert [p.name for p in path.parent.iterdir()] == ["report.html"]  # atomic: no temporary left
    page = parse(path.read_text(encoding="utf-8"))
    summary = plan.summary()
    for key in ("resected_ml", "remnant_ml", "total_ml", "remnant_percent", "tumour_ml"):
        exact, shown = page.cells[f"volumes.{key}"]
        assert float(exact) == summary["volumes"][key]
        assert float(re.match(r"-?[\d.]+", shown).group()) == pytest.approx(
            summary["volumes"][key], abs=0.051
        )
    shown_volumes = {
        k: float(page.cells[f"volumes.{k}"][0]) for k in ("resected_ml", "remnant_ml", "total_ml")
    }
    assert shown_volumes["resected_ml"] + shown_volumes["remnant_ml"] == pytest.approx(
        shown_volumes["total_ml"]
    )
    for index, margin in enumerate(summary["margins"]):
        assert float(page.cells[f"margins.{index}.min_mm"][0]) == margin["min_mm"]
        exact, shown = page.cells[f"margins.{index}.fraction_below_threshold"]
        assert float(exact) == margin["fraction_below_threshold"]
        assert float(shown.rstrip(" %")) == pytest.approx(100 * margin["fraction_below_threshold"], abs=0.051)
    for stage, seconds in summary["timings_s"].items():
        assert float(page.cells[f"timings_s.{stage}"][0]) == seconds
    assert json.loads(page.scripts["plan-summary"]) == json.loads(json.dumps(summary))
    for name in case.vessels:
        contacts = [c for c in summary["vessel_contacts"] if c["vessel"] == name]
        assert float(page.cells[f"vessel_contacts.count.{name}"][0]) == len(contacts)
        if contacts:
            largest = float(page.cells[f"vessel_contacts.largest_calibre_mm.{name}"][0])
            assert largest == max(c["calibre_mm"] for c in contacts)
    for index, contact in enumerate(summary["vessel_contacts"]):
        assert float(page.cells[f"vessel_contacts.{index}.calibre_mm"][0]) == contact["calibre_mm"]
    text = " ".join(page.text)
    assert plan.case_name in text and "Vessel contacts" in text and "Plan parameters" in text
    for warning in plan.warnings:
        assert warning in text


def test_report_without_rendering_keeps_the_tables_and_says_why(plan, case, tmp_path):
    text = report.write_report(plan, case, tmp_path / "report.html", render=False).read_text(encoding="utf-8")
    page = parse(text)
    assert not [a for tag, a in page.attributes if tag == "img" and a.get("class") == "view"]
    assert "volumes.remnant_percent" in page.cells
    note = re.search(r'id="no-images">([^<]*)<', text)
    assert note and "turned off" in note.group(1)


def test_report_says_when_no_opengl_is_available(plan, case, tmp_path, monkeypatch):
    # The probe itself fails cleanly on a window class this VTK does not have (in a subprocess).
    assert render._probe("vtkNoSuchRenderWindow", timeout_s=60.0) is None
    monkeypatch.setitem(render._backend_cache, "backend", None)
    assert not report.opengl_available()
    with pytest.raises(LiverPlanError, match="OpenGL"):
        render.render_views(plan, case)
    text = report.write_report(plan, case, tmp_path / "report.html").read_text(encoding="utf-8")
    page = parse(text)
    assert not [a for tag, a in page.attributes if tag == "img" and a.get("class") == "view"]
    assert "no OpenGL library" in re.search(r'id="no-images">([^<]*)<', text).group(1)
    assert float(page.cells["volumes.total_ml"][0]) == plan.volumes["total_ml"]


def test_cut_through_tumour_is_flagged_in_red(plan, case, tmp_path):
    margin = plan.margins[0]
    cut = dataclasses.replace(plan, margins=(dataclasses.replace(margin, cuts_tumour=True, min_mm=-2.0),))
    text = report.report_html(cut, case, render=False)
    assert re.search(r'<tr class="cut">.*CUTS THROUGH THE TUMOUR', text)
    assert 'class="alert"' in text and "cuts through tumour 1" in text
    assert re.search(r'class="num bad" data-key="margins.0.min_mm"', text)


def test_remnant_bar_against_the_clinical_thresholds():
    for percent in (12.5, 25.0, 35.0, 64.0, 100.0, 0.0, -3.0, 130.0):
        svg = ElementTree.fromstring(report_tables.remnant_bar_svg(percent, width=520))
        rects = svg.findall("rect")
        bar = next(r for r in rects if r.get("class") == "remnant-bar")
        zones = [r for r in rects if r.get("class") is None]
        left = float(zones[0].get("x"))
        span = sum(float(z.get("width")) for z in zones)
        assert span == pytest.approx(500.0, abs=0.2)
        assert float(bar.get("width")) == pytest.approx(span * min(max(percent, 0), 100) / 100, abs=0.11)
        ticks = [float(line.get("x1")) for line in svg.findall("line") if line.get("stroke-dasharray")]
        assert ticks == pytest.approx(
            [left + span * t / 100 for t in report_tables.REMNANT_THRESHOLDS_PERCENT], abs=0.11
        )
        labels = [t.text for t in svg.findall("text")]
        assert {"20 %", "30 %", "40 %"} <= set(labels) and f"remnant {percent:.1f} %" in labels
        # The bar takes the colour of the zone it ends in: red-ish below 20 %, green from 40 %.
        red, green, _ = mcolors.to_rgb(bar.get("fill"))
        if percent < 20:
            assert red > green
        if percent >= 40:
            assert green > red


def test_margin_colour_function_steps_at_the_threshold_and_band():
    function, (low, high) = render.margin_colour_function(10.0, 5.0)
    assert low < 0 and high >= 15.0
    colours = render.margin_colours(10.0, 5.0)
    assert len({colours[band] for band in ("inside", "below", "band", "above")}) == 4
    expected = {
        -4.0: "inside",
        0.0: "below",
        9.99: "below",
        10.0: "band",
        14.99: "band",
        15.0: "above",
        40.0: "above",
    }
    for distance, band in expected.items():
        assert function.GetColor(distance) == pytest.approx(colours[band], abs=1e-6), distance
    # Each band's colour has the hue the render checks look for.
    for band in ("below", "band", "above"):
        assert hue_fraction(np.array([[colours[band]]]), band) == 1.0, band
    with pytest.raises(InputError):
        render.margin_colour_function(-1.0)


def test_render_views_rejects_bad_views_and_sizes(plan, case):
    with pytest.raises(InputError, match="unknown view"):
        render.render_views(plan, case, views=("frontal",))
    with pytest.raises(InputError, match="size"):
        render.render_views(plan, case, size=(0, 10))
    with pytest.raises(InputError, match="unknown view"):
        report.report_html(plan, case, views=("oblique",))


def test_rendered_report_is_self_contained(rendered_report):
    page = parse(rendered_report)
    assert not re.search(r"https?://", rendered_report) and "url(" not in rendered_report
    for tag, attributes in page.attributes:
        assert tag not in ("link", "iframe", "object", "embed")
        assert "href" not in attributes or attributes["href"].startswith("#")
        if "src" in attributes:
            assert tag == "img" and attributes["src"].startswith("data:image/png;base64,")
    images = {a["data-view"]: a["src"] for tag, a in page.attributes if tag == "img" and "data-view" in a}
    assert list(images) == ["anterior", "resection"]
    for source in images.values():
        pixels = decode_png(base64.b64decode(source.split(",", 1)[1]))
        assert pixels.shape == (240, 320, 3) and pixels.std() > 0.05


def test_renders_show_every_band_of_the_margin_map(plan, case, gl):
    values = distances(plan)
    # Thresholds at the surface's own distance terciles: each colour covers a third of it.
    first, second = np.percentile(values, [33.3, 66.7])
    shown = with_threshold(plan, float(first))
    images = render.render_views(
        shown, case, views=("resection", "left"), size=(320, 240), uncertainty_mm=float(second - first)
    )
    assert list(images) == ["resection", "left"]
    pixels = [decode_png(png) for png in images.values()]
    for view in pixels:
        assert view.shape == (240, 320, 3) and view.std() > 0.05
    facing = pixels[0]
    for band in ("below", "band", "above"):
        assert hue_fraction(facing, band) > 0.01, band
    # Threshold 0 and no band: a surface that stays clear of the tumour is all green.
    assert values.min() > 0
    green = render.render_views(
        with_threshold(plan, 0.0), case, views="resection", size=(320, 240), uncertainty_mm=0.0
    )
    green = decode_png(green["resection"])
    assert hue_fraction(green, "above") > 0.05
    assert hue_fraction(green, "below") < 1e-4 and hue_fraction(green, "band") < 1e-4


def highlighted_fraction(pixels: np.ndarray) -> float:
    """Fraction of pixels of the resected part's hue."""
    hsv = mcolors.rgb_to_hsv(pixels)
    resected_hue = mcolors.rgb_to_hsv(np.array(render._RESECTED_RGB))[0]
    return float(np.mean((np.abs(hsv[..., 0] - resected_hue) < 0.04) & (hsv[..., 1] > 0.15)))


def test_resected_part_is_highlighted(plan, case, gl):
    pixels = decode_png(render.render_views(plan, case, views=("anterior",), size=(320, 240))["anterior"])
    assert highlighted_fraction(pixels) > 0.005


def test_loaded_plan_renders_from_its_surface(plan, case, gl, tmp_path):
    plan.to_json(tmp_path / "plan.json")
    loaded = ResectionPlan.from_json(tmp_path / "plan.json")
    assert loaded.surface_mesh is None and loaded.volumetry is None
    path = report.write_report(
        loaded, case, tmp_path / "report.html", views=("resection", "anterior"), size=(240, 180)
    )
    text = path.read_text(encoding="utf-8")
    page = parse(text)
    assert float(page.cells["volumes.resected_ml"][0]) == plan.volumes["resected_ml"]
    sources = [a["src"] for tag, a in page.attributes if tag == "img" and "data-view" in a]
    assert len(sources) == 2
    pixels = [decode_png(base64.b64decode(source.split(",", 1)[1])) for source in sources]
    assert min(p.std() for p in pixels) > 0.05
    # No masks in a loaded plan: the resected side is found from the surface and the tumours.
    assert highlighted_fraction(pixels[1]) > 0.005
    # Meshed again and mapped again: the margin map is there, with the plan's own colours.
    for band in ("below", "band", "above"):
        share = np.mean(banded(distances(plan), plan.parameters.margin_threshold_mm) == band)
        if share > 0.1:
            assert hue_fraction(pixels[0], band) > 0.01, band


def test_resected_side_from_masks_and_from_the_surface_agree(plan, case):
    from liverplan.kernels.geometry import centre_of_mass, points_of

    points = points_of(case.liver)
    from_masks = render._resected_side(plan, case, points, plan.surface_mesh) > 0
    without_masks = dataclasses.replace(plan, volumetry=None)
    from_surface = render._resected_side(without_masks, case, points, plan.surface_mesh) > 0
    assert 0.05 < from_masks.mean() < 0.95
    assert np.mean(from_masks == from_surface) > 0.97
    # The tumour's side is the resected side.
    centre = centre_of_mass(case.tumours[0])[None]
    assert render._resected_side(plan, case, centre, plan.surface_mesh)[0] > 0
    assert render._resected_side(without_masks, case, centre, plan.surface_mesh)[0] > 0


def test_report_of_an_edited_plan_says_it_needs_evaluating(plan):
    control = plan.surface.control_points
    edited = plan.with_control_point(0, 0, control[0, 0] + 1.0)
    page = parse(report.report_html(edited, None))
    text = " ".join(page.text)
    assert "has not been evaluated" in text and "without the case" in text
    assert not [key for key in page.cells if key.startswith(("volumes.", "margins."))]


def planar_plan(case, offset_mm: float):
    """A plan whose surface is the plane ``offset_mm`` beyond the tumour, towards the nearest
    liver surface, clipped to the liver; no volumetry (as for a plan loaded from a file)."""
    from liverplan import margins, surface
    from liverplan.kernels.geometry import centre_of_mass, points_of
    from liverplan.planning.pipeline import PlanParameters

    tumour = points_of(case.tumours[0])
    centre = centre_of_mass(case.tumours[0])
    liver = points_of(case.liver)
    normal = liver[np.argmin(np.linalg.norm(liver - centre, axis=1))] - centre
    normal /= np.linalg.norm(normal)
    origin = centre + (np.max((tumour - centre) @ normal) + offset_mm) * normal
    u = np.cross(normal, [0.0, 0.0, 1.0] if abs(normal[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    extent = np.linspace(-250.0, 250.0, 6)
    grid = origin + extent[:, None, None] * u + extent[None, :, None] * v
    mesh = margins.clip_inside(surface.fit_bezier(grid).mesh(resolution=(150, 150)), case.liver)
    return ResectionPlan(
        case_name=case.name,
        parameters=PlanParameters(),
        contour_points=np.zeros((0, 3)),
        efa={},
        surface=None,
        surface_mesh=margins.margin_map(mesh, case.tumours),
    )


def test_renders_of_the_real_case_show_its_margin_map(case_a, gl, tmp_path):
    plan = planar_plan(case_a, offset_mm=12.0)
    values = distances(plan)
    assert values.min() == pytest.approx(12.0, abs=1.0)
    images = render.render_views(plan, case_a, views=("resection", "anterior"), size=(320, 240))
    facing, anterior = (decode_png(png) for png in images.values())
    assert facing.std() > 0.05 and anterior.std() > 0.05
    threshold = plan.parameters.margin_threshold_mm
    for band in ("band", "above"):
        if np.mean(banded(values, threshold) == band) > 0.05:
            assert hue_fraction(facing, band) > 0.005, band
    # Nothing of the surface is closer than 10 mm: no red anywhere.
    assert hue_fraction(facing, "below") < 1e-4 and hue_fraction(anterior, "below") < 1e-4
    assert highlighted_fraction(anterior) > 0.005
    text = report.write_report(plan, case_a, tmp_path / "report.html", size=(320, 240)).read_text(
        encoding="utf-8"
    )
    assert len([a for tag, a in parse(text).attributes if tag == "img" and "data-view" in a]) == 2
    assert "portal" in text and "hepatic" in text
