"""``selfprop reproduce``: the six experiments of docs/model.md, their plan and analysis.

The figures are drawn by analysis/study_figures.py (beside the per-run figures of
analysis/figures.py), report.md written by workflows/studies/report.py.

All runs share one protocol per gamma step (t_equil = 10 transient, then t_measure of
measurement), so that the quick and the full reproduction measure the same quantity
and the full one can confirm the quick one. The sweeps:

* hysteresis -- L = 15, C = 0.45, a in {0.1 (full), 1, 5} x three seeds, on the phase
  diagram's grid (at its a, its own chains): E(gamma) as seed means (Figs. 1, 3);
* phase, phase_dense -- L x C x a x seed, gamma up then down in steps of 2, each bracket
  walked in steps of 0.5, then refined to 0.25 near each transition until the seeds'
  scatter dominates, each leg ending two clear steps past its transition: gamma_c on both
  legs, the mean over three seeds (Fig. 6); RSA starts up to C = 0.45, the triangular
  lattice above;
* state -- C from 0.1 (0.15) to 0.55 or 0.7 at low gamma, a in {0.5, 2}, three Y in the
  full run: En against 1/C (Fig. 2);
* stiffness -- the a = 1 hysteresis chain (seed 1) at other Y: sensitivity of gamma_c and C0;
* snapshots -- N = 400, L = 25, a = 1, gamma = 1 and 5, fresh starts with a dump (Figs. 4, 5).

Disordered runs of every sweep feed the state equation.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selfprop.analysis.figures import FORMATS
from selfprop.analysis.movie import write_movie
from selfprop.analysis.phase import (
    STATE_EQUATION_ERR_FLOOR,
    VORTEX_THRESHOLD,
    add_phases,
    ensemble_transitions,
    enskog_fit,
    grid_of,
    grid_value,
    line_range,
    local_exponents,
    loglog_slope,
    scaling_law,
    scaling_law_in_range,
    seed_means,
    state_equation,
    state_equation_ranges,
    state_equation_residuals,
    transitions,
)
from selfprop.analysis.pipeline import analyze_run, locate
from selfprop.analysis.study_figures import (
    fig1_energy,
    fig2_state,
    fig3_moment,
    fig6_phase,
    fig7_exponents,
    fig_snapshot,
    step_dir,
)
from selfprop.analysis.verdict import steady_flags
from selfprop.files import finite_or_null, write_json
from selfprop.mapping import to_lammps
from selfprop.ownership import Kind, owning
from selfprop.provenance import provenance
from selfprop.provenance import run_code_hash as physics_version
from selfprop.scene import DEFAULT_DT_FRACTION
from selfprop.workflows.chain import Chain, ChainResult, build_chains
from selfprop.workflows.refine import run_refined
from selfprop.workflows.spec import SweepSpec
from selfprop.workflows.studies.claims import claims, minimum_in_C
from selfprop.workflows.studies.report import report_markdown, trends
from selfprop.workflows.sweep import collect

Y_DEFAULT = 1.0e5
#: ``selfprop reproduce --movie``: the fig5 run (gamma = 5) as an animation
MOVIE_NAME = "vortex.gif"


def base_scene(**run: Any) -> dict[str, Any]:
    return {
        "name": "reproduce",
        "box": {"L": 15.0, "walls": "dissipative"},
        "disks": {"C": 0.45, "seed": 1},
        "contact": {"Y": Y_DEFAULT, "gamma": 1.0},
        "drive": {"a": 1.0},
        "run": {"t_equil": 10.0, "t_measure": 20.0, "thermo_every": 100, **run},
    }


@dataclass
class Plan:
    mode: str
    gammas: list[float]
    sweeps: dict[str, SweepSpec] = field(default_factory=dict)
    Y: float = Y_DEFAULT
    #: the figures' files: PNG and PDF, or PNG alone for the quick look
    formats: tuple[str, ...] = FORMATS

    def parameters(self) -> dict[str, Any]:
        # the protocol of the gamma sweeps, as the plan gives it (the smoke plan's is shorter)
        spec = self.sweeps.get("hysteresis") or next(iter(self.sweeps.values()), None)
        run = spec.base["run"] if spec is not None else base_scene()["run"]
        steps = np.diff(sorted(self.gammas))
        seeds = set()
        for v in self.sweeps.values():
            seeds |= {int(x) for x in v.grid.get("disks.seed", [v.base.get("disks", {}).get("seed", 1)])}
        return {
            "mode": self.mode,
            "Y": self.Y,
            "dt": f"{run.get('dt', f'tc/{DEFAULT_DT_FRACTION:g}')} (tc = pi/sqrt(2Y))",
            "t_equil": run["t_equil"],
            "t_measure": run["t_measure"],
            "gamma_grid": self.gammas,
            "gamma_step": float(steps.min()) if len(steps) and np.allclose(steps, steps[0]) else None,
            "vortex_threshold": VORTEX_THRESHOLD,
            "sweeps": {k: {"grid": v.grid, "values": v.values, "direction": v.direction, "refine": v.refine,
                       "settle": v.settle,
                           "init": v.base.get("disks", {}).get("init", "auto")}
                       for k, v in self.sweeps.items()},
            "seeds": sorted(seeds),
        }


#: the phase diagram's gamma grid: a coarse pass in steps of 2, then each leg's bracket
#: walked in steps of 0.5 from its near end, each step continuing the one before, and the
#: new bracket halved to 0.25 (workflows/refine.py). Walking the bracket is a fine ramp
#: there: halving it (1, 0.5, 0.25, each level restarting from the bracket's near end)
#: spent less time above gamma_c before each crossing than the ramp does and widened the
#: hysteresis, up legs by +0.06 to +1.64 and down legs by -0.01 to -0.65 over 6 seeds at four
#: points (workflows/studies/paths.py, docs/reproduction.md "The path to gamma_c")
COARSE_STEP = 2.0
REFINE = [0.5, 0.25]
#: seeds of every phase-diagram point: gamma_c is their mean, with the spread as its error
SEEDS = [1, 2, 3]
#: a gamma_c leg ends once this many steps in a row lie clearly past its transition
#: (workflows/sweep.py settled): the up leg then stops short of gamma = 11 and the down
#: leg starts from where it stopped
SETTLE = 2
#: the hysteresis chains' drive beyond the phase diagram's a (fig1's third branch, fig3)
HYSTERESIS_A_ONLY = 5.0
#: the study's scaling law gamma_c ~ 1/(L^2 C^2) holds below this packing fraction
SCALING_C_MAX = 0.6
#: the full reproduction's packing fractions about the lines' minimum (besides 0.45 and 0.6
#: of the phase diagram's grid): every 0.05 from 0.45 to 0.75
MINIMUM_CS = [0.5, 0.55, 0.65, 0.7, 0.75]
#: the quick reproduction's other box sizes (beside L = 15): smaller than the study's 20
#: and 25, so that the claim "the larger the box, the lower gamma_c" fits in its budget
QUICK_BOXES = [10.0, 20.0]
#: RSA reaches C = 0.50 in an L = 15 box (README, "Reach of the initial states"): the phase
#: diagram starts from RSA up to this packing fraction and from the triangular lattice above
RSA_C_MAX = 0.45


def gamma_grid(step: float) -> list[float]:
    """gamma from 1 to 11 at ``step``: the range of every gamma_c sweep of the reproduction."""
    return [round(1.0 + step * i, 6) for i in range(round(10 / step) + 1)]


def make_plan(mode: str) -> Plan:
    """The sweeps of a reproduction. The phase diagram (fig6) covers C from 0.1 to 0.8
    (quick: 0.3, 0.45 and 0.75 at L = 15, a = 1), three seeds per point, gamma from 1 to 11 in steps
    of 2 refined to 0.25 near each transition; C <= RSA_C_MAX starts from RSA ("phase"),
    denser boxes from the triangular lattice ("phase_dense"). The hysteresis chains of
    fig1 and fig3 (L = 15, C = 0.45) have the same grid and seeds, so that at the phase
    diagram's a they are its chains; a = 5 adds three."""
    if mode == "smoke":
        return smoke_plan()
    if mode not in ("quick", "full"):
        raise ValueError(f"mode {mode!r}: use 'quick' or 'full'")
    quick = mode == "quick"
    coarse = gamma_grid(COARSE_STEP)
    plan = Plan(mode, coarse, formats=(".png",) if quick else FORMATS)
    Ls = [15.0] if quick else [15.0, 20.0, 25.0]
    As = [1.0] if quick else [0.1, 1.0]
    # the phase diagram's protocol and seeds at its (L = 15, C = 0.45) point: the chains of
    # the a it shares with the phase diagram are the same runs (one identity, run once),
    # and fig1 quotes each energy's seed error (the windows are too short for a calibrated
    # within-run one: docs/measurement.md)
    plan.sweeps["hysteresis"] = SweepSpec("hysteresis", base_scene(),
                                          {"drive.a": [*As, HYSTERESIS_A_ONLY], "disks.seed": SEEDS},
                                          "contact.gamma", coarse, "up_down", refine=list(REFINE), settle=SETTLE)
    dense = base_scene()
    dense["disks"]["init"] = "triangular"
    # quick: C = 0.6 between 0.45 and 0.75 puts the lines' minimum inside the grid; the other
    # box sizes (smaller than the study's, for time) come at C = 0.45 alone (phase_boxes)
    Cs_all = [0.3, 0.45, 0.6, 0.75] if quick else [0.1, 0.2, 0.3, 0.45, 0.6, 0.8]
    for name, base, Cs in (("phase", base_scene(), [C for C in Cs_all if C <= RSA_C_MAX]),
                           ("phase_dense", dense, [C for C in Cs_all if C > RSA_C_MAX])):
        plan.sweeps[name] = SweepSpec(name, base, {"box.L": Ls, "disks.C": Cs, "drive.a": As, "disks.seed": SEEDS},
                                      "contact.gamma", coarse, "up_down", refine=list(REFINE), settle=SETTLE)
    if not quick:
        # the lines' minimum resolved: C every 0.05 about it at the study's box sizes, a = 1
        plan.sweeps["phase_minimum"] = SweepSpec(
            "phase_minimum", dense, {"box.L": Ls, "disks.C": MINIMUM_CS, "drive.a": [1.0], "disks.seed": SEEDS},
            "contact.gamma", coarse, "up_down", refine=list(REFINE), settle=SETTLE)
    if quick:
        plan.sweeps["phase_boxes"] = SweepSpec("phase_boxes", base_scene(),
                                               {"box.L": QUICK_BOXES, "disks.C": [0.45], "drive.a": As,
                                                "disks.seed": SEEDS},
                                               "contact.gamma", coarse, "up_down", refine=list(REFINE), settle=SETTLE)
    plan.sweeps["state"] = SweepSpec(
        "state", base_scene(),
        {"disks.C": [0.15, 0.25, 0.35, 0.45, 0.55] if quick else [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7],
         # a = 5 at C = 0.15 overlaps beyond the guard (0.54 R at gamma = 1): these disks are too soft there
         # one box: the phase diagram's disordered steps bring the other sizes
         "drive.a": [0.5, 2.0],
         # C0's dependence on the stiffness (the full run only)
         **({} if quick else {"contact.Y": [3.0e4, Y_DEFAULT, 3.0e5]})},
        "contact.gamma", [1.0, 2.0] if quick else [1.0, 1.5, 2.0], "up")
    plan.sweeps["stiffness"] = SweepSpec(
        # quick: the softer Y only (dt ~ 1/sqrt(Y): a stiffer chain costs 1.7x the default's)
        "stiffness", base_scene(), {"contact.Y": [3.0e4] if quick else [3.0e4, 3.0e5, 1.0e6],
                                    "drive.a": [1.0]}, "contact.gamma", coarse, "up_down", refine=list(REFINE),
        settle=SETTLE)
    snap = base_scene(t_equil=10.0, t_measure=20.0)
    snap["box"]["L"] = 25.0
    snap["disks"] = {"N": 400, "seed": 1}
    n_total = round(30.0 / (math.pi / math.sqrt(2 * Y_DEFAULT) / DEFAULT_DT_FRACTION))
    snap["output"] = {"dump_every": max(1, n_total // 60)}
    plan.sweeps["snapshots"] = SweepSpec("snapshots", snap, {"contact.gamma": [1.0, 5.0]},
                                         "drive.a", [1.0], "up")
    return plan


def smoke_plan() -> Plan:
    """Every sweep of the reproduction on tiny boxes and short runs: for tests of the
    pipeline (figures, report keys), not for physics."""
    gammas = [1.0, 6.0, 11.0]
    plan = Plan("smoke", gammas, Y=2.0e4)

    def b(**kw: Any) -> dict[str, Any]:
        d = base_scene(t_equil=1.0, t_measure=2.0)
        d["box"]["L"] = 8.0
        d["contact"]["Y"] = 2.0e4
        d["run"]["dt"] = "tc/25"
        for k, v in kw.items():
            d.setdefault(k, {}).update(v)
        return d

    plan.sweeps["hysteresis"] = SweepSpec("hysteresis", b(), {"drive.a": [1.0, 5.0]}, "contact.gamma", gammas)
    plan.sweeps["phase"] = SweepSpec("phase", b(), {"box.L": [8.0, 10.0], "drive.a": [1.0], "disks.seed": [1, 2]},
                                     "contact.gamma", gammas, refine=[2.5])
    plan.sweeps["phase_dense"] = SweepSpec("phase_dense", b(disks={"C": 0.6, "init": "triangular"}),
                                           {"box.L": [8.0], "drive.a": [1.0]}, "contact.gamma", gammas, refine=[2.5])
    plan.sweeps["state"] = SweepSpec("state", b(), {"disks.C": [0.2, 0.35, 0.45]}, "contact.gamma", [1.0], "up")
    plan.sweeps["stiffness"] = SweepSpec("stiffness", b(), {"contact.Y": [3.0e4]}, "contact.gamma", gammas)
    snap = b(disks={"N": 30, "seed": 1}, output={"dump_every": 200})
    snap["disks"].pop("C")
    plan.sweeps["snapshots"] = SweepSpec("snapshots", snap, {"contact.gamma": [1.0, 5.0]}, "drive.a", [1.0], "up")
    return plan


#: why a number of report.json is null (strict JSON has no NaN), by its key in a record
REPORT_NULL_REASONS = {
    "gamma_c_err": "no error bar: no crossing inside the swept range (found = false: gamma_c is a bound), "
                   "or none from the chains that found one",
    "gamma_c_first": "the order parameter does not cross the threshold along this leg (found = false)",
    "gamma_c_seed_err": "fewer than two seeds found a crossing: no spread across seeds",
    "gamma_c_fit_err": "no chain found a crossing, so no fit error",
    "ratio": "fewer than two seeds found a crossing: no spread to set against the chains' errors",
    "gamma_c_found_mean": "no chain found a crossing inside the swept range",
    "*": "not defined at this resolution (too few runs or points give it)",
}


#: a reproduction's folder: its runs, figures and report (selfprop.ownership)
REPRODUCTION = Kind("reproduction", lambda name: name in ("runs", "report.json", "report.md")
                    or re.fullmatch(r"fig[0-9][-\w]*\.(png|pdf|gif|mp4)", name) is not None, first=("runs",))


def reproduce(mode: str, out: str | Path, *, force: bool = False, workers: int | None = None,
              scheduler: str | None = None, progress: bool = True, movie: bool = False,
              plan: Plan | None = None) -> dict[str, Any]:
    """Run ``make_plan(mode)`` (or ``plan``, for tests with a plan of their own) into ``out``:
    runs/, fig*.png (and .pdf: ``Plan.formats``), report.json and report.md. ``out`` is the
    reproduction's: files selfprop did not write there are refused unless ``force`` (which
    also redoes every run), and kept with it."""
    plan = plan or make_plan(mode)
    out = Path(out)
    with owning(out, REPRODUCTION, force=force):
        return _reproduce(plan, out, force=force, workers=workers, scheduler=scheduler, progress=progress,
                          movie=movie)


def _reproduce(plan: Plan, out: Path, *, force: bool, workers: int | None, scheduler: str | None,
               progress: bool, movie: bool) -> dict[str, Any]:
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    runs = out / "runs"
    chains: dict[str, list[Chain]] = {name: build_chains(spec, runs) for name, spec in plan.sweeps.items()}
    every = [c for cs in chains.values() for c in cs]
    unique = list({c.identity: c for c in every}.values())
    t_build = time.perf_counter() - t0
    done = run_refined(unique, force=force, workers=workers, scheduler=scheduler, progress=progress)
    results = {r.identity: r for r in done.results}
    t_engine = time.perf_counter() - t0 - t_build
    tables = {}
    failures = []
    for name, cs in chains.items():
        (runs / name).mkdir(parents=True, exist_ok=True)
        # a chain two sweeps share ran once, under the first sweep's grid point: each sweep's
        # table labels it with its own (grid_* columns, which the seed ensembles group by)
        res = collect([dataclasses.replace(results[c.identity], point=c.point) for c in cs], runs / name, name,
                      t_engine)
        failures += [{"sweep": name, "chain": f.identity, "dir": f.failed_dir, "error": f.failure}
                     for f in res.failures]
        if len(res.table):
            tables[name] = add_phases(res.table)
    # one phase diagram: the RSA starts, the lattice starts of denser boxes, the other box sizes
    parts = [tables.pop(k) for k in sorted(tables) if k.startswith("phase_")]
    if parts:
        tables["phase"] = pd.concat([tables.get("phase", pd.DataFrame()), *parts], ignore_index=True)
    report = analyse(plan, tables, runs, out, movie=movie)
    report["failures"] = failures
    report["reused_steps"] = int(sum(results[c.identity].reused for c in unique))
    # a chain shared by two sweeps is one set of runs; LAMMPS time of every run, whether
    # it ran now or was reused from an earlier call
    report["n_runs"] = int(sum(len(results[c.identity].summaries) for c in unique))
    report["n_refined_runs"] = int(sum(len(leg.steps) for leg in done.legs))
    # what the two savings left out: steps past a settled transition, refinement levels
    # where the seeds' scatter already exceeds the grid's share
    report["n_settled_steps_skipped"] = int(sum(len(results[c.identity].skipped) for c in unique))
    report["n_refinement_legs_stopped"] = len(done.settled)
    report["runs_wall_time_s"] = float(sum(s.get("wall_time_s", 0.0) for c in unique
                                           for s in results[c.identity].summaries))
    report["versions"] = provenance()
    report["physics_version"] = physics_version()
    t_total = time.perf_counter() - t0
    report["wall_time_s"] = t_total
    by_sweep = sweep_costs(chains, results)
    report["cost_by_sweep"] = by_sweep
    report["cost_breakdown_s"] = {"rendering_and_validation": t_build, "engine": t_engine,
                                  "analysis_and_figures": t_total - t_build - t_engine,
                                  **{f"lammps_{name}_{part}": c[f"lammps_{part}_s"] for name, c in by_sweep.items()
                                     for part in ("coarse", "refined")}}
    write_json(out / "report.json", finite_or_null(report, REPORT_NULL_REASONS))
    (out / "report.md").write_text(report_markdown(report))
    return report


def sweep_costs(chains: dict[str, list[Chain]], results: dict[str, ChainResult]) -> dict[str, dict[str, Any]]:
    """LAMMPS seconds and runs of each sweep, coarse pass and refined legs apart (a chain
    two sweeps share counts in the first), whether run now or reused from an earlier call;
    ``atom_steps`` (disks x time steps) is the work, to scale a cost to another plan."""
    seen: set[str] = set()
    out: dict[str, dict[str, Any]] = {}
    for name, cs in chains.items():
        rec = {"runs_coarse": 0, "runs_refined": 0, "lammps_coarse_s": 0.0, "lammps_refined_s": 0.0,
               "atom_steps": 0.0}
        for c in cs:
            if c.identity in seen:
                continue
            seen.add(c.identity)
            dt = to_lammps(c.steps[0].scene).dt  # t_c / K: the same for every gamma of a chain
            for s in results[c.identity].summaries:
                part = "refined" if s.get("refine_step") else "coarse"
                rec[f"runs_{part}"] += 1
                rec[f"lammps_{part}_s"] += float(s.get("wall_time_s") or 0.0)
                # a step's clock starts at its own start (t_end is its length)
                rec["atom_steps"] += float(s["N"]) * float(s.get("t_end") or 0.0) / dt
        out[name] = rec
    return out


def refined_steps_max(spec: SweepSpec) -> int:
    """The most refined steps one chain of ``spec`` can run: every leg crossing, each
    level filling its bracket (the widest gap of the values, then each refinement step)."""
    vals = sorted(set(spec.values))
    if not spec.refine or len(vals) < 2:
        return 0
    legs = 2 if spec.direction == "up_down" else 1
    width, n = max(b - a for a, b in itertools.pairwise(vals)), 0
    for r in spec.refine:
        n += max(math.ceil(width / r - 1e-9) - 1, 0)
        width = r
    return legs * n


def estimate_cost(plan: Plan, atom_steps_per_s: float, workers: int = 2) -> dict[str, Any]:
    """What a plan costs before it runs: per sweep, the disk-steps (disks x time steps) of
    its coarse pass and the most its refinement can add, and the LAMMPS seconds these take
    at ``atom_steps_per_s`` per core (a measured rate: ``cost_by_sweep`` of a run gives
    atom_steps / lammps seconds); the total wall time assumes ``workers`` busy cores."""
    seen: set[str] = set()
    out: dict[str, Any] = {"sweeps": {}}
    for name, spec in plan.sweeps.items():
        coarse = refined = 0.0
        runs = 0
        extra = refined_steps_max(spec)
        for c in build_chains(spec, Path("estimate")):  # validates, writes nothing
            if c.identity in seen:
                continue
            seen.add(c.identity)
            p = to_lammps(c.steps[0].scene)
            per_run = c.steps[0].scene.N * (p.n_equil + p.n_measure)
            coarse += per_run * len(c.steps)
            refined += per_run * extra
            runs += len(c.steps)
        out["sweeps"][name] = {"runs_coarse": runs, "atom_steps_coarse": coarse, "atom_steps_refined_max": refined,
                               "lammps_s_coarse": coarse / atom_steps_per_s,
                               "lammps_s_max": (coarse + refined) / atom_steps_per_s}
    total = sum(v["lammps_s_max"] for v in out["sweeps"].values())
    out["lammps_s_coarse"] = sum(v["lammps_s_coarse"] for v in out["sweeps"].values())
    out["lammps_s_max"] = total
    out["wall_s_max"] = total / workers
    return out


def analyse(plan: Plan, tables: dict[str, pd.DataFrame], runs: Path, out: Path, *,
            movie: bool = False) -> dict[str, Any]:
    params = plan.parameters()
    report: dict[str, Any] = {"parameters": params, "figures": {}}
    h = tables["hysteresis"]
    allruns = pd.concat([t for k, t in tables.items() if k not in ("stiffness", "snapshots")], ignore_index=True)
    allruns = allruns[np.isclose(allruns["Y"], plan.Y)]

    # Fig. 1 and the log-log slope of E(gamma) in the disordered phase, from the means
    # over the seeds at the gamma every seed ran (the coarse grid), with their seed errors
    hm = seed_means(h)
    hm = hm[hm["complete"]]
    report["figures"]["fig1"] = fig1_energy(hm, out, formats=plan.formats)
    report["hysteresis_point"] = {"L": float(h["L"].iloc[0]), "C": float(h["C"].iloc[0])} \
        if h["L"].nunique() == 1 and h["C"].nunique() == 1 else None
    report["hysteresis_seeds"] = int(hm["n_seeds"].max())
    # the slope over every seed's disordered up steps, refined ones included (the scatter of
    # the runs about the line is its error): the seed means alone leave two gas steps at a = 5
    slopes = []
    for a, g in h[(h["direction"] == "up") & (h["phase"] == "disordered")].groupby("a"):
        s, se = loglog_slope(g["gamma"].to_numpy(), g["E"].to_numpy())
        slopes.append({"a": float(a), "slope": s, "slope_err": se, "n": len(g), "n_not_steady": _not_steady(g)})
    report["E_gamma_loglog_slope"] = slopes
    report["E_over_a"] = e_over_a_spread(hm)
    report["E_error_ratio"] = e_error_ratio(hm)

    # Fig. 2: state equation over every disordered run at the default stiffness
    fit = state_equation(allruns)
    # the hysteresis chains at the phase diagram's a are its own: counted once
    ph = tables["phase"]
    report["En_seed_scatter"] = en_seed_scatter(pd.concat([ph, h[~h["chain"].isin(ph["chain"])]],
                                                          ignore_index=True))
    report["state_equation"] = fit.to_dict()
    report["C0"], report["C0_err"] = fit.C0, fit.C0_err
    report["state_equation_ranges"] = state_equation_ranges(allruns)
    report["state_equation_line_range"] = line_range(report["state_equation_ranges"])
    report["state_equation_enskog"] = enskog_fit(allruns)
    resid = state_equation_residuals(allruns, fit)
    report["state_equation_residuals"] = residuals_by_C(resid)
    report["figures"]["fig2"] = fig2_state(allruns, fit, resid, out, formats=plan.formats)

    # Fig. 3: one chain's steps (the first seed), its M(t) traces beside them
    report["figures"]["fig3"] = fig3_moment(first_seed(h), runs, out, formats=plan.formats)
    report["moment"] = moment_summary(h)

    # Figs. 4, 5
    snaps = tables.get("snapshots")
    if snaps is not None:
        for fig, gamma in (("fig4", 1.0), ("fig5", 5.0)):
            row = snaps[np.isclose(snaps["gamma"], gamma)]
            d = step_dir(runs, row.iloc[0]) if len(row) else None
            if d is not None and (d / "dump.lammpstrj").exists():
                r = row.iloc[0]
                report["figures"][fig] = fig_snapshot(
                    d / "dump.lammpstrj", out, fig,
                    rf"N = {int(r['N'])}, L = {r['L']:g}, a = {r['a']:g}, $\gamma$ = {gamma:g}: {r['phase']} "
                    rf"($|\langle\Phi\rangle|$ = {abs(r['order']):.2f})", formats=plan.formats)
                if movie and fig == "fig5":
                    # the vortex forming from the random start; remade with the figures on every call
                    report["movie"] = str(write_movie(d / "dump.lammpstrj", out / MOVIE_NAME, force=True).path)
        cols = [c for c in ("gamma", "N", "L", "a", "order", "order_err", "E", "E_err", "phase", "steady")
                if c in snaps]
        report["snapshots"] = snaps[cols].to_dict("records")
        # the density near the walls against the centre, from each snapshot's frames
        for snap, (_, row) in zip(report["snapshots"], snaps.iterrows(), strict=True):
            d = step_dir(runs, row)
            if d is not None and (d / "dump.lammpstrj").exists():
                dens = analyze_run(locate(d / "dump.lammpstrj"), None, make_figures=False).summary
                snap.update({k: dens[k] for k in ("C_wall", "C_wall_err", "C_centre", "C_centre_err") if k in dens})

    # Fig. 6: gamma_c of every point of the phase diagram, both legs, the mean over its
    # seeds (one chain per seed): one record per (L, C, a, leg). The hysteresis chains (a
    # finer grid, one seed) are their own records; every chain once in gamma_c_chains (a
    # chain two sweeps share is one identity, run once)
    phase_trans = ensemble_transitions(tables["phase"])
    report["gamma_c"] = [t.to_dict() for t in phase_trans]
    report["gamma_c_hysteresis"] = [t.to_dict() for t in ensemble_transitions(h)]
    both = pd.concat([tables["phase"], h], ignore_index=True).drop_duplicates(subset=["chain", "direction", "gamma"])
    report["gamma_c_chains"] = [t.to_dict() for t in transitions(both)]
    report["figures"]["fig6"] = fig6_phase([t.to_dict() for t in phase_trans], params, out, formats=plan.formats)
    exps: dict[str, dict[str, list[dict[str, Any]]]] = {}
    laws, ranges, laws_all = {}, {}, {}
    for var in ("C", "L"):
        exps[var] = {d: [e.to_dict() for e in local_exponents(phase_trans, var, d)] for d in ("up", "down")}
    for direction in ("up", "down"):
        ranged = scaling_law_in_range(phase_trans, direction)
        laws[direction] = ranged.to_dict() if ranged.law else None
        ranges[direction] = ranged.ranges
        law = scaling_law(phase_trans, direction)
        laws_all[direction] = law.to_dict() if law else None
    # the study's law is a statement about the dilute side of the minimum: fitted there alone
    below = [t for t in phase_trans if t.C < SCALING_C_MAX - 1e-9]
    claim_laws, claim_ranges = {}, {}
    for direction in ("up", "down"):
        ranged = scaling_law_in_range(below, direction)
        claim_laws[direction] = ranged.law.to_dict() if ranged.law else None
        claim_ranges[direction] = ranged.ranges
    report["scaling_law_dilute"] = claim_laws
    report["scaling_law_dilute_ranges"] = claim_ranges
    report["local_exponents"] = exps
    report["scaling_law"] = laws
    report["scaling_law_ranges"] = ranges
    report["scaling_law_full_range"] = laws_all
    report["figures"]["fig7"] = fig7_exponents(exps, out, ranges, formats=plan.formats)
    report["trends"] = trends(report["gamma_c"])
    report["C_min"] = minimum_in_C(report["gamma_c"])

    # stiffness sensitivity: gamma_c of the a = 1 hysteresis chain and C0 at other Y
    sens = []
    stiff = tables.get("stiffness")
    if stiff is not None:
        # the stiffness chains' seed (base_scene's)
        base_rows = first_seed(h)
        base_rows = base_rows[np.isclose(base_rows["a"], 1.0)]
        report["stiffness_point"] = {"L": float(base_rows["L"].iloc[0]), "C": float(base_rows["C"].iloc[0]),
                                     "a": 1.0} if len(base_rows) else None
        for Y, g in pd.concat([stiff, base_rows]).groupby("Y"):
            rec: dict[str, Any] = {"Y": float(Y)}
            for t in transitions(g):
                rec[f"gamma_c_{t.direction}"] = t.gamma_c if t.found else None
                rec[f"gamma_c_{t.direction}_err"] = t.gamma_c_err if t.found else None
            dis = g[(g["phase"] == "disordered") & (g["direction"] == "up")]
            s, se = loglog_slope(dis["gamma"].to_numpy(), dis["E"].to_numpy())
            rec["E_gamma_slope"], rec["E_gamma_slope_err"] = s, se
            rec["n_not_steady"] = _not_steady(g)
            rec["E_at_gamma1"] = float(g[(g["direction"] == "up") & np.isclose(g["gamma"], 1.0)]["E"].mean())
            st = tables.get("state")
            if st is not None and (np.isclose(st["Y"], Y)).any():
                try:
                    fitY = state_equation(st[np.isclose(st["Y"], Y)])
                    rec["C0"], rec["C0_err"] = fitY.C0, fitY.C0_err
                except ValueError:
                    pass
            sens.append(rec)
    report["stiffness_sensitivity"] = sens
    report["claims"] = claims(report, trends)
    return report


def first_seed(t: pd.DataFrame) -> pd.DataFrame:
    """The rows of the table's first seed (all of them without a seed axis)."""
    if "grid_seed" not in t or t["grid_seed"].isna().all():
        return t
    return t[t["grid_seed"] == t["grid_seed"].min()]


def en_seed_scatter(t: pd.DataFrame) -> dict[str, Any] | None:
    """The relative scatter of En across seeds (std / En) at the disordered coarse steps
    that every seed of a point ran, against the state equation's error floor."""
    m = seed_means(t)
    g = m[m["complete"] & (m["phase"] == "disordered") & (m["n_seeds"] >= 2)]
    rel = (g["En_spread"] / g["En"].abs()).replace([np.inf, -np.inf], np.nan).dropna()
    if not len(rel):
        return None
    return {"n": len(rel), "median": float(rel.median()), "max": float(rel.max()),
            "floor": STATE_EQUATION_ERR_FLOOR}


def e_error_ratio(hm: pd.DataFrame) -> dict[str, Any] | None:
    """How the seed error of E compares with the within-run one over fig1's points (median
    and range of the seeds' spread over the mean within-run error, which is seed_err over
    the error of the mean the within-run errors predict), gas and vortex apart."""
    out: dict[str, Any] = {}
    for phase in ("disordered", "vortex"):
        g = hm[(hm["phase"] == phase) & (hm["n_seeds"] >= 2)]
        r = g["E_ratio"].dropna()
        if len(r):
            out[phase] = {"n": len(r), "median": float(r.median()), "min": float(r.min()), "max": float(r.max())}
    return out or None


def _not_steady(rows: pd.DataFrame) -> int:
    return int((~steady_flags(rows["steady"])).sum()) if "steady" in rows else 0


def e_over_a_spread(h: pd.DataFrame) -> list[dict[str, Any]]:
    """How close the disordered up-leg branches E/a of different a lie, at each gamma where
    at least two a are disordered: the largest over the smallest E/a."""
    d = h[(h["direction"] == "up") & (h["phase"] == "disordered") & (h["a"] > 0)]
    out = []
    for gamma, g in d.groupby("gamma"):
        if g["a"].nunique() < 2:
            continue
        ea = g["E"] / g["a"]
        out.append({"gamma": float(gamma), "a": sorted(float(x) for x in g["a"].unique()),
                    "ratio": float(ea.max() / ea.min()), "n_not_steady": _not_steady(g)})
    return out


def residuals_by_C(resid: pd.DataFrame) -> list[dict[str, Any]]:
    """Per packing fraction of the state-equation fit: runs, and how many lie more than
    2 sigma above or below the line."""
    out = []
    grid = grid_of(resid["C"].tolist())
    keys = [grid_value(c, grid) for c in resid["C"]]
    for c, g in resid.groupby(keys):
        p = g["pull"]
        out.append({"C": float(c), "n": len(g), "n_above": int((p > 2).sum()), "n_below": int((p < -2).sum()),
                    "mean_pull": float(p.mean())})
    return out


def moment_summary(h: pd.DataFrame, a: float = 5.0) -> dict[str, Any] | None:
    """Fig. 3's claims as counts: <M> within 2 sigma of zero in the disordered steps,
    beyond it in the vortex steps, and the signs there; None without steps at ``a``."""
    g = h[np.isclose(h["a"], a)]
    if not len(g):
        return None
    zero = (g["M"].abs() <= 2 * g["M_err"])
    dis, vor = g["phase"] == "disordered", g["phase"] == "vortex"
    return {"a": a, "n_disordered": int(dis.sum()), "n_disordered_zero": int((dis & zero).sum()),
            "n_vortex": int(vor.sum()), "n_vortex_nonzero": int((vor & ~zero).sum()),
            "n_vortex_positive": int((vor & ~zero & (g["M"] > 0)).sum()),
            "n_vortex_negative": int((vor & ~zero & (g["M"] < 0)).sum()),
            "n_vortex_steady": int(vor.sum()) - _not_steady(g[vor])}
