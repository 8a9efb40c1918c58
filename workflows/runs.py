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
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd

from selfprop.analysis.summary import (
    Summary,
    current_summary,
    is_current,
    load_summary,
    measure_more,
    summary_of_run,
    write_summary,
)
from selfprop.errors import SceneError
from selfprop.layout import RUN_RECORD, SCENE_JSON, THERMO_TABLES
from selfprop.rundir import RunDir, run_files, scene_from_json, scene_of
from selfprop.scene import Scene
from selfprop.simulate import Outcome, extend, resume, simulate, simulate_in

log = logging.getLogger(__name__)


#: an extension measures at least this share of the run so far: the estimate of how much
#: longer to measure is a lower bound on short windows (their tau reads low), and each
#: extension is a LAMMPS start
MIN_EXTENSION = 0.5


def until_steady(outcome: Outcome, rd: RunDir, scene: Scene, **extend_kw: Any) -> Outcome:
    """A run measured until steady (``run.until_steady``), extended in place
    (selfprop.simulate.extend) until its window earns its verdict
    (selfprop.analysis.summary.measure_more), more time cannot help, or it reaches
    ``run.t_max``. Any other run is returned as it is."""
    if not scene.run.until_steady:
        return outcome
    while True:
        df = pd.read_parquet(outcome.directory / THERMO_TABLES[0])
        t_offset = outcome.record.get("t_offset")
        if t_offset is not None:
            df = df.assign(time=df["time"] - t_offset)
        enough, extra, reason = measure_more(df, scene)
        t_run = float(df["time"].iloc[-1])
        left = scene.run.t_max - t_run
        if enough or not math.isfinite(extra) or left <= 1e-9 * scene.run.t_max:
            return outcome
        extra = min(max(extra, MIN_EXTENSION * t_run), left)
        log.info("%s: %s; measuring %.3g time units longer (t = %.4g of at most %g)", outcome.directory, reason,
                 extra, t_run, scene.run.t_max)
        outcome = extend(rd, scene, extra, **extend_kw)


def summarized(outcome: Outcome, scene: Scene) -> Summary:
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
              on_reuse: Callable[[Summary], None] | None = None, progress: bool = False) -> Summary:
    """Render, run and summarise one scene in ``directory``; return the summary. A
    directory holding this identity's finished run is reused (``on_reuse(summary)`` is
    called); one holding anything else is refused unless ``force`` (selfprop.rundir).
    ``progress``: a progress line on stderr (selfprop.progress)."""
    outcome = simulate(scene, directory, np_ranks=np_ranks, inprocess=inprocess, template_dirs=template_dirs,
                       force=force, progress=progress)
    summary = _measured(outcome, scene, lambda: RunDir(outcome.directory, outcome.record["identity"],
                                                       writes=run_files(scene)),
                        np_ranks=np_ranks, inprocess=inprocess, template_dirs=template_dirs, progress=progress)
    if outcome.reused and on_reuse is not None:
        on_reuse(summary)
    return summary


def run_in(rd: RunDir, scene: Scene, **kwargs: Any) -> Summary:
    """:func:`selfprop.simulate.simulate_in`, measured until steady where the scene asks
    for it, and the summary of what it ran (or found)."""
    outcome = simulate_in(rd, scene, **kwargs)
    extend_kw = {k: kwargs[k] for k in ("np_ranks", "inprocess", "reuse", "template_dirs", "csv") if k in kwargs}
    return _measured(outcome, scene, lambda: rd, **extend_kw)


def _measured(outcome: Outcome, scene: Scene, rundir: Callable[[], RunDir], **extend_kw: Any) -> Summary:
    """The summary of a core run's outcome, measured until steady where the scene asks for
    it: a finished run whose summary is current is taken as it is; one that just ran, or
    whose summary an edited analysis made stale, first goes through :func:`until_steady`
    (which extends it only if its window has not earned its verdict). ``rundir`` makes the
    run directory an extension writes through, only when one is needed."""
    if not (outcome.reused and is_current(load_summary(outcome.directory), outcome.record)):
        outcome = until_steady(outcome, rundir(), scene, **extend_kw)
    return summarized(outcome, scene)


def finished_summary(rd: RunDir, scene: Scene) -> Summary | None:
    """The current summary of this identity's finished run in ``rd``, or None."""
    record = rd.finished()
    if record is None:
        return None
    return summarized(Outcome(rd.path, record, True), scene)


def resume_run(directory: str | Path, *, np_ranks: int = 1, inprocess: bool = False,
               progress: bool = False) -> Summary:
    """Continue a killed run (selfprop.simulate.resume); return the summary of the whole run."""
    scene, outcome = resume(directory, np_ranks=np_ranks, inprocess=inprocess, progress=progress)
    return summarized(outcome, scene)


def load_run_summary(directory: str | Path) -> Summary | None:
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


def extend_run(directory: str | Path, t_extra: float, *, np_ranks: int = 1, progress: bool = False,
               key: str = "--extend") -> Summary:
    """Measure the finished run in ``directory`` ``t_extra`` time units longer, in place
    (selfprop.simulate.extend: it needs the run's final restart file); return the summary
    of the whole, longer run. The run keeps its identity."""
    d = Path(directory)
    if not (d / SCENE_JSON).is_file() or not (d / RUN_RECORD).is_file():
        raise SceneError(key, str(d), "holds no finished selfprop run", "give the directory of a finished run")
    if not (isinstance(t_extra, int | float) and math.isfinite(t_extra) and t_extra > 0):
        raise SceneError("--by", t_extra, "must be a time > 0", "give the time units to add, e.g. --by 50")
    scene = scene_from_json(d / SCENE_JSON, key)
    info = scene_of(d)
    folders = info.get("templates", {}).get("folders", []) if isinstance(info.get("templates"), dict) else []
    rd = RunDir(d, str(info.get("identity", "")), key=key,
                writes=run_files(scene, final_restart=True, csv=(d / THERMO_TABLES[1]).exists()))
    outcome = extend(rd, scene, float(t_extra), np_ranks=np_ranks, template_dirs=[Path(f) for f in folders] or None,
                     csv=(d / THERMO_TABLES[1]).exists(), progress=progress)
    return summarized(outcome, scene)
