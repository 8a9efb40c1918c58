"""The accuracy-cost study behind the default time step (``selfprop accuracy``).

For dt = t_c/k (t_c = pi/sqrt(2Y), the undamped pair contact time) and each integrator
(LAMMPS velocity-Verlet, ``fix gear3``) it measures

* binary collisions, disk-disk and disk-wall, at several gamma: restitution e,
  dissipation d = 1 - e and contact time t_c against :mod:`selfprop.mapping`'s analytic
  values. Each collision is repeated at ``n_phases`` start times spread uniformly over
  one step, because a contact switches its force on and off between steps: the error of
  one collision has a part of first order in dt whose sign depends on that phase, and
  which averages out over the random phases of a gas. The *bias* (mean over phases) is
  what shifts steady states; the *spread* (largest single error) is reported too.
  e is read from the velocities after separation, t_c from the free flights before and
  after the contact extrapolated to the touching distance, so neither needs
  interpolation between steps.
* steady states (a disordered gas and a vortex): the bias of E, <|M|> and the mean
  number of contacts from paired runs (:func:`run_paired`, :func:`paired_bias`): each
  seed's equilibrated state continued at every k, the difference to the finest k taken
  per seed, its mean and standard error over seeds, so that the error is the seed
  scatter of the difference and noise is not mistaken for bias. The long runs' absolute
  levels against the inverse-variance mean of the finest runs stay in states.csv
  (:func:`compare_to_reference`);
* the energy-balance residual (injected - dissipated - dE) / throughput of a short
  continuation (from the long run's restart file) sampled at every step, with its error;
* cost: the CPU time of LAMMPS's loop per simulated time unit (and per disk and time
  unit) of each long run's deck, continued from its final state for ``cost_steps``
  steps, ``cost_repeats`` times interleaved with every other deck of the study
  (:func:`measure_costs`): the median, with the range of the repeats. Timed apart from
  the long runs, which share the machine with each other (``--jobs``), so that cost
  doubles when the step count doubles and not when a neighbour starts.

:func:`dt_rule` picks, per integrator, the cheapest k whose deterministic errors
(collision biases, energy balance) are below the tolerance and whose steady-state
averages are not significantly above it (|err| - 2 sigma < tol), for that k and every
finer one.

:func:`run_stiffness` (``python -m selfprop.workflows.studies.accuracy stiffness OUT``) moves the
stiffness Y at fixed restitution (gamma ~ sqrt(Y)) with the same paired runs, and brackets
the transition against Y.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selfprop import mapping
from selfprop.analysis.balance import energy_balance
from selfprop.analysis.stats import Estimate
from selfprop.analysis.steady import classify_phase
from selfprop.analysis.verdict import exclusion_note, judge_table
from selfprop.deck import LOG_NAME, render_deck, write_deck
from selfprop.engine import open_lammps
from selfprop.errors import RunError
from selfprop.files import NULL_REASONS, finite_or_null, write_json
from selfprop.run import run_in, run_scene
from selfprop.rundir import DECK_NAME, RunDir, identity, physics_of, scene_identity
from selfprop.scene import Scene, scene_from_dict, tc_undamped
from selfprop.timing import Case, interleave, loop_time, median

INTEGRATORS = ("verlet", "gear3")


@dataclass(frozen=True)
class StatePoint:
    """One steady state of the study (the paper's parameters)."""

    name: str
    L: float
    C: float
    a: float
    gamma: float
    #: a vortex: <|M|> is its order parameter and enters the dt rule; in the disordered
    #: phase <|M|> only measures fluctuations (~10 % noise here) and is reported alone
    ordered: bool = False


@dataclass(frozen=True)
class StudyConfig:
    k_values: tuple[int, ...] = (5, 10, 20, 50, 100, 200)
    integrators: tuple[str, ...] = INTEGRATORS
    collision_gammas: tuple[float, ...] = (1.0, 5.0, 11.0)
    n_phases: int = 64
    state_points: tuple[StatePoint, ...] = (
        StatePoint("gas", 15.0, 0.45, 5.0, 2.0),
        StatePoint("vortex", 15.0, 0.45, 5.0, 10.0, ordered=True),
    )
    t_equil: float = 10.0
    #: the long runs start the energy-balance and timing continuations and give absolute
    #: levels (states.csv); the biases come from the paired runs
    t_measure: float = 10.0
    Y: float = 1.0e5
    R: float = 0.5
    seed: int = 7
    tolerance: float = 0.01
    #: length of the every-step-sampled continuation that measures the energy balance
    t_balance: float = 5.0
    #: its thermo rows per undamped contact time
    balance_rows_per_tc: float = 2.0
    #: the timed continuation of each long run, and its interleaved repeats
    cost_steps: int = 20_000
    cost_repeats: int = 5
    #: paired runs (:func:`run_paired`): each seed's state point equilibrated once at
    #: k = paired_k_equil (t_equil, then paired_t_start more), then continued from that
    #: restart at every k; the window [paired_t_skip, + paired_t_window] of each
    #: continuation starts after the relaxation from k_equil's steady state to k's
    #: (E relaxes in ~0.4 time units here). Paired runs come apart within ~1.5 time units
    #: (:func:`paired_divergence`), so the window's length, not the pairing, sets the error
    #: (docs/accuracy.md): 32 units x 12 seeds put the gas E below 0.3 %
    paired_seeds: tuple[int, ...] = tuple(range(1, 13))
    paired_k_equil: int = 20
    paired_t_start: float = 1.0
    paired_t_skip: float = 1.5
    paired_t_window: float = 32.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


FULL = StudyConfig()
#: a smoke test of the machinery (used by the tests): too short for conclusions
QUICK = replace(FULL, k_values=(5, 20, 100), collision_gammas=(1.0, 11.0), n_phases=16,
                t_equil=1.0, t_measure=2.0, t_balance=0.5, cost_steps=5_000, cost_repeats=3,
                paired_seeds=(1, 2, 3), paired_t_start=0.2, paired_t_skip=0.2, paired_t_window=0.5)


# ------------------------------------------------------------------ collisions
@dataclass(frozen=True)
class _Collision:
    kind: str  # "pair" or "wall"
    phase: float  # where in a step the contact starts, in [0, 1)
    t0: float  # exact start of the contact
    ids: tuple[int, ...]  # LAMMPS atom ids (1-based): (left, right) or (disk,)


def collision_scene(integrator: str, k: float, gamma: float, cfg: StudyConfig = FULL) -> tuple[Scene, list[_Collision]]:
    """One scene holding n_phases head-on pair collisions and as many wall collisions.

    Pairs approach at relative speed 2 in the middle of the box, wall disks hit x = 0
    at speed 1; rows are 2.5 apart so nothing else touches. No drive, so the flights
    before and after contact are straight lines (exact for both integrators).
    """
    R, n = cfg.R, cfg.n_phases
    dt = tc_undamped(cfg.Y) / k
    L = 2.5 * (n + 1)
    xc = 0.6 * L
    positions: list[list[float]] = []
    velocities: list[list[float]] = []
    collisions: list[_Collision] = []
    for i in range(n):
        phase = (i + 0.5) / n
        # two free steps before the contact, then the contact starts `phase` into a step
        t0 = (2.0 + phase) * dt
        y = 2.5 * (i + 1)
        gap = 2.0 * t0
        positions += [[xc - R - gap / 2, y], [xc + R + gap / 2, y]]
        velocities += [[1.0, 0.0], [-1.0, 0.0]]
        collisions.append(_Collision("pair", phase, t0, (len(positions) - 1, len(positions))))
    for i in range(n):
        phase = (i + 0.5) / n
        t0 = (2.0 + phase) * dt
        positions.append([R + t0, 2.5 * (i + 1)])
        velocities.append([-1.0, 0.0])
        collisions.append(_Collision("wall", phase, t0, (len(positions),)))
    t_wall = mapping.contact_time_wall(cfg.Y, gamma)
    t_run = 3.0 * dt + 1.2 * max(t_wall, mapping.contact_time_pair(cfg.Y, gamma)) + 10.0 * dt
    scene = scene_from_dict({
        "name": f"collisions-{integrator}-k{k:g}-gamma{gamma:g}",
        "box": {"L": L, "walls": "dissipative"},
        "disks": {"R": R, "positions": positions, "velocities": velocities},
        "contact": {"Y": cfg.Y, "gamma": gamma},
        "drive": {"a": 0.0},
        "run": {"dt": f"tc/{k:g}", "t_equil": 0.0, "t_measure": t_run, "integrator": integrator,
                "thermo_every": 10, "sample_every": 1},
    })
    return scene, collisions


def _final_state(directory: Path) -> tuple[float, np.ndarray, np.ndarray]:
    """Run the deck in-process and return (time, x, v) by atom id, at full precision
    (a dump would round them)."""
    lmp = open_lammps(log=directory / LOG_NAME)
    cwd = os.getcwd()
    os.chdir(directory)
    try:
        lmp.file("in.lmp")
        n = int(lmp.extract_global("nlocal"))
        ids = np.array(lmp.numpy.extract_atom("id")[:n], dtype=np.int64)
        x = np.array(lmp.numpy.extract_atom("x")[:n, :2], dtype=float)
        v = np.array(lmp.numpy.extract_atom("v")[:n, :2], dtype=float)
        t = float(lmp.extract_global("ntimestep")) * float(lmp.extract_global("dt"))
    finally:
        lmp.close()
        os.chdir(cwd)
    order = np.argsort(ids)
    return t, x[order], v[order]


def measure_collisions(integrator: str, k: float, gamma: float, directory: str | Path,
                       cfg: StudyConfig = FULL) -> list[dict[str, Any]]:
    """Simulate the collisions of :func:`collision_scene`; one row per collision."""
    scene, collisions = collision_scene(integrator, k, gamma, cfg)
    rd = RunDir(directory, scene_identity(scene))
    d = rd.path
    with rd.lock():  # the study's own directory: what an earlier study left there is replaced
        rd.clear(inputs=True)
        write_deck(scene, d, ident=rd.identity, command=f"lmp -in {DECK_NAME}")
        t, x, v = _final_state(d)
    R, Y = cfg.R, cfg.Y
    rows: list[dict[str, Any]] = []
    for c in collisions:
        if c.kind == "pair":
            i, j = c.ids[0] - 1, c.ids[1] - 1
            gap = float(np.linalg.norm(x[j] - x[i])) - 2 * R
            v_out = float(v[j, 0] - v[i, 0])
            v_in = 2.0
            e_exact, tc_exact = mapping.restitution_pair(Y, gamma), mapping.contact_time_pair(Y, gamma)
        else:
            i = c.ids[0] - 1
            gap = float(x[i, 0]) - R
            v_out = float(v[i, 0])
            v_in = 1.0
            e_exact, tc_exact = mapping.restitution_wall(Y, gamma), mapping.contact_time_wall(Y, gamma)
        if gap <= 0 or v_out <= 0:
            raise RuntimeError(f"{c.kind} collision (phase {c.phase}) not over after t = {t}: "
                               f"gap {gap}, separation speed {v_out} (in {d})")
        e = v_out / v_in
        tc = (t - gap / v_out) - c.t0
        rows.append({
            "integrator": integrator, "k": k, "gamma": gamma, "kind": c.kind,
            "phase": c.phase, "e": e, "e_exact": e_exact, "tc": tc, "tc_exact": tc_exact,
            "err_e": e / e_exact - 1.0,
            "err_d": (1.0 - e) / (1.0 - e_exact) - 1.0,
            "err_tc": tc / tc_exact - 1.0,
        })
    return rows


def collision_summary(rows: pd.DataFrame) -> pd.DataFrame:
    """Per (integrator, k): largest |bias| (mean over phases) and largest |error| over
    gamma and collision kind."""
    g = rows.groupby(["integrator", "k", "gamma", "kind"])
    bias = g[["err_e", "err_d", "err_tc"]].mean().abs()
    spread = rows.assign(
        err_e=rows["err_e"].abs(), err_d=rows["err_d"].abs(), err_tc=rows["err_tc"].abs()
    ).groupby(["integrator", "k"])[["err_e", "err_d", "err_tc"]].max()
    out = bias.groupby(["integrator", "k"]).max().add_prefix("bias_")
    return out.join(spread.add_prefix("max_")).reset_index()


# --------------------------------------------------------------- steady states
def state_scene(sp: StatePoint, integrator: str, k: float, cfg: StudyConfig = FULL) -> Scene:
    """The long run of a state point, with the scene defaults for thermo and power
    sampling (so its loop time is what a user's run costs), ending in a restart file."""
    scene = scene_from_dict({
        "name": f"{sp.name}-{integrator}-k{k:g}",
        "box": {"L": sp.L},
        "disks": {"C": sp.C, "R": cfg.R, "seed": cfg.seed},
        "contact": {"Y": cfg.Y, "gamma": sp.gamma},
        "drive": {"a": sp.a},
        "run": {"dt": f"tc/{k:g}", "t_equil": cfg.t_equil, "t_measure": cfg.t_measure,
                "integrator": integrator},
    })
    # the restart file must fall on the last step, and restart_every on a thermo step:
    # round the run to whole thermo intervals (a change of < thermo_every/2 steps)
    dt, every = _dt(scene), scene.run.thermo_every
    n_equil = round(cfg.t_equil / dt)
    n_total = every * max(1, round((n_equil + round(cfg.t_measure / dt)) / every))
    return scene.with_updates({"run.t_measure": (n_total - n_equil) * dt, "output.restart_every": n_total})


def _dt(scene: Scene) -> float:
    return mapping.to_lammps(scene).dt


def balance_scene(scene: Scene, k: float, cfg: StudyConfig = FULL) -> Scene:
    """The continuation that measures the energy balance: every step sampled, so that
    E(end) - E(start) = int (P_in - P_diss) dt holds up to the integrator's own error
    (sampling every 10th step would add a noise of ~0.5 % of the throughput)."""
    return scene.with_updates({
        "run.t_equil": 0.0, "run.t_measure": cfg.t_balance, "run.sample_every": 1,
        "run.thermo_every": max(1, round(k * cfg.balance_rows_per_tc)), "output.restart_every": 0,
    })


def balance_residual(df: pd.DataFrame, n_blocks: int = 5) -> tuple[float, float]:
    """Energy-balance residual of a run sampled every step, and its standard error from
    n_blocks consecutive blocks (the per-collision errors are independent between blocks)."""
    total = energy_balance(df)
    edges = np.linspace(df["time"].iloc[0], df["time"].iloc[-1], n_blocks + 1)
    parts = []
    for lo, hi in itertools.pairwise(edges):
        blk = df[(df["time"] >= lo - 1e-12) & (df["time"] <= hi + 1e-12)]
        if len(blk) >= 2:
            parts.append(energy_balance(blk).residual)
    sig = float(np.std(parts, ddof=1) / math.sqrt(len(parts))) if len(parts) > 1 else math.nan
    return total.residual, sig


def continuation(start_dir: Path, start_summary: dict[str, Any], scene: Scene, directory: Path) -> Path:
    """Run ``scene`` from start_dir's final restart file in a run directory of its own,
    whose identity names the run it continues; reused when finished. Returns its path."""
    rd = RunDir(directory, identity({"scene": physics_of(scene), "continues": start_summary["identity"]}))
    if rd.check() is None:
        start = str((start_dir / "restart.a").resolve())
        run_in(rd, scene, restart_in=start, csv=False, scene_extra={"continues_from": start})
    return rd.path


def run_state_point(sp: StatePoint, integrator: str, k: float, directory: str | Path,
                    cfg: StudyConfig = FULL) -> dict[str, Any]:
    """The long run (E, <|M|>, cost) and its balance continuation; reused when directory
    already holds them (selfprop.rundir: the same identity, finished); one table row."""
    scene = state_scene(sp, integrator, k, cfg)
    d = Path(directory)
    summary = run_scene(scene, d)
    df = pd.read_parquet(d / "thermo.parquet")
    loop = loop_time(d / LOG_NAME)
    t_total = float(df["time"].iloc[-1] - df["time"].iloc[0])

    # a run directory of its own beside the long run's
    bal = continuation(d, summary, balance_scene(scene, k, cfg), d.with_name(d.name + "-balance"))
    balance, balance_sig = balance_residual(pd.read_parquet(bal / "thermo.parquet"))
    return {
        "state": sp.name, "integrator": integrator, "k": k, "dt": _dt(scene),
        "N": scene.N, "gamma": sp.gamma,
        "E": summary["E"], "E_sig": summary["E_err"],
        "abs_M": summary["abs_M"], "abs_M_sig": summary["abs_M_err"],
        "max_overlap": summary["max_overlap"],
        "balance": balance, "balance_sig": balance_sig,
        "loop_s": loop, "t_total": t_total,
    }


COST_COLUMNS = ("cost_per_time", "cost_per_time_lo", "cost_per_time_hi", "cost_per_disk_time")


def measure_costs(runs: dict[str, tuple[Scene, Path]], directory: Path, cfg: StudyConfig = FULL,
                  ) -> dict[str, dict[str, float]]:
    """CPU seconds of LAMMPS's loop per simulated time unit of each long run's deck (the
    production deck: thermo, sampling and guards as a user's run has them), continued
    from the run's final state (DIR/restart.a) for cfg.cost_steps steps, one process
    per run, cfg.cost_repeats rounds interleaved (:func:`selfprop.timing.interleave`):
    the median and the range of the repeats, per time unit and per disk and time unit.
    Reused from directory/cost.json while every run's identity and the settings match."""
    directory.mkdir(parents=True, exist_ok=True)
    key = {"runs": {name: scene_identity(scene) for name, (scene, _) in sorted(runs.items())},
           "steps": cfg.cost_steps, "repeats": cfg.cost_repeats}
    cache = directory / "cost.json"
    if cache.exists():
        stored = json.loads(cache.read_text())
        if stored.get("key") == key:
            # a cost no timing gave is null there (strict JSON), NaN here as when it was measured
            return {name: {k: math.nan if v is None else v for k, v in c.items() if k != NULL_REASONS}
                    for name, c in stored["costs"].items()}
    cases = []
    for name, (scene, run_dir) in runs.items():
        d = directory / name
        d.mkdir(exist_ok=True)
        timed = scene.with_updates({"output.restart_every": 0})
        restart = os.path.relpath(run_dir / "restart.a", d)
        (d / "in.lmp").write_text(render_deck(timed, restart_file=restart, n_steps=cfg.cost_steps))
        cases.append(Case(name, d))
    times = interleave(cases, cfg.cost_repeats)
    costs = {}
    for name, (scene, _) in runs.items():
        per_time = [t.cpu_s / (t.steps * _dt(scene)) for t in times[name]]
        finite = [c for c in per_time if math.isfinite(c)] or [math.nan]
        costs[name] = {"cost_per_time": median(per_time), "cost_per_time_lo": min(finite),
                       "cost_per_time_hi": max(finite), "cost_per_disk_time": median(per_time) / scene.N}
    write_json(cache, finite_or_null({"key": key, "costs": costs}, {"*": "no repeat of this timing was finite"}))
    return costs


def compare_to_reference(states: pd.DataFrame) -> pd.DataFrame:
    """Relative errors of E and <|M|> against the inverse-variance mean of the finest-dt
    runs (one per integrator) of each state point, with one-sigma errors."""
    out = states.copy()
    for name, grp in states.groupby("state"):
        finest = grp[grp["k"] == grp["k"].max()]
        for q in ("E", "abs_M"):
            w = 1.0 / finest[f"{q}_sig"].to_numpy() ** 2
            ref = float(np.sum(w * finest[q].to_numpy()) / np.sum(w))
            ref_sig = float(1.0 / math.sqrt(np.sum(w)))
            idx = out["state"] == name
            out.loc[idx, f"{q}_ref"] = ref
            out.loc[idx, f"{q}_err"] = out.loc[idx, q] / ref - 1.0
            out.loc[idx, f"{q}_err_sig"] = np.sqrt(out.loc[idx, f"{q}_sig"] ** 2 + ref_sig**2) / ref
    return out


# ------------------------------------------------------------------ paired runs
#: what the paired runs compare: name -> (thermo column, take its modulus)
PAIRED_QUANTITIES: dict[str, tuple[str, bool]] = {
    "E": ("E", False), "abs_M": ("M", True), "n_contacts": ("n_contacts", False),
}
#: the error a stated bias must reach; beyond it the tables give a 2-sigma upper bound
PAIRED_TARGET = 0.003


def paired_start_scene(sp: StatePoint, integrator: str, seed: int, cfg: StudyConfig = FULL) -> Scene:
    """One seed's equilibration, shared by every continuation of the seed: the state point
    at dt = t_c/paired_k_equil for t_equil + paired_t_start, ending in a restart file."""
    return state_scene(sp, integrator, cfg.paired_k_equil, replace(cfg, seed=seed, t_measure=cfg.paired_t_start))


def paired_scene(start: Scene, updates: dict[str, Any], k: float, cfg: StudyConfig = FULL) -> Scene:
    """A continuation of ``start`` with ``updates`` (its dt given as t_c/k), one thermo row
    and one power sample per undamped contact time, so that every variant's window holds
    the same number of rows."""
    every = max(1, round(k))
    return start.with_updates({
        **updates, "run.dt": f"tc/{k:g}", "run.t_equil": 0.0,
        "run.t_measure": cfg.paired_t_skip + cfg.paired_t_window,
        "run.thermo_every": every, "run.sample_every": every, "output.restart_every": 0,
    })


def paired_window(df: pd.DataFrame, cfg: StudyConfig = FULL) -> dict[str, Any]:
    """The averages of :data:`PAIRED_QUANTITIES` over a continuation's window, with that
    window's verdict (analysis/verdict.py)."""
    t = df["time"].to_numpy(float) - float(df["time"].iloc[0])
    eps = 1e-9 * max(1.0, cfg.paired_t_skip + cfg.paired_t_window)
    w = df[(t >= cfg.paired_t_skip - eps) & (t <= cfg.paired_t_skip + cfg.paired_t_window + eps)]
    out: dict[str, Any] = {}
    for name, (col, modulus) in PAIRED_QUANTITIES.items():
        x = w[col].to_numpy(float)
        out[name] = float(np.mean(np.abs(x) if modulus else x))
    out.update(judge_table(w).to_dict())
    out["n_rows"] = len(w)
    return out


def run_paired(sp: StatePoint, integrator: str, seed: int, variants: dict[Any, tuple[dict[str, Any], float]],
               directory: Path, cfg: StudyConfig = FULL) -> list[dict[str, Any]]:
    """One seed of a paired comparison: equilibrate (:func:`paired_start_scene`), then
    continue the same restart once per variant, ``variants[v] = (scene updates, k)``.
    One row per variant: the window averages, their verdict and the loop time."""
    start = paired_start_scene(sp, integrator, seed, cfg)
    start_dir = directory / "start"
    summary = run_scene(start, start_dir)
    rows = []
    for v, (updates, k) in variants.items():
        scene = paired_scene(start, updates, k, cfg)
        row = {"state": sp.name, "integrator": integrator, "seed": seed, "variant": v, "dt": _dt(scene),
               "start_steady": bool(summary.get("steady", False))}
        try:
            d = continuation(start_dir, summary, scene, directory / f"v{v:g}")
        except RunError as exc:  # a guard stopped it (too soft for this state): no window, say why
            row.update({name: math.nan for name in PAIRED_QUANTITIES})
            row.update({"steady": False, "warnings": [str(exc).splitlines()[0]], "failed": ["run"], "n_rows": 0,
                        "loop_s": math.nan})
            rows.append(row)
            continue
        row.update(paired_window(pd.read_parquet(d / "thermo.parquet"), cfg))
        row["loop_s"] = loop_time(d / LOG_NAME)
        rows.append(row)
    return rows


def paired_bias(values: pd.DataFrame, group: list[str], variant: str, quantities: Iterable[str],
                ref: Any = None) -> pd.DataFrame:
    """The bias of each variant against a reference variant, from paired runs.

    ``values`` holds one row per (seed, *group, variant) with each quantity's window
    average. Per seed, d = q(variant) / q(ref) - 1 compares two runs from the same initial
    state, so the part of the noise the two share cancels; the bias is the mean of d over
    seeds and its error the standard error of that mean (seeds are independent). The
    reference is ``ref``, or the largest variant of each group. ``{q}_unpaired_sig`` is
    the error the same runs give when their seed means are compared unpaired: the ratio of
    the two says what the pairing bought. ``steady`` holds when every window compared is
    steady; ``failed`` counts the tags of those that are not."""
    rows = []
    for key, grp in values.groupby(group):
        key = key if isinstance(key, tuple) else (key,)
        r = grp[variant].max() if ref is None else ref
        base = grp[grp[variant] == r].set_index("seed")
        for v, sub in grp.groupby(variant):
            sub = sub.set_index("seed")
            seeds = sub.index.intersection(base.index)
            n = len(seeds)
            row: dict[str, Any] = dict(zip(group, key, strict=True))
            row.update({variant: v, "ref": r, "n_seeds": n})
            for q in quantities:
                x, x0 = sub.loc[seeds, q].to_numpy(float), base.loc[seeds, q].to_numpy(float)
                ok = np.isfinite(x) & np.isfinite(x0)  # a run a guard stopped has no window
                x, x0 = x[ok], x0[ok]
                n = int(ok.sum())
                d = x / x0 - 1.0
                row[f"{q}_bias"] = float(np.mean(d)) if n else math.nan
                row[f"{q}_bias_sig"] = float(np.std(d, ddof=1) / math.sqrt(n)) if n > 1 else math.nan
                row[f"{q}_unpaired_sig"] = (float(math.sqrt((np.var(x, ddof=1) + np.var(x0, ddof=1)) / n)
                                                  / np.mean(x0)) if n > 1 else math.nan)
            if "steady" in grp:
                flags = [*sub.loc[seeds, "steady"], *base.loc[seeds, "steady"]]
                row["steady"] = bool(all(flags))
                tags = [tuple(f) for f in [*sub.loc[seeds, "failed"], *base.loc[seeds, "failed"]]]
                row["failed"] = exclusion_note(tags)
            rows.append(row)
    return pd.DataFrame(rows)


def paired_divergence(directory: Path, quantity: str = "E", bin_width: float = 0.25) -> pd.DataFrame:
    """How fast paired continuations come apart: per (state, integrator, k) and time bin
    since the common restart, the rms over seeds of q_k(t)/q_ref(t) - 1 (q_k interpolated
    onto the reference's rows), beside sqrt(2) times the reference's relative standard
    deviation, the level two independent runs reach. Read from the run directories that
    :func:`run_study` leaves under directory/paired."""
    col, modulus = PAIRED_QUANTITIES[quantity]
    rows = []
    for seed_dir in sorted((directory / "paired").iterdir()):
        state, integrator, _ = seed_dir.name.rsplit("-", 2)
        runs = {float(d.name[1:]): d for d in seed_dir.iterdir() if d.name.startswith("v")
                and (d / "thermo.parquet").exists()}
        if not runs:
            continue
        ref = max(runs)
        tables = {k: pd.read_parquet(d / "thermo.parquet") for k, d in runs.items()}
        t_ref = tables[ref]["time"].to_numpy(float) - float(tables[ref]["time"].iloc[0])
        x_ref = tables[ref][col].to_numpy(float)
        x_ref = np.abs(x_ref) if modulus else x_ref
        for k, df in tables.items():
            if k == ref:
                continue
            t = df["time"].to_numpy(float) - float(df["time"].iloc[0])
            x = df[col].to_numpy(float)
            x = np.interp(t_ref, t, np.abs(x) if modulus else x)
            d = x / x_ref - 1.0
            b = np.floor(t_ref / bin_width).astype(int)
            for i in np.unique(b):
                rows.append({"state": state, "integrator": integrator, "k": k, "seed": seed_dir.name,
                             "t": (i + 0.5) * bin_width, "d2": float(np.mean(d[b == i] ** 2)),
                             "level2": 2.0 * float(np.var(x_ref) / np.mean(x_ref) ** 2)})
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    g = df.groupby(["state", "integrator", "k", "t"])
    out = pd.DataFrame({"rms": np.sqrt(g["d2"].mean()), "independent": np.sqrt(g["level2"].mean()),
                        "n_seeds": g["seed"].nunique()}).reset_index()
    return out


def bias_bound(bias: float, sig: float, target: float) -> str:
    """'+0.12 ± 0.05' where the error meets target or the bias is resolved (above 3 sigma),
    else '< 0.4 (2σ)': an upper bound on |b|; 'ref' for the reference itself."""
    if bias == 0 and sig == 0:
        return "ref"
    if not math.isfinite(sig):
        return "n/a"
    if sig <= target or abs(bias) > 3 * sig:
        return f"{_pct(bias)} ± {100 * sig:.2g}"
    return f"< {100 * (abs(bias) + 2 * sig):.2g} (2σ)"


# ----------------------------------------------------------------- the table
def study_table(coll: pd.DataFrame, states: pd.DataFrame, paired: pd.DataFrame, Y: float) -> pd.DataFrame:
    """One row per (integrator, k): collision errors, steady-state biases from the paired
    runs (``{state}_{q}_err`` and ``_err_sig``, against the finest k of the same integrator),
    the energy balance and overlap of the long runs, cost."""
    table = collision_summary(coll)
    for name, grp in paired.rename(columns={"variant": "k"}).groupby("state"):
        cols = grp.set_index(["integrator", "k"])
        renamed = {"steady": "steady", "failed": "failed"}
        for q in PAIRED_QUANTITIES:
            renamed.update({f"{q}_bias": f"{q}_err", f"{q}_bias_sig": f"{q}_err_sig",
                            f"{q}_unpaired_sig": f"{q}_unpaired_sig"})
        cols = cols[list(renamed)].rename(columns=renamed).add_prefix(f"{name}_")
        table = table.join(cols, on=["integrator", "k"])
    for name, grp in states.groupby("state"):
        cols = grp.set_index(["integrator", "k"])[["balance", "balance_sig", "max_overlap"]].add_prefix(f"{name}_")
        table = table.join(cols, on=["integrator", "k"])
    cost = states.groupby(["integrator", "k"])[list(COST_COLUMNS)].mean()
    table = table.join(cost, on=["integrator", "k"])
    table.insert(2, "dt", [tc_undamped(Y) / k for k in table["k"]])
    return table.sort_values(["integrator", "k"]).reset_index(drop=True)


def _checks(row: pd.Series, states: Iterable[StatePoint], tol: float) -> dict[str, bool]:
    """Which of a row's errors meet the tolerance. Deterministic ones (collisions, the
    every-step energy balance) by their value; noisy steady-state averages by not being
    significantly above it (|err| - 2 sigma < tol), so that noise is not taken for bias."""
    ok = {
        "collision e": row["bias_err_e"] < tol,
        "collision t_c": row["bias_err_tc"] < tol,
    }
    for sp in states:
        s = sp.name
        for q in ("E", "abs_M") if sp.ordered else ("E",):
            ok[f"{s} {q}"] = abs(row[f"{s}_{q}_err"]) - 2 * row[f"{s}_{q}_err_sig"] < tol
        ok[f"{s} balance"] = abs(row[f"{s}_balance"]) < tol
    return ok


def dt_rule(table: pd.DataFrame, states: Iterable[StatePoint], tol: float) -> dict[str, dict[str, Any]]:
    """Per integrator: the cheapest k that meets every check, as every finer k does."""
    states = list(states)
    rule: dict[str, dict[str, Any]] = {}
    for integ, grp in table.groupby("integrator"):
        grp = grp.sort_values("k", ascending=False)
        best: dict[str, Any] | None = None
        for _, row in grp.iterrows():
            checks = _checks(row, states, tol)
            if not all(checks.values()):
                failed = [name for name, good in checks.items() if not good]
                if best is not None:
                    best["coarser_fails"] = failed
                break
            best = {"k": int(row["k"]), "dt": float(row["dt"]),
                    "cost_per_disk_time": float(row["cost_per_disk_time"]), "coarser_fails": []}
        rule[str(integ)] = best if best is not None else {"k": None}
    return rule


# ------------------------------------------------------------------- outputs
def _pct(x: float, signed: bool = True) -> str:
    sign = "+" if signed else ""
    return f"{100 * x:{sign}.2g}" if abs(x) >= 1e-3 else f"{100 * x:{sign}.1e}"


def markdown_table(table: pd.DataFrame, states: list[str]) -> str:
    head = ["integrator", "k", "dt", "\\|e bias\\| %", "\\|t_c bias\\| %", "\\|e\\| worst %"]
    for s in states:
        head += [f"E {s} %", f"<\\|M\\|> {s} %", f"contacts {s} %", f"balance {s} %"]
    head += ["s / time unit", "µs / (disk·time)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, r in table.iterrows():
        # collision columns are magnitudes (largest over gamma and disk-disk/disk-wall)
        cells = [str(r["integrator"]), f"{r['k']:g}", f"{r['dt']:.3g}", _pct(r["bias_err_e"], False),
                 _pct(r["bias_err_tc"], False), _pct(r["max_err_e"], False)]
        for s in states:
            for q in PAIRED_QUANTITIES:
                cells.append(bias_bound(r[f"{s}_{q}_err"], r[f"{s}_{q}_err_sig"], PAIRED_TARGET))
            cells.append(f"{_pct(r[f'{s}_balance'])} ± {100 * r[f'{s}_balance_sig']:.2g}")
        cells += [f"{r['cost_per_time']:.3g} ({r['cost_per_time_lo']:.3g}–{r['cost_per_time_hi']:.3g})",
                  f"{1e6 * r['cost_per_disk_time']:.3g}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(table: pd.DataFrame, states: list[StatePoint], path: Path, tol: float) -> None:
    """Error against cost, log-log: one panel for the collisions, one per state point
    (<|M|> only where it is an order parameter), one for the energy balance."""
    from matplotlib.figure import Figure  # a figure of its own: the caller's backend is left alone

    Series = list[tuple[str, str, str | None]]
    panels: list[tuple[str, Series, float]] = [
        ("binary collisions: bias over contact phases", [("bias_err_e", "e", None), ("bias_err_tc", "t_c", None)],
         1e-8),
    ]
    for sp in states:
        series: Series = [(f"{sp.name}_E_err", "E", f"{sp.name}_E_err_sig")]
        if sp.ordered:
            series.append((f"{sp.name}_abs_M_err", "<|M|>", f"{sp.name}_abs_M_err_sig"))
        panels.append((f"'{sp.name}' (gamma = {sp.gamma:g}): paired bias vs the finest k, ± 1 SE over seeds",
                       series, 1e-4))
    panels.append(("energy-balance residual (injected - dissipated - dE) / throughput",
                   [(f"{sp.name}_balance", sp.name, f"{sp.name}_balance_sig") for sp in states], 1e-5))
    ncol = 2
    nrow = math.ceil(len(panels) / ncol)
    fig = Figure(figsize=(11, 4.2 * nrow))
    axes = fig.subplots(nrow, ncol, squeeze=False)
    styles = {"verlet": ("C0", "o"), "gear3": ("C3", "s")}
    linestyles = ["-", "--", ":"]
    for ax, (title, series, floor) in zip(axes.flat, panels, strict=False):
        for integ, grp in table.groupby("integrator"):
            color, marker = styles.get(str(integ), ("k", "^"))
            grp = grp.sort_values("k")
            x = 1e6 * grp["cost_per_disk_time"].to_numpy()
            # the range of the interleaved repeats, per disk as x
            scale = x / grp["cost_per_time"].to_numpy()
            xerr = [x - scale * grp["cost_per_time_lo"].to_numpy(), scale * grp["cost_per_time_hi"].to_numpy() - x]
            for (col, label, sig), ls in zip(series, linestyles, strict=False):
                y = np.maximum(np.abs(grp[col].to_numpy()), floor)
                if sig is not None:
                    s_ = grp[sig].to_numpy()
                    # the reference against itself is no point of the curve
                    y = np.where((grp[col].to_numpy() == 0) & (s_ == 0), np.nan, y)
                    lower = y - np.maximum(y - s_, floor)
                    ax.errorbar(x, y, xerr=xerr, yerr=[lower, s_], color=color, marker=marker, ls=ls, ms=4,
                                capsize=2, label=f"{integ} {label}")
                else:
                    ax.errorbar(x, y, xerr=xerr, color=color, marker=marker, ls=ls, ms=4, capsize=2,
                                label=f"{integ} {label}")
                if ls == "-":
                    for xi, yi, k in zip(x, y, grp["k"], strict=True):
                        ax.annotate(f"{k:g}", (xi, yi), textcoords="offset points", xytext=(4, 3), fontsize=7,
                                    color=color)
        ax.axhline(tol, color="grey", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylim(bottom=floor)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("cost: µs of loop CPU time per disk per time unit (bars: range of repeats)")
        ax.set_ylabel("|relative error|")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(f"dt = t_c/k (labels: k); dashed grey line: {100 * tol:g} %", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


# ------------------------------------------------------------------ the study
@dataclass
class StudyResult:
    directory: Path
    table: pd.DataFrame
    collisions: pd.DataFrame
    states: pd.DataFrame
    rule: dict[str, dict[str, Any]]
    config: StudyConfig
    wall_s: float = 0.0
    files: dict[str, Path] = field(default_factory=dict)


def rule_text(rule: dict[str, dict[str, Any]], tol: float) -> str:
    lines = []
    for integ, r in rule.items():
        if r.get("k") is None:
            lines.append(f"{integ}: no dt of the study meets {100 * tol:g} %")
        else:
            more = f" (the next coarser k fails on: {', '.join(r['coarser_fails'])})" if r["coarser_fails"] else ""
            lines.append(f"{integ}: dt = tc/{r['k']} = {r['dt']:.3g} is the cheapest with every error "
                         f"below {100 * tol:g} %{more}")
    return "\n".join(lines)


def run_study(directory: str | Path, cfg: StudyConfig = FULL, *, jobs: int = 1,
              progress: Callable[[str], None] | None = None) -> StudyResult:
    """Run (or reuse) every simulation of the study and write its outputs to directory:
    accuracy.csv, accuracy.md, accuracy.png, collisions.csv, states.csv, paired.csv,
    paired_runs.csv, paired_divergence.csv, accuracy.json."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda _msg: None)
    t0 = time.perf_counter()

    coll_rows: list[dict[str, Any]] = []
    for integ in cfg.integrators:
        for k in cfg.k_values:
            for g in cfg.collision_gammas:
                coll_rows += measure_collisions(integ, k, g, out / "collisions" / f"{integ}-k{k:g}-g{g:g}", cfg)
        say(f"collisions done: {integ}")
    coll = pd.DataFrame(coll_rows)

    tasks = [(sp, integ, k) for sp in cfg.state_points for integ in cfg.integrators for k in cfg.k_values]

    def one(task: tuple[StatePoint, str, int]) -> dict[str, Any]:
        sp, integ, k = task
        row = run_state_point(sp, integ, k, out / "states" / f"{sp.name}-{integ}-k{k:g}", cfg)
        say(f"{sp.name} {integ} k={k:g}: E = {row['E']:.5g} ± {row['E_sig']:.2g}, "
            f"<|M|> = {row['abs_M']:.4g} ± {row['abs_M_sig']:.2g} ({row['loop_s']:.1f} s)")
        return row

    # longest runs first, so that parallel jobs finish together
    tasks.sort(key=lambda t: -t[2])
    if jobs > 1:
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            state_rows = list(pool.map(one, tasks))
    else:
        state_rows = [one(t) for t in tasks]
    say(f"timing: {len(tasks)} decks, {cfg.cost_repeats} interleaved repeats of {cfg.cost_steps} steps")
    runs = {f"{sp.name}-{integ}-k{k:g}": (state_scene(sp, integ, k, cfg), out / "states" / f"{sp.name}-{integ}-k{k:g}")
            for sp, integ, k in tasks}
    costs = measure_costs(runs, out / "cost", cfg)
    for row in state_rows:
        row.update(costs[f"{row['state']}-{row['integrator']}-k{row['k']:g}"])
    states = compare_to_reference(pd.DataFrame(state_rows))

    variants: dict[Any, tuple[dict[str, Any], float]] = {k: ({}, k) for k in cfg.k_values}
    seeds = [(sp, integ, seed) for sp in cfg.state_points for integ in cfg.integrators for seed in cfg.paired_seeds]

    def pair(task: tuple[StatePoint, str, int]) -> list[dict[str, Any]]:
        sp, integ, seed = task
        rows = run_paired(sp, integ, seed, variants, out / "paired" / f"{sp.name}-{integ}-s{seed}", cfg)
        say(f"paired {sp.name} {integ} seed {seed}: " + ", ".join(f"k={r['variant']:g} E={r['E']:.5g}" for r in rows))
        return rows

    if jobs > 1:
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            paired_rows = [r for rows in pool.map(pair, seeds) for r in rows]
    else:
        paired_rows = [r for task in seeds for r in pair(task)]
    paired_values = pd.DataFrame(paired_rows)
    paired = paired_bias(paired_values, ["state", "integrator"], "variant", PAIRED_QUANTITIES)

    names = [sp.name for sp in cfg.state_points]
    table = study_table(coll, states, paired, cfg.Y)
    rule = dt_rule(table, cfg.state_points, cfg.tolerance)
    files = {
        "table_csv": out / "accuracy.csv",
        "table_md": out / "accuracy.md",
        "plot": out / "accuracy.png",
        "collisions": out / "collisions.csv",
        "states": out / "states.csv",
        "paired": out / "paired.csv",
        "paired_runs": out / "paired_runs.csv",
        "divergence": out / "paired_divergence.csv",
        "json": out / "accuracy.json",
    }
    table.to_csv(files["table_csv"], index=False)
    coll.to_csv(files["collisions"], index=False)
    states.to_csv(files["states"], index=False)
    paired.to_csv(files["paired"], index=False)
    paired_values.to_csv(files["paired_runs"], index=False)
    paired_divergence(out).to_csv(files["divergence"], index=False)
    text = rule_text(rule, cfg.tolerance)
    n_bad = int((~paired_values["steady"].astype(bool)).sum())
    files["table_md"].write_text(
        "# Accuracy and cost of the time step\n\n"
        f"dt = t_c/k, t_c = pi/sqrt(2Y) = {tc_undamped(cfg.Y):.4g} (Y = {cfg.Y:g}). Errors relative, in %; "
        f"steady-state columns: bias against the finest k of the same integrator from {len(cfg.paired_seeds)} "
        f"paired seeds (window {cfg.paired_t_skip:g} to {cfg.paired_t_skip + cfg.paired_t_window:g} after a "
        f"common restart), ± one standard error over seeds, or a 2σ upper bound where that error is above "
        f"{100 * PAIRED_TARGET:g} %; {n_bad} of "
        f"{len(paired_values)} paired windows fail the verdict "
        f"({exclusion_note([tuple(f) for f in paired_values['failed']]) or 'none'}: the windows are short by "
        "design, the seed scatter of the paired differences is their error); cost is the CPU time of "
        "LAMMPS's loop on one "
        f"core, median of {cfg.cost_repeats} interleaved repeats of a {cfg.cost_steps}-step continuation of each "
        "run (their range in brackets).\n\n"
        + markdown_table(table, names)
        + "\n" + "\n".join(f"- {line}" for line in text.splitlines()) + "\n"
    )
    plot(table, list(cfg.state_points), files["plot"], cfg.tolerance)
    wall = time.perf_counter() - t0
    record = json.loads(json.dumps({"config": cfg.to_dict(), "rule": rule, "rule_text": text, "wall_s": wall},
                                   default=str))
    write_json(files["json"], finite_or_null(record, {"*": "not measured: no run of this rule gave a finite value"}))
    return StudyResult(out, table, coll, states, rule, cfg, wall, files)


# -------------------------------------------------------------- the stiffness
@dataclass(frozen=True)
class StiffnessConfig:
    """The stiffness as the second knob: Y at fixed restitution (gamma scaled with
    sqrt(Y), :func:`selfprop.mapping.gamma_at_fixed_restitution`) and dt = t_c(Y)/k."""

    Y_values: tuple[float, ...] = (1.0e4, 3.0e4, 1.0e5, 3.0e5, 1.0e6, 3.0e6)
    #: the stiffness at which the state points' gamma are given (StudyConfig.Y)
    k: int = 20
    integrator: str = "verlet"
    #: paired runs from each seed's equilibrated state at StudyConfig.Y
    seeds: tuple[int, ...] = tuple(range(1, 13))
    #: the paired window (StudyConfig.paired_t_window): the Y effects are percents
    t_window: float = 16.0
    #: the transition bracket: gamma at StudyConfig.Y (each run at its Y's equivalent, the same e),
    #: from a random start, at the first state point's L, C and a
    transition_gammas: tuple[float, ...] = (3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0)
    transition_seeds: tuple[int, ...] = (1, 2, 3)
    transition_t_equil: float = 10.0
    transition_t_measure: float = 20.0


STIFFNESS = StiffnessConfig()
QUICK_STIFFNESS = replace(STIFFNESS, Y_values=(1.0e4, 1.0e5), seeds=(1, 2), t_window=QUICK.paired_t_window,
                          transition_gammas=(3.0, 8.0),
                          transition_seeds=(1,), transition_t_equil=1.0, transition_t_measure=1.0)


def stiffness_updates(sp: StatePoint, Y: float, cfg: StudyConfig = FULL) -> dict[str, Any]:
    """The scene updates that move a state point to stiffness Y at its restitution."""
    return {"contact.Y": Y, "contact.gamma": mapping.gamma_at_fixed_restitution(sp.gamma, cfg.Y, Y)}


def transition_runs(directory: Path, cfg: StudyConfig = FULL, st: StiffnessConfig = STIFFNESS,
                    progress: Callable[[str], None] | None = None) -> pd.DataFrame:
    """One run per (Y, gamma, seed) from a random start at the first state point's L, C, a:
    its phase by the rule of analysis/steady.py on <Phi>, with the window's verdict
    ('stopped' where a guard stopped the run)."""
    say = progress or (lambda _msg: None)
    base = cfg.state_points[0]
    rows = []
    for Y in st.Y_values:
        for g in st.transition_gammas:
            for seed in st.transition_seeds:
                sp = replace(base, name="transition", gamma=g)
                c = replace(cfg, seed=seed, t_equil=st.transition_t_equil, t_measure=st.transition_t_measure)
                scene = state_scene(sp, st.integrator, st.k, c).with_updates(stiffness_updates(sp, Y, cfg))
                row = {"Y": Y, "gamma_ref": g, "gamma": scene.contact.gn, "seed": seed,
                       "e_pair": mapping.restitution_pair(Y, scene.contact.gn)}
                try:
                    s = run_scene(scene, directory / f"Y{Y:g}-g{g:g}-s{seed}")
                except RunError as exc:  # a guard stopped it: too soft for this state, no phase
                    rows.append({**row, "order": math.nan, "order_err": math.nan, "phase_rule": "stopped",
                                 "steady": False, "failed": ["run"], "error": str(exc).splitlines()[0]})
                    say(f"transition Y={Y:g} gamma={scene.contact.gn:.4g} seed {seed}: stopped ({rows[-1]['error']})")
                    continue
                order = Estimate(float(s["order"]), float(s["order_err"]), float(s["order_tau"]),
                                 int(s["n_samples"]))
                rows.append({**row, "order": s["order"], "order_err": s["order_err"],
                             "phase_rule": classify_phase(order), "steady": bool(s["steady"]),
                             "failed": list(s["failed"]), "error": ""})
                say(f"transition Y={Y:g} gamma={scene.contact.gn:.4g} seed {seed}: "
                    f"<Phi> = {s['order']:.3f} ± {s['order_err']:.2g} ({rows[-1]['phase_rule']})")
    return pd.DataFrame(rows)


def transition_bracket(runs: pd.DataFrame) -> pd.DataFrame:
    """Per Y: gamma_c (as gamma at the reference Y, i.e. as a restitution) lies above the
    largest gamma, below the first one where a seed formed a vortex, where seeds were
    disordered and none formed one, and at or below the smallest gamma where every seed
    did; e_pair at both ends. ``n_stopped`` counts the runs a guard stopped."""
    rows = []
    for Y, grp in runs.groupby("Y"):
        by = grp.groupby("gamma_ref")["phase_rule"].agg(list).sort_index()
        any_v = [g for g, ph in by.items() if "vortex" in ph]
        all_v = [g for g, ph in by.items() if all(p == "vortex" for p in ph)]
        first = min(any_v) if any_v else math.inf
        lo = max([g for g, ph in by.items() if g < first and "disordered" in ph and "vortex" not in ph],
                 default=math.nan)
        hi = min(all_v) if all_v else math.nan
        e_of = dict(zip(grp["gamma_ref"], grp["e_pair"], strict=False))
        rows.append({"Y": Y, "gamma_ref_lo": lo, "gamma_ref_hi": hi,
                     "e_lo": e_of.get(lo, math.nan), "e_hi": e_of.get(hi, math.nan),
                     "n_steady": int(grp["steady"].sum()), "n_runs": len(grp),
                     "n_stopped": int((grp["phase_rule"] == "stopped").sum())})
    return pd.DataFrame(rows)


def hard_disk_fit(bias: pd.DataFrame, quantities: Iterable[str] = ("E", "abs_M"), at: float = FULL.Y,
                  ) -> pd.DataFrame:
    """Per state and quantity, the paired bias against x = t_c(Y)/t_c(ref) = sqrt(ref/Y)
    fitted as b0 + A x^q over the Y where it is known (weighted least squares, q on a grid
    from 0.5 to 3, b0 and A linear): b0 is the hard-disk limit (x = 0) relative to the
    reference, q the order of the soft-disk correction in the contact time (1 for a
    correction linear in t_c). ``b0_lo``/``b0_hi`` span b0 over the q whose chi^2 is
    within 1 of the best (the error of q carried into b0); ``at_vs_hard`` is the quantity at
    Y = ``at`` relative to the hard-disk limit, (1 + b(at)) / (1 + b0) - 1, at the best q."""
    rows = []
    grid = np.round(np.arange(0.5, 3.0 + 1e-9, 0.01), 2)
    for (state, ref), grp in bias.groupby(["state", "ref"]):
        for q in quantities:
            g = grp[np.isfinite(grp[f"{q}_bias"])]
            if len(g) < 4:  # three parameters and at least one degree of freedom
                continue
            x = np.sqrt(ref / g["variant"].to_numpy(float))
            y = g[f"{q}_bias"].to_numpy(float)
            sig = g[f"{q}_bias_sig"].to_numpy(float)
            # the reference is exact against itself: give it the smallest error of the others
            sig = np.where(sig > 0, sig, np.min(sig[sig > 0]) if np.any(sig > 0) else 1.0)
            fits = []
            for p in grid:
                A = np.vstack([np.ones_like(x), x**p]).T / sig[:, None]
                coef, *_ = np.linalg.lstsq(A, y / sig, rcond=None)
                fits.append((float(np.sum((A @ coef - y / sig) ** 2)), float(p), coef, np.linalg.inv(A.T @ A)))
            chi2, p, coef, cov = min(fits, key=lambda f: f[0])
            near = [f[2][0] for f in fits if f[0] <= chi2 + 1.0]
            xa = math.sqrt(ref / at)
            b0, b_at = float(coef[0]), float(coef[0] + coef[1] * xa**p)
            jac = np.array([-(1 + b_at) / (1 + b0) ** 2 + 1 / (1 + b0), xa**p / (1 + b0)])
            rows.append({"state": state, "quantity": q, "ref": ref, "q": p, "b0": b0,
                         "b0_sig": float(math.sqrt(cov[0, 0])), "b0_lo": float(min(near)), "b0_hi": float(max(near)),
                         "A": float(coef[1]), "chi2_dof": chi2 / (len(x) - 3), "n_Y": len(x), "at_Y": at,
                         "at_vs_hard": (1 + b_at) / (1 + b0) - 1,
                         "at_vs_hard_sig": float(math.sqrt(jac @ cov @ jac))})
    return pd.DataFrame(rows)


def run_stiffness(directory: str | Path, cfg: StudyConfig = FULL, st: StiffnessConfig = STIFFNESS,
                  progress: Callable[[str], None] | None = None) -> dict[str, Path]:
    """E, <|M|> and the contact count of each state point against Y at fixed e (paired:
    every Y continues the same equilibrated states, the stiffest Y is the reference), their
    cost, and the transition bracket against Y. Writes stiffness.csv, stiffness_runs.csv,
    transition.csv, transition_bracket.csv and stiffness.md to directory."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda _msg: None)
    cfg = replace(cfg, paired_t_window=st.t_window)
    rows: list[dict[str, Any]] = []
    for sp in cfg.state_points:
        variants = {Y: (stiffness_updates(sp, Y, cfg), float(st.k)) for Y in st.Y_values}
        for seed in st.seeds:
            rows += run_paired(sp, st.integrator, seed, variants, out / "paired" / f"{sp.name}-s{seed}", cfg)
            say(f"stiffness {sp.name} seed {seed}: " + ", ".join(f"Y={r['variant']:g} E={r['E']:.5g}"
                                                                   for r in rows[-len(variants):]))
    values = pd.DataFrame(rows)
    values["cost_per_time"] = values["loop_s"] / (cfg.paired_t_skip + cfg.paired_t_window)
    values["steps_per_time"] = 1.0 / values["dt"]
    bias = paired_bias(values, ["state", "integrator"], "variant", PAIRED_QUANTITIES)
    # the absolute levels beside the relative differences
    levels = values.groupby(["state", "variant"])[[*PAIRED_QUANTITIES, "cost_per_time", "steps_per_time"]].median()
    bias = bias.join(levels.add_suffix("_median"), on=["state", "variant"])
    trans = transition_runs(out / "transition", cfg, st, say)
    bracket = transition_bracket(trans)
    bias.to_csv(out / "stiffness.csv", index=False)
    values.to_csv(out / "stiffness_runs.csv", index=False)
    trans.to_csv(out / "transition.csv", index=False)
    bracket.to_csv(out / "transition_bracket.csv", index=False)
    return {"stiffness": out / "stiffness.csv", "runs": out / "stiffness_runs.csv",
            "transition": out / "transition.csv", "bracket": out / "transition_bracket.csv",
            **stiffness_report(out, cfg, st)}


def stiffness_report(directory: Path, cfg: StudyConfig = FULL, st: StiffnessConfig = STIFFNESS) -> dict[str, Path]:
    """hard_disk_fit.csv and stiffness.md from the tables :func:`run_stiffness` wrote."""
    bias = pd.read_csv(directory / "stiffness.csv")
    bracket = pd.read_csv(directory / "transition_bracket.csv")
    # the contact count vanishes with t_c: a soft-disk quantity, fitted as a power of Y instead
    fit = hard_disk_fit(bias, at=cfg.Y)
    files = {"fit": directory / "hard_disk_fit.csv", "md": directory / "stiffness.md"}
    fit.to_csv(files["fit"], index=False)
    files["md"].write_text(stiffness_markdown(bias, bracket, cfg, st) + fit_markdown(fit) + contacts_markdown(bias))
    return files


def contacts_markdown(bias: pd.DataFrame) -> str:
    """The exponent s of <contacts> ~ Y^s per state (least squares in log-log over the Y
    where the contact count is known); a hard-disk gas has none, so s -> -1/2 as t_c."""
    lines = ["", "| state | contacts ~ Y^s: s | Y values |", "|---|---|---|"]
    for state, grp in bias.groupby("state"):
        g = grp[np.isfinite(grp["n_contacts_median"]) & (grp["n_contacts_median"] > 0)]
        if len(g) >= 2:
            slope = float(np.polyfit(np.log(g["variant"]), np.log(g["n_contacts_median"]), 1)[0])
            lines.append(f"| {state} | {slope:.3f} | {len(g)} |")
    return "\n".join(lines) + "\n"


def fit_markdown(fit: pd.DataFrame) -> str:
    lines = ["", "Hard-disk limit: bias = b0 + A·x^q, x = sqrt(ref/Y) = t_c(Y)/t_c(ref), weighted fit "
             "(b0 range: q within Δχ² = 1 of the best).", "",
             "| state | quantity | q | b0 (Y → ∞) % | b0 range % | chi²/dof | Y values | at Y | vs hard-disk limit % |",
             "|---|---|---|---|---|---|---|---|---|"]
    for _, r in fit.iterrows():
        lines.append(f"| {r['state']} | {r['quantity']} | {r['q']:.2f} | "
                     f"{100 * r['b0']:+.3g} ± {100 * r['b0_sig']:.2g} | "
                     f"{100 * r['b0_lo']:+.3g} … {100 * r['b0_hi']:+.3g} | {r['chi2_dof']:.2g} | {int(r['n_Y'])} | "
                     f"{r['at_Y']:g} | {100 * r['at_vs_hard']:+.3g} ± {100 * r['at_vs_hard_sig']:.2g} |")
    return "\n".join(lines) + "\n"


def stiffness_markdown(bias: pd.DataFrame, bracket: pd.DataFrame, cfg: StudyConfig, st: StiffnessConfig) -> str:
    lines = [f"# The stiffness at fixed restitution ({st.integrator}, dt = t_c/{st.k})\n",
             f"Paired against Y = {bias['ref'].max():g} over {len(st.seeds)} seeds; ± one standard error, or a "
             f"2σ bound where it is above {100 * PAIRED_TARGET:g} %.\n",
             "| state | Y | gamma | E (median) | E % | <\\|M\\|> % | contacts (median) | contacts % | "
             "steps / time unit | loop s / time unit | windows steady |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    sps = {sp.name: sp for sp in cfg.state_points}
    for _, r in bias.iterrows():
        g = mapping.gamma_at_fixed_restitution(sps[r["state"]].gamma, cfg.Y, r["variant"])
        cells = [r["state"], f"{r['variant']:g}", f"{g:.4g}", f"{r['E_median']:.5g}",
                 bias_bound(r["E_bias"], r["E_bias_sig"], PAIRED_TARGET),
                 bias_bound(r["abs_M_bias"], r["abs_M_bias_sig"], PAIRED_TARGET),
                 f"{r['n_contacts_median']:.3g}",
                 bias_bound(r["n_contacts_bias"], r["n_contacts_bias_sig"], PAIRED_TARGET),
                 f"{r['steps_per_time_median']:.4g}", f"{r['cost_per_time_median']:.3g}",
                 "all" if r["steady"] else r["failed"].split(" (")[0]]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"| Y | gamma_c above (gamma at Y = {cfg.Y:g}) | at or below | e above | e at or below | "
              "runs stopped by a guard | windows steady |",
              "|---|---|---|---|---|---|---|"]
    def cell(x: float, fmt: str) -> str:
        return format(x, fmt) if math.isfinite(x) else "–"

    for _, r in bracket.iterrows():
        lines.append(f"| {r['Y']:g} | {cell(r['gamma_ref_lo'], 'g')} | {cell(r['gamma_ref_hi'], 'g')} | "
                     f"{cell(r['e_lo'], '.5g')} | {cell(r['e_hi'], '.5g')} | {int(r['n_stopped'])} | "
                     f"{int(r['n_steady'])} of {int(r['n_runs'])} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # python -m selfprop.workflows.studies.accuracy stiffness OUT [--quick]
    import argparse

    ap = argparse.ArgumentParser(prog="python -m selfprop.workflows.studies.accuracy",
                                 description="the stiffness at fixed restitution (docs/accuracy.md)")
    ap.add_argument("what", choices=["stiffness"])
    ap.add_argument("output")
    ap.add_argument("--quick", action="store_true", help="a smoke test: too short for conclusions")
    a = ap.parse_args()
    q = a.quick
    done = run_stiffness(a.output, QUICK if q else FULL, QUICK_STIFFNESS if q else STIFFNESS, progress=print)
    print("\n".join(str(p) for p in done.values()))
