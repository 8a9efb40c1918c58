"""Does gamma_c depend on the path taken to it? ``selfprop paths -o DIR``.

Two protocols reach the transitions at the same step duration (the reproduction's
10 + 20 time units per gamma step, :data:`T_STEP`), from the same seeds and initial states:

* ``ramp`` -- a fine continuous ramp, gamma from 1 to 11 in steps of :data:`RAMP_STEP`
  = 0.5, up then down, each step continuing from the one before; a leg ends once
  :data:`RAMP_SETTLE` steps in a row lie clearly past its transition, the same distance in
  gamma (4) as the reproduction's two coarse steps;
* ``refined`` -- the reproduction's own protocol (workflows/studies/reproduce.py ``REFINE``):
  a coarse pass in steps of 2, then refined legs inside each leg's bracket, starting from
  its near end (workflows/refine.py).

At each (L, C, a) point of :data:`POINTS` both run over the same seeds, and each leg's
gamma_c is the reproduction's ensemble rule (analysis/phase.py ``ensemble_transitions``,
the seeds' mean with their spread as the error, every window fitted: the windows near
gamma_c are intermittent, and the reproduction's steps are too short for most of them to be
steady). :func:`analyse` gives refined - ramp per leg with its error, and whether the two
agree within :data:`Z_AGREE` sigma. DIR gets ``runs/`` (reused on a rerun), ``paths.json``
and ``paths.png``. Not part of ``selfprop reproduce``: it measures that protocol.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from selfprop.analysis.figures import grid, save_study, styled, subplots
from selfprop.errors import SceneError
from selfprop.files import finite_or_null, write_json
from selfprop.mapping import to_lammps
from selfprop.ownership import Kind, check_folder, owning
from selfprop.scene import scene_from_dict
from selfprop.workflows.spec import SweepSpec
from selfprop.workflows.studies.reproduce import COARSE_STEP, REFINE, RSA_C_MAX, SETTLE, base_scene, gamma_grid
from selfprop.workflows.studies.waiting import Z_AGREE, agree, duration_record
from selfprop.workflows.sweep import run_sweeps

#: the reproduction's gamma step: t_equil + t_measure (base_scene)
T_STEP = 30.0
RAMP_STEP = 0.5
#: the ramp's legs end as far past their transition, in gamma, as the reproduction's
RAMP_SETTLE = round(SETTLE * COARSE_STEP / RAMP_STEP)
PROTOCOLS = ("ramp", "refined")
#: (L, C, a): the reproduction's hysteresis point, a larger box at two packing fractions,
#: and the weaker drive
POINTS: tuple[dict[str, float], ...] = (
    {"L": 15.0, "C": 0.45, "a": 1.0},
    {"L": 20.0, "C": 0.45, "a": 1.0},
    {"L": 20.0, "C": 0.3, "a": 1.0},
    {"L": 15.0, "C": 0.45, "a": 0.1},
)
SEEDS = (1, 2, 3, 4, 5, 6)
JSON_NAME = "paths.json"
FIGURE_NAME = "paths"
#: the study's folder (selfprop.ownership)
PATHS = Kind("path study", lambda name: name in ("runs", JSON_NAME, f"{FIGURE_NAME}.png", f"{FIGURE_NAME}.pdf"),
             first=("runs",))


def point_name(point: dict[str, float]) -> str:
    return f"L{point['L']:g}-C{point['C']:g}-a{point['a']:g}"


def sweep_name(point: dict[str, float], protocol: str) -> str:
    return f"{point_name(point)}-{protocol}"


def make_spec(point: dict[str, float], protocol: str, seeds: Sequence[int] = SEEDS,
              **base: Any) -> SweepSpec:
    """The sweep of one protocol at one point (module docstring); ``base`` overrides scene
    keys as ``section={...}`` (a tiny box for tests)."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol {protocol!r}: use one of {PROTOCOLS}")
    scene = base_scene()
    scene["box"]["L"], scene["disks"]["C"], scene["drive"]["a"] = point["L"], point["C"], point["a"]
    if point["C"] > RSA_C_MAX:  # as the reproduction starts its denser boxes
        scene["disks"]["init"] = "triangular"
    for sec, vals in base.items():
        scene.setdefault(sec, {}).update(vals)
    name = sweep_name(point, protocol)
    if protocol == "ramp":
        return SweepSpec(name, scene, {"disks.seed": list(seeds)}, "contact.gamma", gamma_grid(RAMP_STEP),
                         "up_down", settle=RAMP_SETTLE)
    return SweepSpec(name, scene, {"disks.seed": list(seeds)}, "contact.gamma", gamma_grid(COARSE_STEP),
                     "up_down", refine=list(REFINE), settle=SETTLE)


