"""``selfprop run``: render a scene, run it, write the thermo table and summary.json.

A run directory holds in.lmp, data.lmp, scene.json (inputs and provenance),
log.lammps, thermo.parquet, thermo.csv and summary.json. summary.json is written
last and atomically: its presence is the run's "done" postcondition.
"""

from __future__ import annotations

import json
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selfprop.analysis.stats import mean_with_error, mser_truncation
from selfprop.deck import LOG_NAME, SCENE_JSON, Deck, write_deck
from selfprop.engine import parse_log, run_inprocess, run_lmp
from selfprop.errors import RunError
from selfprop.scene import Scene

SUMMARY = "summary.json"
FAILED = "FAILED"

#: quantities averaged over the steady state, and the thermo column each comes from
OBSERVABLES = {
    "E": "E",
    "KE": "KE",
    "E_el": "E_el",
    "M": "M",
    "abs_M": "M",
    "order": "order",
    "abs_order": "order",
    "P_in": "P_in_avg",
    "P_diss": "P_diss_avg",
    "n_contacts": "n_contacts",
}


def steady_state(df: pd.DataFrame, t_equil: float) -> pd.DataFrame:
    """Rows of the measurement window: after t_equil, and after any longer transient
    that MSER-5 finds in E (the documented rule; see analysis/stats.py)."""
    window = df[df["time"] >= t_equil - 1e-9]
    if len(window) < 8:
        return window
    cut = mser_truncation(window["E"].to_numpy())
    return window.iloc[cut:]


def summarize(df: pd.DataFrame, scene: Scene) -> dict[str, Any]:
    ss = steady_state(df, scene.run.t_equil)
    out: dict[str, Any] = {
        "N": scene.N,
        "C": scene.C,
        "L": scene.box.lx,
        "gamma": scene.contact.gn,
        "a": scene.drive.a,
        "Y": scene.contact.Y,
        "t_start": float(ss["time"].iloc[0]) if len(ss) else math.nan,
        "t_end": float(df["time"].iloc[-1]),
        "n_samples": len(ss),
    }
    for name, col in OBSERVABLES.items():
        if col not in ss or len(ss) == 0:
            continue
        x = ss[col].to_numpy()
        if name.startswith("abs_"):
            x = np.abs(x)
        est = mean_with_error(x)
        out[name] = est.mean
        out[f"{name}_err"] = est.err
        out[f"{name}_tau"] = est.tau
    if "max_overlap" in df:
        out["max_overlap"] = float(df["max_overlap"].max())
    if "P_in" in out and out["P_in"]:
        out["balance_residual"] = (out["P_in"] - out["P_diss"]) / out["P_in"]
    if scene.drive.a > 0 and "E" in out:
        out["En"] = out["E"] * scene.contact.gn / (scene.N * scene.disks.m * scene.drive.a)
        out["En_err"] = out["E_err"] * scene.contact.gn / (scene.N * scene.disks.m * scene.drive.a)
    return out


def write_tables(df: pd.DataFrame, directory: Path) -> None:
    for name, writer in (("thermo.parquet", df.to_parquet), ("thermo.csv", df.to_csv)):
        tmp = directory / (name + ".tmp")
        writer(tmp, index=False)
        tmp.replace(directory / name)


def write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=float) + "\n")
    tmp.replace(path)


def python_drive_callback(scene: Scene) -> Any:
    """The ``python_callback`` driver: F = m a v/|v| set from Python through fix external.
    Its global 'energy' carries the injected power, so f_drive reads like fix selfprop."""
    a, vmin2 = scene.drive.a, scene.drive.vmin**2

    def attach(lmp: Any) -> None:
        def callback(caller: Any, step: int, nlocal: int, tag: Any, x: Any, f: Any) -> None:
            v = lmp.numpy.extract_atom("v")[:nlocal]
            m = lmp.numpy.extract_atom("rmass")[:nlocal]
            speed = np.sqrt(np.einsum("ij,ij->i", v, v))
            moving = speed * speed > vmin2
            scale = np.where(moving, m * a / np.where(moving, speed, 1.0), 0.0)
            f[:, :] = v * scale[:, None]
            lmp.fix_external_set_energy_global("drive", float(np.sum(m * a * speed * moving)))

        lmp.set_fix_external_callback("drive", callback, lmp)

    return attach


def execute(deck: Deck, *, np_ranks: int = 1, inprocess: bool = False) -> pd.DataFrame:
    """Run a written deck and return its thermo table."""
    scene = deck.scene
    if scene.drive.driver == "python_callback" and scene.drive.a > 0:
        if np_ranks > 1:
            raise RunError("driver = 'python_callback' runs in-process on one rank only", deck.directory)
        run_inprocess(deck.directory, callback=python_drive_callback(scene))
    elif inprocess:
        run_inprocess(deck.directory)
    else:
        run_lmp(deck.directory, np_ranks=np_ranks)
    return parse_log(deck.directory / LOG_NAME)


def run_scene(scene: Scene, directory: str | Path, *, np_ranks: int = 1, inprocess: bool = False,
              template_dirs: list[Path] | None = None) -> dict[str, Any]:
    """Render, run and summarise one scene in ``directory``; return the summary."""
    d = Path(directory)
    cmd = " ".join(shlex.quote(a) for a in ["selfprop", *sys.argv[1:]]) if sys.argv[0].endswith("selfprop") else None
    deck = write_deck(scene, d, template_dirs=template_dirs, command=cmd)
    (d / SUMMARY).unlink(missing_ok=True)
    t0 = time.perf_counter()
    try:
        df = execute(deck, np_ranks=np_ranks, inprocess=inprocess)
    except RunError as exc:
        (d / FAILED).write_text(str(exc) + "\n")
        if (d / LOG_NAME).exists():
            try:
                write_tables(parse_log(d / LOG_NAME), d)
            except RunError:
                pass
        raise
    wall = time.perf_counter() - t0
    (d / FAILED).unlink(missing_ok=True)
    write_tables(df, d)
    summary = summarize(df, scene)
    summary["wall_time_s"] = wall
    summary["np"] = np_ranks
    summary["identity"] = scene.identity()
    write_json(d / SUMMARY, summary)
    return summary


def load_summary(directory: str | Path) -> dict[str, Any] | None:
    p = Path(directory) / SUMMARY
    if not p.exists():
        return None
    data: dict[str, Any] = json.loads(p.read_text())
    return data


def scene_of(directory: str | Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((Path(directory) / SCENE_JSON).read_text())
    return data
