"""Batch reconstruction: many inputs in, one result folder per input out, on Ray.

``holoscene batch INPUT... --out DIR`` is :func:`run_batch` behind the command line:

- :mod:`holoscene.batch.inputs` finds the inputs (a folder: every image and every detections
  JSON, an image and a JSON with the same stem being one input; or a JSON-lines manifest);
- :mod:`holoscene.batch.results` runs one input into ``DIR/<id>/`` atomically (a temporary
  folder renamed when complete), keeps ``DIR/summary.jsonl`` and decides what a rerun skips;
- :mod:`holoscene.batch.ray_runner` is the only module that imports Ray: one actor per worker
  loads the body model, the templates and the detectors once and reconstructs many inputs.

Only the Ray part needs the ``[batch]`` extra; discovery and the result files do not.
"""

from holoscene.batch.errors import BatchError, BatchInterrupted, RayUnavailableError
from holoscene.batch.inputs import BatchInput, discover_inputs
from holoscene.batch.results import (
    BatchConfig,
    BatchPlan,
    BatchProgress,
    ErrorInfo,
    Outcome,
    plan_batch,
    progress_line,
    read_summary,
    run_input,
)
from holoscene.batch.runner import BatchReport, run_batch

__all__ = [
    "BatchConfig",
    "BatchError",
    "BatchInput",
    "BatchInterrupted",
    "BatchPlan",
    "BatchProgress",
    "BatchReport",
    "ErrorInfo",
    "Outcome",
    "RayUnavailableError",
    "discover_inputs",
    "plan_batch",
    "progress_line",
    "read_summary",
    "run_batch",
    "run_input",
]
