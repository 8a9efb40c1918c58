"""Hostile and absurd input: no string a scene or sweep holds reaches a deck as a command,
and every absurd number stops with one `selfprop: error:` line (exit 2) that names its key,
before anything is allocated."""

from __future__ import annotations

import dataclasses
import math
import re
import sys
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from selfprop import cli
from selfprop.deck import render_deck, write_deck
from selfprop.engine import run_inprocess
from selfprop.errors import RunError, SceneError
from selfprop.guards import drive_fix, tripped
from selfprop.initial import _Grid, grid_cells, make_state, rsa_positions
from selfprop.scene import BYTES_PER_BIN, TRIANGULAR_MAX_C, load_scene, scene_from_dict
from selfprop.workflows.chain import build_chains
from selfprop.workflows.spec import MAX_CHAIN_STEPS, load_sweep, sweep_from_dict

SMALL = {"box": {"L": 6.0}, "disks": {"N": 8, "seed": 3}, "contact": {"Y": 2.0e4},
         "run": {"t_equil": 0.0, "t_measure": 0.01, "thermo_every": 10, "sample_every": 5}}

#: strings a hostile user would put in a name: a new command line, a continued line,
#: a variable, a comment, quotes, a Jinja expression, control and non-ASCII characters
HOSTILE = [
    "x\nshell touch INJECTED #",
    "x\r\nshell touch INJECTED",
    "x &",
    "x ${dt}",
    "x # y",
    "x' shell touch INJECTED '",
    'x"y',
    "{{ 7 * 7 }}",
    "x\x00y",
    "x\x1b[2J",
    "x\u2028shell touch INJECTED",
    "",
    "x" * 1001,
]

#: one line `KEY = VALUE: problem; fix`, as the CLI prints it
ONE_LINE = re.compile(r"^selfprop: error: [\w.\-\[\] ]+ = .+: .+; .+$")


def small(**sections: dict[str, Any]) -> dict[str, Any]:
    d: dict[str, Any] = {k: dict(v) for k, v in SMALL.items()}
    d["name"] = "small"
    for k, v in sections.items():
        if k == "name":
            d["name"] = v
        else:
            d.setdefault(k, {}).update(v)
    return d


def commands(deck: str) -> list[list[str]]:
    """The commands LAMMPS reads from a deck: lines joined at a trailing '&', '#' outside
    quotes ends the line, words split on whitespace (LAMMPS's Input::parse)."""
    out: list[list[str]] = []
    text = re.sub(r"&[ \t]*\n", " ", deck)
    for line in text.splitlines():
        quote = None
        cut = len(line)
        for i, c in enumerate(line):
            if quote is None and c == "#":
                cut = i
                break
            if c in "\"'":
                quote = None if quote == c else (c if quote is None else quote)
        words = line[:cut].split()
        if words:
            out.append(words)
    return out


# ------------------------------------------------------------------ injection
@pytest.mark.parametrize("name", HOSTILE, ids=range(len(HOSTILE)))
def test_a_hostile_scene_name_is_refused_naming_the_key(name: str) -> None:
    with pytest.raises(SceneError) as exc:
        scene_from_dict(small(name=name))
    assert exc.value.key == "name"
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("name", HOSTILE, ids=range(len(HOSTILE)))
def test_a_hostile_sweep_name_is_refused_before_any_step_is_named(name: str) -> None:
    with pytest.raises(SceneError) as exc:
        sweep_from_dict({"name": name, "base": small(), "continuation": {"values": [1.0, 2.0]}})
    assert exc.value.key == "name"


def test_a_hostile_grid_string_is_refused_as_the_grid_key() -> None:
    with pytest.raises(SceneError) as exc:
        sweep_from_dict({"name": "t", "base": small(), "grid": {"box.walls": ["periodic\nshell touch INJECTED"]}})
    assert exc.value.key == "grid.box.walls"


