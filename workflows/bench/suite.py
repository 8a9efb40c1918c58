"""The suite: each benchmark's settings (default, --quick, --large) and the run of the
named ones, in order."""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from selfprop.workflows.bench.analysis import bench_analysis
from selfprop.workflows.bench.common import machine_info, steady_speed
from selfprop.workflows.bench.drivers import bench_drivers
from selfprop.workflows.bench.mpi import bench_mpi
from selfprop.workflows.bench.rsa import bench_rsa
from selfprop.workflows.bench.scaling import bench_scaling
from selfprop.workflows.bench.sweep import bench_sweep
from selfprop.workflows.bench.tuning import bench_tuning

BENCHMARKS: dict[str, Callable[..., dict[str, Any]]] = {
    "drivers": bench_drivers, "scaling": bench_scaling, "mpi": bench_mpi,
    "sweep": bench_sweep, "rsa": bench_rsa, "tuning": bench_tuning, "analysis": bench_analysis,
}

#: settings of each benchmark: the default run (under ~10 minutes on 2 shared cores),
#: the --quick one (a smoke run of a minute), and what --large adds (the 10^6 disks)
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "default": {
        "drivers": {},
        "scaling": {},
        "mpi": {},
        "sweep": {},
        "rsa": {"sizes": (100_000, 1_000_000)},
        "tuning": {},
        "analysis": {},
    },
    "quick": {
        "drivers": {"sizes": (400,), "repeats": 1, "disk_steps": 1e6, "kernel_disk_steps": 1e6, "alt_rounds": 2},
        "scaling": {"sizes": (1_000, 10_000), "repeats": 1, "disk_steps": 2e6, "min_steps": 100},
        "mpi": {"sizes": (10_000,), "repeats": 1, "disk_steps": 2e6},
        "sweep": {"repeats": 1, "n_gamma": 2, "t_equil": 0.3, "t_measure": 0.3, "overhead_repeats": 2,
                  "quick_sweeps": ("snapshots",)},
        "rsa": {"sizes": (10_000,), "repeats": 1},
        "tuning": {"sizes": (400,), "repeats": 1, "disk_steps": 1e6, "segment_disk_steps": 4e5, "rounds": 2},
        "analysis": {"sizes": (400,), "frames": 5, "repeats": 1},
    },
}
LARGE: dict[str, dict[str, Any]] = {
    "scaling": {"sizes": (1_000, 10_000, 30_000, 100_000, 300_000, 1_000_000)},
    "mpi": {"sizes": (100_000, 1_000_000)},
}


def settings(name: str, quick: bool = False, large: bool = False) -> dict[str, Any]:
    kw = dict(PRESETS["quick" if quick else "default"][name])
    if large and not quick:
        kw.update(LARGE.get(name, {}))
    return kw


def run_benchmarks(names: Sequence[str], workdir: Path, *, quick: bool = False, large: bool = False,
                   repeats: int | None = None, report: Callable[[dict[str, Any]], None] | None = None,
                   ) -> dict[str, Any]:
    """Run the named benchmarks in workdir; each result is passed to report as it comes."""
    workdir.mkdir(parents=True, exist_ok=True)
    out: dict[str, Any] = {"machine": machine_info(), "quick": quick, "large": large, "results": {}}
    needs_speed = {"drivers", "scaling", "mpi", "tuning"}
    if needs_speed & set(names):
        v_rms = steady_speed(workdir, *((2.0, 1.0) if quick else (20.0, 10.0)))
    else:
        v_rms = math.nan
    out["v_rms"] = v_rms
    for name in names:
        kw = settings(name, quick, large)
        if repeats is not None and name != "rsa":
            kw["repeats"] = repeats
        if name in needs_speed:
            kw["v_rms"] = v_rms
        if name != "rsa":
            kw = {"workdir": workdir, **kw}
        result = BENCHMARKS[name](**kw)
        out["results"][name] = result
        if report:
            report(result)
    out["machine"]["loadavg_end"] = os.getloadavg()
    return out
