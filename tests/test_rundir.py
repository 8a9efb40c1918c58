"""The run directory (selfprop.rundir): what a run may replace, reuse or must refuse; one
identity; provenance; zero-step runs; strict JSON; sweep validation and its lock;
resuming from the final restart. Each case is one the code before RunDir got wrong."""

from __future__ import annotations

import fcntl
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from test_faults import BASE as FAULTS_BASE
from test_sweep import BASE

from selfprop import cli
from selfprop.errors import SceneError
from selfprop.layout import LOCK_NAME
from selfprop.mapping import to_lammps
from selfprop.ownership import MANIFEST
from selfprop.provenance import run_code_hash, run_sources, scene_identity
from selfprop.rundir import RunDir
from selfprop.scene import load_scene, scene_from_dict
from selfprop.workflows.chain import build_chains
from selfprop.workflows.spec import sweep_from_dict
from selfprop.workflows.sweep import run_sweep


def write_scene(path: Path, gamma: float = 1.0, t_measure: float = 0.3, extra: str = "") -> Path:
    """test_faults' 12 soft disks, with another gamma or t_measure."""
    path.write_text(FAULTS_BASE.replace('name = "base"', 'name = "small"').replace("gamma = 1.0", f"gamma = {gamma!r}")
                    .replace("t_measure = 0.3", f"t_measure = {t_measure!r}") + extra)
    return path


def files(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir()) if p.is_file()}


def one_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err.strip()


