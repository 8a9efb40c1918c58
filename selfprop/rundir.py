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
    FAILED,
    INPUTS,
    LOCK_NAME,
    LOG_NAME,
    RESTART_FILES,
    RUN_OUTPUTS,
    RUN_RECORD,
    SCENE_JSON,
    SELFPROP_FILES,
    SUMMARY,
    THERMO_TABLES,
)
from selfprop.scene import Scene, load_scene, scene_from_dict


def _ours(name: str) -> bool:
    return name in SELFPROP_FILES or (name.endswith(".tmp") and name[:-4] in SELFPROP_FILES)


def _bookkeeping(name: str) -> bool:
    """The lock file and temporary names: present in any directory selfprop has touched."""
    return name == LOCK_NAME or (name.endswith(".tmp") and _ours(name))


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

    ``needs``: files besides summary.json that a finished run must have (a sweep step's
    final restart file)."""

    def __init__(self, path: str | Path, ident: str, *, key: str = "-o", needs: tuple[str, ...] = ()) -> None:
        self.path = Path(path)
        self.identity = ident
        self.key = key
        self.needs = needs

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
        of this identity's finished run (to reuse) or None (to run: always with ``force``)."""
        if not self.path.exists():
            return None
        if not self.path.is_dir():
            raise SceneError(self.key, str(self.path), "is a file, not a directory",
                             "give a directory (it is created if missing)")
        names = sorted(p.name for p in self.path.iterdir() if not _bookkeeping(p.name))
        recorded = self._recorded_identity()
        # without selfprop's scene.json nothing here is known to be selfprop's, whatever its name
        foreign = [n for n in names if recorded is None or not _ours(n)]
        if not force:
            if foreign:
                shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
                raise SceneError(self.key, str(self.path), f"holds files selfprop did not write ({shown})",
                                 "choose an empty or new directory, or give --force to replace selfprop's "
                                 "files there (the others are kept)")
            # another identity's finished run, or one a resume could still finish
            kept = RUN_RECORD in names or (FAILED not in names and any(n in RESTART_FILES for n in names))
            if recorded != self.identity and kept:
                raise SceneError(self.key, str(self.path), "holds a run of another scene, template or code version "
                                 f"(identity {recorded}; this one is {self.identity})",
                                 "choose another directory, or give --force to replace it")
            if recorded == self.identity and kept and RUN_RECORD not in names:
                raise SceneError(self.key, str(self.path), "holds a killed run of this scene with restart files",
                                 f"continue it with selfprop run --resume {self.path}, or give --force to start "
                                 "it again")
        return None if force else self.finished()

    def clear(self, *, inputs: bool = False) -> None:
        """Remove the outputs of an earlier run (and its inputs): only selfprop's files."""
        for name in RUN_OUTPUTS + (INPUTS if inputs else ()):
            (self.path / name).unlink(missing_ok=True)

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
