"""Measurements that earn their verdict: a run measured until steady is extended in place
until its window is steady (or it reaches t_max), a finished run can be extended by hand,
and sweep steps continue from where their predecessor's extended window ended."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_faults import BASE
from test_rundir import one_error

from selfprop import cli
from selfprop.workflows.spec import sweep_from_dict
from selfprop.workflows.sweep import run_sweep

#: the 12 soft disks of test_faults, measured until steady from a first chunk of 0.5
UNTIL = BASE + "until_steady = true\nt_max = 40.0\n"


def _table(d: Path) -> pd.DataFrame:
    return pd.read_parquet(d / "thermo.parquet")


def test_a_run_is_extended_until_its_window_earns_its_verdict(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "s.toml").write_text(UNTIL)
    out = tmp_path / "run"
    assert cli.main(["run", str(tmp_path / "s.toml"), "-o", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    m = s["measured"]
    record = json.loads((out / "run.json").read_text())
    assert m["extensions"] == len(record["extended"]) >= 1  # the first chunk of 0.5 was never enough
    assert m["stopped"] in ("steady", "cap") and (m["stopped"] == "steady") == (s["steady"] is True)
    df = _table(out)
    # one continuous table: every step once, in order, to where the run stopped
    assert np.all(np.diff(df["step"].to_numpy()) > 0) and float(df["time"].iloc[-1]) == pytest.approx(m["t_run"])
    assert m["t_run"] > 0.5 and (m["stopped"] != "cap" or m["t_run"] == pytest.approx(40.0, rel=1e-3))
    # reused as it is: nothing runs, nothing is extended
    capsys.readouterr()
    log = (out / "log.lammps").stat().st_mtime_ns
    assert cli.main(["run", str(tmp_path / "s.toml"), "-o", str(out)]) == 0
    assert "reused, nothing was run" in capsys.readouterr().out
    assert (out / "log.lammps").stat().st_mtime_ns == log
    # extended by hand, in place: the same identity, the window longer
    assert cli.main(["run", "--extend", str(out), "--by", "2"]) == 0
    longer = json.loads((out / "summary.json").read_text())
    assert longer["identity"] == s["identity"] and longer["t_end"] == pytest.approx(s["t_end"] + 2.0, abs=0.05)
    assert longer["measured"]["extensions"] == m["extensions"] + 1


def test_extend_refuses_what_it_cannot_extend(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "s.toml").write_text(BASE)
    out = tmp_path / "fixed"
    assert cli.main(["run", str(tmp_path / "s.toml"), "-o", str(out)]) == 0
    capsys.readouterr()
    assert cli.main(["run", "--extend", str(out), "--by", "2"]) == 2
    assert "holds no complete final restart file (restart.end); extend a run measured with" in one_error(capsys)
    assert cli.main(["run", "--extend", str(out)]) == 2
    assert "needs --by T" in one_error(capsys)
    assert cli.main(["run", "--extend", str(tmp_path), "--by", "2"]) == 2
    assert "holds no finished selfprop run" in one_error(capsys)
    assert cli.main(["run", "--extend", str(out), "--by", "-1"]) == 2
    assert "--by = -1.0: must be a time > 0" in one_error(capsys)


def test_sweep_steps_measured_until_steady_continue_from_the_extended_end(tmp_path: Path) -> None:
    base = load_scene_dict()
    spec = sweep_from_dict({"name": "u", "base": base,
                            "continuation": {"key": "contact.gamma", "values": [1.0, 2.0], "direction": "up"}})
    res = run_sweep(spec, tmp_path / "sw", workers=1, progress=False)
    assert not res.failures
    t = res.table.sort_values("index")
    assert all(isinstance(m, dict) and m["extensions"] >= 1 for m in t["measured"])
    first, second = (tmp_path / "sw" / p for p in t["path"])
    # the second step starts where the first one's last extension ended
    assert float(_table(second)["time"].iloc[0]) == pytest.approx(float(_table(first)["time"].iloc[-1]))
    assert "read_restart    ../" in (second / "in.lmp").read_text()


def load_scene_dict() -> dict[str, object]:
    import tomllib

    data = tomllib.loads(UNTIL)
    data["run"]["t_max"] = 6.0
    return data
