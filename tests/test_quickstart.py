"""docs/quickstart.md runs as written: its bash blocks in order in an empty folder (the
environment's selfprop on PATH), then its Python blocks in one session, and each leaves
what the page says it does."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from docblocks import code_blocks, exec_blocks
from matplotlib.figure import Figure


@pytest.mark.slow
def test_quickstart_runs_as_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    shell, python = code_blocks("quickstart.md", "bash"), code_blocks("quickstart.md", "python")
    assert len(shell) == 2 and len(python) == 1
    assert "pip install selfprop" in code_blocks("quickstart.md", "console")[0]
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "OMP_NUM_THREADS": "1"}
    for block in shell:
        done = subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=tmp_path, env=env, capture_output=True,
                              text=True, timeout=600)
        assert done.returncode == 0, done.stdout + done.stderr
    summary = json.loads((tmp_path / "runs" / "gas" / "summary.json").read_text())
    assert summary["N"] == 129 and "E_err" in summary
    assert (tmp_path / "first-sweep.png").stat().st_size > 0
    chains = list((tmp_path / "runs" / "first-sweep" / "chains").iterdir())
    assert len(chains) == 1 and chains[0].name.startswith("L15-C0.45-a1-seed7-")
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {}
    exec_blocks("quickstart.md", python, namespace)
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"E = {summary['E']:.1f} +- {summary['E_err']:.1f}, phase {summary['phase']}"
    table = namespace["table"]
    assert list(table["direction"]) == ["up", "up", "up", "down", "down"]  # type: ignore[index]
    assert list(table["value"]) == [1.0, 5.0, 9.0, 5.0, 1.0]  # type: ignore[index]
    assert isinstance(namespace["fig"], Figure)
    assert (tmp_path / "first-sweep-python.png").stat().st_size > 0
