"""How long a gamma step must wait: gamma_c up and down and the hysteresis width against
the step duration (issue 14 item 3). ``selfprop waiting -o DIR``.

The plan (:func:`make_plan`): at the reproduction's hysteresis point, L = 15, C = 0.45,
a = 1, Y = 1e5 (workflows/studies/reproduce.py ``base_scene``), one sweep per step duration
t_step in :data:`DURATIONS` = 10, 30, 100, 300 time units, each step t_equil = t_step / 3
of transient and t_measure = 2 t_step / 3 of measurement (the reproduction's own step,
10 + 20, is t_step = 30). Each sweep is three chains, ``disks.seed`` = 1, 2, 3 (a grid
axis), gamma 3, 4, ..., 9 up then down (:data:`GAMMAS`: steps of 1 around the
reproduction's gamma_c at this point, 5.7 up and 4.9 down in docs/full-run, with room for
the transition to move with the wait), each step continuing from the one before, and each
leg refined near its crossing to 0.5 and then 0.25 (:data:`REFINE`, workflows/refine.py).

:func:`analyse` gives, per duration, gamma_c of each leg over the seeds
(analysis/phase.py ``ensemble_transitions``, fitted over every window, with the count of
those not steady: :func:`duration_record` says why) and the width gamma_c,up - gamma_c,down
(:func:`hysteresis_width`: from each seed's own pair of legs, then over the seeds), with
the verdict of the steps' windows and what the reproduction would cost at each duration
(:func:`protocol_cost`); :func:`convergence` says which durations agree with the longest.
DIR gets ``runs/`` (the sweeps' run directories, reused on a rerun by the same code),
``waiting.json`` and ``waiting.png``/``.pdf``; ``--analyse`` redoes the last two from the
sweep tables in ``runs/``. Not part of ``selfprop reproduce``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from selfprop.analysis.figures import grid, save_study, styled, subplots
from selfprop.analysis.phase import Transition, add_phases, ensemble_transitions, transitions
from selfprop.analysis.seeds import aggregate
from selfprop.analysis.verdict import steady_flags
from selfprop.errors import SceneError
from selfprop.files import finite_or_null, write_json
from selfprop.mapping import to_lammps
from selfprop.ownership import Kind, check_folder, owning
from selfprop.scene import scene_from_dict
from selfprop.workflows.spec import SweepSpec
from selfprop.workflows.studies.reproduce import base_scene, estimate_cost, refined_steps_max
from selfprop.workflows.studies.reproduce import make_plan as reproduction_plan
from selfprop.workflows.sweep import run_sweeps

#: step durations t_step (time units); t_equil is EQUIL_FRACTION of each, the rest measured
DURATIONS = (10.0, 30.0, 100.0, 300.0)
EQUIL_FRACTION = 1.0 / 3.0
SEEDS = (1, 2, 3)
GAMMAS = (3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0)
REFINE = (0.5, 0.25)
POINT = {"L": 15.0, "C": 0.45, "a": 1.0}
#: two gamma_c (or widths) agree when they differ by less than this many standard errors
Z_AGREE = 2.0
JSON_NAME = "waiting.json"
FIGURE_NAME = "waiting"
#: what DIR may hold without --force (the lock file is rundir's)
#: the study's folder: the sweeps' runs, waiting.json and the figure (selfprop.ownership)
WAITING = Kind("waiting study", lambda name: name in ("runs", JSON_NAME, f"{FIGURE_NAME}.png", f"{FIGURE_NAME}.pdf"),
               first=("runs",))


def sweep_name(t_step: float) -> str:
    return f"t{t_step:g}"


def make_spec(t_step: float, seeds: Sequence[int] = SEEDS, gammas: Sequence[float] = GAMMAS,
              refine: Sequence[float] = REFINE, point: dict[str, float] | None = None,
              **base: Any) -> SweepSpec:
    """The sweep of one step duration (module docstring); ``base`` overrides scene keys
    as ``section={...}`` (a tiny box for tests)."""
    t_equil = round(t_step * EQUIL_FRACTION, 9)
    scene = base_scene(t_equil=t_equil, t_measure=round(t_step - t_equil, 9))
    p = {**POINT, **(point or {})}
    scene["box"]["L"], scene["disks"]["C"], scene["drive"]["a"] = p["L"], p["C"], p["a"]
    for sec, vals in base.items():
        scene.setdefault(sec, {}).update(vals)
    return SweepSpec(sweep_name(t_step), scene, {"disks.seed": list(seeds)}, "contact.gamma", list(gammas),
                     "up_down", refine=list(refine))


def make_plan(durations: Sequence[float] = DURATIONS, seeds: Sequence[int] = SEEDS,
              **kw: Any) -> dict[float, SweepSpec]:
    """One sweep per step duration (module docstring)."""
    return {float(t): make_spec(float(t), seeds, **kw) for t in durations}


def hysteresis_width(up: Sequence[Transition], down: Sequence[Transition]) -> dict[str, Any]:
    """gamma_c,up - gamma_c,down of each seed (its down leg continues its own up leg, so the
    two are paired, not independent), then over the seeds by the ensemble rule of
    ``ensemble_transition``: the mean, its error the seeds' standard error floored at the
    mean of the per-seed errors (each the two legs' errors in quadrature) / sqrt(n).
    A seed where either leg found no transition gives no width (``n_found`` counts those
    that did; ``found`` only when all did)."""
    by_seed = {t.seed: t for t in down}
    pairs = [(u, by_seed[u.seed]) for u in up if u.seed in by_seed]
    rows = [{"seed": u.seed, "width": u.gamma_c - d.gamma_c, "width_err": math.hypot(u.gamma_c_err, d.gamma_c_err)}
            for u, d in pairs if u.found and d.found]
    n, nf = len(pairs), len(rows)
    stats = aggregate(rows, ("width",))["width"] if rows else {"mean": math.nan, "seed_err": math.nan,
                                                                "within_err": math.nan}
    fit = stats["within_err"]
    err = max(stats["seed_err"], fit / math.sqrt(nf)) if nf >= 2 else fit
    return {"width": stats["mean"], "width_err": err, "width_seed_err": stats["seed_err"], "width_fit_err": fit,
            "n_seeds": n, "n_found": nf, "found": n > 0 and nf == n, "seeds": [r["seed"] for r in rows],
            "widths": [r["width"] for r in rows], "width_errs": [r["width_err"] for r in rows]}


def leg_rows(t: pd.DataFrame, direction: str) -> pd.DataFrame:
    """The steps a leg's fit uses (phase.transition: the down leg starts from the up leg's top)."""
    rows = [t[t["direction"] == direction]]
    if direction == "down":
        rows += [g[g["direction"] == "up"].sort_values("gamma").tail(1) for _, g in t.groupby("chain")]
    return pd.concat(rows)


def mark_windows(leg: dict[str, Any], t: pd.DataFrame) -> dict[str, Any]:
    """An ensemble leg fitted over every window, with the count of those not steady
    (``n_not_steady``; ``steady_only`` only when there are none)."""
    rows = leg_rows(t, leg["direction"])
    bad = int((~steady_flags(rows["steady"])).sum()) if "steady" in rows else 0
    return {**leg, "n_not_steady": bad, "n_windows": len(rows), "steady_only": bad == 0, "n_excluded": 0,
            "excluded": f"{bad} of {len(rows)} windows not steady, every window fitted" if bad else ""}


def _leg(ens: list[dict[str, Any]], direction: str) -> dict[str, Any] | None:
    return next((e for e in ens if e["direction"] == direction), None)


def duration_record(t_step: float, table: pd.DataFrame, dt: float) -> dict[str, Any]:
    """What one duration's sweep table gives: gamma_c of each leg over the seeds, the
    width, the verdict of its steps' windows and its cost (``dt``: the runs' time step)."""
    t = add_phases(table)
    # Every window is fitted, at every duration alike, and each leg says how many of them
    # were not steady. Near gamma_c the order parameter switches within a long window (the
    # intermittency measured here), so most windows there fail the sampling or the drift
    # test, and phase.transition's steady-only fit would place gamma_c among the few steady
    # steps far from it (at t_step = 300 it found a transition in 1 of 3 up legs).
    fit_rows = t.assign(steady=True)
    per_chain = transitions(fit_rows)
    ens = [mark_windows(e.to_dict(), t) for e in ensemble_transitions(fit_rows)]
    steady_fit = {e.direction: e.n_found for e in ensemble_transitions(t)}
    # parquet gives the tag lists back as arrays
    tags = t["failed"] if "failed" in t else [None] * len(t)
    verdict = aggregate([{"steady": bool(st), "failed": [] if f is None else list(f)}
                         for st, f in zip(steady_flags(t["steady"]), tags, strict=True)], ())
    t_equil = round(t_step * EQUIL_FRACTION, 9)
    refined = t["refine_step"] > 0 if "refine_step" in t else pd.Series(False, index=t.index)
    up, down = _leg(ens, "up"), _leg(ens, "down")
    width = hysteresis_width([c for c in per_chain if c.direction == "up"],
                             [c for c in per_chain if c.direction == "down"])
    # the width is as steady as the windows of both legs
    width["steady_only"] = bool(up and down and up["steady_only"] and down["steady_only"])
    return {
        "t_step": t_step, "t_equil": t_equil, "t_measure": t_step - t_equil,
        "up": up, "down": down, "width": width,
        # legs in which the steady-only fit finds a transition inside the range, for comparison
        "steady_only_fit_found": steady_fit,
        "n_runs": len(t), "n_refined_runs": int(refined.sum()),
        # every window's verdict: the tags counted (a warning's text names its own numbers)
        "steady": verdict["steady"], "n_not_steady": verdict["n_not_steady"],
        "n_with_warnings": int(sum(w is not None and len(w) > 0 for w in t["warnings"])) if "warnings" in t else 0,
        "failed": verdict["failed"],
        "lammps_s": float(t["wall_time_s"].sum()),
        "disk_steps": float((t["N"] * t["t_end"]).sum() / dt),
    }


def agree(a: float, ea: float, b: float, eb: float) -> bool:
    """Whether a +- ea and b +- eb differ by at most Z_AGREE standard errors (independent errors)."""
    return bool(abs(a - b) <= Z_AGREE * math.hypot(ea, eb))


def convergence(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Against the longest duration: which durations give gamma_c up and down and the
    width within Z_AGREE sigma of it; the shortest from which every longer one agrees too
    (``shortest_converged``, None when not even the second longest does); whether the
    longest duration's width is more than Z_AGREE sigma above zero (``hysteresis_survives``)."""
    recs = sorted(records, key=lambda r: r["t_step"])
    if not recs:
        return {}
    ref = recs[-1]
    out: dict[str, Any] = {"reference_t_step": ref["t_step"], "z": Z_AGREE, "agrees": []}

    def value(r: dict[str, Any], key: str) -> tuple[float, float] | None:
        if key == "width":
            w = r["width"]
            return (w["width"], w["width_err"]) if w["found"] else None
        leg = r[key]
        return (leg["gamma_c"], leg["gamma_c_err"]) if leg and leg["found"] else None

    for r in recs:
        rec = {"t_step": r["t_step"]}
        for key in ("up", "down", "width"):
            a, b = value(r, key), value(ref, key)
            rec[key] = None if a is None or b is None else agree(a[0], a[1], b[0], b[1])
        out["agrees"].append(rec)
    shortest = None
    for rec in reversed(out["agrees"][:-1]):
        if all(rec[k] for k in ("up", "down", "width")):
            shortest = rec["t_step"]
        else:
            break
    out["shortest_converged"] = shortest
    w = value(ref, "width")
    out["hysteresis_survives"] = None if w is None else bool(w[0] > Z_AGREE * w[1])
    return out


