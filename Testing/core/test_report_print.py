"""The report's resection sections, the OpenGL probe's cache and the printed page (headless
Chromium, when installed)."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from liverplan import (
    InputError,
    opengl,
    phantom,
    plan_resection,
    render,
    report,
    report_geometry,
    report_tables,
)
from liverplan.kernels.geometry import points_of

from .test_report import parse


@pytest.fixture(scope="module")
def case():
    return phantom.ellipsoid_case(
        semi_axes_mm=(60, 45, 40), tumours=(((22.0, -8.0, 6.0), 9.0),), spacing_mm=(1.5, 1.5, 1.5), resolution=128
    )


@pytest.fixture(scope="module")
def plan(case):
    return plan_resection(case, mesh_resolution=(80, 80))


@pytest.fixture(scope="module")
def page_text(plan, case):
    return report.report_html(plan, case, render=False)


def test_resection_section_gives_reference_points_radius_and_fit_error(plan, page_text):
    page = parse(page_text)
    assert json.loads(page.cells["geometry.p_internal"][0]) == pytest.approx(list(plan.p_internal))
    assert json.loads(page.cells["geometry.p_external"][0]) == pytest.approx(list(plan.p_external))
    radius = float(page.cells["geometry.radius_mm"][0])
    assert radius == pytest.approx(np.linalg.norm(plan.p_internal - plan.p_external))
    # Refilled and refitted, the grid gives back the plan's own fit statistics.
    largest, mean = float(page.cells["fit.max_mm"][0]), float(page.cells["fit.mean_mm"][0])
    assert largest == pytest.approx(plan.surface.fit_max_mm, rel=1e-9)
    assert 0.0 < mean <= plan.surface.fit_rms_mm <= largest
    assert '<section class="resection"' in page_text and 'class="resectogram"' in page_text


def test_margin_loss_warning_follows_the_sphere_design(plan, case, page_text):
    designed = float(np.linalg.norm(plan.p_internal - plan.p_external)) - max(
        float(np.linalg.norm(points_of(t) - plan.p_external, axis=1).max()) for t in case.tumours
    )
    kept = min(m.min_mm for m in plan.margins)
    assert ('id="margin-loss"' in page_text) == (kept < designed - report_geometry.MARGIN_LOSS_TOLERANCE_MM)
    # A sphere designed for far more than the surface keeps always warns.
    deeper = plan.p_external + 1.5 * (plan.p_internal - plan.p_external)
    claimed = dataclasses.replace(plan, p_internal=deeper)
    text = report.report_html(claimed, case, render=False)
    assert 'id="margin-loss"' in text and f"keeps {kept:.2f} mm" in text


def test_edited_surface_has_no_fit_error(plan, case):
    corner = np.asarray(plan.surface.control_points[1, 1]) + [0.0, 0.0, 0.5]
    edited = plan.with_control_point(1, 1, corner).reevaluate(case)
    text = report.report_html(edited, case, render=False)
    assert "edited after the fit" in text and "fit.mean_mm" not in text


def test_trade_off_table_appears_only_when_the_plan_carries_one(plan):
    # The table is there exactly when the plan carries a proposal, with its numbers.
    text = report.report_html(plan, None, render=False)
    assert (plan.proposal is not None) == ('class="trade-off"' in text)
    if plan.proposal is not None:
        first = plan.proposal.trade_off[0]["predicted_resected_ml"]
        assert float(parse(text).cells["resections.0.proposal.trade_off.0.predicted_resected_ml"][0]) == first
    assert report_tables._trade_off_table(None, 0) == ""
    proposal = {"target_margin_mm": 8.0, "margin_mm": 8.4, "resected_ml": 44.0, "trade_off": [
        {"margin_mm": 1.0, "predicted_resected_ml": 20.5, "radius_mm": 20.0},
        {"margin_mm": 5.0, "predicted_resected_ml": 31.0, "radius_mm": 24.0},
        {"margin_mm": 10.0, "predicted_resected_ml": 41.0, "radius_mm": 29.0},
    ]}
    page = parse(report_tables._trade_off_table(proposal, 0))
    assert float(page.cells["resections.0.proposal.trade_off.2.predicted_resected_ml"][0]) == 41.0
    assert "8 mm (target)" in " ".join(page.text)  # a target not among 1, 5, 10 mm gets its own row


# ---- the OpenGL probe's cache ----


@pytest.fixture
def fresh_probe(monkeypatch, tmp_path):
    monkeypatch.setenv("LIVERPLAN_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("LIVERPLAN_OPENGL", raising=False)
    monkeypatch.delenv("LIVERPLAN_OPENGL_CACHE", raising=False)
    monkeypatch.setattr(opengl, "_backend_cache", {})
    return tmp_path / "opengl-probe.json"


def test_override_decides_without_probing(fresh_probe, monkeypatch):
    monkeypatch.setenv("LIVERPLAN_OPENGL", "none")
    assert render.opengl_backend() is None and not fresh_probe.exists()
    monkeypatch.setenv("LIVERPLAN_OPENGL", "vtkOSOpenGLRenderWindow")
    assert render.opengl_backend() == "vtkOSOpenGLRenderWindow"
    monkeypatch.setenv("LIVERPLAN_OPENGL", "Direct3D")
    with pytest.raises(InputError, match="LIVERPLAN_OPENGL"):
        render.opengl_backend()


def test_disk_cache_is_used_and_renewed_when_its_libraries_change(fresh_probe, monkeypatch):
    key = render._cache_key()
    # An entry this machine's probe would not give: read back from disk, not probed.
    fresh_probe.write_text(json.dumps({key: {"backend": "vtkSomeOtherRenderWindow", "libraries": {}}}))
    assert render.opengl_backend() == "vtkSomeOtherRenderWindow"
    # A library file that changed since: the entry is stale, the probe runs again.
    monkeypatch.setattr(opengl, "_backend_cache", {})
    stale = {str(fresh_probe): [1, 0.0]}
    fresh_probe.write_text(json.dumps({key: {"backend": "vtkSomeOtherRenderWindow", "libraries": stale}}))
    probed = render.opengl_backend()
    assert probed != "vtkSomeOtherRenderWindow"
    stored = json.loads(fresh_probe.read_text()).get(key)
    if probed is None:
        assert stored["backend"] == "vtkSomeOtherRenderWindow"  # a failed probe is not kept
    else:
        assert stored["backend"] == probed and all(p.startswith("/") for p in stored["libraries"])
        # Next process: the disk answers.
        monkeypatch.setattr(opengl, "_backend_cache", {})
        assert render.opengl_backend() == probed


def test_cache_can_be_turned_off(fresh_probe, monkeypatch):
    monkeypatch.setenv("LIVERPLAN_OPENGL_CACHE", "off")
    render.opengl_backend()
    assert not fresh_probe.exists()


# ---- the printed report, in headless Chromium ----

CHECK_SCRIPT = """<script>
window.addEventListener("load", () => {
  const images = Array.from(document.images);
  const broken = images.filter((img) => !img.complete || img.naturalWidth === 0).length;
  const out = document.createElement("pre");
  out.id = "image-check";
  out.textContent = `images=${images.length} broken=${broken} resectograms=${
    document.querySelectorAll("img.resectogram").length} views=${document.querySelectorAll("img.view").length}`;
  document.body.appendChild(out);
});
</script>"""


@pytest.fixture(scope="module")
def chromium():
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found is None:
        pytest.skip("headless Chromium is not installed (Debian: apt-get install chromium): print check skipped")
    return found


def run_chromium(chromium, *arguments, timeout=180):
    command = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", *arguments]
    return subprocess.run(command, capture_output=True, text=True, encoding="utf-8", timeout=timeout, check=False)


def test_printed_report_has_the_resectogram_the_renders_and_no_broken_image(plan, case, chromium, tmp_path):
    if not render.opengl_available():
        pytest.skip("no OpenGL library for offscreen rendering: the report has no renders to check")
    path = report.write_report(plan, case, tmp_path / "report.html", size=(480, 360))
    checked = tmp_path / "checked.html"
    checked.write_text(path.read_text(encoding="utf-8").replace("</body>", CHECK_SCRIPT + "</body>"), encoding="utf-8")
    result = run_chromium(chromium, "--virtual-time-budget=10000", "--dump-dom", checked.as_uri())
    found = re.search(r"images=(\d+) broken=(\d+) resectograms=(\d+) views=(\d+)", result.stdout)
    assert found, result.stderr[-2000:]
    images, broken, resectograms, views = map(int, found.groups())
    assert broken == 0 and resectograms == 1 and views == 2 and images == 3
    pdf = tmp_path / "report.pdf"
    run_chromium(chromium, "--no-pdf-header-footer", f"--print-to-pdf={pdf}", path.as_uri())
    assert pdf.is_file() and pdf.read_bytes().startswith(b"%PDF")
    if shutil.which("pdfinfo"):
        info = subprocess.run(["pdfinfo", str(pdf)], capture_output=True, text=True, encoding="utf-8", check=True).stdout
        assert "(A4)" in info and int(re.search(r"Pages:\s+(\d+)", info).group(1)) >= 2
    if shutil.which("pdfimages"):
        listed = subprocess.run(["pdfimages", "-list", str(pdf)], capture_output=True, text=True, encoding="utf-8", check=True).stdout
        sizes = [tuple(map(int, line.split()[3:5])) for line in listed.splitlines()[2:] if line.split()[2] == "image"]
        # Every picture is in the PDF whole, at its own pixel size (none dropped or cut).
        assert (480, 360) in sizes and sizes.count((480, 360)) == 2 and len(sizes) >= 3


def test_clip_to_inside_cuts_on_the_closed_surface():
    from liverplan.kernels.distance import ClosedSurface, exact_signed, triangle_areas
    from liverplan.kernels.geometry import polydata_from_arrays, triangles_of

    ball = phantom.sphere_mesh((0.0, 0.0, 0.0), 30.0, resolution=128)
    # A coarse plane (10 mm cells) at z = 12: a linear clip would cut chords of the circle.
    t = np.linspace(-50.0, 50.0, 11)
    x, y = np.meshgrid(t, t, indexing="ij")
    grid = np.stack([x.ravel(), y.ravel(), np.full(x.size, 12.0)], axis=1)
    index = np.arange(121).reshape(11, 11)
    a, b, c, d = index[:-1, :-1].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    plane = polydata_from_arrays(grid, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]))
    part = render.clip_to_inside(plane, ball)
    points = points_of(part)
    assert exact_signed(ClosedSurface(ball, "ball").distance, points).max() <= 1e-4
    on_circle = np.abs(np.hypot(points[:, 0], points[:, 1]) - np.sqrt(30.0**2 - 12.0**2)) < 0.05
    assert on_circle.sum() >= 30  # the cut points sit on the analytic circle
    area = triangle_areas(points, triangles_of(part))[0].sum()
    assert 0.9 * np.pi * (30.0**2 - 12.0**2) < area < np.pi * (30.0**2 - 12.0**2)