@pytest.mark.parametrize("name", HOSTILE, ids=range(len(HOSTILE)))
def test_a_name_forced_past_validation_adds_no_command_to_the_deck(name: str) -> None:
    benign = scene_from_dict(small())
    # what a user template or a future caller might hand the renderer, past validation
    hostile = dataclasses.replace(scene_from_dict(small()), name=name)
    assert commands(render_deck(hostile)) == commands(render_deck(benign))


def test_lammps_runs_no_command_from_a_forced_hostile_name(tmp_path: Path) -> None:
    scene = dataclasses.replace(scene_from_dict(small()), name="x\nshell touch INJECTED #")
    deck = write_deck(scene, tmp_path)
    data = (tmp_path / "data.lmp").read_text().splitlines()
    assert data[1] == "" and "shell" in data[0]  # the title stays on its line
    (tmp_path / "in0.lmp").write_text(render_deck(scene, deck.params, n_steps=0))
    run_inprocess(tmp_path, "in0.lmp")
    assert not (tmp_path / "INJECTED").exists()


def test_a_file_name_becomes_a_plain_default_name(tmp_path: Path) -> None:
    p = tmp_path / "gas #2 $x&.toml"
    p.write_text('[box]\nL = 6.0\n[disks]\nN = 8\n')
    assert load_scene(p).name == "gas _2 _x_"


@pytest.mark.parametrize("option", ["-o", "--templates"])
def test_control_characters_in_paths_are_refused(tmp_path: Path, option: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    scene = tmp_path / "s.toml"
    scene.write_text('[box]\nL = 6.0\n[disks]\nN = 8\n')
    bad = str(tmp_path / "out\nshell touch INJECTED")
    args = ["deck", str(scene), "-o", bad] if option == "-o" else \
        ["deck", str(scene), "-o", str(tmp_path / "o"), "--templates", bad]
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"selfprop: error: {option} = ") and "control character" in err
    assert "\n" not in err


def test_the_reproduce_command_of_scene_json_is_shell_quoted(tmp_path: Path) -> None:
    import json
    import shlex

    d = tmp_path / "a b;touch INJECTED"
    write_deck(scene_from_dict(small()), d)
    cmd = json.loads((d / "scene.json").read_text())["reproduce"]
    # typed in the run directory, it writes a sibling named after it: one shell word
    assert shlex.split(cmd) == ["selfprop", "run", "scene.json", "-o", f"../{d.name}-reproduced"]


