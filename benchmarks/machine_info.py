"""One line that says which machine a benchmark ran on, to print beside its table.

    from machine_info import machine_line   # benchmarks/ is on sys.path when a script runs
    print(machine_line())
    # machine: Intel(R) Xeon(R) Processor @ 2.00GHz, 2 CPUs usable, load 2.25 2.71 1.82;
    # reference 0.41 s (torch, 1 thread)

Times differ between machines several-fold, and a loaded machine is slower again: the CPU
model, the load average and a reference time measured in the same run let a reader compare a
table with their own machine (run this module alone for the line).
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from pathlib import Path


def cpu_model() -> str:
    """The CPU model from /proc/cpuinfo (``model name``), else the platform's processor name."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def reference_seconds(repeats: int = 3) -> float:
    """Median seconds of a fixed single-threaded torch workload (200 products of 256 x 256
    float32 matrices): the kind of small-tensor work the fits do, on one core."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        gen = torch.Generator().manual_seed(0)
        a = torch.randn(256, 256, generator=gen)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            b = a
            for _ in range(200):
                b = torch.tanh(b @ a)
            times.append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(before)
    return statistics.median(times)


def machine_line() -> str:
    """``machine: <CPU model>, <n> CPUs usable, load <1 5 15 min>; reference <s> (torch, 1 thread)``."""
    cpus = len(os.sched_getaffinity(0))
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    return (f"machine: {cpu_model()}, {cpus} CPUs usable, load {load}; "
            f"reference {reference_seconds():.2f} s (torch, 1 thread)")


if __name__ == "__main__":
    print(machine_line())
