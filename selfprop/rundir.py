"""The run directory: the one owner of what a run's directory holds, for ``selfprop run``,
``run --resume``, ``deck``, sweep steps and the accuracy study.

A run directory holds one run. Its *identity* (selfprop.provenance :func:`identity`) is
the hash of its physics: the validated scene without its ``name``, the contents of the
user templates, and the sources of the code that writes its inputs and reads LAMMPS's
output (the core's deck and engine, the packaged templates, the plugin). The analysis
of the run (``summary.json``) is not part of it: it is derived from the run's files
and re-derived when the analysis changes (selfprop.analysis.summary).

Before anything is written, :meth:`RunDir.check` sorts the directory:

* missing or empty: a new run;
* holding a file that selfprop does not write (``SELFPROP_FILES``; without selfprop's
  scene.json, every file counts as such), or a finished or resumable run of another
  identity: refused (exit 2, naming the directory and
  ``--force``) unless ``force``; ``force`` removes only what selfprop writes;
* holding the finished run of the same identity: reused, nothing is written;
* a killed run of the same identity that ``--resume`` can continue: refused too (the
  message says how to resume);
* anything else (a deck, a failed run, a killed run without restart files): run again.

While a run writes, it holds an exclusive ``flock`` on the lock file ``.selfprop.lock``,
opened for writing (NFS emulates flock by a POSIX lock, which needs a writable file);
the descriptor is passed to LAMMPS, so an orphaned LAMMPS keeps the directory locked.
``run.json`` is written last: its presence with the identity is the "done"
postcondition of the LAMMPS run; a run LAMMPS stopped leaves ``FAILED``.
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pandas as pd

from selfprop.errors import RunError, SceneError, read_input
from selfprop.files import check_path, write_frame, write_json, write_text
from selfprop.layout import (
    DUMP_NAME,
    FAILED,
    FINAL_RESTART,
    INPUTS,
    LOCK_NAME,
    LOG_NAME,
    RESTART_FILES,
    RESUME_DECK,
    RUN_OUTPUTS,
    RUN_RECORD,
    SCENE_JSON,
    SELFPROP_FILES,
    SUMMARY,
    THERMO_TABLES,
)
from selfprop.ownership import RUN, check_folder, claim, entries, owned
from selfprop.scene import Scene, load_scene, scene_from_dict


def run_files(scene: Scene, *, final_restart: bool = False, csv: bool = True, inputs: bool = True) -> frozenset[str]:
    """The names a run of ``scene`` writes into its directory: its inputs, its log,
    tables, record and summary, and its dump and restart files where it writes them."""
    names = {LOG_NAME, THERMO_TABLES[0], RUN_RECORD, SUMMARY, FAILED}
    if inputs:
        names |= set(INPUTS)
    if csv:
        names.add(THERMO_TABLES[1])
    if scene.output.dump_every > 0:
        names.add(DUMP_NAME)
    if scene.output.restart_every > 0:
        names |= {*RESTART_FILES, RESUME_DECK}
    if final_restart or scene.run.until_steady:
        # the final restart of a step a sweep continues, or of a run extended in place (its
        # resume deck continues it)
        names |= {FINAL_RESTART, RESUME_DECK}
    return frozenset(names)


# ------------------------------------------------------------------ locking
@contextmanager
def locked(directory: Path, key: str, what: str = "run") -> Iterator[int]:
    """Hold an exclusive lock on ``directory`` (creating it); yield the lock file's descriptor.

    flock is released by the kernel when the last holder of the descriptor dies, so a
    killed run leaves no stale lock (the lock file itself stays)."""
    directory.mkdir(parents=True, exist_ok=True)
    fd = os.open(directory / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        for attempt in range(LOCK_TRIES):
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                # a probe of lock_held (selfprop status) holds the lock for microseconds:
                # a run that meets one tries again rather than fail
                if attempt == LOCK_TRIES - 1:
                    raise SceneError(key, str(directory), f"is in use by another selfprop {what} (or its LAMMPS)",
                                     "wait until it ends, or choose another directory") from None
                time.sleep(0.02)
        yield fd
    finally:
        os.close(fd)


#: attempts of :func:`locked` before it refuses a directory in use
LOCK_TRIES = 5


def lock_held(directory: Path) -> bool:
    """Whether a selfprop process (or its LAMMPS) holds ``directory``'s lock now. It asks
    by trying a shared lock and letting it go at once: flock has no query, and the kernel
    (or the NFS server) knows the holder wherever it runs."""
    try:
        fd = os.open(directory / LOCK_NAME, os.O_RDONLY)
    except OSError:
        return False  # no lock file: never locked
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


# ------------------------------------------------------------------ the type
class RunDir:
    """One run directory and the identity of the run it is to hold.

    ``needs``: files besides run.json that a finished run must have (a sweep step's
    final restart file); ``writes``: the names the run writes (:func:`run_files`)."""

    def __init__(self, path: str | Path, ident: str, *, key: str = "-o", needs: tuple[str, ...] = (),
                 writes: frozenset[str] = SELFPROP_FILES) -> None:
        self.path = Path(path)
        self.identity = ident
        self.key = key
        self.needs = needs
        #: the names this run writes (:func:`run_files`; by default any a run may write)
        self.writes = writes

    def _recorded_identity(self) -> str | None:
        try:
            data = json.loads((self.path / SCENE_JSON).read_text())
        except (OSError, ValueError):
            return None
        value = data.get("identity") if isinstance(data, dict) else None
        return value if isinstance(value, str) else None

    def recorded(self) -> dict[str, Any] | None:
        """The record (run.json) of the finished run the directory holds, of whatever
        identity: its scene.json's, when the two agree."""
        try:
            data = json.loads((self.path / RUN_RECORD).read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(data, dict) or data.get("identity") != self._recorded_identity():
            return None
        return data

    def finished(self) -> dict[str, Any] | None:
        """The record (run.json) of this identity's finished run, if the directory holds one."""
        data = self.recorded()
        if data is None or data.get("identity") != self.identity:
            return None
        if any(not (self.path / n).exists() for n in self.needs):
            return None
        return data

    def check(self, *, force: bool = False) -> dict[str, Any] | None:
        """Refuse what must not be replaced, before anything is written; return the record
        of this identity's finished run (to reuse) or None (to run: always with ``force``).
        What selfprop did not write here is refused without ``force`` and kept with it
        (selfprop.ownership); a file of a name this run writes that selfprop did not
        write is refused either way."""
        if not self.path.exists():
            return None
        ours = check_folder(self.path, RUN, self.writes, force=force, key=self.key)
        if not force:
            recorded = self._recorded_identity()
            # another identity's finished run, or one a resume could still finish
            kept = RUN_RECORD in ours or (FAILED not in ours and any(n in RESTART_FILES for n in ours))
            if recorded != self.identity and kept:
                raise SceneError(self.key, str(self.path), "holds a run of another scene, template or code version "
                                 f"(identity {recorded}; this one is {self.identity})",
                                 "choose another directory, or give --force to replace it")
            if recorded == self.identity and kept and RUN_RECORD not in ours:
                raise SceneError(self.key, str(self.path), "holds a killed run of this scene with restart files",
                                 f"continue it with selfprop run --resume {self.path}, or give --force to start "
                                 "it again")
        return None if force else self.finished()

    def clear(self, *, inputs: bool = False) -> None:
        """Remove the outputs of an earlier run (and its inputs), then record what this run
        writes: only selfprop's own files are removed, never another's."""
        ours = owned(self.path, RUN)
        for name in RUN_OUTPUTS + (INPUTS if inputs else ()):
            if name in ours:
                (self.path / name).unlink(missing_ok=True)
        claim(self.path, RUN, self.writes)

    def claim_new(self, before: set[str]) -> None:
        """Record as this run's what appeared in the directory since ``before`` (the files a
        user template makes LAMMPS write, say), so that a rerun may replace them."""
        claim(self.path, RUN, set(entries(self.path)) - before)

    @contextmanager
    def lock(self) -> Iterator[int]:
        with locked(self.path, self.key) as fd:
            yield fd

    def write_scene_json(self, info: dict[str, Any]) -> None:
        write_json(self.path / SCENE_JSON, {**info, "identity": self.identity})

    def write_tables(self, df: pd.DataFrame, *, csv: bool = True) -> None:
        """thermo.parquet and (for people and spreadsheets) thermo.csv, each written
        atomically. Sweep steps write the parquet table only: the CSV cost 2 % of a
        400-disk 10^4-step run."""
        for name in THERMO_TABLES if csv else THERMO_TABLES[:1]:
            write_frame(df, self.path / name)

    def fail(self, exc: RunError, thermo: Callable[[], pd.DataFrame], *, csv: bool = True) -> None:
        """FAILED with LAMMPS's message, and the thermo tables of what was logged."""
        write_text(self.path / FAILED, str(exc) + "\n")
        if (self.path / LOG_NAME).exists():
            try:
                self.write_tables(thermo(), csv=csv)
            except RunError:
                pass  # LAMMPS stopped before its first thermo row

    def finish(self, df: pd.DataFrame, record: dict[str, Any], *, csv: bool = True) -> dict[str, Any]:
        """The tables, then run.json (last: it marks the run done). An earlier analysis
        of the directory goes first: it belongs to another run."""
        (self.path / FAILED).unlink(missing_ok=True)
        (self.path / SUMMARY).unlink(missing_ok=True)
        self.write_tables(df, csv=csv)
        record = {**record, "identity": self.identity}
        write_json(self.path / RUN_RECORD, record)
        return record


def scene_of(directory: str | Path) -> dict[str, Any]:
    """The scene.json of a run directory, as written."""
    data: dict[str, Any] = json.loads((Path(directory) / SCENE_JSON).read_text())
    return data


def scene_from_json(path: str | Path, key: str = "scene file") -> Scene:
    """The scene recorded in a run directory's scene.json, validated again."""
    text = read_input(path, key, "scene")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SceneError(key, str(path), f"is not valid JSON ({exc})", "give the scene.json of a run directory") \
            from None
    if not isinstance(data, dict) or not isinstance(data.get("scene"), dict):
        raise SceneError(key, str(path), "holds no 'scene' table", "give the scene.json of a run directory")
    return scene_from_dict(data["scene"])


def load_scene_file(path: str | Path, key: str = "scene file") -> Scene:
    """A scene TOML file, or the scene.json of a run directory (what its reproduce
    command reads)."""
    check_path(key, path)
    read_input(path)  # every unusable file becomes one line, before the parser sees it
    if str(path).endswith(".json"):
        return scene_from_json(path)
    return load_scene(path)
