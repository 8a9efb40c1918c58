"""Independent scenes, each in its own run directory, on a local process pool: the runs of
the explorations (workflows/studies/explore.py), which are not chains of a continuation."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from selfprop.scene import Scene
from selfprop.simulate import check_scene
from selfprop.workflows.runs import run_scene
from selfprop.workflows.sweep import _die_with_parent, step_cost


@dataclass(frozen=True)
class Job:
    scene: Scene
    directory: Path
    template_dirs: tuple[Path, ...] = ()


def _run_job(job: Job, force: bool) -> dict[str, Any]:
    return run_scene(job.scene, job.directory, template_dirs=list(job.template_dirs) or None, force=force)


def run_scenes(jobs: Sequence[Job], *, workers: int | None = None, force: bool = False,
               progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Run (or reuse, selfprop/rundir.py) every job; return the summaries in the jobs' order.
    Every scene is checked before any runs, so a bad one costs nothing already computed.
    The costliest (disks x simulated time) start first, which balances the pool; a failing
    run stops the batch with its error once the runs in flight are done (the others'
    directories are kept, and reused on the next call)."""
    for job in jobs:
        check_scene(job.scene, 1, "pick another drive.driver")
    if workers is None:
        workers = os.cpu_count() or 1
    order = sorted(range(len(jobs)), key=lambda i: -step_cost(jobs[i].scene))
    out: dict[int, dict[str, Any]] = {}

    def done(i: int, summary: dict[str, Any]) -> None:
        out[i] = summary
        if progress is not None:
            progress(f"[{len(out)}/{len(jobs)}] {jobs[i].scene.name}: {summary.get('phase', '?')} "
                     f"({summary.get('wall_time_s', 0.0):.1f} s)")

    if workers <= 1 or len(jobs) <= 1:
        for i in order:
            done(i, _run_job(jobs[i], force))
    else:
        ctx = get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx,
                                 initializer=_die_with_parent, initargs=(os.getpid(),)) as pool:
            futures = {pool.submit(_run_job, jobs[i], force): i for i in order}
            for f in as_completed(futures):
                done(futures[f], f.result())
    return [out[i] for i in range(len(jobs))]
