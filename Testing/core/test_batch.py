"""Batch planning of a cohort: parallel, resumable, failures reported without stopping."""

from __future__ import annotations

import csv
import json

import pytest

from liverplan import io, phantom
from liverplan.cohort.batch import BRANCHES_FILE, PARAMETER_FILE, run_batch


def write_phantom_case(folder, **kwargs):
    case = phantom.ellipsoid_case(resolution=96, vessels=False, **kwargs)
    folder.mkdir(parents=True)
    io.write_mesh(case.liver, folder / "liver.vtk")
    io.write_mesh(case.tumours[0], folder / "tumour.vtk")
    return case


@pytest.fixture()
def cohort(tmp_path):
    cases = tmp_path / "cohort"
    write_phantom_case(cases / "p1", semi_axes_mm=(50, 40, 35), tumours=(((18, -5, 4), 8.0),))
    write_phantom_case(cases / "p2", semi_axes_mm=(55, 42, 38), tumours=(((-20, 6, -3), 7.0),))
    (cases / "p2" / PARAMETER_FILE).write_text(json.dumps({"surface": "bspline", "n_control": [5, 5]}))
    (cases / "broken").mkdir()
    (cases / "broken" / "liver.vtk").write_text("not a mesh at all")
    return cases


@pytest.mark.slow
def test_batch_finishes_the_good_cases_and_names_the_broken_one(cohort, tmp_path):
    out = tmp_path / "out"
    summary = run_batch(cohort, out, workers=2, spacing_mm=2.0)
    assert summary["cases"] == {"broken": "failed", "p1": "done", "p2": "done"}
    assert summary["failed"] == 1 and summary["failures"][0]["case"] == "broken"
    assert "liver.vtk" in summary["failures"][0]["error"]
    assert json.loads((out / "p2" / "plan.json").read_text(encoding="utf-8"))["resections"][0]["parameters"]["surface"] == "bspline"
    with open(out / "measurements.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert {row["case"] for row in rows} == {"p1", "p2"} and {row["method"] for row in rows} == {"PSR"}
    # A second run skips the finished cases and retries the broken one.
    again = run_batch(cohort, out, workers=1, spacing_mm=2.0)
    assert again["skipped"] == 2 and again["done"] == 0
    with open(out / "measurements.csv", newline="") as handle:
        assert len(list(csv.DictReader(handle))) == len(rows)


@pytest.mark.slow
def test_batch_on_a_dask_local_cluster_with_anatomical_plans(tmp_path):
    distributed = pytest.importorskip("distributed")
    cases = tmp_path / "cohort"
    case = phantom.territory_case(semi_axes_mm=(50, 40, 35), tumours=(((18.0, 0.0, 12.0), 7.0),), spacing_mm=2.0)
    folder = cases / "t1"
    folder.mkdir(parents=True)
    io.write_mesh(case.liver, folder / "liver.vtk")
    io.write_mesh(case.tumours[0], folder / "tumour.vtk")
    branches = {name: points.tolist() for name, points in case.truth["branches_mm"].items()}
    (folder / BRANCHES_FILE).write_text(json.dumps(branches))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        summary = run_batch(cases, tmp_path / "out", scheduler=cluster.scheduler_address, spacing_mm=2.0)
    assert summary["cases"] == {"t1": "done"}, summary["failures"]
    with open(tmp_path / "out" / "measurements.csv", newline="") as handle:
        methods = {row["method"] for row in csv.DictReader(handle)}
    assert methods == {"PSR", "AR"}
