"""Independent scenes, each in its own run directory: the runs of the explorations
(workflows/studies/explore.py), which are not chains of a continuation. Each is a task of
the workflows' one executor (selfprop.workflows.executor), as a sweep's chain is."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from selfprop.analysis.summary import Summary
from selfprop.scene import Scene
from selfprop.simulate import check_scene
from selfprop.workflows.chain import OnStep, step_cost
from selfprop.workflows.executor import default_workers, run_tasks
from selfprop.workflows.runs import run_scene


@dataclass(frozen=True)
class Job:
    scene: Scene
    directory: Path
    template_dirs: tuple[Path, ...] = ()


def _run_job(job: Job, tick: OnStep | None, force: bool) -> Summary:
    return run_scene(job.scene, job.directory, template_dirs=list(job.template_dirs) or None, force=force)


def run_scenes(jobs: Sequence[Job], *, workers: int | None = None, force: bool = False,
               progress: Callable[[str], None] | None = None) -> list[Summary]:
    """Run (or reuse, selfprop/rundir.py) every job; return the summaries in the jobs' order.
    Every scene is checked before any runs, so a bad one costs nothing already computed.
    The costliest (disks x simulated time) start first, which balances the pool; a failing
    run stops the batch with its error once the runs in flight are done (the others'
    directories are kept, and reused on the next call)."""
    for job in jobs:
        check_scene(job.scene, 1, "pick another drive.driver")
    if workers is None:
        workers = default_workers()
    order = sorted(range(len(jobs)), key=lambda i: -step_cost(jobs[i].scene))
    out: dict[int, Summary] = {}
    task = functools.partial(_run_job, force=force)
    for k, summary in run_tasks(task, [jobs[i] for i in order], workers=workers):
        i = order[k]
        out[i] = summary
        if progress is not None:
            progress(f"[{len(out)}/{len(jobs)}] {jobs[i].scene.name}: {summary.get('phase', '?')} "
                     f"({summary.get('wall_time_s', 0.0):.1f} s)")
    return [out[i] for i in range(len(jobs))]
