"""Scenes: every validation rule of issue 2, section 3, and the one-line messages.

Each failure must be a SceneError whose single-line message reads
``key = value: problem; fix``. The cases below give the key, a fragment of the value
as printed, a fragment of the problem and a fragment of the fix.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest

from selfprop.errors import SceneError
from selfprop.scene import (
    DEFAULT_DT_FRACTION,
    DT_MIN_FRACTION,
    SECTIONS,
    SEED_MAX,
    Scene,
    load_scene,
    resolve_dt,
    scene_from_dict,
    tc_undamped,
)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def base() -> dict[str, Any]:
    """A valid scene: the study's gas at L = 15, C = 0.45."""
    return {
        "name": "t",
        "box": {"L": 15.0, "walls": "dissipative"},
        "disks": {"C": 0.45, "seed": 7},
        "contact": {"Y": 1.0e5, "gamma": 1.0},
        "drive": {"a": 1.0},
        "run": {"t_equil": 1.0, "t_measure": 1.0},
    }


def with_(**changes: Any) -> dict[str, Any]:
    """base() with dotted keys set; a value of None deletes the key."""
    data = copy.deepcopy(base())
    for dotted, value in changes.items():
        section, key = dotted.split("__")
        table = data.setdefault(section, {})
        if value is None:
            table.pop(key, None)
        else:
            table[key] = value
    return data


def assert_message(exc: SceneError, key: str, value: str, problem: str, fix: str) -> None:
    msg = str(exc)
    assert "\n" not in msg, msg
    assert msg.startswith(f"{key} = "), msg
    body, sep, fix_text = msg.rpartition("; ")
    assert sep, f"no '; fix' part in {msg!r}"
    assert problem in body, msg
    assert value in body[: body.index(problem) if problem else len(body)], msg
    assert fix in fix_text, msg
    assert exc.key == key


