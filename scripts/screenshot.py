"""Render the extension's screenshot (Resources/Screenshot1.png) from a real plan.

Plans a case with liverplan (sphere method from two reference points, LPS mm) and renders
it with :func:`liverplan.outputs.render.render_views`: the resection surface clipped to the liver,
coloured by its margin, with the liver, tumours and vessels. Usage::

    LIVERPLAN_DATA=/work/shared/data python scripts/screenshot.py \\
        "$LIVERPLAN_DATA/liver-case-a" --pi=-73.7895,-220.1495,-270.1202 \\
        --pe=26.6927,-220.1495,-270.1202 --out Resources/Screenshot1.png

Without ``--pi``/``--pe`` the points are placed automatically (anterior view).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import liverplan as lp
from liverplan.outputs.render import VIEWS, render_views

log = logging.getLogger("screenshot")


def _vector(text: str) -> tuple[float, float, float]:
    values = [float(v) for v in text.split(",")]
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z, got {text!r}")
    return tuple(values)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("case", type=Path, help="case folder (liverplan read_case)")
    parser.add_argument("--pi", type=_vector, help="internal reference point X,Y,Z (mm, LPS)")
    parser.add_argument("--pe", type=_vector, help="external reference point X,Y,Z (mm, LPS)")
    parser.add_argument("--out", type=Path, required=True, help="PNG file to write")
    parser.add_argument("--view", default="anterior", choices=sorted(VIEWS))
    parser.add_argument("--size", type=int, nargs=2, default=(800, 600), metavar=("WIDTH", "HEIGHT"))
    parser.add_argument("--mesh-resolution", type=int, default=200, help="surface samples per direction")
    args = parser.parse_args(argv)
    if (args.pi is None) != (args.pe is None):
        parser.error("give both --pi and --pe, or neither")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    case = lp.read_case(args.case)
    points = {} if args.pi is None else {"p_internal": args.pi, "p_external": args.pe}
    plan = lp.plan_resection(case, mesh_resolution=(args.mesh_resolution,) * 2, **points).check_valid()
    png = render_views(plan, case, views=(args.view,), size=tuple(args.size))[args.view]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_bytes(png)
    volumes = plan.volumes
    log.info(
        "%s: resected %.1f ml, remnant %.1f %%, margin %.1f mm; %d bytes",
        args.out, volumes["resected_ml"], volumes["remnant_percent"], min(m.min_mm for m in plan.margins), len(png),
    )  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
