"""Sweep files: a base scene, grid axes and one continuation axis, read and validated
into a :class:`SweepSpec` before anything runs (the format is the README's "Sweeps").

A sweep is a base scene, grid axes (any scene keys: C, L, a, seed, ...) and one
continuation axis, usually ``contact.gamma``: along it each step starts from the state
the previous step left (through a LAMMPS restart file), first raised, then lowered.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from selfprop.errors import SceneError, read_input
from selfprop.scene import (
    check_integer,
    check_name,
    check_number,
    check_value,
    key_type,
    list_element_error,
    load_scene,
    name_from_file,
    scene_from_dict,
    set_dotted,
)

DIRECTIONS = ("up", "down", "up_down")


@dataclass
class SweepSpec:
    name: str
    base: dict[str, Any]
    grid: dict[str, list[Any]] = field(default_factory=dict)
    key: str = "contact.gamma"
    values: list[Any] = field(default_factory=list)
    direction: str = "up_down"
    #: refinement steps of the continuation near each transition, coarsest first
    #: (workflows/refine.py); empty: the values only
    refine: list[float] = field(default_factory=list)
    #: end a leg once this many steps in a row lie clearly on the far side of its
    #: transition (:func:`settled`); 0: every step runs
    settle: int = 0

    def grid_points(self) -> list[dict[str, Any]]:
        keys = list(self.grid)
        return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(self.grid[k] for k in keys))]

    def sequence(self) -> list[tuple[str, float]]:
        """(direction, value) of every step of a chain."""
        return leg_sequence(self.values, self.direction)


def leg_sequence(values: Sequence[Any], direction: str) -> list[tuple[str, Any]]:
    """(direction, value) of every step of a continuation: up, down, or up then down from
    below the top (the down leg starts from the up leg's last state)."""
    # typed as their key (integers stay integers); a value given twice is one step, not two runs of it
    vals = sorted(set(values))
    if direction == "up":
        return [("up", v) for v in vals]
    if direction == "down":
        return [("down", v) for v in reversed(vals)]
    return [("up", v) for v in vals] + [("down", v) for v in reversed(vals[:-1])]


#: most steps of one chain, and most runs of one sweep, accepted from a sweep file
MAX_CHAIN_STEPS = 10_000
MAX_SWEEP_RUNS = 100_000


def _values(cont: dict[str, Any], key: str) -> list[Any]:
    """The continuation values, typed as the scene key they set (integers for integer
    keys), each through the scene's own type check."""
    integer = key_type(key).removesuffix(" | None") == "int"
    number: Callable[[str, Any], Any] = (
        (lambda k, v: check_integer(k, v)) if integer else (lambda k, v: check_number(k, v))
    )
    if "values" in cont:
        vals = cont["values"]
        if not isinstance(vals, list) or not vals:
            raise SceneError("continuation.values", vals, "must be a non-empty list of numbers",
                             "write values = [1, 2, 3]")
        if len(vals) > MAX_CHAIN_STEPS:
            raise SceneError("continuation.values", f"<{len(vals)} values>", f"holds more than {MAX_CHAIN_STEPS}",
                             "sweep fewer values")
        try:
            return [number("continuation.values", v) if integer else float(number("continuation.values", v))
                    for v in vals]
        except SceneError as exc:
            raise list_element_error(exc, "values") from None
    missing = [k for k in ("start", "stop", "step") if k not in cont]
    if missing:
        raise SceneError("continuation", cont, f"has neither values nor {missing[0]}",
                         "give values = [...] or start, stop and step")
    start, stop, step = (number(f"continuation.{k}", cont[k]) for k in ("start", "stop", "step"))
    if step <= 0 or stop < start:
        raise SceneError("continuation.step", step, "must be > 0 with stop >= start",
                         "e.g. start = 1, stop = 11, step = 0.5")
    count = (stop - start) / step + 1
    if count > MAX_CHAIN_STEPS:
        raise SceneError("continuation.step", cont["step"],
                         f"gives {count:.3g} steps from {start:g} to {stop:g}, more than {MAX_CHAIN_STEPS} per chain",
                         f"use step >= {(stop - start) / (MAX_CHAIN_STEPS - 1):.3g}")
    if integer:
        return list(range(start, stop + 1, step))
    n = math.floor((stop - start) / step + 1e-9) + 1
    return [round(start + i * step, 12) for i in range(n)]


def sweep_from_dict(data: dict[str, Any], base_dir: Path | None = None) -> SweepSpec:
    known = {"name", "base", "grid", "continuation"}
    for k in data:
        if k not in known:
            raise SceneError(k, data[k], "is not a sweep key", f"valid keys: {', '.join(sorted(known))}")
    # step names (name, grid labels, values) reach deck comments like scene names
    name = check_name("name", data.get("name", "sweep"))
    base = data.get("base")
    if isinstance(base, str):
        path = (base_dir or Path.cwd()) / base
        read_input(path)  # a FIFO would block load_scene, bad UTF-8 would escape it
        base_scene = load_scene(path)
        base_dict = base_scene.to_dict()
    elif isinstance(base, dict):
        base_dict = dict(base)
        base_dict.setdefault("name", name)
        base_scene = scene_from_dict(base_dict)
    else:
        raise SceneError("base", base, "is missing", "give base = \"scene.toml\" or a [base] table of scene sections")
    grid = data.get("grid", {})
    if not isinstance(grid, dict):
        raise SceneError("grid", grid, "must be a table", 'write [grid] "drive.a" = [1, 5]')
    points = 1
    for key, vals in grid.items():
        if not isinstance(vals, list) or not vals:
            raise SceneError(f"grid.{key}", vals, "must be a non-empty list", f'write "{key}" = [value1, value2]')
        set_dotted({}, key, vals[0])
        for v in vals:
            check_value(key, v, f"grid.{key}")
            if isinstance(v, str):
                check_name(f"grid.{key}", v)  # it becomes part of the step names
        points *= len(vals)
    cont = data.get("continuation", {})
    if not isinstance(cont, dict):
        raise SceneError("continuation", cont, "must be a table", "write [continuation] key = ... values = [...]")
    unknown = set(cont) - {"key", "values", "start", "stop", "step", "direction", "refine", "settle"}
    if unknown:
        k = sorted(unknown)[0]
        raise SceneError(f"continuation.{k}", cont[k], "is not a continuation key",
                         "valid: key, values, start, stop, step, direction, refine, settle")
    key = cont.get("key", "contact.gamma")
    if not isinstance(key, str):
        raise SceneError("continuation.key", key, "must be a string", 'write key = "contact.gamma"')
    try:
        set_dotted({}, key, 0.0)
    except SceneError as exc:
        raise SceneError("continuation.key", key, "names no scene key", exc.fix) from None
    if key_type(key).removesuffix(" | None") not in ("float", "int", "float | str"):
        raise SceneError("continuation.key", key, "is not a numeric scene key", 'continue along e.g. "contact.gamma"')
    refine = _refine_steps(cont.get("refine", []), key)
    settle = _settle_steps(cont.get("settle", 0), key)
    cont = {k: v for k, v in cont.items() if k not in ("refine", "settle")}
    direction = cont.get("direction", "up_down")
    if direction not in DIRECTIONS:
        raise SceneError("continuation.direction", direction, "is not allowed", f"use one of {', '.join(DIRECTIONS)}")
    if cont:
        values = _values(cont, key)
    elif _get(base_scene.to_dict(), key) is None:  # gamma_n and gamma_s given instead
        raise SceneError("continuation", cont, f"is missing, and the base scene gives no {key}",
                         "give [continuation] key and values")
    else:
        values = [float(_get(base_scene.to_dict(), key))]
    spec = SweepSpec(name=name, base=base_dict, grid=grid, key=key, values=values, direction=direction,
                     refine=refine, settle=settle)
    runs = points * len(spec.sequence())
    if runs > MAX_SWEEP_RUNS:
        raise SceneError("grid", f"<{points} points>", f"gives {runs} runs with the continuation's "
                         f"{len(spec.sequence())} steps, more than {MAX_SWEEP_RUNS}", "sweep fewer values")
    return spec


def _settle_steps(value: Any, key: str) -> int:
    """``continuation.settle``: end a leg after this many clearly settled steps (0: off)."""
    value = check_integer("continuation.settle", value, minimum=0, maximum=MAX_CHAIN_STEPS)
    if value and key != "contact.gamma":
        raise SceneError("continuation.settle", value, f"ends a leg past a transition in contact.gamma, not {key}",
                         'continue along "contact.gamma", or leave settle out')
    return value


def _refine_steps(value: Any, key: str) -> list[float]:
    """``continuation.refine``: the refinement steps near each transition, coarsest first
    (workflows/refine.py), e.g. [0.5, 0.25]."""
    if value == []:
        return []
    if key != "contact.gamma":
        raise SceneError("continuation.refine", value, f"refines a transition in contact.gamma, not {key}",
                         'continue along "contact.gamma", or leave refine out')
    if not isinstance(value, list):
        raise SceneError("continuation.refine", value, "must be a list of steps", "write refine = [0.5, 0.25]")
    steps = [float(check_number("continuation.refine", v)) for v in value]
    if any(x <= 0 for x in steps) or any(b >= a for a, b in itertools.pairwise(steps)):
        raise SceneError("continuation.refine", value, "must be steps > 0, each finer than the one before",
                         "write refine = [0.5, 0.25]")
    if len(steps) > 8:
        raise SceneError("continuation.refine", f"<{len(steps)} steps>", "holds more than 8 levels",
                         "refine in fewer levels")
    return steps


def _get(d: dict[str, Any], key: str) -> Any:
    sec, name = key.split(".")
    return d.get(sec, {}).get(name)


def load_sweep(path: str | Path) -> SweepSpec:
    p = Path(path)
    try:
        data = tomllib.loads(read_input(p, "sweep file", "sweep"))
    except tomllib.TOMLDecodeError as exc:
        raise SceneError("sweep file", str(p), f"is not valid TOML ({exc})", "fix the syntax at that line") from None
    data.setdefault("name", name_from_file(p))
    return sweep_from_dict(data, p.parent)
