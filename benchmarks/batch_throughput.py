"""Throughput of ``holoscene batch`` on Ray here, its overhead, and a projection to N nodes.

    python benchmarks/batch_throughput.py                 # Stage I only, no check (about 5 min)
    python benchmarks/batch_throughput.py --full          # Stage II and the physics check too
    python benchmarks/batch_throughput.py --loop 4 --one 5 --two 8
    python benchmarks/batch_throughput.py --resilience 200   # 10 malformed, a worker killed midway

Inputs are copies of ``examples/standing.json``. Measured, in this order:

1. **loop**: :func:`holoscene.batch.run_input` called in a loop in this process (warm model):
   what one core does without Ray;
2. **1 worker** and **2 workers**: :func:`holoscene.batch.run_batch` on an embedded Ray (the
   command's own code path); the rate is the steady state between the finish of the first
   round (one input per worker) and of the last input, so Ray's start and the actors' model
   loading are reported apart (``start-up``);
3. **dispatch**: the same one-call-in-flight-per-actor loop with no-op calls: what the driver
   spends per input, whatever the input costs.

Ray's overhead per input is the steady wall time per input with one worker minus the time the
actor spent in ``run_input`` on the same inputs (``summary.jsonl``'s ``seconds``); against the
loop it is the wall time per input with one worker minus the loop's (the first input of each
left out: it pays for lazy loading). ``cpu s`` is the process CPU time per input (batch.json's
``cpu_seconds``), which other jobs on the machine change far less than wall times. The projection to N nodes of C cores is
``min(N * C * efficiency / t_input, 1 / t_dispatch)`` inputs per second, ``efficiency`` being the
measured 2-worker speed-up over 2: it assumes nodes like this one and outputs on a path that
keeps up (a few hundred KB per input).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from machine_info import machine_line

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
EXAMPLE = ROOT / "examples" / "standing.json"
NODES = (1, 2, 4, 10, 50, 100)
PROX_FRAMES = 100_000


def make_inputs(folder: Path, count: int) -> Path:
    """``count`` copies of the bundled standing example, ``in000.json`` ..."""
    folder.mkdir(parents=True)
    for i in range(count):
        shutil.copy(EXAMPLE, folder / f"in{i:03d}.json")
    return folder


def loop_seconds(folder: Path, out: Path, config) -> list[float]:
    """Seconds of each :func:`run_input` called in a loop here (the model loaded before)."""
    from holoscene.batch import discover_inputs, run_input
    from holoscene.pipeline import warm

    warm()
    times, cpu = [], []
    for item in discover_inputs([folder]):
        t0, c0 = time.perf_counter(), time.process_time()
        outcome = run_input(item, out, config)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        assert outcome.status == "done", outcome
    return times, cpu


def ray_run(folder: Path, out: Path, config, workers: int) -> dict:
    """One :func:`run_batch` with ``workers`` actors on the Ray already started; its times."""
    from dataclasses import replace

    from holoscene.batch import run_batch

    finishes: list[float] = []
    t0 = time.perf_counter()

    def on_progress(p) -> None:
        while len(finishes) < p.done + p.failed:
            finishes.append(time.perf_counter() - t0)

    report = run_batch([folder], out, replace(config, workers=workers), on_progress)
    assert report.failed == 0 and report.done == len(finishes), report
    steady = (finishes[-1] - finishes[workers - 1]) / (len(finishes) - workers)  # seconds per input
    lines = [json.loads(line) for line in (out / "summary.jsonl").read_text().splitlines()]
    steady_ids = [line["id"] for line in lines[workers:]]  # the inputs of the steady state
    actor = [line["seconds"] for line in lines[workers:]]
    cpu = [json.loads((out / i / "batch.json").read_text())["cpu_seconds"] for i in steady_ids]
    return {"workers": workers, "inputs": len(finishes), "wall_s": report.seconds, "first_round_s": finishes[workers - 1],
            "steady_s_per_input": steady, "per_minute": 60.0 / steady, "actor_s": statistics.mean(actor),
            "actor_cpu_s": statistics.mean(cpu)}


def dispatch_seconds(ray, workers: int, calls: int) -> float:
    """Driver seconds per call of the batch's scheduling pattern (one call in flight per actor)
    with no-op calls on ``workers`` actors."""

    @ray.remote(num_cpus=0)
    class Echo:
        def run(self, item):
            return item

    actors = [Echo.remote() for _ in range(workers)]
    ray.get([a.run.remote(None) for a in actors])
    t0 = time.perf_counter()
    inflight = {a.run.remote(0): a for a in actors}
    sent = len(actors)
    while inflight:
        ready, _ = ray.wait(list(inflight), num_returns=1)
        actor = inflight.pop(ready[0])
        ray.get(ready[0])
        if sent < calls:
            inflight[actor.run.remote(sent)] = actor
            sent += 1
    seconds = (time.perf_counter() - t0) / calls
    for a in actors:
        ray.kill(a)
    return seconds


def resilience(count: int, bad: int, kill_after: int) -> None:
    """The command on ``count`` inputs (``bad`` of them malformed) with one actor SIGKILLed once
    ``kill_after`` inputs are finished, then the same command again; checks the summary."""
    import os
    import signal
    import subprocess

    work = Path(tempfile.mkdtemp(prefix="batch-resilience-"))
    folder, out = make_inputs(work / "in", count - bad), work / "out"
    for i in range(bad):
        (folder / f"bad{i:02d}.json").write_text('{"image_size": [640, 480], "people": [{"format": "coco17"}]}')
    cmd = [sys.executable, "-m", "holoscene.cli", "batch", str(folder), "--out", str(out), "--no-check",
           "--stage1-only"]
    t0 = time.perf_counter()
    run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    killed = None
    while run.poll() is None and killed is None:
        summary = out / "summary.jsonl"
        if summary.exists() and len(summary.read_text().splitlines()) >= kill_after and list(out.glob(".partial/*")):
            found = subprocess.run(["pgrep", "-f", "ray::ReconstructWorker.run"], capture_output=True, text=True,
                                   check=False)
            if found.stdout.split():
                killed = int(found.stdout.split()[0])
                os.kill(killed, signal.SIGKILL)
        time.sleep(0.5)
    stdout, stderr = run.communicate()
    first_s = time.perf_counter() - t0
    lines = [json.loads(line) for line in (out / "summary.jsonl").read_text().splitlines()]
    ids = [line["id"] for line in lines]
    done = sorted(line["id"] for line in lines if line["status"] == "done")
    failed = [line for line in lines if line["status"] == "failed"]
    folders = sorted(p.name for p in out.iterdir() if p.is_dir() and not p.name.startswith("."))
    t1 = time.perf_counter()
    again = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, check=False)
    second_s = time.perf_counter() - t1
    print(" ".join(cmd[1:]).replace(str(work), "$TMP"))
    print(f"first run: exit {run.returncode} in {first_s:.0f} s; {stdout.strip()}")
    print(f"  killed worker pid {killed} after {kill_after} inputs; deaths logged: "
          f"{stderr.count('died on')}")
    print(f"  summary lines {len(lines)}, distinct ids {len(set(ids))}, done {len(done)}, failed {len(failed)} "
          f"({sorted({f['error']['code'] for f in failed})}), result folders {len(folders)}, "
          f"folders == done ids: {folders == done}")
    print(f"  a failed line: {failed[0] if failed else None}")
    print(f"second run: exit {again.returncode} in {second_s:.1f} s; {again.stdout.strip()}")
    shutil.rmtree(work, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--full", action="store_true", help="Stage II and the physics check (default: Stage I only)")
    parser.add_argument("--loop", type=int, default=4, help="inputs of the loop without Ray")
    parser.add_argument("--one", type=int, default=5, help="inputs with 1 worker")
    parser.add_argument("--two", type=int, default=8, help="inputs with 2 workers")
    parser.add_argument("--calls", type=int, default=400, help="no-op calls of the dispatch measurement")
    parser.add_argument("--cores-per-node", type=int, default=2)
    parser.add_argument("--resilience", type=int, metavar="N",
                        help="instead: the command on N inputs, 5 %% malformed, a worker killed midway, a rerun")
    args = parser.parse_args()
    if args.resilience:
        print(machine_line(), flush=True)
        resilience(args.resilience, max(1, args.resilience // 20), args.resilience // 2)
        return

    from holoscene.batch import BatchConfig
    from holoscene.batch.ray_runner import connect

    config = BatchConfig(check=args.full, stage2=args.full)
    work = Path(tempfile.mkdtemp(prefix="batch-bench-"))
    print(machine_line(), flush=True)
    try:
        loop, loop_cpu = loop_seconds(make_inputs(work / "loop", args.loop), work / "loop-out", config)
        t_loop = statistics.mean(loop[1:]) if len(loop) > 1 else loop[0]
        cpu_loop = statistics.mean(loop_cpu[1:]) if len(loop_cpu) > 1 else loop_cpu[0]
        t0 = time.perf_counter()
        ray, owned, _ = connect(BatchConfig(workers=2))
        ray_start = time.perf_counter() - t0
        one = ray_run(make_inputs(work / "one", args.one), work / "one-out", config, 1)
        two = ray_run(make_inputs(work / "two", args.two), work / "two-out", config, 2)
        dispatch = dispatch_seconds(ray, 2, args.calls)
        if owned:
            ray.shutdown()
    finally:
        shutil.rmtree(work, ignore_errors=True)

    speedup = two["per_minute"] / one["per_minute"]
    overhead = one["steady_s_per_input"] - one["actor_s"]
    versus_loop = one["steady_s_per_input"] - t_loop
    what = "Stage I + Stage II + physics check" if args.full else "Stage I only, no physics check"
    print(f"\ninputs: examples/standing.json copies ({what})")
    print(f"{'run':<26}{'inputs':>7}{'s/input':>9}{'per min':>9}{'actor s':>9}{'cpu s':>7}{'start-up s':>12}")
    print(f"{'loop, no Ray':<26}{len(loop):>7}{t_loop:>9.2f}{60 / t_loop:>9.2f}{t_loop:>9.2f}{cpu_loop:>7.2f}"
          f"{loop[0] - t_loop:>12.1f}")
    for r in (one, two):
        name = f"Ray, {r['workers']} worker(s)"
        print(f"{name:<26}{r['inputs']:>7}{r['steady_s_per_input']:>9.2f}"
              f"{r['per_minute']:>9.2f}{r['actor_s']:>9.2f}{r['actor_cpu_s']:>7.2f}"
              f"{r['first_round_s'] - r['actor_s']:>12.1f}")
    print(f"\nembedded Ray start {ray_start:.1f} s; 2 workers / 1 worker: x {speedup:.2f} (target >= 1.7)")
    print(f"Ray's overhead per input (1 worker, wall - actor): {1000 * overhead:.0f} ms = "
          f"{100 * overhead / one['actor_s']:.2f} % of its reconstruction (target < 5 %)")
    print(f"against the loop: {1000 * versus_loop:+.0f} ms per input ({100 * versus_loop / t_loop:+.2f} %)")
    print(f"dispatch: {1000 * dispatch:.2f} ms of driver time per input (no-op calls, 2 actors)")

    efficiency = speedup / 2
    t_input = one["actor_s"]
    print(f"\nprojection: nodes of {args.cores_per_node} cores like this one, efficiency {efficiency:.2f} per core, "
          f"{t_input:.1f} s per input, {1000 * dispatch:.2f} ms dispatch")
    print("(the last two columns: every core as fast as the loop's CPU time, "
          f"{cpu_loop:.1f} s per input, i.e. nodes that do nothing else)")
    print(f"{'nodes':>6}{'workers':>9}{'inputs/min':>12}{'bound by':>10}{'100k inputs':>14}"
          f"{'idle: /min':>12}{'100k':>9}")
    for n in NODES:
        workers = n * args.cores_per_node
        compute = workers * efficiency / t_input
        rate = min(compute, 1 / dispatch)
        idle = min(workers / cpu_loop, 1 / dispatch)
        print(f"{n:>6}{workers:>9}{60 * rate:>12.0f}{'CPU' if compute <= 1 / dispatch else 'driver':>10}"
              f"{PROX_FRAMES / rate / 3600:>12.1f} h{60 * idle:>12.0f}{PROX_FRAMES / idle / 3600:>7.1f} h")
    print(json.dumps({"loop_s": loop, "loop_cpu_s": loop_cpu, "one": one, "two": two, "ray_start_s": ray_start, "dispatch_s": dispatch}))


if __name__ == "__main__":
    main()