CASES: list[tuple[str, dict[str, Any], str, str, str, str]] = [
    # id, scene, key, value, problem, fix
    ("unknown key", with_(disks__radius=0.5), "disks.radius", "0.5", "not a scene key",
     "valid [disks] keys: N, C, R, m, init, seed"),
    ("unknown section", {**base(), "disk": {"N": 3}}, "disk", "{'N': 3}", "not a scene section",
     "[box], [disks], [contact], [drive], [run], [output]"),
    ("L zero", with_(box__L=0.0), "box.L", "0.0", "must be > 0", "positive"),
    ("L negative", with_(box__L=-15), "box.L", "-15", "must be > 0", "positive"),
    ("Lx negative", with_(box__L=None, box__Lx=-2.0, box__Ly=10.0), "box.Lx", "-2.0", "must be > 0", "positive"),
    ("L not a number", with_(box__L="15"), "box.L", "'15'", "must be a number", "L = 1.0"),
    ("L below a disk", with_(box__L=0.8, disks__C=None, disks__N=1), "box.L", "0.8",
     "below a disk diameter", "larger"),
    ("R zero", with_(disks__R=0.0), "disks.R", "0.0", "must be > 0", "positive"),
    ("m negative", with_(disks__m=-1.0), "disks.m", "-1.0", "must be > 0", "positive"),
    ("N zero", with_(disks__C=None, disks__N=0), "disks.N", "0", "must be >= 1", "at least 1"),
    ("N not integer", with_(disks__C=None, disks__N=100.0), "disks.N", "100.0", "must be an integer", "N = 100"),
    ("C zero", with_(disks__C=0.0), "disks.C", "0.0", "must be > 0", "positive"),
    ("C below one disk", with_(disks__C=1e-4), "disks.C", "0.0001", "fewer than one disk", "raise C"),
    ("Y zero", with_(contact__Y=0.0), "contact.Y", "0.0", "must be > 0", "positive"),
    ("gamma negative", with_(contact__gamma=-1.0), "contact.gamma", "-1.0", "must be >= 0", "zero or a positive"),
    ("speed zero", with_(disks__init_speed=0.0), "disks.init_speed", "0.0", "must be > 0", "positive"),
    ("thermo zero", with_(run__thermo_every=0), "run.thermo_every", "0", "must be >= 1", "at least 1"),
    # C beyond what the init reaches
    ("rsa beyond", with_(disks__C=0.53, disks__init="rsa"), "disks.C", "0.53", "RSA saturates near 0.547",
     'init = "square" or "triangular"'),
    ("square beyond", with_(disks__C=0.80, disks__init="square"), "disks.C", "0.8",
     "square lattice of disks cannot exceed pi/4", 'init = "triangular"'),
    ("square beyond in box", with_(box__L=15.5, disks__C=0.76, disks__init="square"), "disks.C", "0.76",
     "more than the 225 disks", 'init = "triangular"'),
    ("auto square beyond", with_(disks__C=0.80), "disks.C", "0.8", "init = 'square'", 'init = "triangular"'),
    ("triangular beyond", with_(disks__C=0.92, disks__init="triangular"), "disks.C", "0.92",
     "cannot exceed 0.907", "lower C"),
    ("triangular beyond in box", with_(disks__C=0.85, disks__init="triangular"), "disks.C", "0.85",
     "more than the 238 disks", "enlarge the box"),
    ("N beyond square", with_(box__L=15.5, disks__C=None, disks__N=226, disks__init="square"), "disks.N", "226",
     "more than the 225 disks", 'init = "triangular"'),
    # N against C and L
    ("N vs C", with_(disks__N=100), "disks.N", "100", "disagrees with C = 0.45 in this box (C gives N = 129)",
     "only one of N and C"),
    ("N vs positions", with_(disks__C=None, disks__N=3, disks__positions=[[2.0, 2.0], [5.0, 5.0]]),
     "disks.N", "3", "disagrees with the 2 positions", "make it match"),
    ("neither N nor C", with_(disks__C=None), "disks.N", "None", "is missing", "give N"),
    # damping
    ("overdamped", with_(contact__gamma=450.0), "contact.gamma", "450.0",
     "critical damping sqrt(2Y) = 447.2", "allow_overdamped = true"),
    ("overdamped gamma_n", with_(contact__gamma=None, contact__gamma_n=500.0, contact__gamma_s=1.0),
     "contact.gamma_n", "500.0", "critical damping", "allow_overdamped = true"),
    # time step
    ("dt too large", with_(run__dt="tc/4"), "run.dt", "'tc/4'", f"above tc/{DT_MIN_FRACTION:g}",
     f'"tc/{DEFAULT_DT_FRACTION:g}"'),
    ("dt number too large", with_(run__dt=0.002), "run.dt", "0.002", "above tc/5 = 0.001405", "smaller dt"),
    ("dt zero", with_(run__dt=0.0), "run.dt", "0.0", "must be > 0", "positive"),
    ("dt garbage", with_(run__dt="fast"), "run.dt", "'fast'", "neither a number nor 'tc/K'", "tc/50"),
    ("dt damping", with_(contact__gamma=None, contact__gamma_n=1.0, contact__gamma_s=2000.0,
                         contact__Y=1e7, run__dt="tc/5.5"),
     "run.dt", "'tc/5.5'", "2*gamma_s*dt", "use dt <="),
    # seeds
    ("seed zero", with_(disks__seed=0), "disks.seed", "0", "outside LAMMPS's seed range 1..900000000", "pick a seed"),
    ("seed too large", with_(disks__seed=SEED_MAX + 1), "disks.seed", "900000001", "seed range", "pick a seed"),
    ("seed negative", with_(disks__seed=-3), "disks.seed", "-3", "seed range", "pick a seed"),
    ("seed float", with_(disks__seed=2.5), "disks.seed", "2.5", "must be an integer", "seed = 100"),
    # choices and explicit states
    ("walls", with_(box__walls="sticky"), "box.walls", "'sticky'", "not allowed", "dissipative, elastic, periodic"),
    ("wall fix", with_(box__wall_fix="wall/lj93"), "box.wall_fix", "'wall/lj93'", "not allowed",
     "selfprop/walls, wall/gran"),
    ("driver", with_(drive__driver="magic"), "drive.driver", "'magic'", "not allowed", "selfprop, propel_self"),
    ("noise negative", with_(drive__noise=-0.1), "drive.noise", "-0.1", "must be >= 0", "zero or a positive"),
    ("noise text", with_(drive__noise="lots"), "drive.noise", "'lots'", "must be a number", "noise = 1.0"),
    ("density negative", with_(drive__density_c_star=-0.5), "drive.density_c_star", "-0.5", "must be >= 0",
     "zero or a positive"),
    ("density rc zero", with_(drive__density_rc=0.0), "drive.density_rc", "0.0", "must be > 0", "positive"),
    ("density every zero", with_(drive__density_every=0), "drive.density_every", "0", "must be >= 1", "at least 1"),
    ("density every float", with_(drive__density_every=2.5), "drive.density_every", "2.5", "must be an integer",
     "density_every = 100"),
    ("density rc small", with_(drive__density_c_star=0.6, drive__density_rc=0.9), "drive.density_rc", "0.9",
     "counts no neighbour", "density_rc > 1"),
    ("density other driver", with_(drive__density_c_star=0.6, drive__driver="propel_self"), "drive.density_c_star",
     "0.6", "only implemented by driver = 'selfprop'", "density_c_star = 0"),
    ("noise other driver", with_(drive__noise=0.5, drive__driver="addforce"), "drive.noise", "0.5",
     "only implemented by driver = 'selfprop'", "noise = 0"),
    ("integrator", with_(run__integrator="rk4"), "run.integrator", "'rk4'", "not allowed", "verlet, gear3"),
    ("positions ignored", with_(disks__C=None, disks__init="rsa", disks__positions=[[2.0, 2.0]]),
     "disks.init", "'rsa'", "ignores the positions", 'init = "explicit"'),
    ("positions malformed", with_(disks__C=None, disks__positions=[[2.0, 2.0], [3.0]]),
     "disks.positions[1]", "[3.0]", "not a [x, y] pair", "write it as [x, y]"),
    ("explicit overlap", with_(disks__C=None, disks__positions=[[2.0, 2.0], [2.5, 2.0]]),
     "disks.positions[1]", "[2.5, 2.0]", "overlaps disk 0", "at least 2R = 1 apart"),
    ("explicit wall", with_(disks__C=None, disks__positions=[[0.2, 2.0]]),
     "disks.positions[0]", "[0.2, 2.0]", "overlaps a wall", "at least R from every wall"),
    ("explicit no positions", with_(disks__C=None, disks__N=2, disks__init="explicit"),
     "disks.init", "'explicit'", "needs positions", "positions = [[x, y], ...]"),
    ("velocities count", with_(disks__C=None, disks__positions=[[2.0, 2.0]], disks__velocities=[[1.0, 0], [0, 1.0]]),
     "disks.velocities", "<2 entries>", "one [vx, vy] pair per position", "as many velocities"),
]


