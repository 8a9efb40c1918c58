"""The run directory: the one owner of what a run's directory holds, for ``selfprop run``,
``run --resume``, ``deck``, sweep steps and the accuracy study.

A run directory holds one run. Its *identity* (:func:`identity`) is the hash of what
decides the numbers it holds: the validated scene without its ``name`` (a label), the
contents of the user templates, and the hash of every source file of the package
(:func:`code_hash`: Python sources, templates and plugin sources, found by walking the
package, not listed by hand), so that a change of the mapping, the deck or the
steady-state rule makes every cached summary stale.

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
``summary.json`` is written last: its presence with the identity is the "done"
postcondition; a run LAMMPS stopped leaves ``FAILED``.
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

from selfprop import __version__
from selfprop.errors import RunError, SceneError
from selfprop.files import write_frame, write_json, write_text
from selfprop.scene import Scene

DECK_NAME = "in.lmp"
DATA_NAME = "data.lmp"
SCENE_JSON = "scene.json"
DUMP_NAME = "dump.lammpstrj"
LOG_NAME = "log.lammps"
SUMMARY = "summary.json"
FAILED = "FAILED"
THERMO_TABLES = ("thermo.parquet", "thermo.csv")
#: the files of the deck's ``restart K restart.a restart.b`` line (templates/deck.lmp.j2)
RESTART_FILES = ("restart.a", "restart.b")
#: the restart file a sweep step ends with (its successor starts from it)
FINAL_RESTART = "restart.end"
RESUME_DECK = "in.resume.lmp"
LOCK_NAME = ".selfprop.lock"
#: what a run writes besides its inputs (removed before a new run: left over, these would
#: be taken for the new run's, and a stale restart file would even be resumed from)
RUN_OUTPUTS = (SUMMARY, FAILED, *THERMO_TABLES, *RESTART_FILES, FINAL_RESTART, DUMP_NAME, LOG_NAME, RESUME_DECK)
INPUTS = (DECK_NAME, DATA_NAME, SCENE_JSON)
#: every name selfprop writes into a run directory (and their temporary names)
SELFPROP_FILES = frozenset((*INPUTS, *RUN_OUTPUTS, LOCK_NAME))


def _ours(name: str) -> bool:
    return name in SELFPROP_FILES or (name.endswith(".tmp") and name[:-4] in SELFPROP_FILES)


def _bookkeeping(name: str) -> bool:
    """The lock file and temporary names: present in any directory selfprop has touched."""
    return name == LOCK_NAME or (name.endswith(".tmp") and _ours(name))


# ------------------------------------------------------------------ identity
def source_files() -> list[tuple[str, Path]]:
    """Every source file of the installed package, by package-qualified name: each Python
    module, template and plugin source (not the compiled plugin, whose bytes differ
    between builds of the same sources)."""
    import selfprop
    import selfprop.analysis
    import selfprop.fix_selfprop
    import selfprop.templates
    import selfprop.workflows

    out = []
    for pkg in (selfprop, selfprop.analysis, selfprop.workflows, selfprop.templates, selfprop.fix_selfprop):
        root = Path(pkg.__file__ or "").parent
        out += [(f"{pkg.__name__}/{f.name}", f) for f in sorted(root.iterdir())
                if f.suffix in (".py", ".j2", ".cpp", ".h")]
    return out


@functools.cache
def code_hash() -> str:
    """sha256 of :func:`source_files`, computed once per process."""
    h = hashlib.sha256()
    for name, f in source_files():
        h.update(name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def template_contents(template_dirs: list[Path] | None) -> dict[str, str]:
    """sha256 of every file in the user template folders, by path relative to its folder:
    an edited template is another identity although the folder's path is the same."""
    out: dict[str, str] = {}
    for i, d in enumerate(template_dirs or []):
        for f in sorted(p for p in Path(d).rglob("*") if p.is_file()):
            out[f"{i}/{f.relative_to(d)}"] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def physics_of(scene: Scene) -> dict[str, Any]:
    """The validated scene, defaults filled in, without its name (a label, not physics)."""
    return {k: v for k, v in scene.to_dict().items() if k != "name"}


