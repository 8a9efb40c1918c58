"""Result files written atomically: a temporary name in the same directory, then a
rename (atomic on POSIX), so a killed run never leaves a half-written file that a
rerun would take for a finished one."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd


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