def protocol_cost(t_step: float, rate: float) -> dict[str, Any]:
    """What the quick and the full reproduction would cost with every gamma sweep at this
    step duration (``reproduce.estimate_cost``: disk-steps counted, the refinement at its
    most), and the LAMMPS seconds at ``rate`` disk-steps per second and core."""

    t_equil = round(t_step * EQUIL_FRACTION, 9)
    out: dict[str, Any] = {"t_step": t_step, "rate_disk_steps_per_s": rate}
    for mode in ("quick", "full"):
        plan = reproduction_plan(mode)
        for spec in plan.sweeps.values():
            if spec.direction == "up_down":  # the gamma sweeps; the state sweep and snapshots keep theirs
                spec.base["run"].update(t_equil=t_equil, t_measure=round(t_step - t_equil, 9))
        est = estimate_cost(plan, rate)
        steps = sum(v["atom_steps_coarse"] + v["atom_steps_refined_max"] for v in est["sweeps"].values())
        out[mode] = {"disk_steps_max": steps, "lammps_s_max": est["lammps_s_max"],
                     "wall_s_max_two_workers": est["wall_s_max"]}
    return out


def check_output(out: Path, force: bool) -> None:
    """Refuse a DIR holding what this study does not write, unless ``force`` (selfprop.ownership)."""
    check_folder(out, WAITING, WAITING.owns, force=force)