def _canonical(x: Any) -> Any:
    """Numbers as floats (a = 1 and a = 1.0 are one scene), containers recursively."""
    if isinstance(x, dict):
        return {k: _canonical(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_canonical(v) for v in x]
    if isinstance(x, int) and not isinstance(x, bool):
        return float(x)
    return x


def identity(physics: dict[str, Any], template_dirs: list[Path] | None = None) -> str:
    """The one identity of a run (or of a sweep chain): its physics, the template contents
    and the code."""
    blob = json.dumps({"physics": _canonical(physics), "templates": template_contents(template_dirs),
                       "code": code_hash()}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def scene_identity(scene: Scene, template_dirs: list[Path] | None = None) -> str:
    return identity({"scene": physics_of(scene)}, template_dirs)


# ---------------------------------------------------------------- provenance
@functools.cache
def _plugin_identity() -> str:
    """Path and sha256 of the plugin LAMMPS loads: two builds of one selfprop version
    (another compiler, another lammps wheel) are told apart."""
    from selfprop.fix_selfprop import plugin_path

    try:
        path = plugin_path()
    except FileNotFoundError as exc:
        return f"missing ({exc})"
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    return f"{path} sha256:{digest} (built against lammps {dist_version('lammps')})"


def dist_version(dist: str) -> str:
    """Installed version of a distribution, or 'not installed'."""
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def provenance() -> dict[str, str]:
    """Versions of everything a run depends on (a copy: callers may extend it)."""
    return dict(_provenance())


@functools.cache
def _provenance() -> dict[str, str]:
    # looked up once per process: a sweep step paid 1.5 ms for it (docs/benchmarks.md)
    return {
        "selfprop": __version__,
        "lammps": dist_version("lammps"),
        "plugin": _plugin_identity(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        **{d: dist_version(d) for d in ("numpy", "scipy", "pandas", "mpich")},
    }


@functools.cache
def git_revision() -> str | None:
    """The commit (with ``-dirty`` for uncommitted changes) of the checkout the package runs
    from, or None for an installed copy."""
    import selfprop

    root = Path(selfprop.__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return None
    try:
        rev = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty", "--abbrev=40"],
                             capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev or None


def full_provenance(ident: str, template_dirs: list[Path] | None) -> dict[str, Any]:
    """What a run's scene.json records about how it was made."""
    return {
        "identity": ident,
        "code_hash": code_hash(),
        "git_revision": git_revision(),
        "versions": provenance(),
        "templates": {"folders": [str(Path(t).resolve()) for t in template_dirs or []],
                      "sha256": template_contents(template_dirs)},
    }


def reproduce_command(directory: Path, np_ranks: int = 1, template_dirs: list[Path] | None = None) -> str:
    """The command that runs this scene again, to be typed in the run directory: it reads
    the directory's own scene.json and writes a fresh sibling directory, so that it works
    in a copy of the directory and can never overwrite the original."""
    cmd = ["selfprop", "run", SCENE_JSON, "-o", f"../{directory.resolve().name}-reproduced"]
    if np_ranks > 1:
        cmd += ["--np", str(np_ranks)]
    for t in template_dirs or []:
        cmd += ["--templates", str(Path(t).resolve())]
    return shlex.join(cmd)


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

    def finished(self) -> dict[str, Any] | None:
        """The summary of this identity's finished run, if the directory holds one."""
        try:
            data = json.loads((self.path / SUMMARY).read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(data, dict) or data.get("identity") != self.identity:
            return None
        if any(not (self.path / n).exists() for n in self.needs):
            return None
        return data

    def check(self, *, force: bool = False) -> dict[str, Any] | None:
        """Refuse what must not be replaced, before anything is written; return the summary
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
            kept = SUMMARY in names or (FAILED not in names and any(n in RESTART_FILES for n in names))
            if recorded != self.identity and kept:
                raise SceneError(self.key, str(self.path), "holds a run of another scene, template or code version "
                                 f"(identity {recorded}; this one is {self.identity})",
                                 "choose another directory, or give --force to replace it")
            if recorded == self.identity and kept and SUMMARY not in names:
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

    def finish(self, df: pd.DataFrame, summary: dict[str, Any], *, csv: bool = True) -> dict[str, Any]:
        """The tables, then summary.json (last: it marks the run done)."""
        (self.path / FAILED).unlink(missing_ok=True)
        self.write_tables(df, csv=csv)
        summary = {**summary, "identity": self.identity}
        write_json(self.path / SUMMARY, summary)
        return summary


def load_summary(directory: str | Path) -> dict[str, Any] | None:
    p = Path(directory) / SUMMARY
    if not p.exists():
        return None
    data: dict[str, Any] = json.loads(p.read_text())
    return data
