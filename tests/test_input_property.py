"""A property of the whole input surface, on seeded random scene and sweep dictionaries,
mostly near-valid: each either validates and renders a deck that LAMMPS accepts (`run 0`),
or is refused with one SceneError line `KEY = VALUE: problem; fix`. Never another
exception, never a hang (an alarm per input), never an allocation above a stated bound
(tracemalloc's peak while validating and writing). The inputs that once failed are kept
as regular tests in tests/test_input.py."""

from __future__ import annotations

import copy
import math
import random
import re
import signal
import tracemalloc
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from selfprop.deck import render_deck, write_deck
from selfprop.engine import run_inprocess
from selfprop.errors import SceneError
from selfprop.scene import DUMP_FIELDS, SECTIONS, _fields, scene_from_dict
from selfprop.simulate import callback_driven, python_drive_callback
from selfprop.workflows.chain import build_chains
from selfprop.workflows.spec import sweep_from_dict

#: inputs per run of the test, and the seed: the same inputs every time
N_SCENES = 500
N_SWEEPS = 300
SEED = 20261215
#: bounds each input must stay within (Python allocations while validating and writing
#: the deck; wall time of validating, writing and `run 0`)
PEAK_BYTES = 64e6
SECONDS = 20

MESSAGE = re.compile(r"^[\w.\-\[\] ]+ = .+: .+; .+$", re.DOTALL)

BAD_NUMBERS: list[Any] = [0, -1, 0.0, -0.5, 1e-9, 1e-100, 1e-300, 5e-324, 1e6, 1e12, 1e100, 1e154, 1e308,
                          math.nan, math.inf, -math.inf, 10**20, 2**31, 2**63, True, "1", "abc", [1], {}]
STRINGS: list[Any] = ["", "x\nshell touch INJECTED #", "tc/20", "tc/ 2 0", "tc/1e308", "tc/0", "tc/-5",
                      "dissipative", "elastic", "periodic", "wall/gran", "rsa", "square", "triangular",
                      "explicit", "auto", "rest", "uniform", "random", "two_vortices", "gear3", "verlet",
                      "python_callback", "addforce", "propel_self", "selfprop", "none", "x & y", "${dt}"]
#: valid values of each key, so that most inputs are near-valid
GOOD: dict[str, list[Any]] = {
    "box.L": [3.0, 5.0, 8.0, 12.0], "box.walls": ["dissipative", "elastic", "periodic"],
    "box.wall_fix": ["selfprop/walls", "wall/gran"],
    "disks.N": [1, 2, 5, 20], "disks.C": [0.05, 0.2, 0.45, 0.6], "disks.R": [0.5, 0.25, 1.0],
    "disks.m": [1.0, 2.5], "disks.init": ["auto", "rsa", "square", "triangular"], "disks.seed": [1, 7, 900000000],
    "disks.init_velocity": ["random", "rest", "uniform", "two_vortices"], "disks.init_speed": [0.5, 1.0],
    "contact.Y": [1e4, 1e5], "contact.gamma": [0.0, 1.0, 10.0], "contact.gamma_n": [1.0], "contact.gamma_s": [0.0],
    "contact.allow_overdamped": [True, False],
    "drive.a": [0.0, 1.0, 5.0], "drive.driver": ["selfprop", "propel_self", "addforce", "python_callback"],
    "drive.vmin": [1e-7, 0.0], "drive.rest": ["none", "random"],
    "run.dt": ["tc/20", "tc/50", 1e-4], "run.t_equil": [0.0, 0.005], "run.t_measure": [0.01, 0.02],
    "run.thermo_every": [10, 20], "run.sample_every": [5, 10], "run.integrator": ["verlet", "gear3"],
    "run.overlap_limit": [0.5, 0.9], "run.allow_large_dt": [False, True],
    "output.dump_every": [0, 10], "output.dump_fields": [["id", "x", "y"], list(DUMP_FIELDS)],
    "output.restart_every": [0, 10, 20],
}
KEYS = [f"{s}.{k}" for s, cls in SECTIONS.items() for k in _fields(cls)]


