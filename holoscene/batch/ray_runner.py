"""The Ray side of a batch: connect (or start an embedded Ray), one actor per worker, a queue.

The only module of holoscene that imports Ray (the ``[batch]`` extra). Each worker is an actor
with one CPU that loads the body model, the built-in templates and (when installed) the
detectors once, then reconstructs input after input (:func:`holoscene.batch.results.run_input`);
an input goes to whichever actor frees up first.

A worker that dies (killed, out of memory, its node lost) is restarted by Ray up to
``max_restarts`` times; the input it held goes back to the front of the queue unless its folder
turned out complete (it died after the rename), so an input is never lost and never recorded
twice. An input started ``max_attempts`` times without finishing is failed as ``worker_lost``.

Network: with no address, the embedded Ray binds to 127.0.0.1 only (nothing off this machine
can reach it); a loopback ``--ray-address`` is kept on loopback too. Ray's usage statistics are
off unless the caller's environment turns them on.
"""

from __future__ import annotations

import ipaddress
import logging
import os
import sys
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

from holoscene.batch.errors import BatchError, BatchInterrupted, RayUnavailableError
from holoscene.batch.inputs import BatchInput
from holoscene.batch.results import (
    BatchConfig,
    ErrorInfo,
    Outcome,
    error_info,
    is_complete,
    outcome_of_folder,
    run_input,
)
from holoscene.errors import HolosceneError

logger = logging.getLogger(__name__)

#: Ray reads it once, at import: "0" keeps a node's address on loopback (Ray otherwise replaces
#: 127.0.0.1 by the machine's routable address, ray._private.services.resolve_ip_for_localhost).
LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
POLL_S = 0.5
RESTART_POLL_S = 1.0


