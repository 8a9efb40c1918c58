"""Seed ensembles (workflows/ensemble.py, ``selfprop run --seeds K``): the statistics
across seeds, the run directories, reuse and refusals."""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path

import pytest

from selfprop import cli
from selfprop.analysis.seeds import aggregate

#: 12 soft disks for half a time unit: a fraction of a second per run
TINY = """\
name = "tiny"
[box]
L = 6.0
[disks]
N = 12
seed = 5
[contact]
Y = 2.0e4
gamma = 1.0
[run]
t_equil = 0.2
t_measure = 0.3
dt = "tc/25"
thermo_every = 50
"""


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return p


def test_aggregate_on_hand_made_summaries() -> None:
    runs = [{"E": 1.0, "E_err": 0.1, "steady": True, "phase": "disordered"},
            {"E": 2.0, "E_err": 0.3, "steady": False, "failed": ["drift"], "phase": "disordered"},
            {"E": 4.0, "E_err": 0.2, "steady": True, "warnings": ["w"], "phase": "vortex"}]
    a = aggregate(runs, ("E",))
    assert a["E"]["mean"] == 7.0 / 3
    spread = statistics.stdev([1.0, 2.0, 4.0])
    assert a["E"]["spread"] == pytest.approx(spread, rel=1e-14)
    assert a["E"]["seed_err"] == pytest.approx(spread / math.sqrt(3), rel=1e-14)
    assert a["E"]["within_err"] == pytest.approx(0.2, rel=1e-14)
    assert a["E"]["ratio"] == pytest.approx(spread / 0.2, rel=1e-14)
    assert a["steady"] is False and a["n_not_steady"] == 1 and a["not_steady"] == [1]
    assert a["failed"] == [{"text": "drift", "runs": 1}] and a["warnings"] == [{"text": "w", "runs": 1}]
    assert a["phases"] == {"disordered": 2, "vortex": 1}
    one = aggregate(runs[:1], ("E",))["E"]
    assert one["mean"] == 1.0 and one["within_err"] == 0.1 and math.isnan(one["seed_err"])
    with pytest.raises(ValueError, match="at least one"):
        aggregate([])


def test_run_seeds_three_runs_mean_error_and_reuse(tmp_path: Path, tiny: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ens"
    assert cli.main(["run", str(tiny), "-o", str(out), "--seeds", "3"]) == 0
    text = capsys.readouterr().out
    assert "ensemble of 3 runs, seeds 5..7" in text
    summaries = [json.loads((out / f"seed-{s}" / "summary.json").read_text()) for s in (5, 6, 7)]
    scenes = [json.loads((out / f"seed-{s}" / "scene.json").read_text()) for s in (5, 6, 7)]
    assert [sc["scene"]["disks"]["seed"] for sc in scenes] == [5, 6, 7]
    # three seeds, three trajectories
    assert len({s["E"] for s in summaries}) == 3
    ens = json.loads((out / "ensemble.json").read_text())
    assert ens["seeds"] == [5, 6, 7] and ens["runs"] == ["seed-5", "seed-6", "seed-7"]
    for q in ("E", "abs_M", "order"):
        vals = [s[q] for s in summaries]
        a = ens["aggregate"][q]
        assert a["mean"] == sum(vals) / 3
        assert a["seed_err"] == pytest.approx(statistics.stdev(vals) / math.sqrt(3), rel=1e-12)
        assert a["within_err"] == pytest.approx(sum(s[f"{q}_err"] for s in summaries) / 3, rel=1e-12)
        assert a["ratio"] == pytest.approx(statistics.stdev(vals) / a["within_err"], rel=1e-12)
    assert ens["aggregate"]["steady"] == all(s["steady"] for s in summaries)
    # a second call reuses every finished seed run and writes the same ensemble
    stamps = [(out / f"seed-{s}" / "summary.json").stat().st_mtime_ns for s in (5, 6, 7)]
    assert cli.main(["run", str(tiny), "-o", str(out), "--seeds", "3"]) == 0
    assert capsys.readouterr().out.count("finished run reused") == 3
    assert [(out / f"seed-{s}" / "summary.json").stat().st_mtime_ns for s in (5, 6, 7)] == stamps
    assert json.loads((out / "ensemble.json").read_text())["aggregate"] == ens["aggregate"]
    # a larger ensemble reuses the three and runs the fourth only
    assert cli.main(["run", str(tiny), "-o", str(out), "--seeds", "4"]) == 0
    assert capsys.readouterr().out.count("finished run reused") == 3
    assert (out / "seed-8" / "summary.json").exists()


@pytest.mark.parametrize(("value", "start"), [
    ("1", "--seeds = 1: must be >= 2"),
    ("0", "--seeds = 0: must be >= 2"),
    ("-3", "--seeds = -3: must be >= 2"),
    ("2.5", "--seeds = '2.5': must be a whole number"),
    ("three", "--seeds = 'three': must be a whole number"),
])
def test_bad_seed_count_is_one_line_and_runs_nothing(tmp_path: Path, tiny: Path, value: str, start: str,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ens"
    assert cli.main(["run", str(tiny), "-o", str(out), f"--seeds={value}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"selfprop: error: {start}"), err
    assert not out.exists()


def test_seed_range_and_foreign_directory_refused(tmp_path: Path, tiny: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    high = tmp_path / "high.toml"
    high.write_text(TINY.replace("seed = 5", "seed = 899999999"))
    assert cli.main(["run", str(high), "-o", str(tmp_path / "h"), "--seeds", "3"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("selfprop: error: --seeds = 3: takes disks.seed from 899999999 to 900000001")
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert cli.main(["run", str(tiny), "-o", str(out), "--seeds", "2"]) == 2
    err = capsys.readouterr().err
    assert "holds files selfprop did not write (notes.txt)" in err and "--force" in err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