@pytest.mark.parametrize(("data", "key", "value", "problem", "fix"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_validation_message(data: dict[str, Any], key: str, value: str, problem: str, fix: str) -> None:
    with pytest.raises(SceneError) as info:
        scene_from_dict(data)
    assert_message(info.value, key, value, problem, fix)


def test_valid_base_scene() -> None:
    s = scene_from_dict(base())
    assert s.N == 129
    assert s.C == pytest.approx(129 * math.pi * 0.25 / 225)
    assert s.init == "rsa"


def test_example_scene_loads() -> None:
    s = load_scene(EXAMPLES / "gas.toml")
    assert (s.name, s.N, s.box.walls, s.contact.Y) == ("gas", 129, "dissipative", 1.0e5)


@pytest.mark.parametrize("seed", [1, SEED_MAX])
def test_seed_range_ends_are_valid(seed: int) -> None:
    assert scene_from_dict(with_(disks__seed=seed)).disks.seed == seed


def test_flags_lift_the_limits() -> None:
    s = scene_from_dict(with_(contact__gamma=450.0, contact__allow_overdamped=True, run__dt="tc/100"))
    assert s.contact.gn == 450.0
    s = scene_from_dict(with_(run__dt="tc/4", run__allow_large_dt=True))
    assert resolve_dt(s) == pytest.approx(tc_undamped(1e5) / 4)


def test_auto_init_follows_C() -> None:
    assert scene_from_dict(with_(disks__C=0.49)).init == "rsa"
    assert scene_from_dict(with_(disks__C=0.6)).init == "square"
    pos = [[2.0, 2.0], [4.0, 4.0]]
    assert scene_from_dict(with_(disks__C=None, disks__positions=pos)).init == "explicit"


def test_C_and_N_agree_within_one_disk() -> None:
    assert scene_from_dict(with_(disks__N=129)).N == 129
    assert scene_from_dict(with_(disks__C=None, disks__N=129)).C == pytest.approx(0.4503, abs=1e-4)


def test_dt_forms() -> None:
    tc = tc_undamped(1e5)
    assert resolve_dt(scene_from_dict(base())) == pytest.approx(tc / DEFAULT_DT_FRACTION)
    assert resolve_dt(scene_from_dict(with_(run__dt="tc / 80"))) == pytest.approx(tc / 80)
    assert resolve_dt(scene_from_dict(with_(run__dt=1e-4))) == 1e-4


def test_gamma_n_and_gamma_s_override_gamma() -> None:
    s = scene_from_dict(with_(contact__gamma=None, contact__gamma_n=2.0, contact__gamma_s=0.0))
    assert (s.contact.gn, s.contact.gs) == (2.0, 0.0)
    s = scene_from_dict(with_(contact__gamma_s=0.0))
    assert (s.contact.gn, s.contact.gs) == (1.0, 0.0)


def test_with_updates_validates_and_rejects_unknown_keys() -> None:
    s = scene_from_dict(base())
    assert s.with_updates({"contact.gamma": 3.0}).contact.gn == 3.0
    assert s.contact.gn == 1.0
    with pytest.raises(SceneError) as info:
        s.with_updates({"contact.gama": 3.0})
    assert_message(info.value, "contact.gama", "3.0", "not a scene key", "valid [contact] keys: Y, gamma")
    with pytest.raises(SceneError) as info:
        s.with_updates({"contact.gamma": 1000.0})
    assert_message(info.value, "contact.gamma", "1000.0", "critical damping", "allow_overdamped")


def test_bad_toml(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text("[box]\nL = 15.0\n[disks\nC = 0.45\n")
    with pytest.raises(SceneError) as info:
        load_scene(p)
    assert_message(info.value, "scene file", "bad.toml", "is not valid TOML", "fix the syntax")
    assert "line 3" in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(SceneError) as info:
        load_scene(tmp_path / "nowhere.toml")
    assert_message(info.value, "scene file", "nowhere.toml", "does not exist", "path of a scene TOML file")


def test_unknown_key_in_file(tmp_path: Path) -> None:
    p = tmp_path / "typo.toml"
    p.write_text("[box]\nL = 15.0\n[disks]\nC = 0.45\n[drive]\nforce = 1.0\n")
    with pytest.raises(SceneError) as info:
        load_scene(p)
    assert_message(info.value, "drive.force", "1.0", "not a scene key", "valid [drive] keys: a, driver, vmin")


def test_scene_name_defaults_to_file_stem(tmp_path: Path) -> None:
    p = tmp_path / "my_gas.toml"
    p.write_text("[box]\nL = 10.0\n[disks]\nN = 20\n")
    s = load_scene(p)
    assert isinstance(s, Scene) and s.name == "my_gas" and s.N == 20


@pytest.mark.parametrize("section", list(SECTIONS))
def test_readme_reference_lists_every_key(section: str) -> None:
    """The README's scene reference has one table row per dataclass field, no more."""
    text = (ROOT / "README.md").read_text()
    start = text.index(f"#### `[{section}]`")
    end = text.find("\n#", start + 1)
    rows = [ln for ln in text[start:end].splitlines() if ln.startswith("| `")]
    keys = [ln.split("`")[1] for ln in rows]
    assert keys == [f.name for f in dataclasses.fields(SECTIONS[section])]


def test_a_scene_is_frozen_and_changes_only_through_a_validated_copy() -> None:
    """A loaded scene's values cannot be set past validation (gamma above critical
    damping was accepted, then run, then its own reproduce command failed)."""
    s = load_scene(EXAMPLES / "gas.toml")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.contact.gamma = 500.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.name = "other"  # type: ignore[misc]
    with pytest.raises(SceneError, match=r"contact.gamma = 500.0: is at or above critical damping"):
        s.with_updates({"contact.gamma": 500.0})
    assert s.with_updates({"contact.gamma": 2.0}).contact.gamma == 2.0 and s.contact.gamma == 1.0
    # nothing inside it is mutable either, and it round-trips through its plain form
    assert isinstance(s.output.dump_fields, tuple)
    assert scene_from_dict(s.to_dict()) == s and isinstance(s.to_dict()["output"]["dump_fields"], list)
    explicit = scene_from_dict({"box": {"L": 4.0}, "disks": {"positions": [[1.0, 1.0], [3.0, 3.0]]}})
    assert explicit.disks.positions == ((1.0, 1.0), (3.0, 3.0)) and explicit.N == 2
