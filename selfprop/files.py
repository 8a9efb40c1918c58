"""Result files written atomically: a temporary name in the same directory, then a
rename (atomic on POSIX), so a killed run never leaves a half-written file that a
rerun would take for a finished one. Every JSON file is strict JSON (no NaN, no
Infinity): a number a result cannot define is null, with its reason beside it.

Also the checks of output paths that the command line and the Python API share: a
path's characters, an output directory that must be writable before anything runs, and
an output file (a movie) that must not name a directory."""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from selfprop.errors import SceneError

if TYPE_CHECKING:  # annotations only: the command line imports this module, and stays light
    import pandas as pd

#: the key under which a dict of a JSON file says why its nulls are null
NULL_REASONS = "null_reasons"


def _tmp(path: Path) -> Path:
    return path.with_name(path.name + ".tmp")


def write_text(path: Path, text: str) -> None:
    tmp = _tmp(path)
    tmp.write_text(text)
    tmp.replace(path)


def _plain(x: Any) -> Any:
    """What json cannot write by itself: numpy scalars and arrays, paths."""
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"{type(x).__name__} is not JSON data")


def _first_non_finite(x: Any, where: str = "") -> str | None:
    if isinstance(x, dict):
        return next((w for k, v in x.items() if (w := _first_non_finite(v, f"{where}.{k}")) is not None), None)
    if isinstance(x, list | tuple):
        return next((w for i, v in enumerate(x) if (w := _first_non_finite(v, f"{where}[{i}]")) is not None), None)
    if isinstance(x, float | np.floating) and not math.isfinite(float(x)):
        return where or "."
    return None


def write_json(path: Path, data: dict[str, Any]) -> None:
    """``data`` as strict JSON. A NaN or an infinity is refused (ValueError naming where it
    is): the caller converts it with :func:`finite_or_null`, which records why."""
    bad = _first_non_finite(data)
    if bad is not None:
        raise ValueError(f"{path}: {bad} is not finite, and strict JSON has no NaN: give it as null with a reason "
                         "(selfprop.files.finite_or_null)")
    write_text(path, json.dumps(data, indent=2, allow_nan=False, default=_plain) + "\n")


