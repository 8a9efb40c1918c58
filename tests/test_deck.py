"""Decks: golden files, one test per physical effect, user templates, and plain
``lmp -in in.lmp`` runs of generated decks.

The golden decks live in tests/golden/<name>.lmp. After an intended change of the
template or of the mapping, regenerate them and review the diff:

    SELFPROP_REGEN_GOLDEN=1 .venv/bin/pytest tests/test_deck.py -k golden
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from selfprop.deck import render_deck, write_deck
from selfprop.engine import THERMO_COLUMNS, parse_log
from selfprop.initial import make_state
from selfprop.layout import DATA_NAME, DECK_NAME, SCENE_JSON
from selfprop.mapping import to_lammps
from selfprop.provenance import run_code_hash as code_hash
from selfprop.provenance import scene_identity
from selfprop.scene import Scene, load_scene, scene_from_dict

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "golden"
EXAMPLES = HERE.parent / "examples"
LMP = str(Path(sys.executable).parent / "lmp")

#: representative scenes: every wall kind, three drivers and none, both integrators
SCENES: dict[str, dict[str, Any]] = {
    "periodic_propel_noshear": {
        "name": "periodic_propel_noshear",
        "box": {"L": 20.0, "walls": "periodic"},
        "disks": {"C": 0.3, "seed": 3},
        "contact": {"Y": 1.0e5, "gamma_n": 2.0, "gamma_s": 0.0},
        "drive": {"a": 0.5, "driver": "propel_self"},
        "run": {"dt": "tc/60", "t_equil": 5.0, "t_measure": 5.0, "thermo_every": 200, "sample_every": 20},
    },
    "elastic_gear3_dump_nodrive": {
        "name": "elastic_gear3_dump_nodrive",
        "box": {"L": 12.0, "walls": "elastic"},
        "disks": {"C": 0.6, "init": "square", "seed": 5},
        "contact": {"Y": 2.0e4, "gamma": 3.0},
        "drive": {"a": 0.0},
        "run": {"integrator": "gear3", "t_equil": 1.0, "t_measure": 2.0},
        "output": {"dump_every": 500, "restart_every": 5000},
    },
    "rect_addforce_triangular": {
        "name": "rect_addforce_triangular",
        "box": {"Lx": 20.0, "Ly": 10.0, "walls": "dissipative"},
        "disks": {"C": 0.7, "init": "triangular", "m": 2.0, "seed": 9},
        "contact": {"Y": 1.0e5, "gamma_n": 1.0, "gamma_s": 3.0},
        "drive": {"a": 5.0, "driver": "addforce"},
        "run": {"dt": 1.0e-4, "t_equil": 1.0, "t_measure": 1.0},
    },    # LAMMPS's own styles only: no contact tally, propel/self, wall/gran, verlet
    "plugin_free": {
        "name": "plugin_free",
        "box": {"L": 12.0, "walls": "dissipative", "wall_fix": "wall/gran"},
        "disks": {"C": 0.4, "seed": 4},
        "contact": {"Y": 1.0e5, "gamma": 2.0},
        "drive": {"a": 1.0, "driver": "propel_self"},
        "run": {"t_equil": 0.5, "t_measure": 1.0},
        "output": {"contacts": False},
    },
}


def golden_scene(name: str) -> Scene:
    if name == "gas":
        return load_scene(EXAMPLES / "gas.toml")
    return scene_from_dict(SCENES[name])


GOLDEN_NAMES = ["gas", *SCENES]


def commands(text: str) -> list[str]:
    """The deck's command lines (no comments, no blanks)."""
    return [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]


def render(data: dict[str, Any] | None = None, **changes: Any) -> str:
    """The gas scene, with dotted changes, rendered."""
    d = copy.deepcopy(data or {
        "box": {"L": 15.0, "walls": "dissipative"},
        "disks": {"C": 0.45, "seed": 7},
        "contact": {"Y": 1.0e5, "gamma": 1.0},
        "drive": {"a": 1.0},
    })
    for dotted, value in changes.items():
        section, key = dotted.split("__")
        table = d.setdefault(section, {})
        if value is None:
            table.pop(key, None)
        else:
            table[key] = value
    return render_deck(scene_from_dict(d))


