"""7. What the dump path of ``selfprop analyze`` costs, next to the simulation that wrote the dump.

``selfprop bench analysis`` runs, for N = 400 and N = 20 000 disks
(C = 0.45, the study's gas), a short selfprop simulation that dumps frames, and prints:

* frames/s of the scan, of each reader engine (columnar, MDAnalysis) and of the full
  per-frame analysis (read + every observable), best of ``--repeats`` passes;
* the simulation's cost per step (LAMMPS's own "Loop time" times its "% CPU use", of a
  run without a dump);

Every cost is CPU time (``time.process_time`` for the analysis, loop time x CPU use for
LAMMPS), so the ratios hold on a machine that other jobs share; frames/s are per CPU second.
* the analysis-vs-simulation cost ratio at the default dump interval
  (:data:`DEFAULT_DUMP_EVERY` steps), per frame and for a whole run of the default length
  (t_equil + t_measure = 30 time units), fixed costs (velocity correlations, figures)
  included, and the dump interval at which analysis costs 10 % of the simulation.

No test times anything; the measured figures live in docs/benchmarks-analysis.md.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from selfprop.analysis import pipeline
from selfprop.analysis.dump import iter_frames, scan_dump
from selfprop.scene import resolve_dt, scene_from_dict
from selfprop.timing import read_timings
from selfprop.workflows.bench.common import finish, start
from selfprop.workflows.runs import run_scene

#: Scenes dump nothing by default; this is the interval the benchmark (and the docs) take as
#: the default when a dump is wanted: 1000 steps = 0.35 time units at the default dt = tc/20,
#: Y = 1e5, a few mean free times at C = 0.45, so successive frames are nearly independent.
DEFAULT_DUMP_EVERY = 1000
#: a run of the default scene: t_equil + t_measure
RUN_TIME = 30.0
SIZES = (400, 20_000)


@dataclass
class Measurement:
    N: int
    frames: int
    scan_s: float
    columnar_fps: float
    mdanalysis_fps: float
    analysis_fps: float  # read (columnar) + all per-frame observables
    corr_s: float  # one velocity-correlation evaluation
    figures_s: float
    sim_step_s: float
    dt: float

    def ratio_per_frame(self, dump_every: int = DEFAULT_DUMP_EVERY) -> float:
        return (1.0 / self.analysis_fps) / (self.sim_step_s * dump_every)

    def ratio_run(self, dump_every: int = DEFAULT_DUMP_EVERY, figures: bool = True) -> float:
        steps = RUN_TIME / self.dt
        frames = steps / dump_every
        analysis = frames / self.analysis_fps + min(frames, pipeline.CORR_MAX_FRAMES) * self.corr_s
        analysis += (self.figures_s if figures else 0.0) + self.scan_s * frames / self.frames
        return analysis / (steps * self.sim_step_s)

    def break_even(self, target: float = 0.10) -> float:
        """Dump interval (steps) at which the per-frame analysis costs ``target`` of the simulation."""
        return (1.0 / self.analysis_fps) / (target * self.sim_step_s)


def _scene(N: int, t_measure: float, dump_every: int) -> object:
    L = math.sqrt(N * math.pi * 0.25 / 0.45)
    return scene_from_dict({
        "name": f"bench{N}",
        "box": {"L": L},
        "disks": {"N": N, "seed": 1},
        "contact": {"Y": 1.0e5, "gamma": 1.0},
        "drive": {"a": 1.0},
        "run": {"t_equil": 0.0, "t_measure": t_measure},
        "output": {"dump_every": dump_every},
    })


def _best(fn: Callable[[], object], repeat: int) -> float:
    """Least CPU time of ``repeat`` calls."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def measure(N: int, work: Path, *, frames: int = 20, repeat: int = 3, sim_steps: int | None = None) -> Measurement:
    probe = _scene(N, 1.0, 0)
    dt = resolve_dt(probe)  # type: ignore[arg-type]
    # frames for the readers: a dump every 100 steps
    d_dump = work / f"dump{N}"
    run_scene(_scene(N, frames * 100 * dt, 100), d_dump)  # type: ignore[arg-type]
    # the simulation's own cost, without a dump
    steps = sim_steps or max(2000, int(8.0e6 / N))
    d_sim = work / f"sim{N}"
    run_scene(_scene(N, steps * dt, 0), d_sim)  # type: ignore[arg-type]
    sim = read_timings(d_sim / "log.lammps")[-1]
    if not math.isfinite(sim.cpu_s):
        raise RuntimeError(f"no '% CPU use' line in {d_sim / 'log.lammps'}")

    dump = d_dump / "dump.lammpstrj"
    scan_s = _best(lambda: scan_dump(dump), repeat)
    idx = scan_dump(dump)
    n = len(idx)
    col = _best(lambda: sum(1 for _ in iter_frames(idx, engine="columnar")), repeat)
    mda = _best(lambda: sum(1 for _ in iter_frames(idx, engine="mdanalysis")), max(1, repeat - 1))
    params = pipeline.RunParams(N=N, lx=idx.frames[0].lengths[0], ly=idx.frames[0].lengths[1], Y=1.0e5)
    rng = np.random.default_rng(0)

    def analyse(with_corr: bool) -> None:
        stats = pipeline.FrameStats()
        for f in iter_frames(idx):
            pipeline.process_frame(f, params, stats, with_corr=with_corr, rng=rng)

    full = _best(lambda: analyse(False), repeat)
    with_corr = _best(lambda: analyse(True), max(1, repeat - 1))
    out = work / f"analysis{N}"
    t0 = time.process_time()
    pipeline.analyze([d_dump], out)
    total = time.process_time() - t0
    t0 = time.process_time()
    pipeline.analyze([d_dump], out, make_figures=False)
    figures_s = max(total - (time.process_time() - t0), 0.0)
    return Measurement(
        N=N, frames=n, scan_s=scan_s, columnar_fps=n / col, mdanalysis_fps=n / mda, analysis_fps=n / full,
        corr_s=max(with_corr - full, 0.0) / n, figures_s=figures_s, sim_step_s=sim.cpu_s / sim.steps, dt=dt,
    )


