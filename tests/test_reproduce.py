"""The reproduction pipeline end to end on its smoke plan (tiny boxes, short runs):
every figure and every report key exists; the physics is checked by the quick run."""

from __future__ import annotations

import json
from pathlib import Path

from selfprop.cli import main
from selfprop.workflows.reproduce import make_plan, reproduce


def test_plans_cover_the_study() -> None:
    quick, full = make_plan("quick"), make_plan("full")
    assert len(quick.sweeps["phase"].grid["box.L"]) >= 2
    assert full.sweeps["phase"].grid["box.L"] == [15.0, 20.0, 25.0]
    steps = [b - a for a, b in zip(full.gammas, full.gammas[1:], strict=False)]
    assert max(steps) <= 0.5 and full.gammas[0] == 1.0 and full.gammas[-1] == 11.0
    assert len(full.sweeps["phase"].grid["drive.a"]) >= 2
    assert full.sweeps["phase"].direction == "up_down"


def test_smoke_reproduction_writes_figures_and_report(tmp_path: Path) -> None:
    report = reproduce("smoke", tmp_path, progress=False)
    for i in range(1, 7):
        for ext in ("png", "pdf"):
            assert (tmp_path / f"fig{i}.{ext}").stat().st_size > 1000
    data = json.loads((tmp_path / "report.json").read_text())
    for key in ("C0", "C0_err", "gamma_c", "scaling_law", "parameters", "versions", "wall_time_s",
                "stiffness_sensitivity", "E_gamma_loglog_slope"):
        assert key in data
    for rec in data["gamma_c"]:
        assert {"L", "C", "a", "direction", "gamma_c", "gamma_c_err"} <= set(rec)
        assert rec["direction"] in ("up", "down")
    for key in ("Y", "dt", "t_equil", "t_measure", "seeds", "gamma_grid"):
        assert key in data["parameters"]
    md = (tmp_path / "report.md").read_text()
    assert "C0 =" in md and "fig6.png" in md
    # a second call reuses every run
    again = reproduce("smoke", tmp_path, progress=False)
    assert again["C0"] == report["C0"]


def test_cli_reproduce_rejects_unwritable_output(tmp_path: Path, capsys: object) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main(["reproduce", "--quick", "-o", str(blocker / "out")]) == 2
