"""Progress: a run's line fed by its thermo rows, a sweep's ticks per step, plain lines
off a terminal, a bar on one, nothing with -q."""

from __future__ import annotations

import io
import json
import os
import pty
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from selfprop.mapping import to_lammps
from selfprop.scene import load_scene
from selfprop.workflows.chain import ChainResult, build_chains
from selfprop.workflows.executor import SweepProgress
from selfprop.workflows.spec import sweep_from_dict

SELFPROP = str(Path(sys.executable).parent / "selfprop")




def test_run_progress_is_plain_lines_off_a_terminal(scene: Path, tmp_path: Path) -> None:
    p = to_lammps(load_scene(scene))
    steps = p.n_equil + p.n_measure
    out = tmp_path / "run"
    proc = subprocess.run([SELFPROP, "run", str(scene), "-o", str(out)], capture_output=True, text=True,
                          check=True)
    err = proc.stderr
    assert "\r" not in err and "\x1b" not in err, repr(err)
    lines = [ln for ln in err.splitlines() if ln.startswith("selfprop: run 'short': ")]
    assert lines, err
    # the last line is the log's last thermo row
    thermo = pd.read_parquet(out / "thermo.parquet")
    last = thermo.iloc[-1]
    assert int(last["step"]) == steps
    assert lines[-1] == (f"selfprop: run 'short': {steps}/{steps} steps (100%), t = {last['time']:.4g}, "
                         f"E = {last['E']:.4g}")

    quiet = subprocess.run([SELFPROP, "-q", "run", str(scene), "-o", str(tmp_path / "quiet")],
                           capture_output=True, text=True, check=True)
    assert "selfprop: run" not in quiet.stderr


def test_run_progress_is_a_bar_on_a_terminal(scene: Path, tmp_path: Path) -> None:
    master, slave = pty.openpty()
    proc = subprocess.Popen([SELFPROP, "run", str(scene), "-o", str(tmp_path / "tty")], stdout=subprocess.DEVNULL,
                            stderr=slave)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # the terminal closed with the process
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    assert proc.wait() == 0
    shown = b"".join(chunks).decode(errors="replace")
    assert "\r" in shown and "run 'short': 100%|" in shown, shown


def test_sweep_progress_ticks_once_per_step_with_an_eta(tmp_path: Path) -> None:
    spec = sweep_from_dict({"name": "p", "base": {"box": {"L": 6.0}, "disks": {"N": 12, "seed": 3}},
                            "grid": {"drive.a": [1.0, 2.0]},
                            "continuation": {"key": "contact.gamma", "values": [1.0, 3.0]}})
    chains = build_chains(spec, tmp_path)
    stream = io.StringIO()
    bar = SweepProgress(chains, stream=stream, plain_every=0.0)
    a, b = chains
    bar.step(a.identity, 0, False)
    bar.step(a.identity, 0, False)  # the same tick twice (a worker's tick after its chain's result)
    bar.step(a.identity, 1, True)
    bar.chain(ChainResult(b.identity, b.point, [], 0, "LAMMPS failed"))  # its three steps end with it
    bar.close()
    lines = stream.getvalue().splitlines()
    assert [ln.split(": ")[2].split(" ")[0] for ln in lines] == ["1/6", "2/6", "3/6", "4/6", "5/6", "5/6"]
    assert "ETA" in lines[0]
    assert lines[-1].startswith("selfprop: sweep: 5/6 steps (83%), 1 chain failed, ETA ")
    assert "\r" not in stream.getvalue()


def test_a_sweep_reports_every_step_from_its_workers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    from selfprop import progress
    from selfprop.workflows.sweep import run_sweep

    monkeypatch.setattr(progress, "PLAIN_EVERY_S", 0.0)
    spec = sweep_from_dict({"name": "p", "base": {"box": {"L": 6.0}, "disks": {"N": 12, "seed": 3},
                                                  "contact": {"Y": 2.0e4, "gamma": 1.0},
                                                  "run": {"t_equil": 0.2, "t_measure": 0.3, "dt": "tc/25",
                                                          "thermo_every": 50}},
                            "grid": {"drive.a": [1.0, 2.0]},
                            "continuation": {"key": "contact.gamma", "values": [1.0, 3.0]}})
    res = run_sweep(spec, tmp_path, workers=2, progress=True)
    assert not res.failures
    err = capsys.readouterr().err
    counts = [ln.split(": ")[2].split(" ")[0] for ln in err.splitlines() if ln.startswith("selfprop: sweep: ")]
    assert counts == [f"{k}/6" for k in range(1, 7)], err
    # the ticks came from the workers step by step: the rate, so the ETA, is known before the end
    assert any("ETA" in ln for ln in err.splitlines()), err
    plan = json.loads((tmp_path / "sweep-plan.json").read_text())
    assert sorted(c["chain"] for c in plan["chains"]) == sorted(res.table["chain"].unique())