def run(out: str | Path, plan: dict[float, SweepSpec] | None = None, *, force: bool = False,
        workers: int | None = 1, progress: bool = True) -> dict[str, Any]:
    """Run the plan into ``out`` (finished steps are reused), then :func:`analyse` it."""
    out = Path(out)
    plan = plan or make_plan()
    with owning(out, WAITING, force=force):
        return _run(out, plan, force=force, workers=workers, progress=progress)


def _run(out: Path, plan: dict[float, SweepSpec], *, force: bool, workers: int | None,
         progress: bool) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    swept = run_sweeps({sweep_name(t): spec for t, spec in plan.items()}, out / "runs", force=force, workers=workers,
                       progress=progress)
    failures = [{"t_step": t, "chain": f.identity, "dir": f.failed_dir, "error": f.failure}
                for t in plan for f in swept[sweep_name(t)].failures]
    return analyse(out, plan, failures)


def analyse(out: str | Path, plan: dict[float, SweepSpec] | None = None,
            failures: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """waiting.json and the figure from the sweep tables a run left in ``out/runs/tT``
    (their steps are not looked at again: the analysis can change without a rerun)."""
    out = Path(out)
    plan = plan or make_plan()
    records = []
    for t, spec in plan.items():
        path = out / "runs" / sweep_name(t) / "sweep.parquet"
        if not path.exists():
            raise SceneError("-o", str(out), f"holds no sweep table for t_step = {t:g} ({path})",
                             "run the experiment first (without --analyse)")
        table = pd.read_parquet(path)
        if len(table):
            dt = to_lammps(scene_from_dict(spec.base)).dt  # t_c / K: one for every gamma of the sweep
            rec = duration_record(t, table, dt)
            # the refinement's most: every leg crossing, each level filling its bracket
            rec["n_refined_max"] = refined_steps_max(spec) * len(spec.grid_points())
            records.append(rec)
    spec0 = next(iter(plan.values()))
    sweeps = {t: json.loads((out / "runs" / sweep_name(t) / "sweep.json").read_text()) for t in plan}
    code = {t: s.get("code_hash") for t, s in sweeps.items()}
    conv = convergence(records)
    result: dict[str, Any] = {
        "point": {k: spec0.base[s][k] for s, k in (("box", "L"), ("disks", "C"), ("drive", "a"), ("contact", "Y"))},
        "protocol": {"durations": sorted(plan), "equil_fraction": EQUIL_FRACTION, "gammas": spec0.values,
                     "refine": spec0.refine, "seeds": spec0.grid["disks.seed"], "direction": spec0.direction},
        "durations": records,
        "convergence": conv,
        "failures": failures or [],
        "rate_disk_steps_per_s": sum(r["disk_steps"] for r in records) / sum(r["lammps_s"] for r in records),
        "runs_code_hash": sorted(set(code.values()), key=str),
        # each sweep table records the run's wall time up to its collection: the last is the run's
        "run_wall_time_s": max(float(s.get("wall_time_s") or 0.0) for s in sweeps.values()),
    }
    # the shortest step that agrees with every longer one; the longest when none does
    chosen = conv.get("shortest_converged") or conv.get("reference_t_step")
    result["recommended_t_step"] = chosen
    result["recommended_converged"] = conv.get("shortest_converged") is not None
    result["protocol_cost"] = [protocol_cost(r["t_step"], result["rate_disk_steps_per_s"]) for r in records]
    result["figure"] = figure(records, out, result["point"])
    write_json(out / JSON_NAME, finite_or_null(result, {"*": "not measured: no seed's leg gave this transition"}))
    return result


@styled
def figure(records: Sequence[dict[str, Any]], out: Path, point: dict[str, float] | None = None) -> list[str]:
    """gamma_c up and down (ensemble mean, bars 2 sigma) and the width against t_step; a
    leg some seed found no transition in is drawn as a bound (a triangle at the range end)."""
    fig, (ax, axw) = subplots(2, 1, figsize=(5.6, 6.0), sharex=True, height_ratios=[1.4, 1],
                                  constrained_layout=True)
    recs = sorted(records, key=lambda r: r["t_step"])
    for direction, marker, fill, shift in (("up", "o", True, 0.97), ("down", "s", False, 1.03)):
        pts = [(r["t_step"], r[direction]) for r in recs if r[direction] and r[direction]["found"]]
        if pts:
            ax.errorbar([t * shift for t, _ in pts], [e["gamma_c"] for _, e in pts],
                        yerr=[2 * e["gamma_c_err"] for _, e in pts], marker=marker, mfc="C0" if fill else "none",
                        color="C0" if fill else "C3", ls="-" if fill else "--", capsize=3, lw=1,
                        label=rf"$\gamma_c$ {direction}")
            for t, e in pts:  # each seed's own gamma_c
                ax.plot([t * shift] * len(e["gamma_c_seeds"]), e["gamma_c_seeds"], ".", ms=3,
                        color="C0" if fill else "C3", alpha=0.5)
        for r in recs:
            e = r[direction]
            if e and not e["found"]:
                ax.plot([r["t_step"] * shift], [e["gamma_c"]], "^" if e["bound"] == "above" else "v",
                        color="C0" if fill else "C3", mfc="C0" if fill else "none", ms=7)
    ws = [r for r in recs if r["width"]["n_found"]]
    if ws:
        axw.errorbar([r["t_step"] for r in ws], [r["width"]["width"] for r in ws],
                     yerr=[2 * r["width"]["width_err"] for r in ws], marker="D", color="k", capsize=3, lw=1)
    axw.axhline(0.0, color="0.5", lw=0.8)
    axw.set_xscale("log")
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    axw.set_xticks([r["t_step"] for r in recs])
    axw.xaxis.set_major_formatter(ScalarFormatter())
    axw.xaxis.set_minor_formatter(NullFormatter())
    axw.set_xlabel(r"step duration $t_{step}$ ($t_{equil} = t_{step}/3$)")
    axw.set_ylabel(r"$\gamma_{c,up} - \gamma_{c,down}$")
    ax.set_ylabel(r"$\gamma_c$")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best")
    where = f"$L = {point['L']:g}$, $C = {point['C']:g}$, $a = {point['a']:g}$: " if point else ""
    ax.set_title(where + r"$\gamma_c$ over seeds (bars 2$\sigma$, dots: each seed)", fontsize=9.5)
    grid([ax, axw])
    return save_study(fig, out, FIGURE_NAME)


def parse_durations(text: str) -> list[float]:
    """``--durations 10,30,100``: the step durations, each > 0."""
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        vals = []
    if not vals or any(not math.isfinite(v) or v <= 0 for v in vals):
        raise SceneError("--durations", text, "must be step durations > 0, separated by commas",
                         "e.g. --durations 10,30,100,300")
    return vals


def _pm(x: float, e: float) -> str:
    return f"{x:.2f} +- {e:.2f}" if math.isfinite(x) else "n/a"


def summary_lines(res: dict[str, Any]) -> list[str]:
    """One line per duration, then the convergence verdict (all from ``res``)."""
    lines = []
    for r in res["durations"]:
        parts = [f"t_step = {r['t_step']:g}:"]
        for d in ("up", "down"):
            e = r[d]
            if e is None:
                parts.append(f"{d} none")
            elif e["found"]:
                parts.append(f"{d} {_pm(e['gamma_c'], e['gamma_c_err'])} "
                             f"({e['n_not_steady']}/{e['n_windows']} windows not steady)")
            else:
                parts.append(f"{d} {e['bound']} {e['gamma_c']:g} ({e['n_found']}/{e['n_seeds']} found)")
        w = r["width"]
        parts.append(f"width {_pm(w['width'], w['width_err'])} ({w['n_found']}/{w['n_seeds']} seeds)")
        parts.append(f"{r['n_runs']} runs, {r['lammps_s']:.0f} s, {r['n_not_steady']} not steady")
        lines.append(" ".join(parts))
    c = res["convergence"]
    if c:
        lines.append(f"converged from t_step = {c['shortest_converged']} (against {c['reference_t_step']:g}); "
                     f"hysteresis survives at the longest: {c['hysteresis_survives']}")
    return lines