def finite_or_null(values: Any, reasons: dict[str, str]) -> Any:
    """``values`` with every non-finite number replaced by None, and its reason recorded in
    ``null_reasons`` of the dict that holds it (strict JSON has no NaN). Dicts and lists
    nested inside are converted the same way. ``reasons`` maps a key to its reason; ``"*"``
    is the reason of every other key (default: "not defined for this run"); a null in a
    list takes the reason of the list's key."""
    fallback = reasons.get("*", "not defined for this run")

    def convert(x: Any, reason: str) -> tuple[Any, bool]:
        if isinstance(x, dict):
            return walk(x), False
        if isinstance(x, list | tuple):
            items = [convert(v, reason) for v in x]
            return [v for v, _ in items], any(n for _, n in items)
        if isinstance(x, float | np.floating) and not math.isfinite(float(x)):
            return None, True
        return x, False

    def walk(d: dict[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        why: dict[str, str] = dict(d.get(NULL_REASONS) or {})
        for k, v in d.items():
            if k == NULL_REASONS:
                continue
            reason = reasons.get(k, fallback)
            out[k], nulled = convert(v, reason)
            if nulled:
                why.setdefault(k, reason)
        if why:
            out[NULL_REASONS] = why
        return out

    converted, _ = convert(values, fallback)
    return converted


def write_frame(df: pd.DataFrame, path: Path) -> Path:
    """A table as parquet or CSV, by the file's suffix."""
    tmp = _tmp(path)
    if path.suffix == ".parquet":
        df.to_parquet(tmp, index=False)
    elif path.suffix == ".csv":
        df.to_csv(tmp, index=False)
    else:
        raise ValueError(f"{path}: a table is written as .parquet or .csv")
    tmp.replace(path)
    return path


# ------------------------------------------------------------------ output paths
def check_path(key: str, path: str | Path | None) -> Path:
    """A path given on the command line or to the API: it reaches the reproduce command
    of scene.json and the terminal, so control characters (a newline, a NUL, an escape)
    are refused."""
    if path is None:
        raise SceneError(key, None, "is missing", "give a path")
    if not isinstance(path, str | os.PathLike):
        raise SceneError(key, path, f"is a {type(path).__name__}, not a path", "give a path (a str or a Path)")
    text = os.fspath(path)
    if isinstance(text, bytes):
        raise SceneError(key, text, "is bytes, not a path of text", "give the path as a str or a Path")
    bad = next((c for c in text if ord(c) < 32 or ord(c) == 127), None)
    if bad is not None:
        raise SceneError(key, text, f"holds the control character {bad!r}", "give a path without control characters")
    if text == "":
        raise SceneError(key, text, "is empty", "give a path")
    return Path(text)


def _dangling(key: str, p: Path) -> None:
    """A symbolic link whose target is missing: creating the path would fail on the link."""
    if p.is_symlink() and not p.exists():
        raise SceneError(key, str(p), f"is a symbolic link to {os.readlink(p)}, which does not exist",
                         "remove the link, create its target, or give another path")


def _probe(key: str, p: Path, base: Path, fix: str) -> None:
    """Write and remove a small file in ``base``: what the OS says of writing there (a
    read-only or immutable folder, a full disk) becomes one line naming ``key``."""
    probe = base / f".selfprop-write-test-{os.getpid()}"
    try:
        probe.write_bytes(b"x" * 4096)
    except OSError as exc:
        raise SceneError(key, str(p), f"cannot be written ({exc.strerror or exc})", fix) from None
    finally:
        try:
            probe.unlink(missing_ok=True)
        except OSError:
            pass  # it was never written


def _existing_base(p: Path) -> Path:
    return next((a for a in (p.absolute(), *p.absolute().parents) if a.exists()), Path("/"))


def writable_dir(path: str | Path | None, need_bytes: int = 0, key: str = "-o") -> Path:
    """Prove the output directory writable, and its disk roomy enough for ``need_bytes``,
    without creating it: a refusal leaves no directory behind (the run creates it once
    every check has passed). An existing directory gets a probe file, written and removed;
    a missing one is judged by the nearest folder above it that exists."""
    d = check_path(key, path)
    fix = "choose a writable directory with free space"
    _dangling(key, d)
    if d.exists() and not d.is_dir():
        raise SceneError(key, str(d), "is a file, not a directory", "give a directory (it is created if missing)")
    base = _existing_base(d)
    if not base.is_dir():
        raise SceneError(key, str(d), f"cannot be written (Not a directory): {base} is a file", fix)
    _probe(key, d, base, fix)
    if need_bytes > 0:
        free = shutil.disk_usage(base).free
        if free < need_bytes:
            raise SceneError(key, str(d), f"has {free / 1e6:.3g} MB free, and the run writes about "
                             f"{need_bytes / 1e6:.3g} MB", "free some space there or " + fix)
    return d


def writable_file(path: str | Path | None, *, key: str = "-o", force: bool = False) -> Path:
    """An output file that can be written: not a directory, not a dangling link, not an
    existing file unless ``force``, in a folder where a file can be created (probed, as
    :func:`writable_dir` does)."""
    p = check_path(key, path)
    _dangling(key, p)
    if p.is_dir():
        raise SceneError(key, str(p), "is a directory", "give the name of a file to write, e.g. DIR/movie.gif")
    if p.exists() and not force:
        raise SceneError(key, str(p), "exists", "choose another name, or pass --force to replace it")
    base = _existing_base(p.parent)
    if not base.is_dir():
        raise SceneError(key, str(p), f"cannot be written (Not a directory): {base} is a file",
                         "give a file in a directory")
    _probe(key, p, base, "choose a writable folder")
    return p
