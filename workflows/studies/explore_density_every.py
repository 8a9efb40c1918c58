"""The density drive's update period: E, <|M|> and the mean factor f against drive.density_every.

    selfprop explore density-every -o ROOT        (DIR = ROOT/density-every)

Runs the common scene of docs/explorations.md (examples/drives-scene.toml) with the density
drive at C* = 0.7, r_c = 2, in the vortex (gamma = 11) and in the gas (gamma = 2), for every
K of ``--every`` and every seed 1..``--seeds``, each run in DIR/PHASE-KK-sS. The mean f is the
fix's vector[3] (the sum of the factors the disks felt) over N, averaged by a fix ave/time
that a template added to the packaged deck writes to fmean.txt, over the summary's window.
Per phase and K: the mean over seeds of E, |M|, |order| and f with its seed error
(std / sqrt(n)), the shift from K = 1 in per cent and in units of the combined error, and
how many windows the verdict (analysis/verdict.py) calls steady. Writes
DIR/density_every.json (every run) and DIR/density_every.md (the table).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from selfprop.scene import scene_from_dict
from selfprop.workflows.batch import Job, run_scenes

#: examples/drives-scene.toml, the common scene (a test keeps the two the same)
COMMON_SCENE: dict[str, Any] = {
    "name": "drives-scene",
    "box": {"L": 15.0, "walls": "dissipative"},
    "disks": {"C": 0.45, "seed": 1},
    "contact": {"Y": 1.0e5, "gamma": 11.0},
    "drive": {"a": 5.0, "density_rc": 2.0},
    "run": {"t_equil": 10.0, "t_measure": 20.0},
}
#: the two states of the common scene with the density drive (docs/explorations.md section 4)
PHASES = {"vortex": 11.0, "gas": 2.0}
C_STAR = 0.7
QUANTITIES = ("E", "abs_M", "abs_order", "f_mean")
#: the packaged deck plus the mean factor, every sample, averaged over each thermo interval
TEMPLATE = """{% extends "selfprop/deck.lmp.j2" %}
{% block observables -%}
{{ super() }}
fix             fmean all ave/time {{ s.run.sample_every }} {{ (s.run.thermo_every // s.run.sample_every) }} \
{{ s.run.thermo_every }} f_drive[3] file fmean.txt
{% endblock %}
"""


def scene_dict(phase: str, every: int, seed: int, t_equil: float, t_measure: float) -> dict[str, Any]:
    d = copy.deepcopy(COMMON_SCENE)
    d["name"] = f"{phase}-K{every}-s{seed}"
    d["contact"]["gamma"] = PHASES[phase]
    d["disks"]["seed"] = seed
    d["drive"].update({"density_c_star": C_STAR, "density_every": every})
    d["run"].update({"t_equil": t_equil, "t_measure": t_measure})
    return d


def mean_factor(directory: Path, summary: Mapping[str, Any]) -> float:
    """The mean f over the summary's window, from fmean.txt (step, sum of f)."""
    rows = np.loadtxt(directory / "fmean.txt", ndmin=2)
    dt = summary["t_end"] / rows[-1, 0]
    inside = rows[rows[:, 0] * dt >= summary["t_start"] - 0.5 * dt, 1]
    return float(inside.mean() / summary["N"]) if inside.size else math.nan


def run_all(directory: Path, every: Sequence[int], seeds: Sequence[int], *, t_equil: float = 10.0,
            t_measure: float = 40.0, force: bool = False, workers: int | None = 1,
            progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Every run (``workers`` at a time; None: one per core), one row each."""

    templates = directory / "templates"
    templates.mkdir(parents=True, exist_ok=True)
    (templates / "deck.lmp.j2").write_text(TEMPLATE)
    keys = [(phase, k, seed) for phase in PHASES for k in every for seed in seeds]
    scenes = [scene_from_dict(scene_dict(phase, k, seed, t_equil, t_measure)) for phase, k, seed in keys]
    jobs = [Job(sc, directory / sc.name, (templates,)) for sc in scenes]
    summaries = run_scenes(jobs, workers=workers, force=force, progress=progress)
    rows = []
    for (phase, k, seed), job, summary in zip(keys, jobs, summaries, strict=True):
        s: Mapping[str, Any] = summary  # read by the names of QUANTITIES
        row = {"phase": phase, "every": k, "seed": seed, "steady": bool(s["steady"]),
               "state": s["phase"], "f_mean": mean_factor(job.directory, s)}
        row.update({q: s[q] for q in QUANTITIES if q != "f_mean"})
        rows.append(row)
    return rows


def table(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per phase and K: seed means, seed errors and the shifts from K = 1 (see the module)."""
    out = []
    for phase in dict.fromkeys(r["phase"] for r in rows):
        ref: dict[str, tuple[float, float]] = {}
        for k in sorted({r["every"] for r in rows if r["phase"] == phase}):
            rs = [r for r in rows if r["phase"] == phase and r["every"] == k]
            rec: dict[str, Any] = {"phase": phase, "every": k, "n": len(rs),
                                   "n_steady": sum(r["steady"] for r in rs)}
            for q in QUANTITIES:
                v = np.array([r[q] for r in rs], dtype=float)
                m = float(v.mean())
                e = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan
                ref.setdefault(q, (m, e))
                rec[q], rec[f"{q}_err"] = m, e
                if k != min(r["every"] for r in rows if r["phase"] == phase):
                    m0, e0 = ref[q]
                    rec[f"{q}_shift_pct"] = 100.0 * (m - m0) / m0 if m0 else math.nan
                    rec[f"{q}_shift_sigma"] = (m - m0) / math.hypot(e, e0) if math.hypot(e, e0) > 0 else math.nan
            out.append(rec)
    return out


def markdown(records: Sequence[dict[str, Any]]) -> str:
    lines = ["| phase | K | steady windows | " + " | ".join(QUANTITIES) + " |",
             "|---|---|---|" + "---|" * len(QUANTITIES)]
    for r in records:
        cells = []
        for q in QUANTITIES:
            cell = f"{r[q]:.4g} ± {r[q + '_err']:.2g}"
            if f"{q}_shift_pct" in r:
                cell += f" ({r[q + '_shift_pct']:+.1f} %, {r[q + '_shift_sigma']:+.1f} σ)"
            cells.append(cell)
        lines.append(f"| {r['phase']} | {r['every']} | {r['n_steady']} of {r['n']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
