"""Parameter sweeps with a continuation axis (the study's hysteresis protocol): the
sweep file (selfprop.workflows.spec) becomes chains (selfprop.workflows.chain), which the
executor runs (selfprop.workflows.executor), each refined near its transitions
(selfprop.workflows.refine); one row per step is collected into ``sweep.parquet`` and
``sweep.csv``, and the failures into ``sweep.json``."""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from selfprop.analysis.figures import STUDY_DPI, save, sweep_plot
from selfprop.errors import SceneError
from selfprop.files import check_path, writable_file, write_frame, write_json
from selfprop.ownership import Kind, check_folder, claim
from selfprop.provenance import run_code_hash
from selfprop.rundir import locked
from selfprop.workflows.chain import ChainResult, build_chains, step_dirname
from selfprop.workflows.executor import PLAN
from selfprop.workflows.refine import run_refined
from selfprop.workflows.spec import SweepSpec

#: what a sweep writes into its folder (selfprop.ownership)
SWEEP_FILES = frozenset({"sweep.parquet", "sweep.csv", "sweep.json", PLAN, "chains"})
SWEEP = Kind("sweep", lambda name: name in SWEEP_FILES)


@dataclass
class SweepResult:
    table: pd.DataFrame
    failures: list[ChainResult]
    chains: list[ChainResult]
    wall_time_s: float


def collect(results: list[ChainResult], root: Path, name: str, wall_time_s: float,
            key: str | None = None) -> SweepResult:
    """One row per step into ROOT/sweep.parquet and .csv (``path``: the step's run directory,
    relative to ROOT: the reproduction collects each of its sweeps beside the chains they
    share, ``../chains/ID/STEP``); failures into sweep.json."""
    rows = []
    for res in results:
        point = {f"grid_{k.split('.')[-1]}": v for k, v in res.point.items()}
        chain_dir = Path(res.directory) if res.directory else root / "chains" / res.identity
        for s in res.summaries:
            # a refined leg's steps lie in its own folder beside the chain's
            leg_dir = chain_dir.parent / s["refine_folder"] if s.get("refine_folder") else chain_dir
            step = leg_dir / step_dirname(s["index"], s["direction"], s["value"])
            path = Path(os.path.relpath(step.absolute(), root.absolute())).as_posix()
            rows.append({"chain": res.identity, "path": path, **point, **s})
    table = pd.DataFrame(rows)
    for fname in ("sweep.parquet", "sweep.csv"):
        write_frame(table, root / fname)
    failures = [r for r in results if r.failure is not None]
    write_json(root / "sweep.json", {
        "name": name, **({"key": key} if key else {}), "chains": len(results), "steps": len(table),
        "failures": [{"chain": f.identity, "point": f.point, "dir": f.failed_dir, "error": f.failure}
                     for f in failures],
        "reused_steps": int(sum(r.reused for r in results)), "code_hash": run_code_hash(),
        "wall_time_s": wall_time_s,
    })
    return SweepResult(table, failures, results, wall_time_s)


def run_sweep(spec: SweepSpec, root: str | Path, *, force: bool = False, workers: int | None = None,
              scheduler: str | None = None, np_ranks: int = 1, progress: bool = True,
              on_result: Callable[[ChainResult], None] | None = None) -> SweepResult:
    """Run every chain of a sweep; collect one row per step into sweep.parquet/csv. The
    folder is the sweep's (selfprop.ownership): files selfprop did not write there are
    refused unless ``force`` (which also redoes every step), and kept with it."""
    root = Path(root)
    chains = build_chains(spec, root, np_ranks)
    check_folder(root, SWEEP, SWEEP_FILES, force=force)
    # a second sweep into this directory is refused at once (not queued): both would
    # write sweep.parquet, and waiting could hang a batch job for hours
    with locked(root, "-o", "sweep"):
        claim(root, SWEEP, SWEEP_FILES)
        t0 = time.perf_counter()
        done = run_refined(chains, force=force, workers=workers, scheduler=scheduler, progress=progress,
                           on_result=on_result)
        return collect(done.results, root, spec.name, time.perf_counter() - t0, spec.key)


def run_sweeps(specs: Mapping[str, SweepSpec], runs: Path, *, force: bool = False, workers: int | None = None,
               progress: bool = True) -> dict[str, SweepResult]:
    """Several sweeps run as one: their chains in RUNS/chains, one pass of the executor and
    of each refinement level over all of them (a chain two sweeps share runs once), then
    each sweep collected into RUNS/NAME (its table labels a shared chain with its own grid
    point). For a study's folder, which owns RUNS; a lone sweep is :func:`run_sweep`."""
    t0 = time.perf_counter()
    chains = {name: build_chains(spec, runs) for name, spec in specs.items()}
    unique = list({c.identity: c for cs in chains.values() for c in cs}.values())
    done = run_refined(unique, force=force, workers=workers, progress=progress)
    results = {r.identity: r for r in done.results}
    out = {}
    for name, cs in chains.items():
        (runs / name).mkdir(parents=True, exist_ok=True)
        out[name] = collect([dataclasses.replace(results[c.identity], point=c.point) for c in cs], runs / name,
                            name, time.perf_counter() - t0)
    return out


def summary_table(root: str | Path) -> pd.DataFrame:
    """The step table a sweep wrote (sweep.parquet)."""
    return pd.read_parquet(Path(root) / "sweep.parquet")


def check_sweep_dir(root: str | Path, key: str = "SWEEP") -> Path:
    """A finished sweep's directory (one that holds sweep.parquet), or the SceneError that says why not."""
    d = check_path(key, root)
    if not d.is_dir():
        raise SceneError(key, str(d), "is not a directory", "give the -o directory of a selfprop sweep")
    if not (d / "sweep.parquet").is_file():
        raise SceneError(key, str(d), "holds no sweep.parquet (no finished sweep)",
                         "give the -o directory of a selfprop sweep once it has run (selfprop status shows its state)")
    return d


def plot_sweep(root: str | Path) -> Figure:
    """E, |M| and the order parameter of a sweep's steps against its continuation value,
    per chain and leg, vortex steps marked, with error bars (analysis.figures.sweep_plot)."""
    d = check_sweep_dir(root)
    table = summary_table(d)
    record = json.loads((d / "sweep.json").read_text()) if (d / "sweep.json").is_file() else {}
    key = record.get("key") if isinstance(record, dict) else None
    return sweep_plot(table, xlabel=str(key or "continuation value"),
                      title=f"sweep {record.get('name', d.name)}: filled = vortex, dashed = down leg")


#: what ``selfprop plot -o`` may write
PLOT_FORMATS = (".png", ".pdf", ".svg")


def save_sweep_plot(root: str | Path, output: str | Path, *, force: bool = False) -> Path:
    """:func:`plot_sweep` written to ``output`` (.png, .pdf or .svg), refused where it exists unless ``force``."""
    out = writable_file(output, key="-o", force=force)
    if out.suffix.lower() not in PLOT_FORMATS:
        raise SceneError("-o", str(out), "is not a .png, .pdf or .svg file", "end the name with .png, .pdf or .svg")
    fig = plot_sweep(root)
    out.parent.mkdir(parents=True, exist_ok=True)
    save(fig, out.with_suffix(""), dpi=STUDY_DPI, formats=(out.suffix.lower(),))
    return out
