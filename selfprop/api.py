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

    from selfprop.scene import Scene
    from selfprop.workflows.sweep import SweepResult, SweepSpec


@dataclass(frozen=True)
class RunResult:
    """A finished run: its directory and its summary (summary.json: the averages with
    ``_err``, the verdict ``steady``, ``warnings``, ``failed``, the phase, ...); the thermo
    table is read from thermo.parquet when first asked for."""

    directory: Path
    summary: dict[str, Any]

    @functools.cached_property
    def thermo(self) -> pd.DataFrame:
        """One row per thermo step (thermo.parquet)."""
        import pandas as pd

        from selfprop.rundir import THERMO_TABLES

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
        """The result of the finished run in ``directory``."""
        from selfprop.rundir import load_summary

        d = Path(directory)
        summary = load_summary(d)
        if summary is None:
            raise SceneError("directory", str(d), "holds no finished run (no summary.json)",
                             "give the directory of a finished selfprop run, or run it first")
        return cls(d, summary)


def _scene(scene: Scene | str | Path) -> Scene:
    if isinstance(scene, str | Path):
        from selfprop.cli import load_scene_file

        return load_scene_file(str(scene))
    return scene


def run(scene: Scene | str | Path, directory: str | Path, *, np_ranks: int = 1, force: bool = False,
        templates: Sequence[str | Path] | None = None, progress: bool = True) -> RunResult:
    """Run a scene (a ``Scene``, a scene TOML file or a run's scene.json) in ``directory``,
    as ``selfprop run`` does: a directory holding this scene's finished run is reused, one
    holding anything else is refused unless ``force``. ``progress``: the progress line on
    stderr (plain lines when stderr is no terminal)."""
    from selfprop.run import run_scene

    summary = run_scene(_scene(scene), directory, np_ranks=np_ranks, force=force, progress=progress,
                        template_dirs=[Path(t) for t in templates] if templates else None)
    return RunResult(Path(directory), summary)


def sweep(spec: SweepSpec | dict[str, Any] | str | Path, directory: str | Path, *, workers: int | None = None,
          scheduler: str | None = None, np_ranks: int = 1, force: bool = False,
          progress: bool = True) -> SweepResult:
    """Run a sweep (a ``SweepSpec``, the dict of a sweep file, or a sweep TOML file) into
    ``directory``, as ``selfprop sweep`` does; the result's ``.table`` is sweep.parquet
    (one row per step, ``path`` its run directory), ``.failures`` the failed chains."""
    from selfprop.workflows.sweep import SweepSpec, load_sweep, run_sweep, sweep_from_dict

    if isinstance(spec, str | Path):
        spec = load_sweep(spec)
    elif not isinstance(spec, SweepSpec):
        spec = sweep_from_dict(spec)
    return run_sweep(spec, directory, force=force, workers=workers, scheduler=scheduler, np_ranks=np_ranks,
                     progress=progress)


def analyze(inputs: str | Path | Sequence[str | Path], out: str | Path, *, figures: bool = True,
            every: int = 1, **overrides: Any) -> pd.DataFrame:
    """Analyse run directories, logs or dumps, as ``selfprop analyze`` does; write OUT/
    (summary tables, and per run its tables and figures); return the summary table, one
    row per run. ``overrides``: the parameters a foreign run's files do not give
    (selfprop.analysis.pipeline.Overrides: Y, gamma, a, dt, R, t_equil, ...)."""
    import dataclasses

    from selfprop.analysis.pipeline import Overrides
    from selfprop.analysis.pipeline import analyze as analyze_runs

    known = [f.name for f in dataclasses.fields(Overrides)]
    for key in overrides:
        if key not in known:
            raise SceneError(key, overrides[key], "is not an analysis parameter", f"give one of {', '.join(known)}")
    items = [inputs] if isinstance(inputs, str | Path) else list(inputs)
    return analyze_runs(items, out, over=Overrides(**overrides) if overrides else None, every=every,
                        make_figures=figures)


def reproduce(mode: str, out: str | Path, *, workers: int | None = None, scheduler: str | None = None,
              force: bool = False, movie: bool = False, progress: bool = True) -> dict[str, Any]:
    """The study's experiments, as ``selfprop reproduce``: ``mode`` "quick" or "full";
    writes the figures, report.md and report.json to ``out``; returns the report."""
    from selfprop.workflows.studies.reproduce import reproduce as reproduce_study

    if mode not in ("quick", "full", "smoke"):  # before the output directory is made
        raise SceneError("mode", mode, "is not a reproduction", "give 'quick' (minutes) or 'full' (the study's)")
    return reproduce_study(mode, out, force=force, workers=workers, scheduler=scheduler, progress=progress,
                           movie=movie)


def explore(out: str | Path, sections: Sequence[str] | None = None, *, workers: int | None = None,
            force: bool = False, progress: bool = True) -> dict[str, Any]:
    """The explorations beyond the study, as ``selfprop explore`` (docs/explorations.md):
    ``sections`` among selfprop.workflows.studies.explore.SECTIONS (None: all); returns the record
    of explore.json (each section's wall time; its numbers in OUT/SECTION/results.json)."""
    import sys

    from selfprop.workflows.studies.explore import SECTIONS
    from selfprop.workflows.studies.explore import explore as run_explorations

    return run_explorations(out, list(SECTIONS if sections is None else sections), workers=workers, force=force,
                            progress=(lambda m: print(f"selfprop: {m}", file=sys.stderr, flush=True)) if progress
                            else None)
