"""The Python API that ``import selfprop`` offers (docs/api.md): a run, a sweep, an
analysis and the reproduction as function calls, each the same call the command line
makes. ``selfprop/__init__.py`` exports these names lazily, so that importing the
package stays free of pandas, matplotlib, LAMMPS and MDAnalysis.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from selfprop.errors import SceneError

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from selfprop.analysis.summary import Summary
    from selfprop.scene import Scene
    from selfprop.workflows.spec import SweepSpec
    from selfprop.workflows.sweep import SweepResult


@dataclass(frozen=True)
class RunResult:
    """A finished run: its directory and its summary (summary.json: the averages with
    ``_err``, the verdict ``steady``, ``warnings``, ``failed``, the phase, ...); the thermo
    table is read from thermo.parquet when first asked for."""

    directory: Path
    summary: Summary

    @functools.cached_property
    def thermo(self) -> pd.DataFrame:
        """One row per thermo step (thermo.parquet)."""
        import pandas as pd

        from selfprop.layout import THERMO_TABLES

        return pd.read_parquet(self.directory / THERMO_TABLES[0])

    @property
    def steady(self) -> bool | None:
        """Whether the measured window passed every test of analysis/verdict.py: True, False
        (a test failed), or None (too short to judge, or nothing judged: ``summary['steady_note']``
        says which)."""
        value = self.summary.get("steady", False)
        return None if value is None else bool(value)

    @property
    def warnings(self) -> list[str]:
        """Why the window is not steady (or what else its numbers need), one sentence each."""
        return list(self.summary.get("warnings", []))

    @classmethod
    def load(cls, directory: str | Path) -> RunResult:
        """The result of the finished run in ``directory`` (its summary re-derived from its
        files where the analysis changed since)."""
        from selfprop.workflows.runs import load_run_summary

        d = Path(directory)
        summary = load_run_summary(d)
        if summary is None:
            raise SceneError("directory", str(d), "holds no finished run (no run.json)",
                             "give the directory of a finished selfprop run, or run it first")
        return cls(d, summary)


def _scene(scene: Scene | dict[str, Any] | str | Path) -> Scene:
    """A scene given to the API, validated as the command line validates a scene file:
    a ``Scene`` (checked again: its fields may have been changed since it was made), the
    dict of a scene file, or the path of a scene TOML file or of a run's scene.json."""
    from selfprop.scene import Scene, scene_from_dict

    if isinstance(scene, str | Path):
        from selfprop.rundir import load_scene_file

        return load_scene_file(str(scene))
    if isinstance(scene, Scene):
        return scene_from_dict(scene.to_dict())
    if isinstance(scene, dict):
        return scene_from_dict(scene)
    raise SceneError("scene", scene, f"is a {type(scene).__name__}, not a scene",
                     "give a Scene (selfprop.load_scene), the dict of a scene file, or the path of a scene TOML file")


def run(scene: Scene | dict[str, Any] | str | Path, directory: str | Path, *, np_ranks: int = 1,
        force: bool = False, templates: Sequence[str | Path] | None = None, progress: bool = True) -> RunResult:
    """Run a scene (a ``Scene``, the dict of a scene file, a scene TOML file or a run's
    scene.json) in ``directory``, as ``selfprop run`` does: a directory holding this
    scene's finished run is reused, one holding anything else is refused unless
    ``force``. ``progress``: the progress line on stderr (plain lines when stderr is no
    terminal). Bad input raises SceneError (a ValueError) before anything runs."""
    from selfprop.files import check_path, writable_dir
    from selfprop.simulate import output_bytes
    from selfprop.workflows.runs import run_scene

    sc = _scene(scene)
    _ranks(np_ranks)
    out = writable_dir(directory, need_bytes=output_bytes(sc), key="directory")
    dirs = [check_path("templates", t) for t in templates] if templates else None
    summary = run_scene(sc, out, np_ranks=np_ranks, force=force, progress=progress, template_dirs=dirs)
    return RunResult(out, summary)


def _ranks(np_ranks: Any) -> None:
    if isinstance(np_ranks, bool) or not isinstance(np_ranks, int) or np_ranks < 1:
        raise SceneError("np_ranks", np_ranks, "must be an integer >= 1", "give the number of MPI ranks, e.g. 2")


def sweep(spec: SweepSpec | dict[str, Any] | str | Path, directory: str | Path, *, workers: int | None = None,
          scheduler: str | None = None, np_ranks: int = 1, force: bool = False,
          progress: bool = True) -> SweepResult:
    """Run a sweep (a ``SweepSpec``, the dict of a sweep file, or a sweep TOML file) into
    ``directory``, as ``selfprop sweep`` does; the result's ``.table`` is sweep.parquet
    (one row per step, ``path`` its run directory), ``.failures`` the failed chains."""
    from selfprop.files import writable_dir
    from selfprop.workflows.options import check_scheduler, check_workers
    from selfprop.workflows.spec import SweepSpec, load_sweep, sweep_from_dict
    from selfprop.workflows.sweep import run_sweep

    check_workers(workers)
    _ranks(np_ranks)
    if isinstance(spec, str | Path):
        spec = load_sweep(spec)
    elif isinstance(spec, dict):
        spec = sweep_from_dict(spec)
    elif not isinstance(spec, SweepSpec):
        raise SceneError("spec", spec, f"is a {type(spec).__name__}, not a sweep",
                         "give a SweepSpec, the dict of a sweep file, or the path of a sweep TOML file")
    out = writable_dir(directory, key="directory")
    check_scheduler(scheduler)
    return run_sweep(spec, out, force=force, workers=workers, scheduler=scheduler, np_ranks=np_ranks,
                     progress=progress)


