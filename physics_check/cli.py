"""``physics-check SCENE.glb [--floor-y Y] --out report.json [--picture check.png]``.

Reads a scene GLB (node ``body``, nodes ``object:<name>``, floor from ``--floor-y`` or a node
named ``floor``; glTF frame, metres, +y up), checks it and writes the report as JSON. Exit code
0 when the check ran (whatever the verdict, unless ``--strict``), 1 with ``--strict`` for an
implausible scene, 2 for bad input or a failed check.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from pathlib import Path

from physics_check.check import check_scene
from physics_check.config import CheckConfig
from physics_check.errors import PhysicsCheckError
from physics_check.io import load_glb


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="physics-check", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scene", type=Path, help="scene GLB")
    parser.add_argument("--floor-y", "--floor", dest="floor_y", type=float, default=None,
                        help="floor height y (m); default: the node named 'floor'")
    parser.add_argument("--out", type=Path, required=True, help="report JSON to write")
    parser.add_argument("--picture", type=Path, default=None, help="PNG drawing to write")
    parser.add_argument("--max-penetration-mm", type=float, default=None)
    parser.add_argument("--contact-tolerance-mm", type=float, default=None)
    parser.add_argument("--object-decomposition", choices=["coacd", "hull", "shell_hulls"], default=None)
    parser.add_argument("--body-decomposition", choices=["auto", "part_hulls", "coacd", "hull"],
                        default=None)
    parser.add_argument("--no-sim", action="store_true", help="skip the stability simulations")
    parser.add_argument("--cache-dir", default=None, help="coacd cache directory")
    parser.add_argument("--strict", action="store_true", help="exit 1 if not plausible")
    parser.add_argument("-v", "--verbose", action="store_true")
    return parser


def config_from_args(args: argparse.Namespace) -> CheckConfig:
    """The default :class:`CheckConfig` with the options given on the command line."""
    changes = {k: v for k, v in {
        "max_penetration_mm": args.max_penetration_mm,
        "contact_tolerance_mm": args.contact_tolerance_mm,
        "object_decomposition": args.object_decomposition,
        "body_decomposition": args.body_decomposition,
        "cache_dir": args.cache_dir,
    }.items() if v is not None}
    if args.no_sim:
        changes["simulate"] = False
    return dataclasses.replace(CheckConfig(), **changes)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        report = check_scene(load_glb(args.scene, args.floor_y), config_from_args(args),
                             picture_path=args.picture)
    except PhysicsCheckError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(report.model_dump_json(indent=2))
    verdict = "plausible" if report.plausible else "NOT plausible"
    print(f"{verdict}: max penetration {report.max_penetration_mm:.1f} mm, body supported "
          f"{report.body_supported}, objects stable {report.objects_stable} "
          f"({report.timings_s['total']:.2f} s) -> {args.out}")
    for reason in report.reasons:
        print(f"  - {reason}")
    return 1 if args.strict and not report.plausible else 0


if __name__ == "__main__":
    sys.exit(main())
