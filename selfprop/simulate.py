"""The core run: render a scene, run it in LAMMPS, write its thermo table and run.json;
continue a killed run from its last restart file. It writes LAMMPS's outputs and knows
nothing of averages: ``selfprop run`` composes it with the analysis's summary on a
higher floor (selfprop.workflows.runs).

A run directory holds in.lmp, data.lmp, scene.json (inputs and provenance, with the
command that reproduces the run), log.lammps, thermo.parquet, thermo.csv and run.json
(the run's record: identity, wall time, ranks). Every file selfprop writes is written to
a temporary name and renamed; run.json comes last: its presence is the run's "done"
postcondition. A run that LAMMPS stops leaves a FAILED file (LAMMPS's message), its log
and the thermo tables of the rows it wrote. A run killed outright leaves neither
run.json nor FAILED.

Resuming. With ``[output] restart_every = K`` LAMMPS writes restart.a and restart.b in
turn, so one of them is complete whenever the other is cut short by a kill. ``resume_run``
takes the newest file LAMMPS can read, replays in.lmp from it (read_restart instead of
read_data, every ``run`` as ``run N upto``), appends to log.lammps behind a marker line,
and merges the thermo rows: those up to the restart step from before, the later ones
from the continuation. LAMMPS restarts are not bit-exact continuations of one ``run``:
a restart keeps x and v but not the forces, and the new run's setup recomputes them
with full-step velocities where velocity Verlet had used half-step ones (and rebuilds
the neighbour lists, reordering the force sums). The continuation is exact, bit for
bit on one rank, when the original deck itself starts a new ``run`` at every restart
step (``run K upto``, ``run 2K upto``, ...), which performs the same setup there.
"""

from __future__ import annotations

import logging
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selfprop.deck import Deck, checked_render, write_deck
from selfprop.engine import (
    RESUME_MARK_PREFIX,
    parse_log,
    parse_log_text,
    restart_step,
    run_inprocess,
    run_lmp,
)
from selfprop.errors import RunError, SceneError
from selfprop.files import write_text
from selfprop.guards import preflight, raise_if_tripped
from selfprop.initial import State
from selfprop.layout import DECK_NAME, DUMP_NAME, FINAL_RESTART, LOG_NAME, RESTART_FILES, RESUME_DECK, SCENE_JSON
from selfprop.mapping import to_lammps
from selfprop.ownership import entries
from selfprop.progress import follow_run
from selfprop.provenance import reproduce_command, scene_identity
from selfprop.rundir import RunDir, run_files, scene_from_json, scene_of
from selfprop.scene import Scene

log = logging.getLogger(__name__)


def output_bytes(scene: Scene) -> int:
    """A generous estimate of what a run writes: log and thermo tables, dump, restarts.
    The CLI checks it against the free space before anything runs."""
    p = to_lammps(scene)
    steps = p.n_equil + p.n_measure
    rows = steps // scene.run.thermo_every + 2
    total = 3 * 250 * rows + 120 * scene.N + 64_000  # log + csv + parquet, data file, deck and JSON
    if scene.output.dump_every > 0:
        frames = steps // scene.output.dump_every + 1
        total += frames * (200 + scene.N * 18 * len(scene.output.dump_fields))
    if scene.output.restart_every > 0:
        total += 2 * (4096 + 200 * scene.N)
    return int(1.2 * total)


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



def callback_driven(scene: Scene) -> bool:
    """Whether the scene is driven by :func:`python_drive_callback`: in this process only."""
    return scene.drive.driver == "python_callback" and scene.drive.a > 0


def check_ranks(scene: Scene, np_ranks: int, fix: str) -> None:
    """Refuse, before anything is written, a rank count the scene's drive cannot run on."""
    if np_ranks > 1 and callback_driven(scene):
        raise SceneError("--np", np_ranks, "cannot run driver = 'python_callback' (a Python callback in this "
                         "process, one rank)", fix)


def execute(deck: Deck, *, np_ranks: int = 1, inprocess: bool = False, reuse: bool = False,
            deck_name: str = DECK_NAME, log: str | None = LOG_NAME, pass_fds: tuple[int, ...] = ()) -> None:
    """Run a written deck: LAMMPS in this process for a callback drive (one rank, which
    every caller has checked), ``inprocess`` or ``reuse`` (the process's kept instance,
    sweeps), else the wheel's ``lmp``."""
    scene = deck.scene
    callback = python_drive_callback(scene) if callback_driven(scene) else None
    if callback is not None or ((inprocess or reuse) and np_ranks == 1):
        run_inprocess(deck.directory, deck_name, log=log, callback=callback, reuse=reuse)
    else:
        run_lmp(deck.directory, deck_name, np_ranks=np_ranks, log=log, pass_fds=pass_fds)