# ------------------------------------------------------------- absurd numbers
def write_scene(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(body)
    return p


ABSURD = [
    ("[box]\nL = 1e308\n[disks]\nC = 0.3\n", "box.L"),
    ("[box]\nL = 1e154\n[disks]\nC = 0.3\n", "box.L"),
    ("[box]\nL = 10.0\n[disks]\nC = 0.3\n[contact]\nY = 1e308\n", "contact.Y"),
    ("[box]\nL = 10.0\n[disks]\nC = 0.3\n[contact]\nY = 1e13\n", "contact.Y"),
    ('[box]\nL = 10.0\n[disks]\nC = 0.3\n[run]\ndt = "tc/1e308"\n', "run.dt"),
    ("[box]\nL = 10.0\n[disks]\nC = 0.3\n[run]\ndt = 5e-324\n", "run.dt"),
    ("[box]\nL = 10.0\n[disks]\nC = 0.3\n[run]\ndt = 1e-300\n", "run.dt"),
    ("[box]\nL = 10.0\n[disks]\nC = 0.3\n[run]\ndt = 1e-9\n", "run.dt"),
    ('[box]\nL = 10.0\n[disks]\nC = 0.3\n[run]\ndt = "tc/ 2 0"\n', "run.dt"),
    ("[box]\nL = 10.0\n[disks]\nC = 0.3\n[run]\nt_measure = 1e9\n", "run.t_measure"),
    ("[box]\nL = 10.0\n[disks]\nC = 0.3\n[run]\nt_equil = 0.0\nt_measure = 1e-9\n", "run.t_measure"),
    ("[box]\nL = 10.0\n[disks]\nC = 0.3\n[run]\nthermo_every = 10000000000\n", "run.thermo_every"),
    ("[box]\nL = 10.0\n[disks]\nC = 0.3\n[output]\nrestart_every = 100\n[run]\nt_measure = 1e4\n",
     "output.restart_every"),
    ("[box]\nL = 40000\n[disks]\nC = 1e-9\n", "box.L"),
    ('[box]\nL = 1e6\n[disks]\nN = 10\ninit = "triangular"\n', "box.L"),  # hung in triangular_capacity
    ("[box]\nL = 51166\n[disks]\nN = 1000000000\n", "disks.N"),
    ("[box]\nL = 51166\n[disks]\nN = 1e9\n", "disks.N"),
    ("[box]\nL = 10.0\n[disks]\nN = 10000000000\n", "disks.N"),
    ("[box]\nL = 1e-98\n[disks]\nN = 1\nR = 1e-100\nm = 1e100\n", "disks.R"),
    ("[box]\nL = 10.0\n[disks]\nC = 0.3\nseed = 1e3\n", "disks.seed"),
]


@pytest.mark.parametrize("command", ["deck", "run"])
@pytest.mark.parametrize(("body", "key"), ABSURD, ids=[f"{k}-{i}" for i, (_, k) in enumerate(ABSURD)])
def test_absurd_numbers_stop_with_one_line_naming_their_key(tmp_path: Path, body: str, key: str, command: str,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """`run` checks the free space of -o too: the scene's own key must be named first."""
    tracemalloc.start()
    try:
        rc = cli.main([command, str(write_scene(tmp_path, body)), "-o", str(tmp_path / "out")])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert ONE_LINE.match(err) and err.startswith(f"selfprop: error: {key} = "), err
    assert peak < 50e6  # refused before anything big was allocated


def test_memory_is_refused_with_the_number_and_the_fix(monkeypatch: pytest.MonkeyPatch) -> None:
    import selfprop.scene as scene_module

    monkeypatch.setattr(scene_module, "available_memory", lambda: 2**30)
    with pytest.raises(SceneError) as exc:
        scene_from_dict(small(box={"L": 2000.0}, disks={"N": 1_000_000, "init": "rsa"}))
    assert exc.value.key == "disks.N"
    assert re.search(r"needs about 1\.\d+ GiB of memory \(1000000 disks\), more than the 1 GiB available",
                     str(exc.value))
    assert "lower N" in str(exc.value)
    # an empty box: LAMMPS's neighbour bins are the cost, and the box is named
    with pytest.raises(SceneError) as exc:
        scene_from_dict(small(box={"L": 20000.0}, disks={"N": 30}))
    assert exc.value.key == "box.L" and "neighbour bins" in str(exc.value)
    assert BYTES_PER_BIN * (20000 / 0.65) ** 2 > 2**30


def test_rsa_grid_is_sized_by_n_not_by_the_box() -> None:
    """L = 2e4 with 30 disks asked for 11.9 GiB of cells; now a few kB, and RSA places them."""
    grid = _Grid(2e4, 2e4, 0.5, False, 30)
    assert grid.nx * grid.ny <= grid_cells(30)
    assert grid.cells.nbytes < 10_000
    tracemalloc.start()
    try:
        scene = scene_from_dict(small(box={"L": 2e4}, disks={"N": 30, "init": "rsa"}))
        pos = make_state(scene).positions
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10e6
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + np.eye(30) * 10
    assert d.min() >= 1.0 and pos.min() >= 0.5 and pos.max() <= 2e4 - 0.5


@pytest.mark.parametrize(("n", "lx", "ly"), [(40, 60.0, 60.0), (25, 400.0, 3.0), (60, 12.0, 12.0)])
def test_a_coarse_rsa_grid_accepts_exactly_the_same_disks(n: int, lx: float, ly: float) -> None:
    """Cells coarser than 2R only change the search: the same candidates are accepted."""
    fine = rsa_positions(n, lx, ly, 0.5, np.random.default_rng(4))
    coarse_grid = _Grid(lx, ly, 0.5, False, 1)  # as few cells as one disk would get
    assert coarse_grid.nx * coarse_grid.ny < (lx // 1) * (ly // 1)
    import selfprop.initial as initial

    orig = initial._Grid
    try:
        initial._Grid = lambda lx, ly, R, periodic, n: orig(lx, ly, R, periodic, 1)  # type: ignore[misc]
        coarse = rsa_positions(n, lx, ly, 0.5, np.random.default_rng(4))
    finally:
        initial._Grid = orig  # type: ignore[misc]
    np.testing.assert_array_equal(fine, coarse)


# ------------------------------------------------------------------ sweep files
def cont(**kw: Any) -> dict[str, Any]:
    return {"name": "t", "base": small(), "continuation": kw}


@pytest.mark.parametrize(("continuation", "key"), [
    ({"start": "abc", "stop": 2, "step": 1}, "continuation.start"),
    ({"start": [1], "stop": 2, "step": 1}, "continuation.start"),
    ({"start": "1", "stop": 2, "step": 1}, "continuation.start"),
    ({"start": 1, "stop": 2, "step": math.nan}, "continuation.step"),
    ({"start": 1, "stop": math.inf, "step": 1}, "continuation.stop"),
    ({"start": 1, "stop": 1e9, "step": 1e-3}, "continuation.step"),
    ({"values": [True, False]}, "continuation.values"),
    ({"values": ["1", "2"]}, "continuation.values"),
    ({"values": [1.0, math.nan]}, "continuation.values"),
    ({"values": list(range(MAX_CHAIN_STEPS + 1))}, "continuation.values"),
    ({"key": "box.walls", "values": [1]}, "continuation.key"),
    ({"key": 3, "values": [1]}, "continuation.key"),
    ({"key": "run.thermo_every", "values": [100.5]}, "continuation.values"),
])
def test_continuations_go_through_the_scene_type_checks(continuation: dict[str, Any], key: str) -> None:
    with pytest.raises(SceneError) as exc:
        sweep_from_dict(cont(**continuation))
    assert exc.value.key == key


def test_huge_step_counts_are_refused_up_front() -> None:
    """start = 1, stop = 1e9, step = 1e-3 ran 46 s, then MemoryError."""
    tracemalloc.start()
    try:
        with pytest.raises(SceneError, match=r"gives 1e\+12 steps"):
            sweep_from_dict(cont(start=1, stop=1e9, step=1e-3))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1e6


def test_grid_values_go_through_the_scene_type_checks() -> None:
    with pytest.raises(SceneError) as exc:
        sweep_from_dict({"name": "t", "base": small(), "grid": {"drive.a": [1.0, True]}})
    assert exc.value.key == "grid.drive.a" and "must be a number" in str(exc.value)
    with pytest.raises(SceneError) as exc:
        sweep_from_dict({"name": "t", "base": small(), "grid": {"disks.seed": [1, 2.5]}})
    assert exc.value.key == "grid.disks.seed" and "must be an integer" in str(exc.value)


def test_too_many_runs_are_refused_up_front() -> None:
    grid = {"drive.a": [float(i) for i in range(1, 400)], "disks.seed": list(range(1, 400))}
    with pytest.raises(SceneError) as exc:
        sweep_from_dict({"name": "t", "base": small(), "grid": grid, "continuation": {"values": [1.0]}})
    assert exc.value.key == "grid"


def test_a_lenient_base_dt_is_refused_in_a_sweep() -> None:
    with pytest.raises(SceneError) as exc:
        sweep_from_dict({"name": "t", "base": small(run={"dt": "tc/ 2 0"})})
    assert exc.value.key == "run.dt"


@pytest.mark.parametrize("continuation", [
    {"key": "run.thermo_every", "values": [100, 200]},
    {"key": "run.thermo_every", "start": 100, "stop": 200, "step": 100},
])
def test_integer_continuation_keys_take_integers(tmp_path: Path, continuation: dict[str, Any]) -> None:
    """Integers stay integers: no 'run.thermo_every = 100.0: must be an integer'."""
    # a window of at least one thermo interval at thermo_every = 200
    spec = sweep_from_dict({"name": "t", "base": small(run={"t_measure": 0.2}),
                            "continuation": {"direction": "up", **continuation}})
    assert spec.values == [100, 200] and all(isinstance(v, int) for v in spec.values)
    chains = build_chains(spec, tmp_path)
    assert [s.scene.run.thermo_every for s in chains[0].steps] == [100, 200]
    assert [s.dirname for s in chains[0].steps] == ["000-up-100", "001-up-200"]


def test_float_continuations_keep_their_identity() -> None:
    """Integer values of a float key are floats as before: chain names do not change."""
    spec = sweep_from_dict(cont(values=[1, 3]))
    assert spec.values == [1.0, 3.0] and all(isinstance(v, float) for v in spec.values)


@pytest.mark.parametrize(("text", "key"), [
    ('[base]\n[base.box]\nL = 6.0\n[base.disks]\nN = 8\n[continuation]\nstart = "abc"\nstop = 2\nstep = 1\n',
     "continuation.start"),
    ('name = "x\\nshell touch INJECTED"\n[base]\n[base.box]\nL = 6.0\n[base.disks]\nN = 8\n', "name"),
])
def test_a_bad_sweep_file_stops_with_one_line(tmp_path: Path, text: str, key: str,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "sw.toml"
    p.write_text(text)
    assert cli.main(["sweep", str(p), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert ONE_LINE.match(err) and err.startswith(f"selfprop: error: {key} = "), err


def test_a_sweep_file_name_becomes_a_plain_default_name(tmp_path: Path) -> None:
    p = tmp_path / "h&y$.toml"
    p.write_text('[base]\n[base.box]\nL = 6.0\n[base.disks]\nN = 8\n')
    assert load_sweep(p).name == "h_y_"


def test_scheduler_without_dask_names_the_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "sw.toml"
    p.write_text('[base]\n[base.box]\nL = 6.0\n[base.disks]\nN = 8\n')
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    assert cli.main(["sweep", str(p), "-o", str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("selfprop: error: --scheduler = 'tcp://127.0.0.1:1': needs dask.distributed")
    assert 'pip install "selfprop[cluster]"' in err and "\n" not in err
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ the drive
def test_a_strong_drive_is_named_as_the_cause() -> None:
    scene = scene_from_dict(small(drive={"a": 1e6})).to_dict()
    fix = drive_fix(scene)
    # a/Y = 1e6/2e4 = 50 per unit mass, 100 R with R = 0.5
    assert fix is not None and "a/Y = 100 R" in fix
    assert "lower drive.a to at most 500" in fix and "raise contact.Y to at least 4e+07" in fix
    # the study's strongest drive, a = 5 at Y = 1e5, is no cause
    assert drive_fix(scene_from_dict(small(drive={"a": 5.0}, contact={"Y": 1e5})).to_dict()) is None


def test_a_guard_tripped_by_a_strong_drive_names_the_drive(tmp_path: Path) -> None:
    scene = scene_from_dict(small(drive={"a": 1e6}, run={"t_measure": 0.5}))
    write_deck(scene, tmp_path)
    with pytest.raises(RunError) as exc:
        run_inprocess(tmp_path)
    g = tripped(exc.value, tmp_path)
    assert g is not None
    assert "the drive is the cause" in str(g) and "lower drive.a" in str(g)


# ------------------------------------------- what the property test found (kept)
@pytest.mark.parametrize(("sections", "key"), [
    ({"box": {"L": 1e12}, "disks": {"N": 12}}, "box.L"),  # ValueError: Maximum allowed dimension exceeded
    ({"box": {"L": 1e6}, "disks": {"C": 0.1}}, "disks.C"),  # MemoryError: 29.1 TiB (RSA grid)
    ({"box": {"L": 10.0}, "disks": {"C": 1e308}}, "disks.C"),  # OverflowError: float infinity to integer
    ({"box": {"L": 2147483648}, "disks": {"C": 0.3}}, "box.L"),  # ValueError: array is too big
    ({"box": {"L": 4.0}, "disks": {"N": 12, "R": 5e-324}}, "disks.R"),  # ZeroDivisionError
])
def test_scenes_the_property_test_found(sections: dict[str, Any], key: str) -> None:
    data = small()
    data["disks"] = {}
    for k, v in sections.items():
        data[k] = dict(v)
    with pytest.raises(SceneError) as exc:
        scene_from_dict(data)
    assert exc.value.key == key


@pytest.mark.parametrize(("spec", "key"), [
    # AttributeError: 'int' object has no attribute 'split'
    ({"continuation": {"key": 3, "start": 1, "stop": 20, "step": True}}, "continuation.key"),
    # a hang: 2e301 steps
    ({"continuation": {"key": "contact.gamma", "start": 0.5, "stop": 20, "step": 1e-300}}, "continuation.step"),
    ({"continuation": {"key": "run.thermo_every", "start": 0.5, "stop": 20, "step": 1e-300}}, "continuation.start"),
    # TypeError: float() of a list, of a dict
    ({"continuation": {"values": [[1.0]]}}, "continuation.values"),
    ({"continuation": {"start": {}, "stop": 2, "step": 1}}, "continuation.start"),
    ({"grid": {"box.walls": [9223372036854775808, math.inf]}}, "grid.box.walls"),
])
def test_sweeps_the_property_test_found(spec: dict[str, Any], key: str) -> None:
    with pytest.raises(SceneError) as exc:
        sweep_from_dict({"name": "sw", "base": small(), **spec})
    assert exc.value.key == key


def test_an_inline_base_without_continuation_continues_along_its_gamma(tmp_path: Path) -> None:
    """TypeError: float(None) — the default came from the raw table, not the validated scene."""
    spec = sweep_from_dict({"name": "sw", "base": small(), "grid": {"drive.a": [1.0, 2.0]}})
    assert spec.values == [1.0]
    assert len(build_chains(spec, tmp_path)) == 2


def test_triangular_capacity_of_a_huge_box_is_bisected_not_stepped() -> None:
    """Stepping the columns down one by one took minutes at L = 2.9e4 (inside the bins limit)."""
    from selfprop.packing import _fits, _max_rows, _triangular_spacing, triangular_capacity

    def stepped(lx: float, ly: float, R: float) -> int:
        best = 0
        for nrow in range(1, _max_rows(ly, R) + 1):
            ncol = _fits(lx, R) + 1
            while ncol >= 1 and _triangular_spacing(nrow, ncol, lx, ly, R)[0] < 2 * R * (1 - 1e-12):
                ncol -= 1
            best = max(best, nrow * ncol)
        return best

    for lx, ly, R in [(15.0, 15.0, 0.5), (25.0, 25.0, 0.5), (7.3, 19.1, 0.3), (3.0, 40.0, 1.0), (1.0, 1.0, 0.5)]:
        assert triangular_capacity(lx, ly, R) == stepped(lx, ly, R)
    import signal

    def hang(signum: int, frame: Any) -> None:
        raise TimeoutError("triangular_capacity hangs")

    old = signal.signal(signal.SIGALRM, hang)
    signal.alarm(60)
    try:
        cap = triangular_capacity(2.9e4, 2.9e4, 0.5)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert 0.906 < cap * math.pi * 0.25 / 2.9e4**2 < TRIANGULAR_MAX_C
