"""The noise model's stationary gamma_c: every gamma step starts from a fresh drive angle.

    selfprop explore noise-stationary -o ROOT        (DIR = ROOT/noise-stationary)

In the gamma_c sweeps of docs/explorations.md section 3.1 the angle theta_i between a disk's
force and its velocity (fix selfprop's noise) starts at 0 in a chain's first step and
travels with the chain through its restart files, so its spread sqrt(2 D_r t) grows with the
chain's age, and a leg's gamma_c mixes gamma with the age of theta. Here every step is a run
of its own that starts from the previous step's final positions and velocities (``disks.init
= "from_run"``: the last frame of its dump) with theta back at 0 (a new fix), and is
equilibrated for ``EQUIL_TIMES / D_r`` before its ``T_MEASURE`` units of measurement, so that
theta has spread to its stationary (uniform) distribution whatever the chain's age. Each step
takes its own noise seed (1000 seed + its index), so that no two steps replay one noise.

gamma goes up from 1 to 11 in steps of 2 and back down (:data:`GAMMAS`), D_r in
:data:`NOISES`, seeds 1-3, on the common scene of the explorations (L = 15, C = 0.45, a = 5).
gamma_c of each leg is the phase diagram's rule (analysis/phase.py ``ensemble_transitions``:
the seeds' mean, their spread as the error, every window fitted), a bound where no seed
crossed. DIR/runs holds every run (reused on a rerun by the same code); results.json and
results.md the legs and the seed-mean |order| and En of every step.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selfprop.analysis.phase import add_phases, ensemble_transitions
from selfprop.mapping import to_lammps
from selfprop.scene import Scene, scene_from_dict
from selfprop.workflows.executor import run_tasks
from selfprop.workflows.runs import run_scene
from selfprop.workflows.spec import leg_sequence
from selfprop.workflows.studies.explore_density_every import COMMON_SCENE

NOISES = (0.01, 0.03, 0.1)
SEEDS = (1, 2, 3)
#: equilibration of every step, in units of 1/D_r: theta's spread sqrt(2 D_r t) is 2.4 rad
#: after 3/D_r, where the mean of cos(theta) over its distribution is exp(-3) = 0.05: near uniform
EQUIL_TIMES = 3.0
T_MEASURE = 20.0
GAMMAS = (1.0, 3.0, 5.0, 7.0, 9.0, 11.0)
#: a step's noise seed: SEED_STRIDE * the chain's seed + the step's index
SEED_STRIDE = 1000


def sequence(gammas: Sequence[float] = GAMMAS) -> list[tuple[str, float]]:
    """(direction, gamma) of a chain's steps: up, then down from below the top, as a sweep's."""
    return leg_sequence(gammas, "up_down")


def step_scene(noise: float, seed: int, index: int, direction: str, gamma: float, start: Path | None,
               t_measure: float = T_MEASURE, base: dict[str, Any] | None = None) -> Scene:
    """One step: the common scene at gamma, equilibrated EQUIL_TIMES / noise, starting from
    ``start``'s final state (None: the chain's first step, from RSA), dumping its first and
    last frames only (the next step starts from the last)."""
    d = copy.deepcopy(base or COMMON_SCENE)
    d["name"] = f"D{noise:g}-s{seed}-{index:02d}-{direction}-{gamma:g}"
    d["contact"]["gamma"] = gamma
    d["drive"]["noise"] = noise
    d["disks"]["seed"] = SEED_STRIDE * seed + index
    if start is not None:
        d["disks"].update(init="from_run", from_run=str(start))
    d["run"].update(t_equil=EQUIL_TIMES / noise, t_measure=t_measure)
    scene = scene_from_dict(d)
    p = to_lammps(scene)
    return scene.with_updates({"output.dump_every": p.n_equil + p.n_measure})


def run_chain(task: tuple[float, int, str], tick: Any = None, *, t_measure: float = T_MEASURE,
              gammas: Sequence[float] = GAMMAS, base: dict[str, Any] | None = None,
              force: bool = False) -> list[dict[str, Any]]:
    """Every step of one (D_r, seed) chain, in order, each from the one before; the rows of
    its table (the step's summary with its chain, direction and gamma). ``tick``: the
    executor's progress callback, unused (a chain reports when it is done)."""
    noise, seed, out = task
    rows: list[dict[str, Any]] = []
    start: Path | None = None
    for index, (direction, gamma) in enumerate(sequence(gammas)):
        scene = step_scene(noise, seed, index, direction, gamma, start, t_measure, base)
        directory = Path(out) / "runs" / scene.name
        summary = run_scene(scene, directory, force=force)
        rows.append({**summary, "chain": f"D{noise:g}-s{seed}", "direction": direction, "gamma": gamma,
                     "value": gamma, "index": index, "grid_noise": noise, "grid_seed": seed})
        start = directory
    return rows


def run_all(out: Path, noises: Sequence[float] = NOISES, seeds: Sequence[int] = SEEDS, *,
            workers: int | None = None, force: bool = False, t_measure: float = T_MEASURE,
            gammas: Sequence[float] = GAMMAS, base: dict[str, Any] | None = None,
            progress: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Every chain, ``workers`` at a time (the longest first): one table of every step."""
    for noise in noises:  # every scene of every chain's first step validated before any runs
        for seed in seeds:
            step_scene(noise, seed, 0, "up", min(gammas), None, t_measure, base)
    tasks = sorted(((float(n), int(s), str(out)) for n in noises for s in seeds), key=lambda t: t[0])
    fn = functools.partial(run_chain, t_measure=t_measure, gammas=tuple(gammas), base=base, force=force)
    rows: list[dict[str, Any]] = []
    for _, chain_rows in run_tasks(fn, tasks, workers=workers or 1):
        rows += chain_rows
        if progress is not None:
            progress(f"{chain_rows[0]['chain']}: {len(chain_rows)} steps")
    return add_phases(pd.DataFrame(rows))


def legs(table: pd.DataFrame) -> list[dict[str, Any]]:
    """gamma_c of every (D_r, leg) over the seeds, every window fitted."""
    out = []
    for noise, sub in table.groupby("grid_noise"):
        for e in ensemble_transitions(sub.assign(steady=True)):
            out.append({**e.to_dict(), "noise": float(noise)})
    return sorted(out, key=lambda r: (r["noise"], r["direction"] != "up"))


def step_means(table: pd.DataFrame) -> pd.DataFrame:
    """The seeds' mean |order| and En (with the standard error) of every (D_r, leg, gamma)."""
    t = table.assign(abs_order=table["order"].abs())
    g = t.groupby(["grid_noise", "direction", "gamma"], sort=False)
    out = g.agg(abs_order=("abs_order", "mean"), abs_order_sd=("abs_order", "std"), En=("En", "mean"),
                En_sd=("En", "std"), n=("abs_order", "size"),
                vortices=("phase", lambda p: int((p == "vortex").sum()))).reset_index()
    out["abs_order_err"] = out["abs_order_sd"] / np.sqrt(out["n"])
    out["En_err"] = out["En_sd"] / np.sqrt(out["n"])
    return out.drop(columns=["abs_order_sd", "En_sd"])


def markdown(leg_records: Sequence[dict[str, Any]], means: pd.DataFrame) -> str:
    lines = ["| D_r | t_equil | leg | γc ± err | per seed | found |", "|---|---|---|---|---|---|"]
    for r in leg_records:
        gc = (f"{r['gamma_c']:.2f} ± {r['gamma_c_err']:.2f}" if r["found"]
              else f"{'>' if r['bound'] == 'above' else '<'} {r['gamma_c']:g} (bound)")
        seeds = ", ".join(f"{x:.2f}" for x in r["gamma_c_seeds"])
        lines.append(f"| {r['noise']:g} | {EQUIL_TIMES / r['noise']:g} | {r['direction']} | {gc} | {seeds} | "
                     f"{r['n_found']} of {r['n_seeds']} |")
    lines += ["", "| D_r | leg | γ | \\|order\\| (seed mean ± s.e.) | En | vortex in |", "|---|---|---|---|---|---|"]
    for _, m in means.iterrows():
        lines.append(f"| {m['grid_noise']:g} | {m['direction']} | {m['gamma']:g} | {m['abs_order']:.3f} ± "
                     f"{m['abs_order_err']:.3f} | {m['En']:.2f} ± {m['En_err']:.2f} | {m['vortices']} of {m['n']} |")
    return "\n".join(lines) + "\n"
