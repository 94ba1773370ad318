"""The ``holoscene`` command line: ``warmup``, ``detect``, ``fit-body``, ``reconstruct``, ``serve``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from holoscene.console import ProgressBar, configure_logging


def _cmd_warmup(args: argparse.Namespace) -> int:
    from holoscene.warmup import ANNY, missing_grids, warm_caches

    missing = len(missing_grids()[0])
    built = iter(range(1, missing + 1))

    def show(done) -> None:
        what = "Anny body model" if done.name == ANNY else f"template grid {next(built)}/{missing} {done.name}"
        print(f"  {what} ready ({done.seconds:.1f} s)", flush=True)

    result = warm_caches(on_done=show)
    how = f"{result.grids_built} built in {result.processes} processes" if result.grids_built else "all cached"
    print(f"Anny body model and {result.grids} template distance grids ready ({how}, {result.seconds:.1f} s)")
    from holoscene.pipeline import warm_physics_check

    count, seconds = warm_physics_check()
    print(f"{count} template convex decompositions for the physics check ready ({seconds:.1f} s)")
    return 0


def _cmd_detect(args: argparse.Namespace) -> int:
    import json

    from holoscene.detect import detections_from_image

    doc = detections_from_image(Path(args.image))  # the file itself: its EXIF may give the focal length
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc))
    print(detect_summary(doc) + f" -> {out}")
    return 0


def detect_summary(doc: dict) -> str:
    """One line of what ``holoscene detect`` found and where each estimate came from."""
    import math

    people = ", ".join(f"{'+'.join(p['sources'])} {p['score']:.2f}" for p in doc["people"])
    objects = ", ".join(f"{o['category']} ({o.get('source', 'given')} {o['score']:.2f})" for o in doc["objects"])
    tilt = doc.get("camera_tilt")
    camera = (f"camera pitch {math.degrees(tilt['pitch']):.1f} deg, roll {math.degrees(tilt['roll']):.1f} deg "
              f"from the {tilt.get('source', 'given')}" if tilt else "camera tilt: none seen (the fit estimates it)")
    if doc.get("camera"):
        camera += f", focal {doc['camera']['fx']:.0f} px from the {doc['camera'].get('source', 'given')}"
    return (f"{len(doc['people'])} person(s) ({people or '-'}); {len(doc['objects'])} object(s) ({objects or '-'}); "
            f"{camera}")


_SMPLX_HELP = ("an SMPL-X .npz model file of your own (licence: smpl-x.is.tue.mpg.de; "
               "pip install -e '.[smplx]') instead of the default Anny body")


def _body_model(args: argparse.Namespace):
    """The body model the command asked for: SMPL-X from ``--smplx-model FILE`` (the user's own
    licensed file), else the default Anny body."""
    if args.smplx_model:
        from holoscene.body.smplx_model import SmplxBody

        return SmplxBody(args.smplx_model)
    from holoscene.body.anny_model import get_anny_body

    return get_anny_body()


def _cmd_fit_body(args: argparse.Namespace) -> int:
    from holoscene.export import body_result_to_dict, write_body_meshes, write_json_atomic
    from holoscene.fit_body import BodyFitConfig, PersonFit, fit_people
    from holoscene.io import load_detections

    detections = load_detections(args.detections)
    model = _body_model(args)
    result = fit_people(detections, model, BodyFitConfig(), ProgressBar())
    out = Path(args.out)
    data = body_result_to_dict(result, model.name)
    data["camera"] = detections.intrinsics.to_dict()
    write_json_atomic(out / "result.json", data)
    meshes = write_body_meshes(result, out, args.mesh_format)
    for person in result.people:
        if isinstance(person, PersonFit):
            err = float(np.nanmean(person.keypoint_error_px))
            print(f"person {person.index}: {person.mode}{' (turned)' if person.flipped else ''}, "
                  f"mean 2D error {err:.1f} px, {sum(person.stage_seconds.values()):.1f} s")
        else:
            print(f"person {person.index}: skipped ({person.reason})")
    print(f"wrote {out / 'result.json'} and {', '.join(str(m) for m in meshes)}")
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    """The HTTP service (``service`` package) under uvicorn; settings from HOLOSCENE_* variables,
    ``--host``/``--port``/``--workers`` override them."""
    import uvicorn

    from service.app import create_app
    from service.jobs import DataDirInUse, lock_data_dir
    from service.settings import get_settings

    given = {"host": args.host, "port": args.port, "workers": args.workers}
    settings = get_settings().model_copy(update={k: v for k, v in given.items() if v is not None})
    try:  # before uvicorn: its failed start-up would print the lifespan's traceback
        lock = lock_data_dir(settings.data_dir)
    except DataDirInUse as exc:
        print(f"DataDirInUse: {exc}", file=sys.stderr)
        return 1
    uvicorn.run(create_app(settings, data_dir_lock=lock), host=settings.host, port=settings.port)
    return 0


def _cmd_reconstruct(args: argparse.Namespace) -> int:
    import json

    from holoscene.errors import InputError
    from holoscene.pipeline import JobRequest, load_json_file, run_job, validate_request

    if not args.detections and not args.image:
        raise InputError("detections", "give --detections, --image, or both")
    detections = load_json_file(args.detections, "detections") if args.detections else None
    image = None
    if args.image:
        try:
            image = Path(args.image).read_bytes()
        except OSError as exc:
            raise InputError("image", f"cannot read {args.image}: {exc.strerror}") from None
    options = {"check": not args.no_check, "stage2": not args.stage1_only,
               "camera_from_lines": not args.no_lines_camera}
    if args.camera_tilt is not None:
        if len(args.camera_tilt) not in (2, 3):
            raise InputError("--camera-tilt", f"expected PITCH ROLL [SIGMA] (radians), got {len(args.camera_tilt)} "
                                              "number(s)")
        pitch, roll, *sigma = args.camera_tilt
        options["camera_tilt"] = {"pitch": pitch, "roll": roll, **({"sigma": sigma[0]} if sigma else {})}
    req = JobRequest(detections=detections, image=image, options=options)
    validate_request(req)
    summary = run_job(req, Path(args.out), ProgressBar(), mesh_library=args.mesh_library,
                      body_model=_body_model(args) if args.smplx_model else None)
    out = Path(args.out)
    result = json.loads((out / "result.json").read_text())
    cam = result.get("camera", {})
    print(f"{summary['objects']} object(s), {summary['people']} body(ies); camera pitch "
          f"{np.degrees(cam.get('pitch', 0.0)):.1f} deg, roll {np.degrees(cam.get('roll', 0.0)):.1f} deg")
    for index, reason in summary["skipped_people"]:
        print(f"person {index}: skipped ({reason})")
    if args.no_check:
        print("physics check skipped (--no-check)")
    elif summary["plausible"] is None:
        print(f"physics check failed: {(out / 'report_error.txt').read_text().strip()}")
    else:
        print(check_summary(json.loads((out / "report.json").read_text())))
    print(f"wrote {', '.join(summary['files'])} in {out}")
    return 0


def check_summary(report: dict) -> str:
    """The CLI's line for a physics report (report.json's ``plausible``, ``reasons``,
    ``max_penetration_mm``): an implausible scene is named by the first of its reasons."""
    depth = f"max penetration {report['max_penetration_mm']:.1f} mm"
    if report["plausible"]:
        return f"physics check: plausible ({depth})"
    reasons = report.get("reasons") or []
    first = reasons[0] if reasons else "no reason given"
    more = f"; {len(reasons) - 1} more reason(s) in report.json" if len(reasons) > 1 else ""
    return f"physics check: implausible: {first} ({depth}{more})"


def _cmd_batch(args: argparse.Namespace) -> int:
    """Many inputs on Ray (``holoscene.batch``): exit 0 when every input is done, 1 when some
    failed (see summary.jsonl), 2 when the run cannot go on, 130 on Ctrl-C."""
    from holoscene.batch import BatchConfig, BatchInterrupted, progress_line, run_batch
    from holoscene.console import STDERR_LINE

    if args.smplx_model:
        _body_model(args)  # a missing or wrong file fails here, before any Ray starts
    config = BatchConfig(check=not args.no_check, stage2=not args.stage1_only, mesh_library=args.mesh_library,
                         retry_failed=args.retry_failed, workers=args.workers, ray_address=args.ray_address,
                         smplx_model=str(Path(args.smplx_model).resolve()) if args.smplx_model else None)
    shown = [None]

    def show(progress) -> None:  # redrawn when a count changes, not on every poll
        counts = (progress.done, progress.failed, progress.running, progress.skipped)
        if counts != shown[0]:
            shown[0] = counts
            STDERR_LINE.draw(f"{progress_line(progress):<110}")

    try:
        report = run_batch(args.inputs, Path(args.out), config, show)
    except (BatchInterrupted, KeyboardInterrupt) as exc:
        STDERR_LINE.end()
        print(f"error: {exc or 'interrupted'}", file=sys.stderr)
        return 130
    finally:
        STDERR_LINE.end()
    print(f"{report.done} done, {report.failed} failed, {report.skipped_complete} complete before, "
          f"{report.kept_failed} failed before (--retry-failed runs them) in {report.seconds:.1f} s on "
          f"{report.workers} worker(s), {report.nodes} node(s); summary: {Path(args.out) / 'summary.jsonl'}")
    return 1 if report.failed or report.kept_failed else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="holoscene", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("warmup", help="build the caches: the Anny body model, the template distance grids "
                                      "and their convex parts (minutes the first time, seconds afterwards)")
    p.set_defaults(func=_cmd_warmup)
    p = sub.add_parser("detect", help="built-in 2D detectors: an image -> a detections JSON file")
    p.add_argument("--image", required=True, help="JPEG/PNG/WebP/... photo")
    p.add_argument("--out", required=True, help="detections JSON to write")
    p.set_defaults(func=_cmd_detect)
    p = sub.add_parser("fit-body", help="Stage I: fit a body to every person's 2D keypoints")
    p.add_argument("--detections", required=True, help="detections JSON (project format or OpenPose)")
    p.add_argument("--out", default="out", help="output directory (default: out)")
    p.add_argument("--mesh-format", choices=("glb", "obj"), default="glb")
    p.add_argument("--smplx-model", metavar="FILE", help=_SMPLX_HELP)
    p.set_defaults(func=_cmd_fit_body)
    p = sub.add_parser("serve", help="start the HTTP service (uvicorn; see README 'Service')")
    p.add_argument("--host", help="address to listen on (default: HOLOSCENE_HOST or 127.0.0.1)")
    p.add_argument("--port", type=int, help="port (default: HOLOSCENE_PORT or 8000)")
    p.add_argument("--workers", type=int, help="worker processes (default: HOLOSCENE_WORKERS or 2)")
    p.set_defaults(func=_cmd_serve)

    p = sub.add_parser("reconstruct", help="body, objects, floor, camera and layout (Stage I + II)")
    p.add_argument("--detections", help="detections JSON with people and objects (optional with --image: "
                                        "the built-in detectors run)")
    p.add_argument("--image", help="the photo (detected when no --detections; drawn under the overlay)")
    p.add_argument("--out", default="out", help="output directory (default: out)")
    p.add_argument("--no-check", action="store_true", help="skip the physics check (report.json)")
    p.add_argument("--stage1-only", action="store_true", help="skip the joint Stage II")
    p.add_argument("--no-lines-camera", action="store_true",
                   help="with --detections and --image: do not read pitch and roll from the image's lines "
                        "(the scene alone sets the camera)")
    p.add_argument("--camera-tilt", type=float, nargs="+", metavar="RAD",
                   help="measured camera PITCH ROLL [SIGMA] in radians (e.g. a phone's gravity sensor; "
                        "sigma default 1 degree): the scene fit's camera prior")
    p.add_argument("--mesh-library", help="folder of <category>/*.obj|ply|glb meshes replacing the templates")
    p.add_argument("--smplx-model", metavar="FILE", help=_SMPLX_HELP)
    p.set_defaults(func=_cmd_reconstruct)

    p = sub.add_parser("batch", help="reconstruct many inputs on Ray (folders or JSON-lines manifests; "
                                     "pip install -e '.[batch]'; see README 'Batch runs on Ray')")
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="a folder (its images and detections JSON; the same stem is one input) or a "
                        "JSON-lines manifest of {id, image, detections, options}")
    p.add_argument("--out", required=True, help="output folder: DIR/<id>/ per input and DIR/summary.jsonl")
    p.add_argument("--workers", type=int, help="Ray actors, one CPU each (default: the CPUs of this machine, "
                                               "or of the cluster with --ray-address)")
    p.add_argument("--ray-address", metavar="ADDR", help="join a running Ray cluster (default: RAY_ADDRESS; "
                                                         "without either, an embedded Ray is started and stopped)")
    p.add_argument("--retry-failed", action="store_true", help="run again the inputs that failed before")
    p.add_argument("--no-check", action="store_true", help="skip the physics check (report.json)")
    p.add_argument("--stage1-only", action="store_true", help="skip the joint Stage II")
    p.add_argument("--mesh-library", help="folder of <category>/*.obj|ply|glb meshes replacing the templates "
                                          "(every node must see it)")
    p.add_argument("--smplx-model", metavar="FILE", help=_SMPLX_HELP + " (every node must see it)")
    p.set_defaults(func=_cmd_batch)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(args.verbose)
    from holoscene.errors import HolosceneError

    try:
        return args.func(args)
    except HolosceneError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