def lines_with(text: str, word: str) -> list[str]:
    return [ln for ln in commands(text) if word in ln.split() or any(w.startswith(word) for w in ln.split())]


# ---------------------------------------------------------------- golden files
#: the deck's variants, as template inputs: a sweep step (from a restart file, ending with
#: one), a resume of a run with restart files from its restart at step 40000
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "gas": ("gas", {}),
    **{name: (name, {}) for name in SCENES},
    "variant_sweep_step": ("gas", {"restart_file": "../000-up-1/restart.end", "final_restart": "restart.end"}),
    "variant_resume": ("gas_restarts", {"restart_file": "restart.b", "resume_step": 40000}),
}


def _variant_scene(name: str) -> Scene:
    if name == "gas_restarts":
        return golden_scene("gas").with_updates({"output.restart_every": 20000, "output.dump_every": 10000})
    return golden_scene(name)


@pytest.mark.parametrize("name", list(VARIANTS))
def test_golden_deck(name: str) -> None:
    scene_name, variant = VARIANTS[name]
    text = render_deck(_variant_scene(scene_name), **variant)
    path = GOLDEN / f"{name}.lmp"
    if os.environ.get("SELFPROP_REGEN_GOLDEN") == "1":
        GOLDEN.mkdir(exist_ok=True)
        path.write_text(text)
    assert path.exists(), f"{path} missing: run SELFPROP_REGEN_GOLDEN=1 pytest tests/test_deck.py -k golden"
    assert text == path.read_text(), (
        f"rendered deck differs from {path}; if the change is intended, regenerate with "
        "SELFPROP_REGEN_GOLDEN=1 and review the diff"
    )


def test_deck_holds_only_derived_numbers() -> None:
    """Every number of the physics lines comes from mapping.to_lammps."""
    s = golden_scene("rect_addforce_triangular")
    p = to_lammps(s)
    text = render_deck(s, p)
    pair = lines_with(text, "pair_style")[0].split()
    assert pair[2:] == [repr(p.kn), "NULL", repr(p.gamman), "${gamma_t_pair}", repr(p.xmu), "1"]
    assert f"variable        gamma_t_pair equal {p.gammat!r}" in text
    assert f"timestep        {p.dt!r}" in text
    assert f"run             {p.n_equil + p.n_measure}" in text


# ------------------------------------------------------------ effects on / off
def test_no_dump_lines_without_dumps() -> None:
    assert not lines_with(render(), "dump") and not lines_with(render(), "restart")
    on = render(output__dump_every=100)
    dump = lines_with(on, "dump")
    assert dump[0].split()[:5] == ["dump", "particles", "all", "custom", "100"]
    assert dump[0].split()[-8:] == ["id", "radius", "x", "y", "z", "vx", "vy", "vz"]
    assert lines_with(render(output__restart_every=1000), "restart") == ["restart         1000 restart.a restart.b"]


def wall_fix_words(text: str) -> dict[str, str]:
    """The keyword values of the one fix selfprop/walls line."""
    (line,) = lines_with(text, "selfprop/walls")
    w = line.split()
    assert w[:4] == ["fix", "walls", "all", "selfprop/walls"]
    return {"kn": w[5], "gamman": w[7], "gammat": w[9], "xmu": w[11], "x": " ".join(w[13:15]),
            "y": " ".join(w[16:18])}


def test_no_wall_fixes_in_a_periodic_box() -> None:
    walled = render()
    assert wall_fix_words(walled) == {"kn": "100000.0", "gamman": "1.0", "gammat": "1.0", "xmu": "10000.0",
                                      "x": "0.0 15.0", "y": "0.0 15.0"}
    assert not lines_with(walled, "wall/gran")
    assert "boundary        f f p" in walled
    reference = render(box__wall_fix="wall/gran")
    assert len(lines_with(reference, "wall/gran")) == 2 and not lines_with(reference, "selfprop/walls")
    for periodic in (render(box__walls="periodic"), render(box__walls="periodic", box__wall_fix="wall/gran")):
        assert "wall" not in " ".join(commands(periodic))
        assert "boundary        p p p" in periodic