def check_scene(scene: Scene, np_ranks: int, fix: str) -> None:
    """What a run of ``scene`` needs besides a valid scene, checked before anything is written."""
    check_ranks(scene, np_ranks, fix)


@dataclass(frozen=True)
class Outcome:
    """A finished core run: its directory, its record (run.json) and whether a finished
    run of the same identity was found there and reused (nothing ran)."""

    directory: Path
    record: dict[str, Any]
    reused: bool


def simulate_in(rd: RunDir, scene: Scene, *, np_ranks: int = 1, inprocess: bool = False, reuse: bool = False,
                template_dirs: list[Path] | None = None, restart_in: str | None = None,
                final_restart: str | None = None, csv: bool = True, command: str | None = None,
                scene_extra: dict[str, Any] | None = None, relative_time: bool = False,
                record_extra: dict[str, Any] | None = None, force: bool | None = None,
                progress: bool = False, state: State | None = None) -> Outcome:
    """Write and run one scene in a checked run directory; the one life of a run
    (``selfprop run``, sweep steps, the accuracy study).

    ``restart_in``: start from that restart file; ``final_restart``: end by writing one;
    ``relative_time``: the run's clock starts where its predecessor stopped, and the record
    keeps that start (``t_offset``) for the analysis, which measures t_equil from it;
    ``record_extra``: what run.json carries for the analysis of this run (a sweep step's
    index, direction and value); ``force`` (not None): check the directory again once
    locked (another run may have finished there since the caller's check); ``progress``:
    a progress line on stderr from the thermo rows as they arrive; ``state``: the initial
    state the caller's preflight made (else it is made here). A LAMMPS failure raises
    RunError (LAMMPS's message and the directory) after FAILED and the tables of the
    partial log are written."""
    with rd.lock() as lock:
        done = None if force is None else rd.check(force=force)
        if done is not None:
            return Outcome(rd.path, done, True)
        rd.clear(inputs=True)
        before = set(entries(rd.path))
        deck = write_deck(scene, rd.path, template_dirs=template_dirs, ident=rd.identity, restart_in=restart_in,
                          final_restart=final_restart, extra=scene_extra, state=state,
                          command=command or reproduce_command(rd.path, np_ranks, template_dirs))
        p = deck.params
        log.info("run '%s' in %s: N = %d, %d steps of dt = %.4g (t = %g), %d rank(s)", scene.name, rd.path, p.N,
                 p.n_equil + p.n_measure, p.dt, scene.run.t_equil + scene.run.t_measure, np_ranks)
        t0 = time.perf_counter()
        try:
            with follow_run(rd.path / LOG_NAME, p.n_equil + p.n_measure, f"run '{scene.name}'", enabled=progress):
                execute(deck, np_ranks=np_ranks, inprocess=inprocess, reuse=reuse, pass_fds=(lock,))
            df = parse_log(rd.path / LOG_NAME)
        except RunError as exc:
            rd.fail(exc, lambda: parse_log(rd.path / LOG_NAME), csv=csv)
            rd.claim_new(before)
            raise_if_tripped(exc, rd.path)
            raise
        rd.claim_new(before)
        record: dict[str, Any] = {"wall_time_s": time.perf_counter() - t0, "np": np_ranks}
        if relative_time:
            record["t_offset"] = float(df["time"].iloc[0])
        if record_extra:
            record["extra"] = dict(record_extra)
        return Outcome(rd.path, rd.finish(df, record, csv=csv), False)


def simulate(scene: Scene, directory: str | Path, *, np_ranks: int = 1, inprocess: bool = False,
             template_dirs: list[Path] | None = None, force: bool = False, progress: bool = False) -> Outcome:
    """Render and run one scene in ``directory``. A directory holding this identity's
    finished run is reused; one holding anything else is refused unless ``force``
    (selfprop.rundir). ``progress``: a progress line on stderr (selfprop.progress)."""
    check_scene(scene, np_ranks, "run it with --np 1, or pick another drive.driver")
    state = preflight(scene)
    rd = RunDir(directory, scene_identity(scene, template_dirs), writes=run_files(scene))
    done = rd.check(force=force)
    if done is not None:
        return Outcome(rd.path, done, True)
    # a run measured until steady ends with the restart file its extensions continue from
    final = FINAL_RESTART if scene.run.until_steady else None
    return simulate_in(rd, scene, np_ranks=np_ranks, inprocess=inprocess, template_dirs=template_dirs, force=force,
                       progress=progress, state=state, final_restart=final)


