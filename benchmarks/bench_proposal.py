"""Automatic proposals (METHOD.md 8): the surrogate search and the whole proposal.

On liver-case-a (one 96.7 ml tumour) at 1 mm voxels, with the baselines measured in the
same run: the case's labelmap (shared with the plan) and one plan_resection of the
hand-placed sphere of benchmarks/bench_plan.py. Targets (issue 13): the surrogate search
at most 0.5 s, the proposal at most 3 s per tumour including the full pipeline on the
final candidates.
"""

from __future__ import annotations

from bench_plan import _case_dir, case_a_reference_points

from liverplan import layouts, phantom, plan_resection, proposal, sphere_search


def stages():
    result = []
    demo = phantom.ellipsoid_case((90, 70, 60), tumours=(((20.0, -10.0, 45.0), 6.0),), vessels=False)
    result.append(("proposal surrogate search, phantom (6 mm tumour at 15 mm)",
                   lambda: proposal.propose_resections(demo, evaluate=False)))
    result.append(("proposal with full pipeline, phantom", lambda: proposal.propose_resections(demo)))
    case_dir = _case_dir()
    if case_dir is not None:
        case = layouts.read_case(case_dir)
        label = case.labelmap()
        field = sphere_search.LiverField(case, label)
        p_internal, p_external = case_a_reference_points(case)
        result += [
            ("baseline: labelmap of liver-case-a (1 mm)", case.labelmap),
            ("baseline: plan_resection liver-case-a, hand-placed sphere",
             lambda: plan_resection(case, p_internal=p_internal, p_external=p_external, power=0.99)),
            ("proposal surrogate blocks liver-case-a", lambda: sphere_search.LiverField(case, label).blocks(80.0)),
            ("proposal surrogate search liver-case-a (given the labelmap)",
             lambda: sphere_search.group_search(case, field, (0,), 10.0)),
            ("proposal surrogate, whole (labelmap, search, trade-off) liver-case-a",
             lambda: proposal.propose_resections(case, evaluate=False)),
            ("proposal with full pipeline liver-case-a (one tumour)", lambda: proposal.propose_resections(case)),
        ]
    return result


if __name__ == "__main__":
    for name, function in stages():
        print(name)
        function()
