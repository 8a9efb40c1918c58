"""Sweeps: continuation through restarts, identity and reuse, failures, dask, the
analysis of sweep tables (on constructed tables with exact answers)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from selfprop.analysis.phase import (
    Transition,
    add_phases,
    phase_of,
    scaling_law,
    state_equation,
    transition,
)
from selfprop.errors import SceneError
from selfprop.workflows.chain import build_chains
from selfprop.workflows.spec import sweep_from_dict
from selfprop.workflows.sweep import run_sweep

# small and soft, so each step costs a fraction of a second
BASE = {
    "box": {"L": 6.0},
    "disks": {"N": 12, "seed": 3},
    "contact": {"Y": 2.0e4, "gamma": 1.0},
    "drive": {"a": 1.0},
    "run": {"t_equil": 0.2, "t_measure": 0.3, "dt": "tc/25", "thermo_every": 50},
}


def spec(**kw: object) -> dict[str, object]:
    d: dict[str, object] = {"name": "t", "base": json.loads(json.dumps(BASE)), "grid": {"drive.a": [1.0, 2.0]},
                            "continuation": {"key": "contact.gamma", "values": [1.0, 3.0]}}
    d.update(kw)
    return d


def test_sweep_axis_must_name_a_scene_key() -> None:
    with pytest.raises(SceneError, match=r"drive\.force = .*is not a scene key.*valid \[drive\] keys"):
        sweep_from_dict(spec(grid={"drive.force": [1.0]}))
    with pytest.raises(SceneError, match=r"continuation\.key"):
        sweep_from_dict(spec(continuation={"key": "contact", "values": [1.0]}))
    with pytest.raises(SceneError, match=r"continuation\.direction"):
        sweep_from_dict(spec(continuation={"values": [1.0], "direction": "sideways"}))


def test_every_scene_is_validated_before_anything_runs(tmp_path: Path) -> None:
    s = sweep_from_dict(spec(grid={"disks.seed": [1, 0]}))
    with pytest.raises(SceneError, match=r"disks\.seed"):
        build_chains(s, tmp_path)
    assert not (tmp_path / "chains").exists()


def test_continuation_sequence_and_start_stop_step() -> None:
    s = sweep_from_dict(spec(continuation={"start": 1.0, "stop": 2.0, "step": 0.5}))
    assert s.sequence() == [("up", 1.0), ("up", 1.5), ("up", 2.0), ("down", 1.5), ("down", 1.0)]


def test_chain_continues_through_restarts_and_is_reused(tmp_path: Path) -> None:
    s = sweep_from_dict(spec())
    res = run_sweep(s, tmp_path, workers=2, progress=False)
    assert not res.failures
    t = res.table
    assert len(t) == 2 * 3  # two chains, up 1 -> 3, down to 1
    for _, chain in t.groupby("chain"):
        chain = chain.sort_values("index")
        assert list(chain["direction"]) == ["up", "up", "down"]
        assert list(chain["value"]) == [1.0, 3.0, 1.0]
        # each step starts at the time the previous one stopped
        assert np.all(np.diff(chain["t_offset"]) > 0.49)
    d = next((tmp_path / "chains").iterdir())
    steps = sorted(p for p in d.iterdir() if p.is_dir())
    assert "read_data" in (steps[0] / "in.lmp").read_text()
    second = (steps[1] / "in.lmp").read_text()
    assert "read_restart    ../000-up-1/restart.end" in second
    # the new gamma is in the deck that continues the state: pair gamma_n^L = 2 gamma
    assert "gran/hooke 20000.0 NULL 6.0" in second

    again = run_sweep(s, tmp_path, workers=1, progress=False)
    assert sum(r.reused for r in again.chains) == 6
    pd.testing.assert_frame_equal(again.table.drop(columns=[]), t)

    # a lost summary is derived again from the step's files: nothing runs
    (steps[2] / "summary.json").unlink()
    third = run_sweep(s, tmp_path, workers=1, progress=False)
    assert sum(r.reused for r in third.chains) == 6
    pd.testing.assert_frame_equal(third.table, t)
    # a lost run record is a run that did not finish: it is redone, the rest reused
    (steps[2] / "run.json").unlink()
    third = run_sweep(s, tmp_path, workers=1, progress=False)
    assert sum(r.reused for r in third.chains) == 5
    forced = run_sweep(s, tmp_path, workers=1, progress=False, force=True)
    assert sum(r.reused for r in forced.chains) == 0


def test_a_failing_chain_is_reported_and_the_others_finish(tmp_path: Path) -> None:
    base = json.loads(json.dumps(BASE))
    # a drive so strong that overlaps pass 0.5 R within the first step: the guard halts LAMMPS
    s = sweep_from_dict(spec(base=base, grid={"drive.a": [3000.0, 1.0]}))
    res = run_sweep(s, tmp_path, workers=1, progress=False)
    assert len(res.failures) == 1
    f = res.failures[0]
    assert f.point == {"drive.a": 3000.0}
    assert "halt" in (f.failure or "").lower() and f.failed_dir and Path(f.failed_dir).exists()
    assert (Path(f.failed_dir) / "FAILED").exists()
    assert len(res.table) == 3
    info = json.loads((tmp_path / "sweep.json").read_text())
    assert info["failures"][0]["dir"] == f.failed_dir


def test_python_callback_sweeps_run_in_process(tmp_path: Path) -> None:
    """driver = "python_callback" needs its callback in the process that runs the step:
    its sweep gives fix selfprop's numbers (the two follow the same trajectory), one
    rank only, refused for --np 2 before anything runs."""
    tables = {}
    for driver in ("selfprop", "python_callback"):
        base = json.loads(json.dumps(BASE))
        base["drive"]["driver"] = driver
        res = run_sweep(sweep_from_dict(spec(base=base, grid={})), tmp_path / driver, workers=1, progress=False)
        assert not res.failures, res.failures[0].failure if res.failures else ""
        tables[driver] = res.table
    np.testing.assert_allclose(tables["python_callback"]["E"], tables["selfprop"]["E"], rtol=1e-9)
    base = json.loads(json.dumps(BASE))
    base["drive"]["driver"] = "python_callback"
    with pytest.raises(SceneError, match=r"--np = 2: cannot run driver = 'python_callback'"):
        build_chains(sweep_from_dict(spec(base=base, grid={})), tmp_path / "np2", np_ranks=2)
    assert not (tmp_path / "np2" / "chains").exists()


def test_dask_scheduler_runs_the_same_tasks(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    s = sweep_from_dict(spec(grid={"drive.a": [1.0]}))
    local = run_sweep(s, tmp_path / "local", workers=1, progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        remote = run_sweep(s, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
    assert not remote.failures
    cols = ["value", "E", "abs_order", "P_in"]
    # one rank, same seed: the runs are bit-identical wherever they execute
    np.testing.assert_array_equal(local.table[cols].to_numpy(), remote.table[cols].to_numpy())


# ---------------------------------------------------------- analysis of tables
def _chain(gammas: list[float], orders_up: list[float], orders_down: list[float]) -> pd.DataFrame:
    rows = []
    for g, o in zip(gammas, orders_up, strict=True):
        rows.append({"chain": "c", "direction": "up", "gamma": g, "order": o, "order_err": 0.01,
                     "L": 15.0, "C": 0.45, "a": 1.0, "Y": 1e5})
    for g, o in zip(gammas[-2::-1], orders_down, strict=True):
        rows.append({"chain": "c", "direction": "down", "gamma": g, "order": o, "order_err": 0.01,
                     "L": 15.0, "C": 0.45, "a": 1.0, "Y": 1e5})
    return pd.DataFrame(rows)


def test_phase_rule() -> None:
    assert phase_of(0.6, 0.05) == "vortex"
    assert phase_of(0.08, 0.02) == "disordered"
    assert phase_of(-0.6, 0.05) == "vortex"  # either sense of rotation
    assert phase_of(0.26, 0.1) == "vortex"  # undetermined within 2 sigma: the mean decides
    assert phase_of(math.nan, 0.1) == "undetermined"


def test_transition_interpolates_the_threshold_crossing() -> None:
    g = [1.0, 2.0, 3.0, 4.0]
    t = _chain(g, [0.05, 0.05, 0.45, 0.6], [0.5, 0.05, 0.05])
    up = transition(t, "up")
    assert up is not None and up.found
    # 0.25 is halfway between 0.05 and 0.45: gamma_c = 2.5
    assert up.gamma_c == pytest.approx(2.5)
    assert up.bracket == (2.0, 3.0)
    assert 1 / math.sqrt(12) <= up.gamma_c_err < 0.5
    down = transition(t, "down")
    assert down is not None and down.found
    # the down leg goes 4 (0.6), 3 (0.5), 2 (0.05): crossing at 3 - 0.25/0.45
    assert down.gamma_c == pytest.approx(3.0 - (0.5 - 0.25) / 0.45)
    none = transition(_chain(g, [0.05] * 4, [0.05] * 3), "up")
    assert none is not None and not none.found and none.gamma_c == 4.0


def test_state_equation_recovers_c0_exactly() -> None:
    C = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    A, k = 12.0, 1.0 / 0.8
    En = A * (1 / C - k)
    t = pd.DataFrame({"C": C, "En": En, "En_err": 0.01 * En, "a": 1.0, "phase": "disordered"})
    fit = state_equation(add_phases(t.assign(order=0.05, order_err=0.01)))
    assert fit.C0 == pytest.approx(0.8, rel=1e-9)
    assert fit.slope == pytest.approx(A, rel=1e-9)
    assert fit.C0_err < 1e-6


def test_scaling_law_recovers_exponents() -> None:
    trans = []
    for L in (15.0, 20.0, 25.0):
        for C in (0.2, 0.3, 0.45):
            gc = 3.0 * (L / 15) ** -1.5 * (C / 0.3) ** -0.5
            trans.append(Transition(L, C, 1.0, 1e5, "up", gc, 0.05 * gc, (gc - 0.5, gc + 0.5), True))
    law = scaling_law(trans, "up")
    assert law is not None
    assert law.alpha == pytest.approx(-1.5, abs=1e-9)
    assert law.beta == pytest.approx(-0.5, abs=1e-9)
    assert law.n == 9


def test_sweep_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from selfprop.cli import main

    scene = tmp_path / "base.toml"
    scene.write_text(
        '[box]\nL = 6.0\n[disks]\nN = 12\nseed = 3\n[contact]\nY = 2.0e4\ngamma = 1.0\n'
        '[run]\nt_equil = 0.2\nt_measure = 0.3\ndt = "tc/25"\nthermo_every = 50\n'
    )
    sweep = tmp_path / "s.toml"
    sweep.write_text('base = "base.toml"\n[grid]\n"drive.a" = [1.0]\n[continuation]\nvalues = [1.0, 2.0]\n')
    assert main(["sweep", str(sweep), "-o", str(tmp_path / "out"), "--workers", "1"]) == 0
    assert "3 steps" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "base.toml"\n[grid]\n"drive.speed" = [1.0]\n')
    assert main(["sweep", str(bad), "-o", str(tmp_path / "out2")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "drive.speed" in err[0] and "valid [drive] keys" in err[0]


def test_transition_fits_a_logistic_over_the_leg() -> None:
    """A leg sampled from a logistic curve with noise: gamma_c (threshold crossing of the
    fit) comes back within its error, and a leg with an intermittent step (the vortex
    breaking up once) gets a larger error than a clean one."""
    g = list(np.arange(1.0, 11.5, 1.0))
    true = 0.05 + 0.6 / (1 + np.exp(-(np.array(g) - 5.3) / 0.6))
    # threshold crossing of the true curve
    gc_true = 5.3 + 0.6 * math.log((0.25 - 0.05) / (0.65 - 0.25))
    rng = np.random.default_rng(1)
    clean = true + rng.normal(0, 0.01, len(g))
    t = _chain(g, list(clean), list(clean[-2::-1]))
    up = transition(t, "up")
    assert up is not None and up.method == "sigmoid"
    assert abs(up.gamma_c - gc_true) < 3 * up.gamma_c_err
    noisy = clean.copy()
    noisy[7] = 0.06  # gamma = 8: the vortex broke up during that step
    up_noisy = transition(_chain(g, list(noisy), list(clean[-2::-1])), "up")
    assert up_noisy is not None and up_noisy.gamma_c_err > up.gamma_c_err