# ------------------------------------------------------------------ extending
def extend(rd: RunDir, scene: Scene, t_extra: float, *, np_ranks: int = 1, inprocess: bool = False,
           reuse: bool = False, template_dirs: list[Path] | None = None, csv: bool = True,
           progress: bool = False) -> Outcome:
    """Measure a finished run ``t_extra`` time units longer, in place: continue it from its
    final restart file (restart.end) with its own deck's resume variant (the log appended
    behind a marker, the dump appended, ``run N upto``, a new restart.end at the end), and
    merge the thermo rows. The run keeps its identity; its record lists the extensions, its
    summary is dropped (derived again from the longer table)."""
    with rd.lock() as lock:
        record = rd.finished()
        if record is None:
            raise SceneError(rd.key, str(rd.path), "holds no finished run of this scene to extend",
                             "run it first")
        restart = rd.path / FINAL_RESTART
        step = restart_step(restart) if restart.is_file() else None
        if step is None:
            raise SceneError(rd.key, str(rd.path), f"holds no complete final restart file ({FINAL_RESTART})",
                             "extend a run measured with run.until_steady = true (it writes one), or run it again "
                             "longer")
        params = to_lammps(scene)
        n_extra = max(scene.run.thermo_every, round(t_extra / params.dt / scene.run.thermo_every)
                      * scene.run.thermo_every)
        text = checked_render(scene, params, template_dirs, restart_file=FINAL_RESTART, resume_step=step,
                              n_steps=step + n_extra, final_restart=FINAL_RESTART)
        write_text(rd.path / RESUME_DECK, text)
        _drop_partial_line(rd.path / LOG_NAME)
        truncate_dump(rd.path / DUMP_NAME, step)
        before = set(entries(rd.path))
        t0 = time.perf_counter()
        try:
            with follow_run(rd.path / LOG_NAME, step + n_extra, f"extend '{scene.name}'", enabled=progress):
                execute(Deck(rd.path, scene, params), np_ranks=np_ranks, inprocess=inprocess, reuse=reuse,
                        deck_name=RESUME_DECK, log=None, pass_fds=(lock,))
            df = merged_thermo(rd.path / LOG_NAME, scene.run.thermo_every)
        except RunError as exc:
            rd.fail(exc, lambda: merged_thermo(rd.path / LOG_NAME, scene.run.thermo_every), csv=csv)
            rd.claim_new(before)
            raise_if_tripped(exc, rd.path)
            raise
        rd.claim_new(before)
        extensions = [*record.get("extended", []), {"step": step, "steps": n_extra}]
        record = {**record, "wall_time_s": float(record.get("wall_time_s", 0.0)) + time.perf_counter() - t0,
                  "extended": extensions}
        return Outcome(rd.path, rd.finish(df, record, csv=csv), False)


# ------------------------------------------------------------------ resuming
_MARK = re.compile("^" + re.escape(RESUME_MARK_PREFIX) + r"(\d+) from (\S+)[ \t]*$", re.MULTILINE)


def latest_restart(directory: Path, logged: int | None = None) -> tuple[Path, int] | None:
    """The restart file of a run directory with the latest step among those LAMMPS reads
    in full (by step, not by date: a copied directory may not keep the dates) and, given
    ``logged`` (the last step of the log), not beyond it.

    LAMMPS writes a step's restart file before its thermo row: a run killed between the
    two has a restart whose row is missing, and a continuation from it could only log
    that row from a fresh fix ave/time (P_in_avg = P_diss_avg = 0). The other restart
    file, one interval older, continues bit for bit."""
    names = {*RESTART_FILES, *(p.name for p in directory.glob("restart.*") if not p.name.endswith(".tmp"))}
    found = []
    for name in sorted(names):
        f = directory / name
        step = restart_step(f) if f.is_file() else None
        if step is not None and (logged is None or step <= logged):
            found.append((step, name, f))
    if not found:
        return None
    step, _, f = max(found)
    return f, step


def _last_logged_step(log: Path) -> int | None:
    try:
        df = merged_thermo(log, 1)
    except (RunError, OSError):
        return None
    return int(df["step"].iloc[-1])


def merged_thermo(log: Path, thermo_every: int) -> pd.DataFrame:
    """The thermo rows of a run and of its continuations, each continuation taking over
    after its restart step. The row at the restart step stays the one logged before:
    fix ave/time starts empty in a new run, so the continuation's first row has no
    averaged power."""
    parts = _MARK.split(log.read_text(errors="replace"))
    df = _thermo_or_empty(parts[0])
    for i in range(1, len(parts), 3):
        step, seg = int(parts[i]), parts[i + 2]
        before = df[df["step"] <= step] if len(df) else df
        new = _thermo_or_empty(seg)
        if len(new):
            have = len(before) and bool((before["step"] == step).any())
            first = (new["step"] == step) & (not have) & (step % thermo_every == 0)
            new = new[(new["step"] > step) | first]
        df = pd.concat([before, new], ignore_index=True) if len(before) else new.reset_index(drop=True)
    if not len(df):
        raise RunError(f"no thermo output in {log}")
    return df


