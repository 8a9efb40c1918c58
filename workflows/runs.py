"""A run and its summary: the core run (selfprop.simulate: LAMMPS's outputs and run.json)
composed with the analysis's summary (selfprop.analysis.summary: summary.json). What
``selfprop run``, ``run --resume``, seed ensembles, sweep steps and the studies call.

A finished run of the same identity is reused; its summary is reused too when the
analysis is the same, else re-derived from the run's files without LAMMPS (and logged),
so an edited analysis rule re-analyses every cached run, and an edited report, help text
or figure changes nothing at all.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd

from selfprop.analysis.summary import current_summary, summary_of_run, write_summary
from selfprop.layout import RUN_RECORD, SCENE_JSON, THERMO_TABLES
from selfprop.rundir import RunDir, scene_from_json
from selfprop.scene import Scene
from selfprop.simulate import Outcome, resume, simulate, simulate_in

log = logging.getLogger(__name__)


def summarized(outcome: Outcome, scene: Scene) -> dict[str, Any]:
    """The summary of a core run's outcome: computed from its table for a run that just
    ran, the current one (re-derived where the analysis changed) for a reused run."""
    if outcome.reused:
        summary, derived = current_summary(outcome.directory, scene, outcome.record)
        if derived:
            log.info("%s: finished run reused, its summary re-derived from its files (the analysis changed)",
                     outcome.directory)
        return summary
    df = pd.read_parquet(outcome.directory / THERMO_TABLES[0])
    summary = summary_of_run(df, scene, outcome.record)
    write_summary(outcome.directory, summary)
    return summary


def run_scene(scene: Scene, directory: str | Path, *, np_ranks: int = 1, inprocess: bool = False,
              template_dirs: list[Path] | None = None, force: bool = False,
              on_reuse: Callable[[dict[str, Any]], None] | None = None, progress: bool = False) -> dict[str, Any]:
    """Render, run and summarise one scene in ``directory``; return the summary. A
    directory holding this identity's finished run is reused (``on_reuse(summary)`` is
    called); one holding anything else is refused unless ``force`` (selfprop.rundir).
    ``progress``: a progress line on stderr (selfprop.progress)."""
    outcome = simulate(scene, directory, np_ranks=np_ranks, inprocess=inprocess, template_dirs=template_dirs,
                       force=force, progress=progress)
    summary = summarized(outcome, scene)
    if outcome.reused and on_reuse is not None:
        on_reuse(summary)
    return summary


def run_in(rd: RunDir, scene: Scene, **kwargs: Any) -> dict[str, Any]:
    """:func:`selfprop.simulate.simulate_in` and the summary of what it ran (or found)."""
    return summarized(simulate_in(rd, scene, **kwargs), scene)


def finished_summary(rd: RunDir, scene: Scene) -> dict[str, Any] | None:
    """The current summary of this identity's finished run in ``rd``, or None."""
    record = rd.finished()
    if record is None:
        return None
    return summarized(Outcome(rd.path, record, True), scene)


def resume_run(directory: str | Path, *, np_ranks: int = 1, inprocess: bool = False,
               progress: bool = False) -> dict[str, Any]:
    """Continue a killed run (selfprop.simulate.resume); return the summary of the whole run."""
    scene, outcome = resume(directory, np_ranks=np_ranks, inprocess=inprocess, progress=progress)
    return summarized(outcome, scene)


def load_run_summary(directory: str | Path) -> dict[str, Any] | None:
    """The current summary of the finished run in ``directory`` (re-derived where the
    analysis changed), or None when it holds no finished selfprop run."""
    d = Path(directory)
    if not (d / RUN_RECORD).is_file() or not (d / SCENE_JSON).is_file():
        return None
    rd = RunDir(d, "")
    record = rd.recorded()
    if record is None:
        return None
    return summarized(Outcome(d, record, True), scene_from_json(d / SCENE_JSON))
