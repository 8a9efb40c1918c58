"""4. Sweep throughput: runs per minute with 1 and 2 workers, and what a sweep step
costs besides its LAMMPS loop."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import selfprop.deck as deck_mod
import selfprop.fix_selfprop as fx
from selfprop.analysis.summary import summarize
from selfprop.deck import render_deck
from selfprop.engine import lmp_command, open_lammps, parse_log, run_env, run_inprocess
from selfprop.initial import make_state, write_data_file
from selfprop.layout import LOG_NAME
from selfprop.mapping import to_lammps
from selfprop.provenance import provenance
from selfprop.provenance import run_code_hash as physics_version
from selfprop.scene import Scene, scene_from_dict
from selfprop.timing import median, parse_timing
from selfprop.workflows.bench.common import finish, start
from selfprop.workflows.chain import RESTART_NAME, Step, build_chains, run_step
from selfprop.workflows.executor import execute_chains
from selfprop.workflows.spec import SweepSpec
from selfprop.workflows.studies.reproduce import base_scene, make_plan


def sweep_spec(n_gamma: int, t_equil: float, t_measure: float, grid: dict[str, list[Any]] | None = None) -> Any:
    """Chains of the quick reproduction's kind: its base scene (L = 15, C = 0.45) and its
    gamma grid (first n_gamma values, up then down), 4 chains (2 a x 2 seeds) so that
    2 workers share the work evenly."""

    gammas = make_plan("quick").gammas[:n_gamma]
    base = base_scene(t_equil=t_equil, t_measure=t_measure)
    base["name"] = "bench-sweep"
    return SweepSpec("bench-sweep", base, grid or {"drive.a": [1.0, 5.0], "disks.seed": [1, 2]},
                     "contact.gamma", gammas, "up_down")


def _timed(fn: Callable[[], Any], repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return median(ts)


def run_overhead(workdir: Path, *, n: int = 400, steps: int = 10_000, repeats: int = 5) -> dict[str, Any]:
    """What a sweep step costs besides its LAMMPS loop, for an n-disk, steps-step run (in
    process, as the sweep runs one-rank steps), fresh and continued from a restart; and
    the pieces of that cost, each timed alone."""

    root = workdir / "overhead"
    d = base_scene(t_equil=0.0)
    d["box"]["L"] = 25.0
    d["disks"] = {"N": n, "seed": 1}
    scene0 = scene_from_dict(d)
    params = to_lammps(scene0)
    scene = scene0.with_updates({"run.t_measure": steps * params.dt})
    params = to_lammps(scene)
    n_steps = params.n_equil + params.n_measure

    fresh_total, cont_total, fresh_loop, cont_loop = [], [], [], []
    for rep in range(repeats):
        chain = root / f"chain{rep}"
        shutil.rmtree(chain, ignore_errors=True)
        first, second = chain / "000-up-1", chain / "001-up-2"
        t0 = time.perf_counter()
        run_step(Step(0, "up", 1.0, scene, f"bench-{rep}-000"), first, None)
        fresh_total.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        run_step(Step(1, "up", 2.0, scene.with_updates({"contact.gamma": 2.0}), f"bench-{rep}-001"), second,
                 first / RESTART_NAME)
        cont_total.append(time.perf_counter() - t0)
        fresh_loop.append(parse_timing((first / LOG_NAME).read_text()).loop_s)
        cont_loop.append(parse_timing((second / LOG_NAME).read_text()).loop_s)

    # the pieces, each timed alone
    probe = root / "probe"
    probe.mkdir(parents=True, exist_ok=True)
    state = make_state(scene)

    def instance() -> None:
        open_lammps().close()

    kept = open_lammps()

    def instance_clear() -> None:  # what a sweep worker does between steps
        kept.command("clear")

    def setup_only(restart: bool) -> float:
        """LAMMPS's read_data (or read_restart), init, setup and write_restart: a run of
        0 steps in process, less the instance start; deck and data file written first."""
        text = render_deck(scene, params, n_steps=0, final_restart=RESTART_NAME,
                           restart_file=os.path.relpath(first / RESTART_NAME, probe) if restart else None)
        (probe / "in.lmp").write_text(text)
        write_data_file(probe / "data.lmp", state, params, "probe")
        return _timed(lambda: run_inprocess(probe), repeats)

    (probe / "empty.lmp").write_text("units lj\n")
    env = run_env()

    def process() -> None:
        subprocess.run([*lmp_command(1), "-in", "empty.lmp", "-log", "none", "-screen", "none"], cwd=probe, env=env,
                       check=True, capture_output=True)

    def binary() -> None:
        # the wheel's executable itself, with the two paths its Python wrapper would set
        subprocess.run([str(_lmp_binary()), "-in", "empty.lmp", "-log", "none", "-screen", "none"], cwd=probe,
                       env=_binary_env(), check=True, capture_output=True)

    log_path = first / LOG_NAME
    df = parse_log(log_path)

    pieces = {
        "render_deck": _timed(lambda: render_deck(scene, params), repeats),
        "render_deck_cached_env": _render_cached(scene, params, repeats),
        "provenance": _timed(provenance, repeats),
        "data_file": _timed(lambda: write_data_file(probe / "data.lmp", make_state(scene), params, "probe"),
                            repeats),
        "physics_version_hash": _timed(physics_version, repeats),
        "instance_start": _timed(instance, repeats),
        "instance_clear": _timed(instance_clear, repeats),
        "lammps_setup_fresh": setup_only(False),
        "lammps_setup_restart": setup_only(True),
        "post_parse_log": _timed(lambda: parse_log(log_path), repeats),
        "post_thermo_parquet": _timed(lambda: df.to_parquet(probe / "thermo.parquet", index=False), repeats),
        "post_thermo_csv": _timed(lambda: df.to_csv(probe / "thermo.csv", index=False), repeats),
        "post_summarize": _timed(lambda: summarize(df, scene), repeats),
        "process_start_lmp": _timed(process, repeats),
        "process_start_lmp_binary": _timed(binary, repeats),
    }
    kept.close()
    for k in ("lammps_setup_fresh", "lammps_setup_restart"):
        pieces[k] -= pieces["instance_start"]
    loop = median(fresh_loop)
    # the overhead (rendering, data file, process start, continuation) and the rest
    start_fresh = pieces["render_deck"] + pieces["data_file"] + pieces["instance_clear"] + pieces["lammps_setup_fresh"]
    start_cont = pieces["render_deck"] + pieces["instance_clear"] + pieces["lammps_setup_restart"]
    output = pieces["post_parse_log"] + pieces["post_thermo_parquet"] + pieces["post_summarize"]
    ovf = median(t - lp for t, lp in zip(fresh_total, fresh_loop, strict=True))
    ovc = median(t - lp for t, lp in zip(cont_total, cont_loop, strict=True))
    return {
        "N": n, "steps": n_steps, "loop_s": loop, "loop_cont_s": median(cont_loop),
        "overhead_fresh_s": ovf, "overhead_continued_s": ovc,
        "overhead_fresh_frac": ovf / loop, "overhead_continued_frac": ovc / median(cont_loop),
        "startup_fresh_frac": start_fresh / loop, "startup_continued_frac": start_cont / loop,
        "output_frac": output / loop,
        "pieces_s": pieces,
    }


def _lmp_binary() -> Path:
    import lammps

    return Path(lammps.__file__).parent / "lmp"


def _binary_env() -> dict[str, str]:
    env = run_env()
    libs = [f for f in metadata.files("mpich") or [] if str(f).endswith("libmpi.so.12")]
    if libs:
        mpi_dir = str(Path(str(libs[0].locate())).resolve().parent)
        env["LD_LIBRARY_PATH"] = ":".join(p for p in (env.get("LD_LIBRARY_PATH"), mpi_dir) if p)
    env["LAMMPS_PLUGIN_PATH"] = fx.plugin_dir()
    return env


def _render_cached(scene: Scene, params: Any, repeats: int) -> float:
    """render_deck with its Jinja environment built once (a tuning candidate for
    selfprop.deck, which builds and compiles it on every call); measured by patching
    selfprop.deck.environment for the duration of this timing only."""
    import functools


    original = deck_mod.environment
    cached = functools.lru_cache(maxsize=8)(lambda dirs: original(list(dirs) if dirs else None))

    def environment(template_dirs: list[Path] | None = None) -> Any:
        return cached(tuple(template_dirs or ()))

    deck_mod.environment = environment
    try:
        render_deck(scene, params)  # the first call compiles, as before
        return _timed(lambda: render_deck(scene, params), repeats)
    finally:
        deck_mod.environment = original


def _throughput(workdir: Path, make_chains: Callable[[Path], list[Any]], workers: Sequence[int],
                repeats: int) -> list[dict[str, Any]]:
    """Wall time of execute_chains with each worker count (interleaved, the order reversed
    every other repetition) and the LAMMPS loop time inside, one row per worker count."""

    walls: dict[int, list[float]] = {w: [] for w in workers}
    loops: dict[int, list[float]] = {w: [] for w in workers}
    n_runs = 0
    for rep in range(repeats):
        order = list(workers) if rep % 2 == 0 else list(reversed(workers))
        for w in order:
            root = workdir / f"w{w}-r{rep}"
            shutil.rmtree(root, ignore_errors=True)
            chains = make_chains(root)
            t0 = time.perf_counter()
            results = execute_chains(chains, force=True, workers=w, progress=False)
            walls[w].append(time.perf_counter() - t0)
            failed = [r for r in results if r.failure]
            if failed:
                raise RuntimeError(f"bench sweep chain failed: {failed[0].failure}")
            n_runs = sum(len(c.steps) for c in chains)
            loops[w].append(sum(parse_timing((c.directory / s.dirname / LOG_NAME).read_text()).loop_s
                                for c in chains for s in c.steps))
    rows = []
    w0 = workers[0]
    for w in workers:
        wall = median(walls[w])
        rows.append({
            "workers": w, "chains": len(chains), "runs": n_runs, "wall_s": wall, "runs_per_min": 60.0 * n_runs / wall,
            "loop_s_total": median(loops[w]),
            # the part of each worker's time that is not LAMMPS's loop
            "overhead_frac": median(wl * w / lp - 1.0 for wl, lp in zip(walls[w], loops[w], strict=True)),
            "speedup": median(a / b for a, b in zip(walls[w0], walls[w], strict=True)),
            # how much longer the same LAMMPS loops took with w runs side by side: 2 when
            # two runs shared one core's worth of free CPU
            "loop_inflation": median(lp / l0 for lp, l0 in zip(loops[w], loops[w0], strict=True)),
        })
        # what the speedup would be had the w runs not slowed each other down: an upper
        # estimate for a machine with w free cores (shared caches still cost something)
        rows[-1]["speedup_est_free_cores"] = rows[-1]["speedup"] * rows[-1]["loop_inflation"]
    return rows


#: the quick reproduction's sweeps that the throughput sample takes (all of their chains):
#: a third of its work, with both its long chains (hysteresis, stiffness) and its many
#: short ones (state)
QUICK_SAMPLE = ("hysteresis", "state", "stiffness")


def quick_sample_chains(root: Path, sweeps: Sequence[str] = QUICK_SAMPLE) -> list[Any]:
    """The unique chains of the named sweeps of the quick reproduction, under root."""

    plan = make_plan("quick")
    chains = [c for name in sweeps for c in build_chains(plan.sweeps[name], root / name)]
    return list({c.identity: c for c in chains}.values())


def bench_sweep(workdir: Path, *, workers: Sequence[int] = (1, 2), repeats: int = 2, n_gamma: int = 3,
                t_equil: float = 10.0, t_measure: float = 10.0, grid: dict[str, list[Any]] | None = None,
                quick_sweeps: Sequence[str] = QUICK_SAMPLE, quick_repeats: int = 1,
                overhead_n: int = 400, overhead_steps: int = 10_000, overhead_repeats: int = 5) -> dict[str, Any]:
    """Runs per minute with 1 and 2 workers, interleaved: of small sweeps (the chains of
    :func:`sweep_spec`: the pool's fixed cost shows) and of a sample of the quick
    reproduction itself (``quick_sweeps``; none: skipped); the per-run overhead against
    a 400-disk, 10^4-step run (:func:`run_overhead`)."""

    res = start("sweep")
    spec = sweep_spec(n_gamma, t_equil, t_measure, grid)
    res["rows"] = _throughput(workdir / "sweep", lambda root: build_chains(spec, root), workers, repeats)
    res["chain"] = {"gammas": spec.sequence(), "grid": spec.grid, "t_equil": t_equil, "t_measure": t_measure,
                    "N": scene_from_dict(spec.base).N}
    if quick_sweeps:
        res["quick_sample"] = {
            "sweeps": list(quick_sweeps),
            "rows": _throughput(workdir / "quick-sample", lambda root: quick_sample_chains(root, quick_sweeps),
                                workers, quick_repeats),
        }
    res["overhead"] = run_overhead(workdir, n=overhead_n, steps=overhead_steps, repeats=overhead_repeats)
    return finish(res)
