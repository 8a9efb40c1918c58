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

#: a refusal: KEY = VALUE: problem; fix (a key that is no plain name is quoted)
MESSAGE = re.compile(r"^(?:[\w.\-\[\] ]+|'.*'|\".*\") = .+: .+; .+$", re.DOTALL)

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


# --------------------------------------------- options of movie, analyze, status and the API
# Property-based (hypothesis, derandomized: the same examples every run): every value an
# option can be given either works or is refused with one line `KEY = VALUE: problem;
# fix` (exit status 2 on the command line, SceneError in the API), within the same time
# and memory bounds as the scenes above.
from hypothesis import HealthCheck, given, settings  # noqa: E402 (the scene tests above need none of it)
from hypothesis import strategies as st  # noqa: E402

import selfprop  # noqa: E402
from selfprop import cli  # noqa: E402

OPTION_SETTINGS = settings(max_examples=25, deadline=None, derandomize=True, database=None,
                           suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
#: numbers as an option may be written: ordinary, zero, negative, huge, tiny, not finite
NUMBERS = st.one_of(st.floats(min_value=1e-3, max_value=10.0), st.sampled_from([0.0, -1.0, -5.0, 1e-300, 1e30,
                                                                               1e308, math.nan, math.inf]),
                    st.floats(allow_nan=True, allow_infinity=True))
INTEGERS = st.one_of(st.integers(min_value=1, max_value=4), st.integers(min_value=-10, max_value=0),
                     st.sampled_from([10**6, 2**31, 10**20]), st.integers())
WORDS = st.one_of(st.text(max_size=12), st.sampled_from(["1.5", "abc", "1e3", "", " ", "-0", "0x10", "nan"]))
OPTION_VALUE = st.one_of(NUMBERS.map(repr), INTEGERS.map(str), WORDS)


def cli_outcome(argv: list[str], capsys: pytest.CaptureFixture[str], label: str) -> int:
    """Run the command line: exit 0, or exit 2 with one line of the form KEY = VALUE: problem; fix."""
    with bounded(label):
        try:
            rc = cli.main(argv)
        except SystemExit as exc:  # argparse's own refusals
            rc = int(exc.code or 0)
    err = capsys.readouterr().err.strip()
    assert rc in (0, 2), f"{label}: exit {rc}: {err}"
    if rc == 2:
        assert "\n" not in err and err.startswith("selfprop: error: "), f"{label}: {err!r}"
        assert MESSAGE.match(err.removeprefix("selfprop: error: ")), f"{label}: not KEY = VALUE: problem; fix: {err!r}"
    return rc


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished run with a dump of a few frames: cheap to analyse and to film."""
    from selfprop.workflows.runs import run_scene

    d = tmp_path_factory.mktemp("tiny") / "run"
    run_scene(scene_from_dict({"name": "tiny", "box": {"L": 6.0}, "disks": {"N": 8, "seed": 3},
                               "contact": {"Y": 2e4},
                               "run": {"t_equil": 0.0, "t_measure": 0.02, "thermo_every": 10, "sample_every": 5},
                               "output": {"dump_every": 10}}), d, progress=False)
    return d


def fresh(tmp_path_factory: pytest.TempPathFactory, name: str) -> Path:
    return tmp_path_factory.mktemp(name)


MOVIE_OPTIONS = ("--fps", "--every", "--width", "--R", "--dt")
WIDTHS = st.one_of(st.integers(min_value=16, max_value=160), st.integers(max_value=15),
                   st.integers(min_value=7681), st.sampled_from([60000, 1000000]))


@OPTION_SETTINGS
@given(options=st.dictionaries(st.sampled_from(MOVIE_OPTIONS), OPTION_VALUE, max_size=3), width=WIDTHS)
def test_movie_options_work_or_are_refused_in_one_line(tiny_run: Path, tmp_path_factory: pytest.TempPathFactory,
                                                        capsys: pytest.CaptureFixture[str], options: dict[str, str],
                                                        width: int) -> None:
    out = fresh(tmp_path_factory, "movie") / "m.gif"
    argv = ["movie", str(tiny_run), "-o", str(out), "--width", str(width)]
    for key, value in options.items():
        argv += [f"{key}={value}"]
    rc = cli_outcome(argv, capsys, f"movie {argv[4:]}")
    assert out.exists() == (rc == 0) and not any(out.parent.glob(".*part*"))


ANALYZE_NUMBERS = ("Y", "R", "m", "dt", "t_equil", "gamma", "a")


@OPTION_SETTINGS
@given(numbers=st.dictionaries(st.sampled_from(ANALYZE_NUMBERS), NUMBERS, max_size=3),
       every=st.one_of(st.integers(min_value=1, max_value=3), INTEGERS, st.just(True)))
def test_analyze_options_work_or_are_refused_in_one_line_by_the_api_and_the_cli(
        tiny_run: Path, tmp_path_factory: pytest.TempPathFactory, capsys: pytest.CaptureFixture[str],
        numbers: dict[str, float], every: int) -> None:
    out = fresh(tmp_path_factory, "analyze")
    label = f"analyze every={every!r} {numbers!r}"
    with bounded(label):
        try:
            selfprop.analyze(tiny_run, out / "api", figures=False, every=every, **numbers)
            api_ok = True
        except SceneError as exc:
            check_refusal(exc, label)
            api_ok = False
    argv = ["analyze", str(tiny_run), "-o", str(out / "cli"), "--no-figures", f"--every={every:d}"]
    argv += [f"--{k.replace('_', '-')}={v!r}" for k, v in numbers.items()]
    rc = cli_outcome(argv, capsys, label)
    # one check, one answer: what the API refuses the command line refuses (an every of
    # True is an integer to argparse's int, no bool)
    if not isinstance(every, bool):
        assert (rc == 0) == api_ok, f"{label}: the API {'took' if api_ok else 'refused'} it, the CLI exit {rc}"
    assert (out / "cli" / "summary.csv").exists() == (rc == 0)


STATUS_FILES = st.one_of(st.none(), st.text(max_size=20), st.sampled_from(['{"chains": 3}', "[]", '{"chains": [1]}',
                                                                           '{"chains": [{"chain": "c", "steps": 5}]}',
                                                                           '{"N": 8, "E": ', "null"]))


@OPTION_SETTINGS
@given(path=WORDS, plan=STATUS_FILES, summary=STATUS_FILES, record=STATUS_FILES)
def test_status_works_or_is_refused_in_one_line(tmp_path_factory: pytest.TempPathFactory,
                                                 capsys: pytest.CaptureFixture[str], path: str, plan: str | None,
                                                 summary: str | None, record: str | None) -> None:
    """A sweep directory holding any bytes in its plan, chain record and summary (cut off,
    of the wrong shape), or any path at all."""
    root = fresh(tmp_path_factory, "status")
    step = root / "chains" / "c" / "000-up-1"
    step.mkdir(parents=True)
    for name, text in ((root / "sweep-plan.json", plan), (step.parent / "chain.json", record),
                       (step / "summary.json", summary)):
        if text is not None:
            name.write_text(text)
    cli_outcome(["status", str(root)], capsys, f"status plan={plan!r} record={record!r} summary={summary!r}")
    cli_outcome(["status", path], capsys, f"status {path!r}")


API_OBJECTS = st.one_of(st.none(), st.integers(), st.floats(), st.text(max_size=8), st.lists(st.integers(), max_size=2),
                        st.dictionaries(st.text(max_size=6), st.integers() | st.text(max_size=4), max_size=2))


@OPTION_SETTINGS
@given(scene=API_OBJECTS, workers=st.one_of(st.none(), INTEGERS, st.floats(), st.text(max_size=3)),
       np_ranks=st.one_of(st.just(1), INTEGERS))
def test_api_functions_work_or_are_refused_in_one_line(tmp_path_factory: pytest.TempPathFactory, scene: Any,
                                                        workers: Any, np_ranks: Any) -> None:
    """selfprop.run and selfprop.sweep given anything: a SceneError of one line, never an
    AttributeError or TypeError, and nothing written where they were refused."""
    out = fresh(tmp_path_factory, "api")
    for label, call in (
        (f"run({scene!r}, np_ranks={np_ranks!r})", lambda: selfprop.run(scene, out / "run", np_ranks=np_ranks,
                                                                        progress=False)),
        (f"sweep({scene!r}, workers={workers!r})", lambda: selfprop.sweep(scene, out / "sweep", workers=workers,
                                                                          progress=False)),
        (f"analyze({scene!r})", lambda: selfprop.analyze(scene, out / "analysis", figures=False)),
    ):
        with bounded(label):
            try:
                call()
            except SceneError as exc:
                check_refusal(exc, label)
    assert not any(out.iterdir()), f"{scene!r}: refused, but wrote {list(out.iterdir())}"