def test_elastic_walls_have_no_wall_dissipation() -> None:
    w = wall_fix_words(render(box__walls="elastic"))
    assert w["gamman"] == "0.0" and w["gammat"] == "0.0"  # exactly: the plugin takes gamma_n = 0
    for ln in lines_with(render(box__walls="elastic", box__wall_fix="wall/gran"), "wall/gran"):
        w2 = ln.split()
        assert float(w2[7]) < 1e-11 and w2[8] == "0.0" and w2[10] == "0"  # gamma_n floored, gamma_t 0, dampflag 0


def test_no_drive_when_a_is_zero() -> None:
    for driver in ("selfprop", "propel_self", "addforce", "python_callback"):
        on = render(drive__driver=driver)
        assert any(ln.split()[:2] == ["fix", "drive"] for ln in commands(on))
        off = render(drive__driver=driver, drive__a=0.0)
        assert not [ln for ln in commands(off) if "drive" in ln], driver
        assert "variable        P_in equal 0.0" in off


def test_noisy_drive_arguments() -> None:
    """drive.noise = D_r adds 'noise D_r seed S' (S = disks.seed) to fix selfprop; 0 adds nothing."""
    (line,) = [ln.split() for ln in commands(render(drive__noise=0.25)) if ln.split()[:2] == ["fix", "drive"]]
    assert line[-4:] == ["noise", "0.25", "seed", "7"]
    (plain,) = [ln for ln in commands(render(drive__noise=0.0)) if ln.split()[:2] == ["fix", "drive"]]
    assert "noise" not in plain


def test_density_drive_arguments_and_ghost_cutoff() -> None:
    """drive.density_c_star/density_rc add 'density C_star rc R_c' and raise the ghost cutoff
    just above R_c + skin, which fix selfprop asks for."""
    deck = commands(render(drive__density_c_star=0.6, drive__density_rc=2.5, drive__density_every=25))
    (line,) = [ln.split() for ln in deck if ln.split()[:2] == ["fix", "drive"]]
    assert line[-6:] == ["density", "0.6", "rc", "2.5", "every", "25"]
    skin = next(float(ln.split()[1]) for ln in deck if ln.split()[0] == "neighbor")
    (cut,) = [float(ln.split()[2]) for ln in deck if ln.split()[:2] == ["comm_modify", "cutoff"]]
    assert 0 < cut - (2.5 + skin) < 1e-5


@pytest.mark.parametrize(("driver", "style"), [
    ("selfprop", "selfprop"), ("propel_self", "propel/self"), ("addforce", "addforce"),
    ("python_callback", "external"),
])
def test_each_driver_its_fix(driver: str, style: str) -> None:
    fixes = [ln.split() for ln in commands(render(drive__driver=driver, drive__a=2.0)) if ln.split()[0] == "fix"]
    drive = [f for f in fixes if f[1] == "drive"]
    assert len(drive) == 1 and drive[0][3] == style
    if driver == "selfprop":
        assert drive[0][4] == "2.0"  # an acceleration: mass independent
    if driver == "propel_self":
        assert drive[0][5] == "2.0"  # a force m a with m = 1


def test_no_tangential_term_when_gamma_s_is_zero() -> None:
    on = render(contact__gamma=None, contact__gamma_n=2.0, contact__gamma_s=1.5)
    assert "gamma_t_pair equal 3.0" in on and "tangential" in on
    off = render(contact__gamma=None, contact__gamma_n=2.0, contact__gamma_s=0.0)
    assert "gamma_t_pair" not in off and "tangential" not in off
    pair = lines_with(off, "pair_style")[0].split()
    assert pair[4] == "4.0" and pair[5] == "0" and pair[7] == "0"  # gamma_n^L = 2 gamma_n; gamma_t 0, dampflag 0
    assert wall_fix_words(off)["gamman"] == "2.0" and wall_fix_words(off)["gammat"] == "0.0"
    for ln in lines_with(render(contact__gamma=None, contact__gamma_n=2.0, contact__gamma_s=0.0,
                                box__wall_fix="wall/gran"), "wall/gran"):
        w = ln.split()
        assert w[7] == "2.0" and w[8] == "0.0" and w[10] == "0"
    assert "gammat 0.0" in lines_with(off, "selfprop/contacts")[0]


def test_header_says_how_to_run_the_deck() -> None:
    assert "# run by hand: lmp -in in.lmp" in render()
    callback = render(drive__driver="python_callback")
    assert "lmp -in in.lmp" not in callback and "# runs in process only (selfprop run)" in callback
    assert "# run by hand: lmp -in in.lmp" in render(drive__driver="python_callback", drive__a=0.0)