def _thermo_or_empty(text: str) -> pd.DataFrame:
    try:
        return parse_log_text(text)
    except RunError:
        return pd.DataFrame()


def resumes_in_log(log: Path) -> list[dict[str, Any]]:
    if not log.exists():
        return []
    return [{"step": int(m.group(1)), "restart": m.group(2)} for m in _MARK.finditer(log.read_text(errors="replace"))]


def _drop_partial_line(path: Path) -> None:
    """A writer killed mid-line leaves a line without its end; appending after it would
    glue the next output onto it."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with path.open("r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


def truncate_dump(path: Path, step: int) -> None:
    """Cut a dump file before its first frame at or after ``step`` (and any frame cut short)."""
    if not path.exists():
        return
    cut: int | None = None
    with path.open("rb") as f:
        while True:
            pos = f.tell()
            line = f.readline()
            if not line:
                break
            if line.startswith(b"ITEM: TIMESTEP"):
                value = f.readline().strip()
                if not value.isdigit() or int(value) >= step:
                    cut = pos
                    break
    if cut is not None:
        with path.open("r+b") as f:
            f.truncate(cut)


def _reached(directory: Path) -> str:
    """Where a killed run got to, by its log: for a message."""
    step = _last_logged_step(directory / LOG_NAME)
    return "the run wrote no thermo row" if step is None else f"the run reached step {step}"


def resume(directory: str | Path, *, np_ranks: int = 1, inprocess: bool = False,
           progress: bool = False) -> tuple[Scene, Outcome]:
    """Continue a run that was killed, from its newest complete restart file; return its
    scene and the outcome of the whole run. A run that is already complete is returned as
    it is (``reused``).

    The continuation is the run's own deck rendered as its resume variant (block header:
    append to the log behind a marker; block box_and_disks: read_restart; block output:
    append to the dump; block run: only the runs after the restart step, as ``run N upto``),
    with the templates the run was made with."""
    d = Path(directory)
    key = "--resume"
    if not d.is_dir():
        raise SceneError(key, str(d), "is not a directory", "give the run directory of a killed selfprop run")
    if not (d / SCENE_JSON).is_file() or not (d / DECK_NAME).is_file():
        raise SceneError(key, str(d), f"holds no {SCENE_JSON} and {DECK_NAME}",
                         "give the run directory of a killed selfprop run")
    info = scene_of(d)
    if "continues_from" in info:
        raise SceneError(key, str(d), "is a step of a sweep", "resume sweeps by running selfprop sweep again")
    scene = scene_from_json(d / SCENE_JSON, key)
    check_ranks(scene, np_ranks, "resume it with --np 1")
    folders = info.get("templates", {}).get("folders", []) if isinstance(info.get("templates"), dict) else []
    template_dirs = [Path(f) for f in folders] or None
    rd = RunDir(d, info.get("identity", ""), key=key, writes=run_files(scene))
    again = f"run it again with: cd {d} && {info.get('reproduce', 'selfprop run scene.json -o NEW')}"
    with rd.lock() as lock:
        done = rd.finished()
        if done is not None:
            return scene, Outcome(d, done, True)
        if scene_identity(scene, template_dirs) != rd.identity:
            raise SceneError(key, str(d), "was run by another selfprop code version or other template contents: "
                             "a continuation would mix two", again)
        found = latest_restart(d, _last_logged_step(d / LOG_NAME))
        if found is None:
            every = scene.output.restart_every
            problem = (f"holds no complete restart file ({_reached(d)}; restart files are written every "
                       f"{every} steps)" if every else "holds no complete restart file (restart_every = 0)")
            advice = "" if every else "give [output] restart_every = K to make runs resumable; "
            raise SceneError(key, str(d), problem, advice + again)
        restart, step = found
        params = to_lammps(scene)
        write_text(d / RESUME_DECK, checked_render(scene, params, template_dirs, restart_file=restart.name,
                                                   resume_step=step))
        _drop_partial_line(d / LOG_NAME)
        truncate_dump(d / DUMP_NAME, step)
        deck = Deck(d, scene, params)
        t0 = time.perf_counter()
        try:
            with follow_run(d / LOG_NAME, params.n_equil + params.n_measure, f"resume '{scene.name}'",
                            enabled=progress):
                execute(deck, np_ranks=np_ranks, inprocess=inprocess, deck_name=RESUME_DECK, log=None,
                        pass_fds=(lock,))
            df = merged_thermo(d / LOG_NAME, scene.run.thermo_every)
        except RunError as exc:
            rd.fail(exc, lambda: merged_thermo(d / LOG_NAME, scene.run.thermo_every))
            raise_if_tripped(exc, d)
            raise
        record = {"wall_time_s": time.perf_counter() - t0, "np": np_ranks, "resumed": resumes_in_log(d / LOG_NAME)}
        return scene, Outcome(d, rd.finish(df, record), False)
