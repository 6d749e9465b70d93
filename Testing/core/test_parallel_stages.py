"""Volumetry in a worker thread beside the distance stages: the same numbers, the same
progress order from the calling thread, the worker's errors as they are, no thread left."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from liverplan import phantom, plan_resection
from liverplan.errors import ResectionLeakError
from liverplan.planning import pipeline

from .test_distance import _numbers as distance_numbers


@pytest.fixture(scope="module")
def case():
    return phantom.ellipsoid_case(tumours=(((50.0, -15.0, 10.0), 12.0),))


@pytest.fixture(scope="module")
def edited(case):
    plan = plan_resection(case, placement="paper")
    normal = plan.surface.normals(np.array([0.5]), np.array([0.5]))[0]
    return plan.with_control_point(1, 1, plan.surface.control_points[1, 1] + 4.0 * normal)


def _numbers(plan):
    """Every number of an evaluation (test_distance's) and its warnings."""
    return distance_numbers(plan), tuple(plan.evaluation_warnings)


def _evaluate(edited, case, monkeypatch, parallel: bool):
    monkeypatch.setattr(pipeline, "PARALLEL_STAGES", parallel)
    calls = []
    caller = threading.get_ident()

    def progress(fraction, message):
        calls.append((fraction, message, threading.get_ident() == caller))

    before = set(threading.enumerate())
    result = edited.reevaluate(case, progress=progress)
    assert set(threading.enumerate()) <= before  # no thread outlives the evaluation
    return result, calls


def test_parallel_and_serial_evaluations_are_identical(edited, case, monkeypatch):
    serial, serial_calls = _evaluate(edited, case, monkeypatch, parallel=False)
    parallel, parallel_calls = _evaluate(edited, case, monkeypatch, parallel=True)
    assert _numbers(parallel) == _numbers(serial)
    assert list(parallel.timings) == list(serial.timings)
    assert all(t > 0 for t in parallel.timings.values() if t is not None)
    # The same progress reports in the same order, all from the calling thread.
    assert [c[:2] for c in parallel_calls] == [c[:2] for c in serial_calls]
    assert all(on_caller for _, _, on_caller in parallel_calls)
    fractions = [f for f, _, _ in parallel_calls]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0


def test_an_error_of_the_worker_is_raised_as_it_is(edited, case, monkeypatch):
    from liverplan.stages import volumetry

    raised = ResectionLeakError("the growth reached both sides of the surface")

    def leaking(*args, **kwargs):
        raise raised

    monkeypatch.setattr(volumetry, "resection_volumes", leaking)
    before = set(threading.enumerate())
    with pytest.raises(ResectionLeakError) as caught:
        edited.reevaluate(case)
    assert caught.value is raised
    assert set(threading.enumerate()) <= before


def test_the_worker_is_joined_when_a_distance_stage_fails(edited, case, monkeypatch):
    from liverplan.stages import margins

    finished = threading.Event()
    from liverplan.stages import volumetry

    real = volumetry.resection_volumes

    def slow_volumetry(*args, **kwargs):
        result = real(*args, **kwargs)
        finished.set()
        return result

    def failing(*args, **kwargs):
        raise RuntimeError("distance stage failed")

    monkeypatch.setattr(volumetry, "resection_volumes", slow_volumetry)
    monkeypatch.setattr(margins, "safety_margins", failing)
    with pytest.raises(RuntimeError, match="distance stage failed"):
        edited.reevaluate(case)
    assert finished.is_set()  # volumetry ran to its end before the error came out


@pytest.mark.parametrize("parallel", [True, False])
def test_the_error_of_the_first_stage_in_serial_order_comes_out(edited, case, monkeypatch, parallel):
    """Stages as a serial run orders them (volumetry, clip, margins, margin map, vessel
    contacts): with the map and the contacts both failing, the map's error comes out."""
    from liverplan.stages import margins

    class MapError(Exception):
        pass

    def map_fails(*args, **kwargs):
        raise MapError("margin map")

    def contacts_fail(*args, **kwargs):
        raise RuntimeError("vessel contacts")

    monkeypatch.setattr(pipeline, "PARALLEL_STAGES", parallel)
    monkeypatch.setattr(margins, "margin_map", map_fails)
    monkeypatch.setattr(margins, "vessel_contacts", contacts_fail)
    with pytest.raises(MapError):
        edited.reevaluate(case)
    class MarginsError(Exception):
        pass

    def margins_fail(*args, **kwargs):
        raise MarginsError("margins")

    monkeypatch.setattr(margins, "safety_margins", margins_fail)
    with pytest.raises(MarginsError):  # the margins come before the map
        edited.reevaluate(case)
