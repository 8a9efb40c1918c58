"""selfprop status: the chains of a sweep directory from its files, while it runs and
after; and the sweep table's path column."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from selfprop import cli
from selfprop.layout import SUMMARY
from selfprop.rundir import locked
from selfprop.workflows.chain import build_chains
from selfprop.workflows.executor import write_plan
from selfprop.workflows.spec import sweep_from_dict
from selfprop.workflows.status import sweep_status
from selfprop.workflows.sweep import run_sweep

BASE = {
    "box": {"L": 6.0},
    "disks": {"N": 12, "seed": 3},
    "contact": {"Y": 2.0e4, "gamma": 1.0},
    "drive": {"a": 1.0},
    "run": {"t_equil": 0.2, "t_measure": 0.3, "dt": "tc/25", "thermo_every": 50},
}


def spec(grid: dict[str, list[float]]) -> dict[str, object]:
    return {"name": "st", "base": json.loads(json.dumps(BASE)), "grid": grid,
            "continuation": {"key": "contact.gamma", "values": [1.0, 3.0]}}


def status_lines(capsys: pytest.CaptureFixture[str], root: Path) -> tuple[int, list[str], str]:
    rc = cli.main(["status", str(root)])
    out = capsys.readouterr()
    return rc, out.out.splitlines(), out.err


def test_done_failed_and_reused_chains_and_the_path_column(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    # drive.a = 3000 presses disks into the walls beyond the overlap guard in the first step
    s = sweep_from_dict(spec({"drive.a": [1.0, 3000.0]}))
    res = run_sweep(s, tmp_path, workers=1, progress=False)
    assert len(res.failures) == 1
    good_id = next(r.identity for r in res.chains if r.failure is None)
    bad_id = res.failures[0].identity
    # readable folders, named by the grid point and the chain's identity
    seed = BASE["disks"]["seed"]
    good, bad = f"L6-C0.262-a1-seed{seed}-{good_id}", f"L6-C0.262-a3000-seed{seed}-{bad_id}"
    assert sorted(p.name for p in (tmp_path / "chains").iterdir()) == sorted([good, bad])
    assert json.loads((tmp_path / "chains" / good / "chain.json").read_text())["chain"] == good_id

    # every row's path is its step's run directory, relative to the sweep directory; chain its identity
    table = pd.read_parquet(tmp_path / "sweep.parquet")
    assert list(table["path"]) == [f"chains/{good}/000-up-1", f"chains/{good}/001-up-3", f"chains/{good}/002-down-1"]
    assert set(table["chain"]) == {good_id}
    for _, row in table.iterrows():
        summary = json.loads((tmp_path / row["path"] / SUMMARY).read_text())
        assert (summary["index"], summary["E"]) == (row["index"], row["E"])

    rc, lines, _ = status_lines(capsys, tmp_path)
    assert rc == 0
    assert lines[0].startswith(f"done       {good}  drive.a = 1.0: 3/3 steps")
    assert lines[1].startswith(f"failed     {bad}  drive.a = 3000.0: 0/3 steps; step 000-up-1: ")
    assert "halt" in lines[1]
    assert lines[2] == "total: 2 chains (1 done, 1 failed), 3/6 steps done; no sweep is running"

    run_sweep(s, tmp_path, workers=1, progress=False)  # finds the good chain done
    rc, lines, _ = status_lines(capsys, tmp_path)
    assert lines[0] == f"reused     {good}  drive.a = 1.0: 3/3 steps (3 reused)"
    assert lines[2] == "total: 2 chains (1 reused, 1 failed), 3/6 steps done; no sweep is running"


def test_running_pending_and_incomplete_chains(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    s = sweep_from_dict(spec({"drive.a": [1.0, 2.0, 4.0]}))
    chains = build_chains(s, tmp_path)
    write_plan(chains)
    a, b, _ = chains
    # chain b: its first step finished by an earlier (killed) sweep
    step = b.directory / b.steps[0].dirname
    step.mkdir(parents=True)
    (step / SUMMARY).write_text("{}")
    with locked(a.directory, "test"):
        st = sweep_status(tmp_path)
        assert [x.state for x in st.chains] == ["running", "incomplete", "pending"]
        assert [x.done for x in st.chains] == [0, 1, 0]
        # the probe let the lock go: the holder still holds it, and no other taker gets it
        with pytest.raises(Exception, match="in use by another selfprop"), locked(a.directory, "again"):
            pass
    assert [x.state for x in sweep_status(tmp_path).chains] == ["pending", "incomplete", "pending"]
    with locked(tmp_path, "sweep"):
        rc, lines, _ = status_lines(capsys, tmp_path)
    assert rc == 0
    assert lines[-1] == "total: 3 chains (1 incomplete, 2 pending), 1/9 steps done; the sweep is running"
    assert lines[0].startswith(f"pending    {a.directory.name}  drive.a = 1.0: 0/3 steps")


def test_a_directory_that_is_no_sweep_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "notes.txt").write_text("x")
    for d in (tmp_path, tmp_path / "missing"):
        rc, lines, err = status_lines(capsys, d)
        assert rc == 2 and lines == []
        assert err == (f"selfprop: error: SWEEP_DIR = '{d}': holds no sweep (no sweep-plan.json, sweep.json or "
                       "chains/); give the -o directory of a selfprop sweep\n")


def test_the_path_of_a_step_collected_beside_its_chains(tmp_path: Path) -> None:
    """The reproduction keeps the chains of all its sweeps in RUNS/chains and collects each
    sweep's table into RUNS/NAME: the path leads from there to the step."""
    from selfprop.workflows.chain import ChainResult
    from selfprop.workflows.sweep import collect

    res = ChainResult("c0ffee", {"drive.a": 1.0}, [{"index": 1, "direction": "up", "value": 3.0, "E": 1.0}], 0,
                      directory=str(tmp_path / "runs" / "chains" / "c0ffee"))
    (tmp_path / "runs" / "hysteresis").mkdir(parents=True)
    table = collect([res], tmp_path / "runs" / "hysteresis", "hysteresis", 0.0).table
    assert list(table["path"]) == ["../chains/c0ffee/001-up-3"]
    assert (tmp_path / "runs" / "hysteresis" / table["path"][0]).resolve() == \
        tmp_path / "runs" / "chains" / "c0ffee" / "001-up-3"