@contextmanager
def bounded(label: str) -> Iterator[None]:
    """Fail an input that runs longer than SECONDS or allocates more than PEAK_BYTES."""
    def alarm(signum: int, frame: Any) -> None:
        raise TimeoutError(f"{label}: ran longer than {SECONDS} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(SECONDS)
    tracemalloc.start()
    try:
        yield
        peak = tracemalloc.get_traced_memory()[1]
        assert peak < PEAK_BYTES, f"{label}: allocated {peak / 1e6:.0f} MB"
    finally:
        tracemalloc.stop()
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def base_scene(rng: random.Random) -> dict[str, Any]:
    disks = {"N": rng.choice([1, 4, 12])} if rng.random() < 0.5 else {"C": rng.choice([0.1, 0.3])}
    d: dict[str, Any] = {"name": rng.choice(["gen", "gen 2", "g-3_x"]),
                         "box": {"L": rng.choice([4.0, 6.0, 10.0])}, "disks": disks,
                         "contact": {"Y": 2e4}, "drive": {},
                         "run": {"t_equil": 0.0, "t_measure": 0.01, "thermo_every": 10, "sample_every": 5},
                         "output": {}}
    return d


def mutate(d: dict[str, Any], rng: random.Random) -> dict[str, Any]:
    d = copy.deepcopy(d)
    for _ in range(rng.choice([0, 1, 1, 2, 2, 3])):
        r = rng.random()
        if r < 0.02:
            d[rng.choice(["bogus", "Box"])] = {}
            continue
        if r < 0.05:
            d["name"] = rng.choice([*STRINGS, 3, None])
            continue
        key = rng.choice(KEYS)
        section, name = key.split(".")
        pool = GOOD.get(key, []) if r < 0.6 else (BAD_NUMBERS if r < 0.85 else STRINGS)
        if not pool:
            pool = BAD_NUMBERS
        if key in ("disks.positions", "disks.velocities") and r < 0.6:
            value: Any = [[1.0, 1.0], [3.0, 1.0]]
        else:
            value = rng.choice(pool)
        if name in ("Lx", "Ly") and r < 0.6:
            d["box"].pop("L", None)
            d["box"].update(Lx=rng.choice([4.0, 7.0]), Ly=rng.choice([3.0, 5.0]))
            continue
        d.setdefault(section, {})[name] = value
    return d


def check_refusal(exc: SceneError, label: str) -> None:
    text = str(exc)
    assert "\n" not in text, f"{label}: a message of several lines: {text!r}"
    assert MESSAGE.match(text), f"{label}: not KEY = VALUE: problem; fix: {text!r}"


def scenes() -> Iterator[tuple[int, dict[str, Any]]]:
    rng = random.Random(SEED)
    for i in range(N_SCENES):
        yield i, mutate(base_scene(rng), rng)


def test_random_scenes_validate_and_run_or_are_refused_in_one_line(tmp_path: Path) -> None:
    tally = {"accepted": 0, "refused": 0}
    for i, data in scenes():
        label = f"scene #{i} {data!r}"
        d = tmp_path / f"s{i}"
        with bounded(label):
            try:
                scene = scene_from_dict(data)
            except SceneError as exc:
                check_refusal(exc, label)
                tally["refused"] += 1
                continue
            try:
                deck = write_deck(scene, d)
            except SceneError as exc:  # the initial state can fail (RSA out of reach in this box)
                check_refusal(exc, label)
                tally["refused"] += 1
                continue
            (d / "in0.lmp").write_text(render_deck(scene, deck.params, n_steps=0))
            callback = python_drive_callback(scene) if callback_driven(scene) else None
            run_inprocess(d, "in0.lmp", callback=callback, reuse=True)
        tally["accepted"] += 1
    print(f"{N_SCENES} random scenes: {tally}")
    # near-valid on purpose: both outcomes are exercised
    assert tally["accepted"] > N_SCENES // 5 and tally["refused"] > N_SCENES // 5


def test_random_sweeps_build_or_are_refused_in_one_line(tmp_path: Path) -> None:
    rng = random.Random(SEED + 1)
    tally = {"accepted": 0, "refused": 0}
    for i in range(N_SWEEPS):
        base = mutate(base_scene(rng), rng) if rng.random() < 0.3 else base_scene(rng)
        spec: dict[str, Any] = {"name": rng.choice(["sw", "sw 2", "sw-3", *STRINGS[:2]]), "base": base}
        if rng.random() < 0.7:
            key = rng.choice(["contact.gamma", "contact.gamma", "drive.a", "run.thermo_every", "disks.seed",
                              "box.walls", "run.dt", "nope.x", 3])
            def value() -> Any:
                return rng.choice([1, 2, 3, 10, 20, 0.5]) if rng.random() < 0.7 else rng.choice(BAD_NUMBERS)

            if rng.random() < 0.5:
                cont: dict[str, Any] = {"key": key, "values": [value() for _ in range(rng.choice([1, 2, 3]))]}
            else:
                cont = {"key": key, "start": value(), "stop": value(), "step": value()}
            if rng.random() < 0.2:
                cont["direction"] = rng.choice(["up", "down", "sideways"])
            spec["continuation"] = cont
        if rng.random() < 0.5:
            gkey = rng.choice(["drive.a", "disks.seed", "box.walls", "disks.C"])
            pool = GOOD[gkey] if rng.random() < 0.7 else [*BAD_NUMBERS, *STRINGS[:2]]
            spec["grid"] = {gkey: [rng.choice(pool) for _ in range(2)]}
        label = f"sweep #{i} {spec!r}"
        with bounded(label):
            try:
                chains = build_chains(sweep_from_dict(spec), tmp_path / f"w{i}")
            except SceneError as exc:
                check_refusal(exc, label)
                tally["refused"] += 1
                continue
        assert chains and all(c.steps for c in chains)
        tally["accepted"] += 1
    print(f"{N_SWEEPS} random sweeps: {tally}")
    assert tally["accepted"] > N_SWEEPS // 10 and tally["refused"] > N_SWEEPS // 5


@pytest.fixture(autouse=True)
def _close_shared_instance() -> Iterator[None]:
    yield
    from selfprop.engine import _drop_shared

    _drop_shared()