def is_loopback_address(address: str) -> bool:
    """Whether a Ray address ``host:port`` (or ``ray://host:port``) names this machine's loopback."""
    host = address.split("://", 1)[-1].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _prepare_environment(address: str | None) -> None:
    """Environment for Ray before it is imported: no usage statistics, loopback when local."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address is None or is_loopback_address(address):
        os.environ.setdefault(LOOPBACK_ENV, "0")
        constants = sys.modules.get("ray._private.ray_constants")
        if constants is not None and os.environ[LOOPBACK_ENV] == "0":  # imported before us
            constants.ENABLE_RAY_CLUSTER = False


def connect(config: BatchConfig) -> tuple[object, bool, int]:
    """Join ``config.ray_address`` (or ``RAY_ADDRESS``), or start an embedded Ray.

    Returns:
        (the ray module, whether this call started Ray and so must stop it, the CPUs available).
    """
    address = config.ray_address or os.environ.get("RAY_ADDRESS") or None
    _prepare_environment(address)
    try:
        import ray
    except ImportError:
        raise RayUnavailableError("Ray is not installed: pip install -e '.[batch]'") from None
    if ray.is_initialized():  # a caller's own Ray (a benchmark, a notebook): used as it is
        return ray, False, int(ray.cluster_resources().get("CPU", 1))
    quiet = {"logging_level": logging.WARNING, "log_to_driver": logger.isEnabledFor(logging.DEBUG)}
    try:
        if address is not None:
            ray.init(address=address, **quiet)
        else:
            ray.init(address="local", num_cpus=config.workers or os.cpu_count() or 1, include_dashboard=False,
                     **quiet)  # "local": a new instance, never a `ray start` cluster found on disk
    except Exception as exc:  # noqa: BLE001 - Ray raises bare Exception too (a node that timed out)
        if address is None and ray.is_initialized():
            ray.shutdown()  # what did start of the embedded Ray
        where = f"the Ray cluster at {address}" if address else "an embedded Ray"
        raise RayUnavailableError(f"cannot start or join {where}: {exc}") from None
    return ray, True, int(ray.cluster_resources().get("CPU", 1))


def _warm() -> None:
    """Load what every input needs, once per worker process."""
    from holoscene import pipeline
    from holoscene.errors import ModelUnavailableError
    from holoscene.scene.templates import all_builtin_templates

    pipeline.warm()
    all_builtin_templates()
    try:
        from holoscene import detect

        detect.preload()
    except (ImportError, ModelUnavailableError) as exc:  # only image-only inputs need them
        logger.warning("built-in detectors not loaded: %s", exc)


class ReconstructWorker:
    """A Ray actor: loads the models once (the user's SMPL-X too, with ``smplx_model``), then
    reconstructs one input per call."""

    def __init__(self, out_root: str, config: BatchConfig) -> None:
        self.out_root = Path(out_root)
        self.config = config
        self.error: ErrorInfo | None = None
        self.body_model = None
        try:
            _warm()
            if config.smplx_model:
                from holoscene.body.smplx_model import SmplxBody

                self.body_model = SmplxBody(config.smplx_model)
        except HolosceneError as exc:
            self.error = error_info(exc)

    def ready(self) -> tuple[ErrorInfo | None, str]:
        """(None once the models are loaded, else why they could not be; the Ray node's id)."""
        import ray

        return self.error, ray.get_runtime_context().get_node_id()

    def run(self, item: BatchInput) -> Outcome:
        return run_input(item, self.out_root, self.config, body_model=self.body_model)


def _start_actors(ray, count: int, out_root: Path, config: BatchConfig) -> list:
    cls = ray.remote(ReconstructWorker).options(num_cpus=1, max_restarts=config.max_restarts,
                                                max_task_retries=0)
    return [cls.remote(str(out_root), config) for _ in range(count)]


class _Pool:
    """One run's scheduling state: the actors, the queue, the calls in flight.

    A call in flight is ``(actor index, input)``, the input None for a ``ready`` call (the actor
    loading its models, at the start and after each restart).
    """

    def __init__(self, ray, actors: list, items: list[BatchInput], out_root: Path, config: BatchConfig,
                 record: Callable[[Outcome], None]) -> None:
        self.ray, self.actors, self.out_root, self.config, self.record = ray, actors, out_root, config, record
        self.pending = deque(items)
        self.inflight: dict = {actor.ready.remote(): (i, None) for i, actor in enumerate(actors)}
        self.idle: list[int] = []
        self.asleep: list[tuple[float, int]] = []  # (when to ask again, actor) while Ray restarts it
        self.attempts: dict[str, int] = {}
        self.nodes: set[str] = set()

    def running(self) -> int:
        """Inputs on a worker now."""
        return sum(1 for _, item in self.inflight.values() if item is not None)

    def busy(self) -> bool:
        """Inputs left to start or to finish (actors that never got a CPU do not count)."""
        return bool(self.pending) or self.running() > 0

    def dispatch(self) -> None:
        """Ask restarted actors whether they are up; give each idle actor the next input."""
        now = time.monotonic()
        for when, i in [w for w in self.asleep if w[0] <= now]:
            self.asleep.remove((when, i))
            self.inflight[self.actors[i].ready.remote()] = (i, None)
        while self.idle and self.pending:
            i, item = self.idle.pop(), self.pending.popleft()
            self.attempts[item.id] = self.attempts.get(item.id, 0) + 1
            self.inflight[self.actors[i].run.remote(item)] = (i, item)
        if not self.inflight and not self.asleep:
            raise BatchError(f"every worker died; {len(self.pending)} input(s) not run: rerun the same "
                             "command to resume")

    def collect(self) -> None:
        """Wait up to :data:`POLL_S` for a call to finish and handle what did."""
        if not self.inflight:
            time.sleep(POLL_S)
            return
        ready, _ = self.ray.wait(list(self.inflight), num_returns=1, timeout=POLL_S)
        for ref in ready:
            self._handle(ref, *self.inflight.pop(ref))

    def _handle(self, ref, i: int, item: BatchInput | None) -> None:
        from ray.exceptions import RayActorError, RayError

        try:
            value = self.ray.get(ref)
        except RayActorError as exc:
            self._actor_error(i, item, exc)
            return
        except RayError as exc:  # raised past run_input's own handling: a failed line all the same
            if item is None:
                raise BatchError(f"a worker could not start: {str(exc).splitlines()[0]}") from None
            self.record(Outcome(item.id, "failed", ErrorInfo("internal_error", str(exc).splitlines()[0]), 0.0, None))
            self.idle.append(i)
            return
        if item is None:
            error, node = value
            if error is not None:
                raise BatchError(f"a worker could not load its models: {error.message}")
            self.nodes.add(node)
        else:
            self.record(value)
        self.idle.append(i)

    def _actor_error(self, i: int, item: BatchInput | None, exc: Exception) -> None:
        from ray.exceptions import ActorUnavailableError

        if item is not None:  # it died on this input; Ray restarts it or gives up
            logger.warning("worker %d died on %s: %s", i, item.id, str(exc).splitlines()[0][:200])
            _after_death(item, self.attempts[item.id], self.out_root, self.config, self.pending, self.record)
            self.inflight[self.actors[i].ready.remote()] = (i, None)
        elif isinstance(exc, ActorUnavailableError):  # restarting: ask again shortly
            self.asleep.append((time.monotonic() + RESTART_POLL_S, i))
        else:
            logger.warning("worker %d is gone for good (%d restarts at most)", i, self.config.max_restarts)


def run_on_ray(items: list[BatchInput], out_root: Path, config: BatchConfig,
               record: Callable[[Outcome], None], show: Callable[[int], None]) -> tuple[int, int]:
    """Run ``items`` on Ray actors; ``record(outcome)`` for each as it finishes, ``show(running)``
    after each and every :data:`POLL_S` seconds.

    Returns:
        (the number of actors started, the number of Ray nodes they ran on).

    Raises:
        RayUnavailableError, BatchError (the workers cannot load their models, or all died),
        BatchInterrupted (Ctrl-C: the running inputs are stopped, nothing of theirs is kept).
    """
    ray, owned, cpus = connect(config)
    count = max(1, min(len(items), config.workers or cpus))
    actors: list = []
    pool = None
    try:
        actors = _start_actors(ray, count, out_root, config)
        pool = _Pool(ray, actors, items, out_root, config, record)
        while pool.busy():
            pool.dispatch()
            pool.collect()
            show(pool.running())
    except KeyboardInterrupt:
        raise BatchInterrupted("interrupted: the finished inputs are kept; rerun the same command to "
                               "resume") from None
    finally:
        _stop(ray, actors, owned)
    return count, len(pool.nodes)


def _stop(ray, actors: list, owned: bool) -> None:
    """Kill the actors (no restart) and stop Ray if this run started it."""
    for actor in actors:
        try:
            ray.kill(actor, no_restart=True)
        except Exception as exc:  # noqa: BLE001 - stopping anyway; Ray itself may be gone
            logger.debug("could not kill a worker: %s", exc)
    if owned:
        ray.shutdown()


def _after_death(item: BatchInput, attempt: int, out_root: Path, config: BatchConfig,
                 pending: deque, record: Callable[[Outcome], None]) -> None:
    """An input whose worker died: done if its folder is complete, else queued again or lost."""
    folder = out_root / item.id
    if is_complete(folder):
        record(outcome_of_folder(folder))
    elif attempt < config.max_attempts:
        pending.appendleft(item)
    else:
        record(Outcome(item.id, "failed", ErrorInfo("worker_lost", f"its worker died on each of {attempt} "
                                                                  "attempts"), 0.0, None))