def make_plan(points: Sequence[dict[str, float]] = POINTS, seeds: Sequence[int] = SEEDS,
              **base: Any) -> dict[str, SweepSpec]:
    """Both protocols at every point, by sweep name."""
    return {sweep_name(p, pr): make_spec(p, pr, seeds, **base) for p in points for pr in PROTOCOLS}


def _leg(value: dict[str, Any] | None) -> tuple[float, float] | None:
    return (value["gamma_c"], value["gamma_c_err"]) if value and value["found"] else None


def compare(ramp: dict[str, Any], refined: dict[str, Any]) -> dict[str, Any]:
    """refined - ramp for each leg and for the hysteresis width, with the errors in
    quadrature (the protocols' seeds run apart from their first step: independent), the
    pull and whether they agree within Z_AGREE sigma (None where either leg found no
    transition inside the range)."""
    out: dict[str, Any] = {}
    for key in ("up", "down", "width"):
        if key == "width":
            a = (ramp["width"]["width"], ramp["width"]["width_err"]) if ramp["width"]["found"] else None
            b = (refined["width"]["width"], refined["width"]["width_err"]) if refined["width"]["found"] else None
        else:
            a, b = _leg(ramp[key]), _leg(refined[key])
        if a is None or b is None:
            out[key] = {"difference": math.nan, "error": math.nan, "z": math.nan, "agree": None}
            continue
        d, e = b[0] - a[0], math.hypot(a[1], b[1])
        z = d / e if e > 0 else math.nan
        out[key] = {"difference": d, "error": e, "z": z, "agree": agree(b[0], b[1], a[0], a[1])}
    return out


def check_output(out: Path, force: bool) -> None:
    """Refuse a DIR holding what this study does not write, unless ``force`` (selfprop.ownership)."""
    check_folder(out, PATHS, PATHS.owns, force=force)


def run(out: str | Path, plan: dict[str, SweepSpec] | None = None, *, force: bool = False,
        workers: int | None = 2, progress: bool = True) -> dict[str, Any]:
    """Run the plan into ``out`` (finished steps are reused), then :func:`analyse` it."""
    out = Path(out)
    plan = plan or make_plan()
    with owning(out, PATHS, force=force):
        out.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        swept = run_sweeps(plan, out / "runs", force=force, workers=workers, progress=progress)
        failures = [{"sweep": name, "chain": f.identity, "dir": f.failed_dir, "error": f.failure}
                    for name, res in swept.items() for f in res.failures]
        return analyse(out, plan, failures, wall_time_s=time.perf_counter() - t0)


