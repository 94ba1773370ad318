"""One input into its result folder, the summary of a run, and what a rerun skips.

Layout of an output folder ``DIR``::

    DIR/summary.jsonl      one line per input as it finishes (the last line of an id wins)
    DIR/<id>/              the files of ``holoscene reconstruct`` (result.json, scene.glb,
                           overlay.png, report.json and check.png unless the check is off)
                           and batch.json (the input, the resolved options, the worker, times)
    DIR/.partial/          folders being written; each is renamed to DIR/<id>/ when complete

A summary line is ``{"id", "status": "done" | "failed", "error": {"code", "message", "field"} |
null, "seconds", "plausible"}``. ``message`` is the text ``holoscene reconstruct`` prints after
``error:`` for the same input; ``code`` is the service's failure code for the same exception
(``invalid_input``, ``model_unavailable``, ``fit_failed``, ``reconstruction_failed``,
``internal_error``) or ``worker_lost`` (its worker died on every attempt). ``seconds`` is the
wall time of the input on its worker, ``plausible`` the physics check's verdict (null when the
check was off or could not run).

A folder ``DIR/<id>/`` exists only when complete (its batch.json names its files and they are
all there): that is what a rerun skips. A failed input has no folder and is retried only with
``retry_failed``.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import socket
import time
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from holoscene.batch.inputs import BatchInput
from holoscene.errors import FitError, HolosceneError, InputError, ModelUnavailableError

if TYPE_CHECKING:
    from holoscene.body.model import BodyModel

logger = logging.getLogger(__name__)

SUMMARY = "summary.jsonl"
PARTIAL = ".partial"
MARKER = "batch.json"


@dataclass(frozen=True)
class BatchConfig:
    """What a batch run does besides its inputs (the command's options).

    Attributes:
        check: run the physics check on every input (its ``options`` may override it).
        stage2: run the joint Stage II (its ``options`` may override it).
        mesh_library: a folder of user meshes replacing the templates (see ``reconstruct``).
        retry_failed: run again the inputs whose last summary line is ``failed``.
        workers: Ray actors (one CPU each); None: the CPUs of this machine (embedded Ray) or of
            the cluster (``ray_address``).
        ray_address: a running cluster to join (``host:port``); None: ``RAY_ADDRESS``, else an
            embedded Ray started and stopped by the run.
        max_restarts: how often Ray restarts a worker that died.
        max_attempts: how often an input is started before it is failed as ``worker_lost``.
        smplx_model: the user's SMPL-X ``.npz`` (``reconstruct --smplx-model``) that every worker
            loads once in place of the default Anny body; every node must see the path.
    """

    check: bool = True
    stage2: bool = True
    mesh_library: str | None = None
    retry_failed: bool = False
    workers: int | None = None
    ray_address: str | None = None
    max_restarts: int = 3
    max_attempts: int = 3
    smplx_model: str | None = None

    def input_options(self, item: BatchInput) -> dict:
        """The reconstruction options of one input: the command's, then the input's own."""
        return {"check": self.check, "stage2": self.stage2, **item.options}


@dataclass(frozen=True)
class ErrorInfo:
    """Why an input failed: a stable code, the CLI's message, the blamed field (or None)."""

    code: str
    message: str
    field: str | None = None


@dataclass(frozen=True)
class Outcome:
    """How one input finished: one line of ``summary.jsonl`` (see the module docstring)."""

    id: str
    status: str  # "done" | "failed"
    error: ErrorInfo | None
    seconds: float
    plausible: bool | None

    def to_json(self) -> str:
        return json.dumps({"id": self.id, "status": self.status,
                           "error": None if self.error is None else asdict(self.error),
                           "seconds": round(self.seconds, 3), "plausible": self.plausible})


def error_info(exc: BaseException) -> ErrorInfo:
    """The summary's error for an exception: the message is ``str(exc)``, what the CLI prints
    after ``error:``; the codes are the service's for the same types."""
    if isinstance(exc, InputError):
        return ErrorInfo("invalid_input", str(exc), exc.field)
    if isinstance(exc, ModelUnavailableError):
        return ErrorInfo("model_unavailable", str(exc))
    if isinstance(exc, FitError):
        return ErrorInfo("fit_failed", str(exc))
    if isinstance(exc, HolosceneError):
        return ErrorInfo("reconstruction_failed", str(exc))
    return ErrorInfo("internal_error", f"{type(exc).__name__}: {exc}")


def job_request(item: BatchInput, options: dict):
    """The :class:`holoscene.pipeline.JobRequest` of one input, read as ``holoscene reconstruct
    --detections D --image I`` reads its files (same errors, same messages)."""
    from holoscene.pipeline import JobRequest, load_json_file

    if item.problem is not None:
        raise InputError(*item.problem)
    if item.detections is None and item.image is None:
        raise InputError("detections", "give detections, image, or both")
    detections = load_json_file(item.detections, "detections") if item.detections is not None else None
    image = None
    if item.image is not None:
        try:
            image = item.image.read_bytes()
        except OSError as exc:
            raise InputError("image", f"cannot read {item.image}: {exc.strerror}") from None
    return JobRequest(detections=detections, image=image, options=options)


def is_complete(folder: Path) -> bool:
    """Whether ``folder`` holds a complete result: its batch.json and every file it names."""
    try:
        files = json.loads((folder / MARKER).read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return all((folder / name).is_file() for name in files)


def outcome_of_folder(folder: Path) -> Outcome:
    """The ``done`` line of a complete result folder, from its batch.json."""
    meta = json.loads((folder / MARKER).read_text())
    return Outcome(meta["id"], "done", None, float(meta["seconds"]), meta.get("plausible"))


def _publish(tmp: Path, dest: Path) -> None:
    """Rename the finished ``tmp`` to ``dest`` (an incomplete ``dest`` is moved aside first)."""
    if dest.exists():
        old = tmp.parent / f"{dest.name}.old-{uuid.uuid4().hex[:8]}"
        os.rename(dest, old)
        shutil.rmtree(old, ignore_errors=True)
    os.rename(tmp, dest)


def run_input(item: BatchInput, out_root: Path, config: BatchConfig,
              body_model: BodyModel | None = None) -> Outcome:
    """Reconstruct one input into ``out_root/<id>/``, atomically; never raises for a bad input.

    The files are written into ``out_root/.partial/<id>-<random>/`` and renamed to
    ``out_root/<id>/`` once batch.json is written, so a worker killed midway leaves no folder
    under the input's id.

    Args:
        item: the input.
        out_root: the batch's output folder (shared by every worker of a cluster).
        config: the run's options.
        body_model: the body model (None: the default Anny, loaded once per process).

    Returns:
        the input's summary line (``done`` with the check's verdict, or ``failed`` with why).
    """
    from holoscene.pipeline import run_job, validate_request

    t0, cpu0 = time.perf_counter(), time.process_time()
    tmp = Path(out_root) / PARTIAL / f"{item.id}-{uuid.uuid4().hex[:12]}"
    try:
        options = config.input_options(item)
        req = job_request(item, options)
        validate_request(req)
        summary = run_job(req, tmp, None, mesh_library=config.mesh_library, body_model=body_model)
        seconds = time.perf_counter() - t0
        meta = {"id": item.id, "status": "done", "seconds": round(seconds, 3),
                "cpu_seconds": round(time.process_time() - cpu0, 3), "plausible": summary["plausible"],
                "files": summary["files"], "options": summary["options"],
                "inputs": {"detections": None if item.detections is None else str(item.detections),
                           "image": None if item.image is None else str(item.image)},
                "timings_s": {k: round(v, 3) for k, v in summary["timings"].items()},
                "worker": {"host": socket.gethostname(), "pid": os.getpid(), "node_id": _ray_node_id()},
                "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        (tmp / MARKER).write_text(json.dumps(meta, indent=1))
        _publish(tmp, Path(out_root) / item.id)
        return Outcome(item.id, "done", None, seconds, summary["plausible"])
    except Exception as exc:  # a bad input, or a bug: either way one failed line, not the run's end
        if not isinstance(exc, HolosceneError):
            logger.exception("input %s failed unexpectedly", item.id)
        return Outcome(item.id, "failed", error_info(exc), time.perf_counter() - t0, None)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _ray_node_id() -> str | None:
    """The Ray node this runs on (None outside Ray)."""
    try:
        import ray

        return ray.get_runtime_context().get_node_id() if ray.is_initialized() else None
    except Exception:  # noqa: BLE001 - only a label in batch.json
        return None


def read_summary(out_root: Path) -> dict[str, dict]:
    """The last summary line of every id in ``out_root/summary.jsonl`` ({} without one).

    A line that is not JSON (a run killed while writing it) is skipped.
    """
    path = Path(out_root) / SUMMARY
    latest: dict[str, dict] = {}
    if not path.exists():
        return latest
    for raw in path.read_text().splitlines():
        try:
            line = json.loads(raw)
        except json.JSONDecodeError:
            continue
        if isinstance(line, dict) and isinstance(line.get("id"), str):
            latest[line["id"]] = line
    return latest


class SummaryWriter:
    """Appends lines to ``summary.jsonl``, each flushed and synced before the next input."""

    def __init__(self, out_root: Path) -> None:
        path = Path(out_root) / SUMMARY
        self._file = path.open("a")
        if path.stat().st_size and not path.read_bytes().endswith(b"\n"):
            self._file.write("\n")  # a line cut short by a killed run stays its own (skipped) line

    def write(self, outcome: Outcome) -> None:
        self._file.write(outcome.to_json() + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()


@dataclass(frozen=True)
class BatchPlan:
    """What a run does with each input.

    Attributes:
        todo: inputs to run (new, incomplete, or failed with ``retry_failed``).
        complete: ids whose folder holds a complete result (skipped).
        kept_failed: ids whose last line is ``failed`` (skipped without ``retry_failed``).
        unlisted: the ``done`` lines of complete folders the summary does not end with (a run
            stopped between the rename and its line): written before the run starts.
    """

    todo: tuple[BatchInput, ...]
    complete: tuple[str, ...]
    kept_failed: tuple[str, ...]
    unlisted: tuple[Outcome, ...]


def plan_batch(inputs: list[BatchInput], out_root: Path, retry_failed: bool) -> BatchPlan:
    """Decide, from ``out_root``'s folders and summary, which inputs a run starts."""
    latest = read_summary(out_root)
    todo, complete, kept, unlisted = [], [], [], []
    for item in inputs:
        last = latest.get(item.id, {})
        if is_complete(Path(out_root) / item.id):
            complete.append(item.id)
            if last.get("status") != "done":
                unlisted.append(outcome_of_folder(Path(out_root) / item.id))
        elif last.get("status") == "failed" and not retry_failed:
            kept.append(item.id)
        else:
            todo.append(item)
    return BatchPlan(tuple(todo), tuple(complete), tuple(kept), tuple(unlisted))


@dataclass(frozen=True)
class BatchProgress:
    """Counts of a run at one moment, for a progress line.

    Attributes:
        total: inputs of the run (skipped ones included).
        skipped: complete or kept-failed before the run.
        done, failed: finished in this run.
        running: started on a worker and not finished.
        elapsed_s: seconds since the first input was sent to a worker.
    """

    total: int
    skipped: int
    done: int
    failed: int
    running: int
    elapsed_s: float

    @property
    def per_minute(self) -> float:
        """Inputs finished per minute in this run (0 before the first)."""
        finished = self.done + self.failed
        return 60.0 * finished / self.elapsed_s if self.elapsed_s > 0 and finished else 0.0


def progress_line(p: BatchProgress) -> str:
    """``[####----] 12/40 done 10, failed 1, running 2, skipped 1 | 5.3/min, 5 min left``: finished of
    all (the skipped included), this run's counts, and the rate since the first input started."""
    width = 20
    finished = p.skipped + p.done + p.failed
    filled = int(width * finished / p.total) if p.total else width
    left = p.total - finished
    eta = ""
    if p.per_minute > 0 and left:
        minutes = left / p.per_minute
        eta = f", {minutes:.0f} min left" if minutes >= 1 else f", {60 * minutes:.0f} s left"
    return (f"[{'#' * filled}{'-' * (width - filled)}] {finished}/{p.total} done {p.done}, failed {p.failed}, "
            f"running {p.running}, skipped {p.skipped} | {p.per_minute:.1f}/min{eta}")
