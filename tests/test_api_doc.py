"""docs/api.md: its worked example runs as written, and does what its comments say."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from docblocks import code_blocks, exec_blocks

ROOT = Path(__file__).resolve().parents[1]


def test_worked_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                             capsys: pytest.CaptureFixture[str]) -> None:
    blocks = code_blocks("api.md", "python")
    assert len(blocks) == 1
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {}
    exec_blocks("api.md", blocks, namespace)
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "129 0.45"  # as the comment says
    result = namespace["result"]
    thermo = result.thermo  # type: ignore[attr-defined]
    assert len(thermo) == len(pd.read_parquet(tmp_path / "api-demo" / "gas" / "thermo.parquet"))
    assert result.steady is result.summary["steady"]  # type: ignore[attr-defined]
    assert out.splitlines()[1] == (f"E = {result.summary['E']:.1f} +- {result.summary['E_err']:.1f} "  # type: ignore[attr-defined]
                                   f"over {len(thermo)} thermo rows; steady: {result.steady}")  # type: ignore[attr-defined]
    last = namespace["last"]
    assert last.directory.parent.parent.name == "chains"  # type: ignore[attr-defined]
    assert last.summary["index"] == 2 and last.summary["direction"] == "down"  # type: ignore[attr-defined]
    assert (tmp_path / "api-demo" / "snapshot.png").stat().st_size > 0
    table = namespace["table"]
    assert list(table["direction"]) == ["up", "up", "down"]  # type: ignore[index]
    assert list(table["gamma"]) == [1.0, 3.0, 1.0]  # type: ignore[index]
    movie = namespace["movie"]
    assert movie.n_frames >= 2  # type: ignore[attr-defined]
    assert (tmp_path / "api-demo" / "gas.gif").stat().st_size > 0