def analyse(out: str | Path, plan: dict[str, SweepSpec] | None = None,
            failures: list[dict[str, Any]] | None = None, wall_time_s: float | None = None) -> dict[str, Any]:
    """paths.json and the figure from the sweep tables a run left in ``out/runs``."""
    out = Path(out)
    plan = plan or make_plan()
    legs: dict[str, dict[str, Any]] = {}
    for name, spec in plan.items():
        path = out / "runs" / name / "sweep.parquet"
        if not path.exists():
            raise SceneError("-o", str(out), f"holds no sweep table for {name} ({path})",
                             "run the study first (without --analyse)")
        table = pd.read_parquet(path)
        dt = to_lammps(scene_from_dict(spec.base)).dt
        rec = duration_record(T_STEP, table, dt)
        legs[name] = {k: rec[k] for k in ("up", "down", "width", "n_runs", "n_refined_runs", "n_not_steady",
                                          "lammps_s", "disk_steps")}
    points = []
    for spec in plan.values():
        p = {"L": spec.base["box"]["L"], "C": spec.base["disks"]["C"], "a": spec.base["drive"]["a"]}
        if p not in points:
            points.append(p)
    records: list[dict[str, Any]] = []
    for p in points:
        ramp, refined = legs[sweep_name(p, "ramp")], legs[sweep_name(p, "refined")]
        records.append({"point": p, "ramp": ramp, "refined": refined, "refined_minus_ramp": compare(ramp, refined),
                        "cost_ratio_ramp_over_refined": ramp["lammps_s"] / refined["lammps_s"]
                        if refined["lammps_s"] > 0 else math.nan})
    judged = [r["refined_minus_ramp"][k] for r in records for k in ("up", "down")
              if r["refined_minus_ramp"][k]["agree"] is not None]
    result: dict[str, Any] = {
        "protocol": {"t_step": T_STEP, "ramp_step": RAMP_STEP, "ramp_settle": RAMP_SETTLE,
                     "coarse_step": COARSE_STEP, "refine": list(REFINE), "settle": SETTLE,
                     "seeds": next(iter(plan.values())).grid["disks.seed"], "z_agree": Z_AGREE},
        "points": records,
        "n_legs_compared": len(judged),
        "n_legs_agree": sum(bool(j["agree"]) for j in judged),
        # the pulls of every leg: a protocol that does not matter gives rms about 1
        "pull_rms": math.sqrt(sum(j["z"] ** 2 for j in judged) / len(judged)) if judged else math.nan,
        "failures": failures or [],
        "wall_time_s": wall_time_s,
    }
    result["figure"] = figure(records, out)
    write_json(out / JSON_NAME, finite_or_null(result, {"*": "not measured: a leg found no transition in range"}))
    return result


@styled
def figure(records: Sequence[dict[str, Any]], out: Path) -> list[str]:
    """gamma_c up and down of both protocols at each point (bars 2 sigma)."""
    fig, ax = subplots(1, 1, figsize=(6.0, 3.8), constrained_layout=True)
    xs = list(range(len(records)))
    for protocol, shift, color in (("ramp", -0.12, "C0"), ("refined", 0.12, "C3")):
        for direction, marker, dx in (("up", "o", -0.04), ("down", "s", 0.04)):
            pts = [(x, r[protocol][direction]) for x, r in zip(xs, records, strict=True)
                   if r[protocol][direction] and r[protocol][direction]["found"]]
            if pts:
                ax.errorbar([x + shift + dx for x, _ in pts], [e["gamma_c"] for _, e in pts],
                            yerr=[2 * e["gamma_c_err"] for _, e in pts], marker=marker, ls="none", color=color,
                            mfc=color if direction == "up" else "none", capsize=3,
                            label=f"{protocol} ({direction})")
    ax.set_xticks(xs)
    ax.set_xticklabels([f"L={r['point']['L']:g}\nC={r['point']['C']:g}\na={r['point']['a']:g}" for r in records])
    ax.set_ylabel(r"$\gamma_c$")
    ax.set_title(rf"$\gamma_c$ by protocol, {T_STEP:g}-unit steps (bars 2$\sigma$ over seeds)", fontsize=9.5)
    ax.legend(loc="best", fontsize=8)
    grid([ax])
    return save_study(fig, out, FIGURE_NAME)


def summary_lines(res: dict[str, Any]) -> list[str]:
    """One line per point and leg, then the count that agree."""
    lines = []
    for r in res["points"]:
        for d in ("up", "down"):
            c = r["refined_minus_ramp"][d]
            legs = []
            for pr in PROTOCOLS:
                e = r[pr][d]
                legs.append(f"{pr} {e['gamma_c']:.2f} +- {e['gamma_c_err']:.2f}" if e and e["found"]
                            else f"{pr} {'none' if e is None else e['bound'] + ' ' + format(e['gamma_c'], 'g')}")
            diff = (f"refined - ramp {c['difference']:+.2f} +- {c['error']:.2f} ({c['z']:+.1f} sigma)"
                    if c["agree"] is not None else "not compared")
            lines.append(f"{point_name(r['point'])} {d}: {', '.join(legs)}; {diff}")
    lines.append(f"{res['n_legs_agree']} of {res['n_legs_compared']} legs agree within {Z_AGREE:g} sigma; "
                 f"pull rms {res['pull_rms']:.2f}")
    return lines