def analyze(inputs: str | Path | Sequence[str | Path], out: str | Path, *, figures: bool = True,
            every: int = 1, force: bool = False, **overrides: Any) -> pd.DataFrame:
    """Analyse run directories, logs or dumps, as ``selfprop analyze`` does; write OUT/
    (summary tables, and per run its tables and figures); return the summary table, one
    row per run. ``overrides``: the parameters a foreign run's files do not give
    (selfprop.analysis.pipeline.Overrides: Y, gamma, a, dt, R, t_equil, ...). ``force``:
    write into an OUT holding files selfprop did not write (they are kept)."""
    import dataclasses

    from selfprop.analysis.pipeline import Overrides, check_options
    from selfprop.analysis.pipeline import analyze as analyze_runs
    from selfprop.files import writable_dir

    known = [f.name for f in dataclasses.fields(Overrides)]
    for key in overrides:
        if key not in known:
            raise SceneError(key, overrides[key], "is not an analysis parameter", f"give one of {', '.join(known)}")
    over = check_options(Overrides(**overrides), every)
    if isinstance(inputs, str | Path):
        items: list[Any] = [inputs]
    elif isinstance(inputs, Sequence):
        items = list(inputs)
    else:
        raise SceneError("inputs", inputs, f"is a {type(inputs).__name__}, not a path or a list of paths",
                         "give a run directory or file, or a list of them")
    return analyze_runs(items, writable_dir(out, key="out"), over=over, every=every, make_figures=figures,
                        force=force)


def reproduce(mode: str, out: str | Path, *, workers: int | None = None, scheduler: str | None = None,
              force: bool = False, movie: bool = False, progress: bool = True) -> dict[str, Any]:
    """The study's experiments, as ``selfprop reproduce``: ``mode`` "quick" or "full";
    writes the figures, report.md and report.json to ``out``; returns the report."""
    from selfprop.files import writable_dir
    from selfprop.workflows.options import check_scheduler, check_workers
    from selfprop.workflows.studies.reproduce import reproduce as reproduce_study

    if mode not in ("quick", "full", "smoke"):  # before the output directory is made
        raise SceneError("mode", mode, "is not a reproduction", "give 'quick' (minutes) or 'full' (the study's)")
    check_workers(workers)
    check_scheduler(scheduler)
    out = writable_dir(out, key="out")
    return reproduce_study(mode, out, force=force, workers=workers, scheduler=scheduler, progress=progress,
                           movie=movie)


def explore(out: str | Path, sections: Sequence[str] | None = None, *, workers: int | None = None,
            force: bool = False, progress: bool = True) -> dict[str, Any]:
    """The explorations beyond the study, as ``selfprop explore`` (docs/explorations.md):
    ``sections`` among selfprop.workflows.studies.explore.SECTIONS (None: all); returns the record
    of explore.json (each section's wall time; its numbers in OUT/SECTION/results.json)."""
    import sys

    from selfprop.files import writable_dir
    from selfprop.workflows.options import check_workers
    from selfprop.workflows.studies.explore import SECTIONS
    from selfprop.workflows.studies.explore import explore as run_explorations

    check_workers(workers)
    out = writable_dir(out, key="out")

    return run_explorations(out, list(SECTIONS if sections is None else sections), workers=workers, force=force,
                            progress=(lambda m: print(f"selfprop: {m}", file=sys.stderr, flush=True)) if progress
                            else None)


def export(source: str | Path, output: str | Path, *, every: int = 1, radius: float | None = None,
           dt: float | None = None, force: bool = False) -> Path:
    """Write the dump of ``source`` (a run directory, a dump or a GSD file) as ``output``,
    a ``.gsd`` file (HOOMD-blue's format: OVITO, freud and ``gsd.hoomd.open`` read it) or
    an ``.extxyz`` file, as ``selfprop export`` does; returns the path written. An
    existing ``output`` is replaced only with ``force``."""
    from selfprop.analysis.export import export_trajectory

    return export_trajectory(source, output, every=every, radius=radius, dt=dt, force=force).path


def plot(sweep_dir: str | Path) -> Figure:
    """E, |M| and the order parameter of a finished sweep's steps against its continuation
    value, per chain and leg, vortex steps filled, with error bars, as ``selfprop plot``
    draws it; a matplotlib Figure (no pyplot state: ``fig.savefig(...)``, or show it in a notebook)."""
    from selfprop.workflows.sweep import plot_sweep

    return plot_sweep(sweep_dir)