def test_chain_folders_are_readable_and_never_shared(tmp_path: Path) -> None:
    from selfprop.workflows.chain import build_chains

    # a = 1 and a = 1.0000001 print alike: the labels collide, the identities keep them apart
    twins = build_chains(sweep_from_dict(spec({"drive.a": [1.0, 1.0000001]})), tmp_path)
    names = [c.directory.name for c in twins]
    assert [n.rsplit("-", 1)[0] for n in names] == ["L6-C0.262-a1-seed3"] * 2
    assert len(set(names)) == 2 and [n.rsplit("-", 1)[1] for n in names] == [c.identity for c in twins]
    # the same chain reached from two grids (the reproduction's hysteresis and phase sweeps) has one folder
    by_a = build_chains(sweep_from_dict(spec({"drive.a": [1.0], "disks.seed": [3]})), tmp_path)
    by_box = build_chains(sweep_from_dict(spec({"box.L": [6.0], "drive.a": [1.0]})), tmp_path)
    assert by_a[0].identity == by_box[0].identity == twins[0].identity
    assert by_a[0].directory == by_box[0].directory == twins[0].directory
    # other grid axes join the label by the last part of their key
    other = build_chains(sweep_from_dict(spec({"contact.Y": [3.0e4]})), tmp_path)
    assert other[0].directory.name == f"L6-C0.262-a1-seed3-Y30000-{other[0].identity}"
    assert not (tmp_path / "chains").exists()  # building names folders, it makes none