def test_gear3_or_nve() -> None:
    assert "fix             integrate all nve" in render()
    g = render(run__integrator="gear3")
    assert "fix             integrate all gear3" in g and " nve" not in g


def test_observables_and_thermo_columns() -> None:
    text = render()
    thermo = lines_with(text, "thermo_style")[0].split()[2:]
    assert thermo == [k.replace("Step", "step").replace("Time", "time") for k in THERMO_COLUMNS]
    # M about the box centre, with no mass factor
    assert "variable        mz atom (x-7.5)*vy-(y-7.5)*vx" in text


def test_user_template_overrides_a_block(tmp_path: Path) -> None:
    (tmp_path / "deck.lmp.j2").write_text(
        '{% extends "selfprop/deck.lmp.j2" %}\n'
        "{% block neighbors %}neighbor        0.5 bin\nneigh_modify    every 1 delay 0 check yes\n{% endblock %}\n"
    )
    s = golden_scene("gas")
    text = render_deck(s, template_dirs=[tmp_path])
    packaged = render_deck(s)
    assert "neighbor        0.5 bin" in text and "neighbor        0.3 bin" in packaged
    strip = [ln for ln in text.splitlines() if not ln.startswith("neigh")]
    assert strip == [ln for ln in packaged.splitlines() if not ln.startswith("neigh")]


# ----------------------------------------------------- write_deck and plain lmp
def test_write_deck_files(tmp_path: Path) -> None:
    s = golden_scene("gas")
    deck = write_deck(s, tmp_path / "d")
    assert deck.input == tmp_path / "d" / DECK_NAME
    assert {p.name for p in (tmp_path / "d").iterdir()} == {DECK_NAME, DATA_NAME, SCENE_JSON}
    assert deck.input.read_text() == render_deck(s)
    info = json.loads((tmp_path / "d" / SCENE_JSON).read_text())
    p = to_lammps(s)
    for key in ("kn", "gamman", "gammat", "wall_kn", "wall_gamman", "dt", "n_equil", "e_pair", "tc_pair"):
        assert info["derived"][key] == getattr(p, key)
    assert info["identity"] == scene_identity(s) and info["scene"]["disks"]["C"] == 0.45
    # provenance: the code, the versions, and a reproduce command that writes a fresh sibling
    assert info["code_hash"] == code_hash() and "git_revision" in info
    assert {"numpy", "scipy", "mpich", "lammps", "plugin"} <= set(info["versions"])
    assert info["reproduce"] == "selfprop run scene.json -o ../d-reproduced"


def short(name: str) -> Scene:
    s = golden_scene(name)
    return s.with_updates({"run.t_equil": 0.0, "run.t_measure": 300 * float(to_lammps(s).dt)})


@pytest.mark.parametrize("name", GOLDEN_NAMES)
def test_deck_runs_with_plain_lmp(tmp_path: Path, name: str) -> None:
    s = short(name)
    deck = write_deck(s, tmp_path)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "LAMMPS"))}
    env["OMP_NUM_THREADS"] = "1"
    proc = subprocess.run([LMP, "-in", DECK_NAME], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    log = (tmp_path / "log.lammps").read_text()
    # e.g. a thermo_modify placed before thermo_style is silently reset, with only a warning
    assert "WARNING" not in log, [ln for ln in log.splitlines() if "WARNING" in ln]
    df = parse_log(tmp_path / "log.lammps")
    if s.output.contacts:
        assert list(df.columns) == list(THERMO_COLUMNS.values())
        assert (df["max_overlap"] < s.run.overlap_limit).all()
    else:  # no contact tally: no E, E_el, P_diss, contact counts or overlaps
        assert list(df.columns) == ["step", "time", "KE", "M", "order", "P_in", "P_in_avg"]
    assert df["step"].iloc[-1] == deck.params.n_equil + deck.params.n_measure
    # the mass m reaches LAMMPS: the kinetic energy at step 0 is that of the initial state
    v = make_state(s).velocities
    assert df["KE"].iloc[0] == pytest.approx(0.5 * s.disks.m * float((v * v).sum()), rel=1e-9)
    if s.output.dump_every:
        assert (tmp_path / "dump.lammpstrj").exists()
