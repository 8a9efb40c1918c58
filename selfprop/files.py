"""Result files written atomically: a temporary name in the same directory, then a
rename (atomic on POSIX), so a killed run never leaves a half-written file that a
rerun would take for a finished one."""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path
from typing import Any

import pandas as pd

from selfprop.errors import SceneError


def _tmp(path: Path) -> Path:
    return path.with_name(path.name + ".tmp")


def write_text(path: Path, text: str) -> None:
    tmp = _tmp(path)
    tmp.write_text(text)
    tmp.replace(path)


def write_json(path: Path, data: dict[str, Any]) -> None:
    write_text(path, json.dumps(data, indent=2, default=float) + "\n")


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


def finite_or_null(values: dict[str, Any], reasons: dict[str, str]) -> dict[str, Any]:
    """``values`` with every non-finite float replaced by None and its reason recorded in
    ``null_reasons`` (strict JSON has no NaN)."""
    out: dict[str, Any] = {}
    why: dict[str, str] = {}
    for k, v in values.items():
        if isinstance(v, float) and not math.isfinite(v):
            out[k] = None
            why[k] = reasons.get(k, reasons.get("*", "not defined for this run"))
        else:
            out[k] = v
    if why:
        out["null_reasons"] = why
    return out


def check_path(key: str, path: str | Path) -> Path:
    """A path given by a user: it reaches the reproduce command of scene.json and the
    terminal, so control characters (a newline, a NUL, an escape) are refused."""
    text = str(path)
    bad = next((c for c in text if ord(c) < 32 or ord(c) == 127), None)
    if bad is not None:
        raise SceneError(key, text, f"holds the control character {bad!r}", "give a path without control characters")
    if text == "":
        raise SceneError(key, text, "is empty", "give a path")
    return Path(text)


def writable_dir(path: str | Path, need_bytes: int = 0, key: str = "-o") -> Path:
    """Prove the output directory writable, and its disk roomy enough for ``need_bytes``,
    without creating it: a refusal leaves no directory behind (the run creates it once
    every check has passed). An existing directory gets a probe file, written and removed;
    a missing one is judged by the nearest folder above it that exists."""
    d = check_path(key, path)
    fix = "choose a writable directory with free space"
    if d.exists() and not d.is_dir():
        raise SceneError(key, str(d), "is a file, not a directory", "give a directory (it is created if missing)")
    base = next((a for a in (d.absolute(), *d.absolute().parents) if a.exists()), Path("/"))
    if not base.is_dir():
        raise SceneError(key, str(d), f"cannot be written (Not a directory): {base} is a file", fix)
    probe = base / f".selfprop-write-test-{os.getpid()}"
    try:
        probe.write_bytes(b"x" * 4096)
    except OSError as exc:
        raise SceneError(key, str(d), f"cannot be written ({exc.strerror})", fix) from None
    finally:
        try:
            probe.unlink(missing_ok=True)
        except OSError:
            pass  # it was never written
    if need_bytes > 0:
        free = shutil.disk_usage(base).free
        if free < need_bytes:
            raise SceneError(key, str(d), f"has {free / 1e6:.3g} MB free, and the run writes about "
                             f"{need_bytes / 1e6:.3g} MB", "free some space there or " + fix)
    return d
