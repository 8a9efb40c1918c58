"""Seed ensembles: K independent runs of one scene, and the statistics across them.

A run's quoted error (``E_err``, from the autocorrelation of its own time series) says
how far its mean would move in a longer run of the same trajectory; whether it also
says how far another trajectory's mean lies is what an ensemble measures. For K runs
that differ only in ``disks.seed`` (positions and velocities), :func:`aggregate` gives,
for each quantity, the across-seed mean, the spread (std, ddof = 1), the standard error
of the mean ``seed_err`` = spread / sqrt(K), the mean within-run error ``within_err``,
and ``ratio`` = spread / within_err: 1 when the within-run errors hold, above 1 when
runs differ by more than their own errors say (equivalently, ``seed_err`` against the
error of the mean the within-run errors predict, within_err / sqrt(K)).

``selfprop run SCENE --seeds K -o DIR`` (:func:`run_ensemble`) runs seeds S, S+1, ...,
S+K-1 (S the scene's ``disks.seed``) each in its own run directory ``DIR/seed-S``
(selfprop.rundir: reused when finished, refused when foreign) and writes
``DIR/ensemble.json``. DIR itself holds nothing else: other files there are refused
unless ``force``, and kept with it. Sweeps with a ``disks.seed`` grid axis are
aggregated per transition by selfprop.analysis.phase.ensemble_transitions.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from selfprop.analysis.seeds import QUANTITIES, aggregate
from selfprop.analysis.summary import Summary
from selfprop.errors import SceneError
from selfprop.files import finite_or_null, write_json
from selfprop.guards import preflight
from selfprop.ownership import Kind, check_folder, claim
from selfprop.provenance import scene_identity
from selfprop.rundir import RunDir, locked, run_files
from selfprop.scene import SEED_MAX, Scene, scene_from_dict
from selfprop.simulate import check_scene
from selfprop.workflows.runs import run_scene

ENSEMBLE_JSON = "ensemble.json"
#: most seeds of one ensemble: each is a run, validated (its initial state made) before the first
#: starts, and more would not sharpen the mean's error by much (1/sqrt(K))
MAX_SEEDS = 1000
#: why a number of ensemble.json is null
NULL_REASON = ("not defined for these runs: the seeds' summaries give it in fewer than the two runs a spread "
               "needs, or not at all")
_SEED_DIR = re.compile(r"seed-[0-9]+")


def parse_seed_count(value: str | int) -> int:
    """``--seeds K``: an integer >= 2 (one run is no ensemble)."""
    text = str(value).strip()
    if not re.fullmatch(r"[+-]?[0-9]+", text):
        raise SceneError("--seeds", value, "must be a whole number of runs", "give an integer >= 2, e.g. --seeds 3")
    k = int(text)
    if k < 2:
        raise SceneError("--seeds", k, "must be >= 2 (one run has no spread across seeds)",
                         "give --seeds 2 or more, or leave it out for one run")
    if k > MAX_SEEDS:
        raise SceneError("--seeds", k, f"is more than {MAX_SEEDS} runs (the seed error shrinks as 1/sqrt(K): "
                         f"{MAX_SEEDS} seeds already give it to 3 %)", f"give at most --seeds {MAX_SEEDS}")
    return k


def seed_scenes(scene: Scene, k: int) -> list[Scene]:
    """The scene at seeds S .. S+K-1, each validated."""
    first = scene.disks.seed
    last = first + k - 1
    if k > SEED_MAX:
        raise SceneError("--seeds", k, f"is more seeds than LAMMPS's range 1..{SEED_MAX} holds",
                         f"give at most --seeds {MAX_SEEDS}")
    if last > SEED_MAX:
        raise SceneError("--seeds", k, f"takes disks.seed from {first} to {last}, beyond LAMMPS's range "
                         f"1..{SEED_MAX}", f"lower disks.seed to at most {SEED_MAX - k + 1}, or give fewer seeds")
    base = scene.to_dict()
    out = []
    for s in range(first, last + 1):
        d = {**base, "disks": {**base["disks"], "seed": s}}
        out.append(scene_from_dict(d))
    return out


def seed_dir(directory: Path, seed: int) -> Path:
    return directory / f"seed-{seed}"


#: a seed ensemble's folder: ensemble.json and one run directory per seed (selfprop.ownership)
ENSEMBLE = Kind("ensemble", lambda name: name == ENSEMBLE_JSON or bool(_SEED_DIR.fullmatch(name)))


def check_ensemble_dir(directory: Path, scenes: Sequence[Scene], *, force: bool = False) -> None:
    """Refuse a DIR that holds anything but this command's seed run directories and
    ensemble.json (unless ``force``, which keeps those files and writes beside them)."""
    check_folder(directory, ENSEMBLE, ensemble_files(directory, scenes), force=force)


def ensemble_files(directory: Path, scenes: Sequence[Scene]) -> set[str]:
    return {ENSEMBLE_JSON, *(seed_dir(directory, sc.disks.seed).name for sc in scenes)}


def run_ensemble(scene: Scene, directory: str | Path, k: int, *, np_ranks: int = 1,
                 template_dirs: list[Path] | None = None, force: bool = False,
                 run: Callable[..., Summary] | None = None,
                 on_reuse: Callable[[int, Summary], None] | None = None) -> dict[str, Any]:
    """Run the scene at K seeds in DIR/seed-S (each a RunDir: a finished run of the same
    identity is reused), aggregate them and write DIR/ensemble.json; return its content.
    Every seed's scene and directory is checked before the first run starts."""
    run = run or run_scene
    directory = Path(directory)
    scenes = seed_scenes(scene, k)
    check_ensemble_dir(directory, scenes, force=force)
    check_scene(scene, np_ranks, "run it with --np 1, or pick another drive.driver")
    # the preflight's head-on overlap depends on the fastest initial disk: the same at every
    # seed (init_speed) but for two_vortices, whose speeds follow the seed's positions
    per_seed = scene.disks.init_velocity == "two_vortices"
    for i, sc in enumerate(scenes):
        if per_seed or i == 0:
            preflight(sc)
        RunDir(seed_dir(directory, sc.disks.seed), scene_identity(sc, template_dirs),
               writes=run_files(sc)).check(force=force)
    summaries = []
    with locked(directory, "-o", "ensemble"):
        claim(directory, ENSEMBLE, ensemble_files(directory, scenes))
        for sc in scenes:
            seed = sc.disks.seed
            reused = functools.partial(on_reuse, seed) if on_reuse else None
            summaries.append(run(sc, seed_dir(directory, seed), np_ranks=np_ranks, template_dirs=template_dirs,
                                 force=force, on_reuse=reused))
        seeds = [sc.disks.seed for sc in scenes]
        result = {
            "scene": scenes[0].to_dict(),
            "seeds": seeds,
            "runs": [seed_dir(directory, s).name for s in seeds],
            "identities": [s.get("identity") for s in summaries],
            "aggregate": aggregate(summaries),
            "per_seed": [{"seed": s, **{q: summ.get(q) for q in QUANTITIES},
                          **{f"{q}_err": summ.get(f"{q}_err") for q in QUANTITIES},
                          "steady": summ.get("steady", True), "phase": summ.get("phase")}
                         for s, summ in zip(seeds, summaries, strict=True)],
        }
        write_json(directory / ENSEMBLE_JSON, finite_or_null(result, {"*": NULL_REASON}))
    return result


def table_lines(result: dict[str, Any]) -> list[str]:
    """The ensemble as a table for the terminal."""
    agg = result["aggregate"]
    seeds = result["seeds"]
    lines = [f"ensemble of {agg['n_runs']} runs, seeds {seeds[0]}..{seeds[-1]}: mean over seeds, its standard "
             "error (spread/sqrt(K)), the mean within-run error, ratio = spread / within-run error",
             f"{'quantity':>10} {'mean':>12} {'seed_err':>10} {'within_err':>10} {'ratio':>7}"]

    def f(x: Any, w: int, spec: str) -> str:
        return f"{'n/a':>{w}}" if x is None or not math.isfinite(x) else f"{x:>{w}{spec}}"

    for q in QUANTITIES:
        a = agg[q]
        lines.append(f"{q:>10} {f(a['mean'], 12, '.6g')} {f(a['seed_err'], 10, '.3g')} "
                     f"{f(a['within_err'], 10, '.3g')} {f(a['ratio'], 7, '.2f')}")
    lines.append("phases: " + ", ".join(f"{p} {n}" for p, n in agg["phases"].items()))
    return lines
