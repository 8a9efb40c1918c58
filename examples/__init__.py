"""The example scenes and sweeps (one TOML file per experiment, README's table),
installed with the package as ``selfprop.examples``, so that a pip install has them:
``selfprop examples DIR`` writes them into DIR, and the help's "start here" runs from there.

The sweep files name their base scene relative to themselves (``base = "gas.toml"``), so
the files are written together, into one folder.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from selfprop.errors import SceneError
from selfprop.files import writable_dir, write_text


def names() -> list[str]:
    """The file names of the examples, sorted."""
    return sorted(f.name for f in resources.files(__name__).iterdir() if f.name.endswith(".toml"))


def text(name: str) -> str:
    """The contents of one example file."""
    if name not in names():
        raise SceneError("example", name, "is not an example", f"give one of {', '.join(names())}")
    return resources.files(__name__).joinpath(name).read_text(encoding="utf-8")


def write_examples(directory: str | Path, *, force: bool = False) -> list[Path]:
    """Write every example into ``directory`` (made if needed) and return the paths written.
    A file of an example's name that is there already is refused unless ``force``, which
    replaces only the example files: nothing else in the folder is touched."""
    out = writable_dir(directory, key="DIR")
    there = [n for n in names() if (out / n).exists() or (out / n).is_symlink()]
    if there and not force:
        raise SceneError("DIR", str(out), f"holds {', '.join(there)} already",
                         "choose another folder, or pass --force to replace the example files (only those)")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for n in names():
        write_text(out / n, text(n))
        written.append(out / n)
    return written