# ------------------------------------------------------------- refuse, replace, reuse
def test_a_finished_run_of_another_scene_is_refused_unless_force(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    a, b, out = write_scene(tmp_path / "a.toml"), write_scene(tmp_path / "b.toml", gamma=2.0), tmp_path / "run"
    assert cli.main(["run", str(a), "-o", str(out)]) == 0
    before = files(out)
    capsys.readouterr()
    assert cli.main(["run", str(b), "-o", str(out)]) == 2
    err = one_error(capsys)
    assert err.startswith(f"selfprop: error: -o = '{out}': holds a run of another scene") and "--force" in err
    assert files(out) == before
    assert cli.main(["run", str(b), "-o", str(out), "--force"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["gamma"] == 2.0 and summary["identity"] == scene_identity(load_scene(b))


def test_the_same_identity_is_reused_and_said(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, out = write_scene(tmp_path / "a.toml"), tmp_path / "run"
    assert cli.main(["run", str(a), "-o", str(out)]) == 0
    before = files(out)
    capsys.readouterr()
    # the name is a label: a renamed copy of the scene is the same run
    renamed = tmp_path / "renamed.toml"
    renamed.write_text(a.read_text().replace('name = "small"', 'name = "other label"'))
    assert cli.main(["run", str(renamed), "-o", str(out)]) == 0
    assert "reused, nothing was run" in capsys.readouterr().out
    assert files(out) == before


def test_a_folder_of_the_users_own_lammps_files_is_refused(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    for name in ("in.lmp", "log.lammps", "dump.lammpstrj"):
        (out / name).write_text(f"the user's own {name}\n")
    before = files(out)
    a = write_scene(tmp_path / "a.toml")
    # a run would write over the user's in.lmp and log.lammps: refused, --force or not
    for force in ([], ["--force"]):
        assert cli.main(["run", str(a), "-o", str(out), *force]) == 2
        err = one_error(capsys)
        assert err.startswith(f"selfprop: error: -o = '{out}': holds in.lmp, log.lammps, which selfprop did not "
                              "write and this run would write over; move it away"), err
        assert files(out) == before  # not even a lock file
    assert cli.main(["deck", str(a), "-o", str(out)]) == 2
    assert "holds in.lmp, which selfprop did not write" in one_error(capsys)
    assert files(out) == before
    # once the user moved those, what stays is kept: refused without --force, kept byte for byte with it
    for name in ("in.lmp", "log.lammps"):
        (out / name).unlink()
    (out / "notes.txt").write_text("mine\n")
    mine = files(out)
    assert cli.main(["run", str(a), "-o", str(out)]) == 2
    assert "holds files selfprop did not write (dump.lammpstrj, notes.txt)" in one_error(capsys)
    assert cli.main(["run", str(a), "-o", str(out), "--force"]) == 0
    assert (out / "summary.json").exists()
    assert {n: files(out)[n] for n in mine} == mine  # the scene writes no dump: the user's is untouched
    # and a rerun with --force replaces only the run's own files
    assert cli.main(["run", str(a), "-o", str(out), "--force"]) == 0
    assert {n: files(out)[n] for n in mine} == mine


def test_a_deck_into_a_finished_run_leaves_nothing_of_the_old_run(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    a, b, out = write_scene(tmp_path / "a.toml"), write_scene(tmp_path / "b.toml", gamma=2.0), tmp_path / "run"
    assert cli.main(["run", str(a), "-o", str(out)]) == 0
    before = files(out)
    assert cli.main(["deck", str(b), "-o", str(out)]) == 2
    assert files(out) == before
    assert cli.main(["deck", str(b), "-o", str(out), "--force"]) == 0
    assert sorted(files(out)) == [MANIFEST, LOCK_NAME, "data.lmp", "in.lmp", "scene.json"]
    assert json.loads((out / "scene.json").read_text())["scene"]["contact"]["gamma"] == 2.0
    # and the deck's own directory takes the run of its scene
    capsys.readouterr()
    assert cli.main(["run", str(b), "-o", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["gamma"] == 2.0


def test_refusals_create_no_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = write_scene(tmp_path / "a.toml")
    cb = write_scene(tmp_path / "cb.toml", extra="")
    cb.write_text(cb.read_text().replace("a = 1.0", 'a = 1.0\ndriver = "python_callback"'))
    bad = write_scene(tmp_path / "bad.toml", gamma=-1.0)
    cases = [
        ["run", str(a), "-o", str(tmp_path / "o1"), "--templates", str(tmp_path / "none")],
        ["run", str(cb), "-o", str(tmp_path / "o2"), "--np", "2"],
        ["run", str(bad), "-o", str(tmp_path / "o3")],
        ["deck", str(a), "-o", str(tmp_path / "o4"), "--templates", str(tmp_path / "none")],
        ["run", str(write_scene(tmp_path / "zero.toml", t_measure=1e-9)), "-o", str(tmp_path / "o5")],
    ]
    for argv in cases:
        assert cli.main(argv) == 2, argv
        one_error(capsys)
        assert not Path(argv[3]).exists(), argv


# ------------------------------------------------------------------ identity
def test_identity_covers_template_contents_and_every_source(tmp_path: Path) -> None:
    s = load_scene(write_scene(tmp_path / "a.toml"))
    tpl = tmp_path / "tpl"
    tpl.mkdir()
    (tpl / "deck.lmp.j2").write_text('{% extends "selfprop/deck.lmp.j2" %}\n')
    first = scene_identity(s, [tpl])
    (tpl / "deck.lmp.j2").write_text('{% extends "selfprop/deck.lmp.j2" %}\n{% block neighbors %}\n'
                                     "neighbor 0.5 bin\n{% endblock %}\n")
    assert scene_identity(s, [tpl]) != first  # same folder, other contents
    assert scene_identity(s) != first and scene_identity(s) == scene_identity(s.with_updates({}))
    names = {n for n, _ in run_sources()}
    # the code that decides the run's files: the deck, its mapping and initial state, the
    # engine that runs LAMMPS and reads its log, the templates and the plugin's sources
    for needed in ("selfprop.deck", "selfprop.engine", "selfprop.mapping", "selfprop.scene", "selfprop.initial",
                   "selfprop.templates/deck.lmp.j2", "selfprop.fix_selfprop/fix_selfprop.cpp"):
        assert needed in names, needed
    # and nothing of what is derived from them: analysis, workflows, the command line
    assert not [n for n in names if n.startswith(("selfprop.analysis", "selfprop.workflows", "selfprop.cli",
                                                  "selfprop.api"))], names
    assert len(run_code_hash()) == 16


def test_scene_error_carries_its_parts() -> None:
    exc = SceneError("run.dt", 0.5, "is too large", "lower it")
    assert (exc.key, exc.value, exc.problem, exc.fix) == ("run.dt", 0.5, "is too large", "lower it")
    assert str(exc) == "run.dt = 0.5: is too large; lower it"


# ---------------------------------------------------- zero steps and strict JSON
def test_zero_step_runs_and_empty_windows_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    s = load_scene(write_scene(tmp_path / "a.toml"))
    dt = to_lammps(s).dt
    zero = tmp_path / "zero.toml"
    zero.write_text(write_scene(zero, t_measure=0.3 * dt).read_text().replace("t_equil = 0.2", "t_equil = 0.0"))
    for path, says in ((zero, "the measuring window would be empty and the run of zero steps"),
                       (write_scene(tmp_path / "z.toml", t_measure=0.3 * dt), "the measuring window would be empty;")):
        for argv in (["run", str(path), "-o", str(tmp_path / "z")],
                     ["sweep", str(_sweep_of(path)), "-o", str(tmp_path / "z")]):
            assert cli.main(argv) == 2
            line = one_error(capsys)
            assert line.startswith(f"selfprop: error: run.t_measure = {0.3 * dt!r}: is shorter than half a time step")
            assert says in line, line
            assert not (tmp_path / "z").exists()


def _sweep_of(scene: Path) -> Path:
    p = scene.with_suffix(".sweep.toml")
    p.write_text(f'base = "{scene.name}"\n[continuation]\nkey = "contact.gamma"\nvalues = [1.0, 2.0]\n')
    return p


def _strict(text: str) -> Any:
    def refuse(name: str) -> None:
        raise ValueError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_summary_is_strict_json_with_reasons_for_nulls(tmp_path: Path) -> None:
    from selfprop.analysis.summary import summarize

    s = load_scene(write_scene(tmp_path / "a.toml"))
    # a measuring window of one thermo row: a mean, but no error bar and no balance
    df = pd.DataFrame({"step": [0, 50, 100], "time": [0.0, 0.1, 0.25], "E": [1.0, 2.0, 3.0],
                       "KE": [1.0, 2.0, 3.0], "E_el": 0.0, "M": 0.1, "order": 0.2, "P_in": 1.0, "P_diss": 1.0,
                       "P_in_avg": 1.0, "P_diss_avg": 1.0, "n_contacts": 0.0, "max_overlap": 0.0})
    summary = summarize(df, s)
    text = json.dumps(summary, allow_nan=False)
    data = _strict(text)
    assert data["n_samples"] == 1 and data["E"] == 3.0
    nulls = {k for k, v in data.items() if v is None}
    assert {"E_err", "balance_residual", "order_err"} <= nulls and nulls == set(data["null_reasons"])
    assert data["null_reasons"]["E_err"] == "the measuring window holds 1 thermo row, too few for it"


def test_summary_of_a_periodic_box_has_no_phase(tmp_path: Path) -> None:
    """`selfprop run` applies analysis/steady.py's rule of where the phase rule applies, as
    `selfprop analyze` does: a steady window of a walled box gets a phase, a periodic box none."""
    from selfprop.analysis.summary import summarize

    s = load_scene(write_scene(tmp_path / "a.toml"))
    # a steady window whose order is far above the threshold
    rng = np.random.default_rng(1)
    n = 400
    df = pd.DataFrame({"step": np.arange(n) * 10, "time": np.arange(n) * 0.01, "E": 5.0 + rng.normal(0, 0.1, n),
                       "KE": 5.0, "E_el": 0.0, "M": 1.0, "order": 0.7 + rng.normal(0, 0.01, n), "P_in": 1.0,
                       "P_diss": 1.0, "P_in_avg": 1.0, "P_diss_avg": 1.0, "n_contacts": 0.0, "max_overlap": 0.0})
    walled = summarize(df, s.with_updates({"run.t_equil": 0.0}))
    assert walled["steady"] and walled["phase"] == "vortex" and "phase_note" not in walled
    periodic = summarize(df, s.with_updates({"run.t_equil": 0.0, "box.walls": "periodic"}))
    assert periodic["phase"] == "not applicable"
    assert periodic["phase_note"] == "the box is not closed by walls (boundary pp pp: periodic)"


def test_summary_has_the_phase_and_the_documented_balance(tmp_path: Path) -> None:
    from selfprop.analysis.balance import energy_balance
    from selfprop.analysis.summary import steady_state
    from selfprop.workflows.runs import run_scene

    s = load_scene(write_scene(tmp_path / "a.toml"))
    summary = run_scene(s, tmp_path / "r")
    df = pd.read_parquet(tmp_path / "r" / "thermo.parquet")
    assert summary["balance_residual"] == energy_balance(steady_state(df, s.run.t_equil)).residual
    assert summary["phase"] in ("vortex", "disordered", "undetermined")


# -------------------------------------------------------------------- sweeps
def sweep(grid: dict[str, list[Any]], key: str = "contact.gamma", values: list[float] | None = None) -> Any:
    return sweep_from_dict({"name": "t", "base": json.loads(json.dumps(BASE)), "grid": grid,
                            "continuation": {"key": key, "values": values or [1.0, 2.0]}})


def test_the_grid_may_not_name_the_continuation_key(tmp_path: Path) -> None:
    with pytest.raises(SceneError) as info:
        build_chains(sweep({"contact.gamma": [5.0, 9.0]}), tmp_path)
    assert info.value.key == "grid.contact.gamma" and "continuation key too" in info.value.problem


@pytest.mark.parametrize(("key", "values", "section"), [
    ("box.L", [6.0, 7.0], "box"), ("disks.C", [0.3, 0.35], "disks"), ("disks.m", [1.0, 2.0], "disks"),
])
def test_a_continuation_may_not_change_the_disks_or_the_box(tmp_path: Path, key: str, values: list[float],
                                                            section: str) -> None:
    spec = sweep({}, key, values)
    if key == "disks.C":
        del spec.base["disks"]["N"]
    with pytest.raises(SceneError) as info:
        build_chains(spec, tmp_path)
    assert info.value.key == "continuation.key" and f"changes [{section}]" in info.value.problem
    if key == "disks.C":
        assert "and N along a chain" in info.value.problem


def test_duplicate_grid_points_and_values_are_merged(tmp_path: Path) -> None:
    chains = build_chains(sweep({"drive.a": [1.0, 1, 2.0, 1.0]}, values=[1.0, 2.0, 2.0, 1]), tmp_path)
    assert len(chains) == 2
    assert [(st.direction, st.value) for st in chains[0].steps] == [("up", 1.0), ("up", 2.0), ("down", 1.0)]


def test_a_second_sweep_into_a_busy_directory_is_refused_at_once(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    write_scene(tmp_path / "base.toml")
    (tmp_path / "sw.toml").write_text('base = "base.toml"\n[continuation]\nkey = "contact.gamma"\n'
                                      "values = [1.0, 2.0]\n")
    root = tmp_path / "out"
    root.mkdir()
    fd = os.open(root / LOCK_NAME, os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running sweep holds it
        assert cli.main(["sweep", str(tmp_path / "sw.toml"), "-o", str(root), "--workers", "1"]) == 2
    finally:
        os.close(fd)
    assert "is in use by another selfprop sweep" in one_error(capsys)
    assert sorted(p.name for p in root.iterdir()) == [LOCK_NAME]  # no spurious failures recorded
    res = run_sweep(sweep_from_dict({"name": "t", "base": BASE, "continuation": {"values": [1.0, 2.0]}}), root,
                    workers=1, progress=False)
    assert not res.failures and len(res.table) == 3


# ---------------------------------------------------------------- resuming
def _restart_scene(tmp_path: Path) -> Path:
    """Restart files every 500 steps, and the run a whole number of them long."""
    s = load_scene(write_scene(tmp_path / "probe.toml"))
    dt = to_lammps(s).dt
    return write_scene(tmp_path / "r.toml", t_measure=round(2000 - to_lammps(s).n_equil) * dt,
                       extra="[output]\nrestart_every = 500\n")


def test_resume_from_the_final_restart_is_bit_identical(tmp_path: Path) -> None:
    path = _restart_scene(tmp_path)
    p = to_lammps(load_scene(path))
    assert (p.n_equil + p.n_measure) % 500 == 0
    out = tmp_path / "run"
    assert cli.main(["run", str(path), "-o", str(out)]) == 0
    full = {n: (out / n).read_bytes() for n in ("thermo.csv", "summary.json")}
    # killed after its last restart file was written and before that step's thermo row
    # (LAMMPS writes the restart first), so before the tables, the record and the summary too
    for n in ("thermo.csv", "thermo.parquet", "run.json", "summary.json"):
        (out / n).unlink()
    lines = (out / "log.lammps").read_text().splitlines(keepends=True)
    cut = max(i for i, ln in enumerate(lines) if ln.split()[:1] == [str(p.n_equil + p.n_measure)])
    (out / "log.lammps").write_text("".join(lines[:cut]))
    assert cli.main(["run", "--resume", str(out)]) == 0
    assert (out / "thermo.csv").read_bytes() == full["thermo.csv"]
    a, b = (json.loads(t) for t in (full["summary.json"], (out / "summary.json").read_bytes()))
    last = pd.read_csv(out / "thermo.csv").iloc[-1]
    assert last["P_in_avg"] > 0 and last["P_diss_avg"] > 0
    for key in ("E", "E_err", "P_in", "P_diss", "balance_residual"):
        assert a[key] == b[key], key


def test_a_killed_resumable_run_is_not_restarted_from_scratch(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    path = _restart_scene(tmp_path)
    out = tmp_path / "run"
    assert cli.main(["run", str(path), "-o", str(out)]) == 0
    for n in ("run.json", "summary.json"):
        (out / n).unlink()  # as killed
    before = files(out)
    capsys.readouterr()
    assert cli.main(["run", str(path), "-o", str(out)]) == 2
    assert one_error(capsys).endswith(f"continue it with selfprop run --resume {out}, or give --force to start "
                                      "it again")
    assert files(out) == before


def test_a_corrupt_restart_says_how_far_the_run_got(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _restart_scene(tmp_path)
    out = tmp_path / "run"
    assert cli.main(["run", str(path), "-o", str(out)]) == 0
    last = int(pd.read_csv(out / "thermo.csv")["step"].iloc[-1])
    for n in ("run.json", "summary.json", "thermo.csv", "thermo.parquet"):
        (out / n).unlink()
    for n in ("restart.a", "restart.b"):
        (out / n).write_bytes(b"garbage")
    capsys.readouterr()
    assert cli.main(["run", "--resume", str(out)]) == 2
    err = one_error(capsys)
    assert f"the run reached step {last}; restart files are written every 500 steps" in err, err


def test_rundir_check_is_side_effect_free(tmp_path: Path) -> None:
    s = scene_from_dict({**BASE, "name": "x"})
    rd = RunDir(tmp_path / "new", scene_identity(s))
    assert rd.check() is None and not rd.path.exists()


def test_run_and_analyze_report_the_same_averages_under_the_same_names(tmp_path: Path) -> None:
    a, out = write_scene(tmp_path / "a.toml"), tmp_path / "run"
    assert cli.main(["run", str(a), "-o", str(out)]) == 0
    assert cli.main(["analyze", str(out), "-o", str(tmp_path / "an"), "--no-figures"]) == 0
    run = json.loads((out / "summary.json").read_text())
    row = pd.read_csv(tmp_path / "an" / "summary.csv").iloc[0]
    for key in ("E", "E_err", "E_tau", "KE", "abs_M", "abs_M_err", "order", "order_err", "P_in", "P_diss",
                "balance_residual", "phase", "n_samples", "t_start"):
        assert row[key] == pytest.approx(run[key], rel=1e-12) if key != "phase" else row[key] == run[key], key


def test_a_changed_run_code_makes_cached_sweep_steps_stale(tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """run_code_hash covers the deck and the engine: a change there is another chain."""
    import selfprop.provenance

    spec = sweep({})
    before = build_chains(spec, tmp_path)[0]
    monkeypatch.setattr(selfprop.provenance, "run_code_hash", lambda: "deck.py edited")
    after = build_chains(spec, tmp_path)[0]
    assert before.identity != after.identity and before.directory != after.directory
    assert before.steps[1].identity != after.steps[1].identity
