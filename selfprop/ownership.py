"""Every command owns its output folder, and only what it wrote there.

A command that writes a folder (``run``, ``deck``, ``run --seeds``, ``sweep``,
``analyze -o``, ``reproduce``, ``explore``, ``bench``, ``accuracy``, ``calibrate``,
``waiting``) records in the folder's manifest, ``.selfprop-files.json``, its kind and the
names it writes there, before it writes them. Then, before anything runs:

* a folder holding names the manifest does not list (files selfprop did not write, or
  wrote for another command) is refused, naming them, unless ``force``;
* with ``force``, only the command's own names are replaced: every other file survives,
  byte for byte; a name the command would write that a user's file already holds is
  refused even with ``force`` (it would not survive);
* a folder of another kind (a run directory given to ``sweep``, a sweep's folder given
  to ``analyze -o``) is refused, ``force`` or not.

Folders written before the manifest existed are recognised by the files that mark them
(a run directory's scene.json, a sweep's sweep.json and chains/); what such a folder
holds of the names its kind writes counts as selfprop's.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Collection, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from selfprop.errors import SceneError
from selfprop.files import write_json
from selfprop.layout import LOCK_NAME, RUN_RECORD, SCENE_JSON, SELFPROP_FILES

MANIFEST = ".selfprop-files.json"


@dataclass(frozen=True)
class Kind:
    """A kind of folder: its name in messages, and the names it may write there
    (``owns``), for folders of that kind that hold no manifest yet."""

    name: str
    owns: Callable[[str], bool]
    #: the folders the command writes its runs into: claimed before it starts, so that the
    #: rerun of a command killed half-way finds them its own
    first: tuple[str, ...] = ()


def _bookkeeping(name: str) -> bool:
    """The lock, the manifest and temporary names: present wherever selfprop has been."""
    return name in (LOCK_NAME, MANIFEST, MANIFEST + ".tmp") or name.endswith(".tmp")


def entries(directory: Path) -> list[str]:
    """The names in a folder that count: all but the bookkeeping."""
    return sorted(p.name for p in directory.iterdir() if not _bookkeeping(p.name))


def read_manifest(directory: Path) -> tuple[str | None, set[str]]:
    """(kind, names) a folder's manifest records, (None, set()) when it has none."""
    try:
        data = json.loads((directory / MANIFEST).read_text())
    except (OSError, ValueError):
        return None, set()
    if not isinstance(data, dict) or not isinstance(data.get("files"), list):
        return None, set()
    return (str(data["kind"]) if isinstance(data.get("kind"), str) else None,
            {str(n) for n in data["files"] if isinstance(n, str)})


def legacy_kind(directory: Path) -> str | None:
    """The kind of a folder selfprop wrote before manifests, by the files that mark it."""
    names = {p.name for p in directory.iterdir()}
    if SCENE_JSON in names:
        try:
            data = json.loads((directory / SCENE_JSON).read_text())
        except (OSError, ValueError):
            data = None
        if isinstance(data, dict) and isinstance(data.get("identity"), str):
            return "run"
    if RUN_RECORD in names:
        return "run"
    if "sweep.json" in names and "chains" in names:
        return "sweep"
    if "ensemble.json" in names:
        return "ensemble"
    return None


def _a(word: str) -> str:
    return f"{'an' if word[:1] in 'aeiou' else 'a'} {word}"


def _shown(names: Iterable[str]) -> str:
    names = list(names)
    return ", ".join(names[:3]) + (", ..." if len(names) > 3 else "")


def owned(directory: Path, kind: Kind) -> set[str]:
    """The names in ``directory`` that this kind of command wrote (and may replace)."""
    if not directory.is_dir():
        return set()
    recorded_kind, files = read_manifest(directory)
    if recorded_kind == kind.name:
        return files & set(entries(directory))
    if recorded_kind is None and legacy_kind(directory) == kind.name:
        return {n for n in entries(directory) if kind.owns(n)}
    return set()


def check_folder(directory: Path, kind: Kind, writes: Collection[str] | Callable[[str], bool], *,
                 force: bool = False, key: str = "-o") -> set[str]:
    """Refuse, before anything is written, what this command must not write into (module
    docstring); return the names in it that are the command's own. ``writes``: the names
    it will write (or a test of a name)."""
    if not directory.exists():
        return set()
    if not directory.is_dir():
        raise SceneError(key, str(directory), "is a file, not a directory",
                         "give a directory (it is created if missing)")
    recorded_kind, _ = read_manifest(directory)
    other = recorded_kind if recorded_kind is not None else legacy_kind(directory)
    if other is not None and other != kind.name:
        raise SceneError(key, str(directory), f"holds {_a(other)} of selfprop's, not {_a(kind.name)}",
                         f"give the {kind.name} a directory of its own")
    ours = owned(directory, kind)
    foreign = [n for n in entries(directory) if n not in ours]
    will = writes if callable(writes) else (lambda n: n in writes)
    clash = [n for n in foreign if will(n)]
    if clash:
        raise SceneError(key, str(directory), f"holds {_shown(clash)}, which selfprop did not write and this "
                         f"{kind.name} would write over", "move it away, or choose another directory")
    if foreign and not force:
        raise SceneError(key, str(directory), f"holds files selfprop did not write ({_shown(foreign)})",
                         "choose an empty or new directory, or give --force to write beside them (they are kept)")
    return ours


def claim(directory: Path, kind: Kind, names: Iterable[str]) -> None:
    """Record ``names`` as this command's in the folder's manifest (before writing them)."""
    directory.mkdir(parents=True, exist_ok=True)
    recorded_kind, files = read_manifest(directory)
    if recorded_kind not in (None, kind.name):
        files = set()
    if recorded_kind is None and legacy_kind(directory) == kind.name:
        files = {n for n in entries(directory) if kind.owns(n)}
    new = files | set(names)
    if recorded_kind == kind.name and new == files:
        return
    write_json(directory / MANIFEST, {"kind": kind.name, "files": sorted(new)})


@contextmanager
def owning(directory: Path, kind: Kind, *, force: bool = False, key: str = "-o") -> Iterator[None]:
    """A command's whole life in its folder: checked (:func:`check_folder`, the names
    ``kind.owns``), and everything the command made there recorded as its own, also when
    it stops half-way (a rerun may then replace it)."""
    check_folder(directory, kind, kind.owns, force=force, key=key)
    before = set(entries(directory)) if directory.is_dir() else set()
    if kind.first:
        claim(directory, kind, kind.first)
    try:
        yield
    finally:
        if directory.is_dir():
            claim(directory, kind, set(entries(directory)) - before)


#: a run directory: what selfprop writes into one (selfprop.layout)
RUN = Kind("run", lambda n: n in SELFPROP_FILES)