def report(m: Measurement) -> str:
    lines = [
        f"N = {m.N} ({m.frames} frames)",
        f"  scan (index + completeness check)   {m.frames / m.scan_s:10.1f} frames/s",
        f"  read, columnar engine               {m.columnar_fps:10.1f} frames/s",
        f"  read, MDAnalysis engine             {m.mdanalysis_fps:10.1f} frames/s"
        f"   ({m.columnar_fps / m.mdanalysis_fps:.1f}x slower)",
        f"  read + all per-frame observables    {m.analysis_fps:10.1f} frames/s",
        f"  velocity correlation (one frame)    {m.corr_s * 1e3:10.1f} ms",
        f"  figures of one run                  {m.figures_s:10.2f} s",
        f"  simulation                          {m.sim_step_s * 1e3:10.4f} ms/step "
        f"({m.N / m.sim_step_s / 1e6:.1f} M atom-steps/s)",
        f"  dump every {DEFAULT_DUMP_EVERY} steps: analysis / simulation = "
        f"{100 * m.ratio_per_frame():.2f} % per frame, "
        f"{100 * m.ratio_run(figures=False):.1f} % per {RUN_TIME:g}-time-unit run without figures, "
        f"{100 * m.ratio_run():.1f} % with figures",
        f"  dump every 100 steps: {100 * m.ratio_per_frame(100):.1f} % per frame; 10 % is reached at a dump "
        f"every {m.break_even():.0f} steps",
    ]
    return "\n".join(lines)


def bench_analysis(workdir: Path, sizes: Sequence[int] = SIZES, *, frames: int = 20,
                   repeats: int = 3) -> dict[str, Any]:
    """:func:`measure` at each size, in workdir: one row per size, and its report lines."""
    res = start("analysis")
    ms = [measure(N, workdir / "analysis", frames=frames, repeat=repeats) for N in sizes]
    res["rows"] = [asdict(m) for m in ms]
    res["text"] = [report(m) for m in ms]
    return finish(res)
