"""1. The drive fix: each driver's cost per disk-step, in the production deck and in a
kernel deck where the drive dominates."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from selfprop.scene import Scene
from selfprop.simulate import python_drive_callback
from selfprop.timing import Case, interleave, median, paired_ratios, spread
from selfprop.workflows.bench.alternate import run_alternating
from selfprop.workflows.bench.common import bench_scene, deck_text, finish, make_case, start, steps_for, write_state

DRIVE_VARIANTS = ("none", "selfprop", "propel_self", "addforce", "python_callback")
#: fix selfprop's own variants, each the plain drive plus these scene keys: the noise and
#: the density drive of docs/explorations.md sections 3-5, the density drive at its
#: default period (drive.density_every) and at every step
SELFPROP_VARIANTS: dict[str, dict[str, Any]] = {
    "selfprop_noise": {"drive.noise": 0.5},
    "selfprop_density": {"drive.density_c_star": 0.8, "drive.density_rc": 2.0},
    "selfprop_density_every1": {"drive.density_c_star": 0.8, "drive.density_rc": 2.0, "drive.density_every": 1},
}
#: integrator + drive on free disks (templates/bench_kernel.lmp.j2)
KERNEL_TEMPLATE = "bench_kernel.lmp.j2"


def kernel_deck(scene: Scene, steps: int, copies: int = 1, tag: str = "") -> str:
    """A deck where the drive dominates (templates/bench_kernel.lmp.j2): the scene's own
    drive force on free disks in a periodic box, with no contacts, walls, observables
    or guards, so that the loop is integrator + drive; and the drive ``copies`` times
    over (fixes drive1, drive2, ..., each with a/copies), so that it outweighs the
    integrator. The power accounting is left out: only the drive's per-step work is
    timed. ``tag`` goes into the names of the copies, so that decks of two drivers can
    take turns in one process (:func:`run_alternating`)."""
    if copies > 1 and scene.drive.a > 0:
        scene = scene.with_updates({"drive.a": scene.drive.a / copies})
    else:
        copies = 1
    names = ["drive"] if copies == 1 and not tag else [f"drive{tag}{k}" for k in range(1, copies + 1)]
    return deck_text(scene, steps, template=KERNEL_TEMPLATE, drive_names=names)


def _drive_scene(n: int, variant: str) -> Scene:
    if variant == "none":
        return bench_scene(n, a=0.0)
    if variant in SELFPROP_VARIANTS:
        return bench_scene(n).with_updates(SELFPROP_VARIANTS[variant])
    return bench_scene(n, driver=variant)


def _alternating_rows(n: int, decks: str, times: dict[str, list[Any]], names: Sequence[str]) -> list[dict[str, Any]]:
    """Rows of the production decks that took turns in one process: each one's cost per
    disk-step, its ratio to the plain drive's, segment by segment, and the drive's own
    cost over no drive (the same ratio of the drive alone)."""
    base, plain = times["none"], times["selfprop"]
    plain_drive = [t.cpu_ns - b.cpu_ns for t, b in zip(plain, base, strict=True)]
    rows = []
    for v in names:
        ts = times[v]
        scene = _drive_scene(n, v)
        ratios = paired_ratios(ts, plain)
        row: dict[str, Any] = {
            "N": n, "deck": decks, "driver": v, "steps": ts[0].steps,
            "density_every": scene.drive.density_every if scene.drive.density_c_star > 0 else None,
            "cpu_ns": median(t.cpu_ns for t in ts), "wall_ns": median(t.wall_ns for t in ts),
            "modify_frac": median(t.sections.get("Modify", math.nan) / t.loop_s for t in ts),
            "neigh_frac": median(t.sections.get("Neigh", math.nan) / t.loop_s for t in ts),
            "ratio_vs_selfprop": median(ratios), "ratio_vs_selfprop_range": spread(ratios),
        }
        if v != "none":
            drive = [t.cpu_ns - b.cpu_ns for t, b in zip(ts, base, strict=True)]
            dr = [x / y if y > 0 else math.nan for x, y in zip(drive, plain_drive, strict=True)]
            row.update({"drive_cpu_ns": median(drive), "drive_ratio_vs_selfprop": median(dr),
                        "drive_ratio_vs_selfprop_range": spread(dr)})
        rows.append(row)
    return rows


#: drivers whose per-disk cost is tens of times the others': fewer steps, one copy
SLOW_DRIVERS = ("addforce", "python_callback")


def bench_drivers(workdir: Path, sizes: Sequence[int] = (400, 25_000), *, v_rms: float, repeats: int = 5,
                  disk_steps: float = 1e7, kernel_disk_steps: float = 2e7, kernel_copies: int = 8,
                  slow_divisor: int = 10, alt_rounds: int = 10,
                  variants: Sequence[str] = DRIVE_VARIANTS) -> dict[str, Any]:
    """Each driver in two decks, with the no-drive deck of each as the baseline:

    * ``full``: the production deck as the template renders it (walls, contacts,
      observables, guards; each driver with its own power accounting);
    * ``kernel``: integrator + drive on free disks, the drive kernel_copies times over
      (:func:`kernel_deck`), so that the drive dominates the loop;
    * ``kernel-alt``: the kernel decks of no drive, selfprop and propel_self taking
      turns in one process, alt_rounds segments each (:func:`run_alternating`): the
      least noisy of the three on a shared machine;
    * ``full-alt``: the production decks of no drive, the plain selfprop drive and its
      variants (SELFPROP_VARIANTS: noise, density drive) taking turns in one process,
      each with its ratio to the plain drive (the density drive needs the contacts'
      neighbour lists, so it has no kernel deck).

    ``drive_cpu_ns`` is the cost over the baseline per disk-step and per drive copy. The
    slow drivers run slow_divisor times fewer steps and one copy (all compared per
    disk-step). The python_callback driver runs in-process, the others under ``lmp``."""
    res = start("drivers")
    rows: list[dict[str, Any]] = []
    for n in sizes:
        root = workdir / "drivers" / f"N{n}"
        data = write_state(bench_scene(n), root / "data.lmp", v_rms)
        cases: list[Case] = []
        copies: dict[str, int] = {}
        for deck in ("full", "kernel"):
            steps = steps_for(disk_steps if deck == "full" else kernel_disk_steps, n, 100)
            for v in variants:
                scene = _drive_scene(n, v)
                slow = v in SLOW_DRIVERS
                k = max(1, steps // slow_divisor) if slow else steps
                ncopy = 1 if (slow or deck == "full" or v == "none") else kernel_copies
                copies[f"{deck}-{v}"] = ncopy
                text = deck_text(scene, k) if deck == "full" else kernel_deck(scene, k, ncopy)
                cb = python_drive_callback(scene) if v == "python_callback" else None
                cases.append(make_case(root, f"{deck}-{v}", text, data, callback=cb))
        times = interleave(cases, repeats)
        # the two C++ drives and no drive, taking turns in one process
        steps = steps_for(kernel_disk_steps / alt_rounds, n, 100)
        alt = [v for v in ("none", "selfprop", "propel_self") if v in variants]
        if "propel_self" in alt:
            decks = {v: kernel_deck(_drive_scene(n, v), steps, 1 if v == "none" else kernel_copies, tag=v[:2])
                     for v in alt}
            times.update({f"kernel-alt-{v}": ts for v, ts in run_alternating(
                root / "kernel-alternating", decks, data, segment_steps=steps, rounds=alt_rounds).items()})
            copies.update({f"kernel-alt-{v}": 1 if v == "none" else kernel_copies for v in alt})
        if "selfprop" in variants and "none" in variants:
            full_alt = ["none", "selfprop", *SELFPROP_VARIANTS]
            every = bench_scene(n).run.thermo_every  # a segment's last step prints thermo
            # at least 10 updates of the density drive's held factors per segment, so that
            # each segment pays its share of them
            lo = 10 * _drive_scene(n, "selfprop_density").drive.density_every
            steps = -(-steps_for(disk_steps / alt_rounds, n, lo) // every) * every
            # the plain drive first: the base deck whose lines the others change
            decks = {v: deck_text(_drive_scene(n, v), steps) for v in ["selfprop", *full_alt[:1], *full_alt[2:]]}
            alt_times = run_alternating(root / "full-alternating", decks, data, segment_steps=steps, rounds=alt_rounds)
        for deck in ("full", "kernel", "kernel-alt"):
            base = times.get(f"{deck}-none")
            ref = times.get(f"{deck}-propel_self")
            for v in variants:
                if f"{deck}-{v}" not in times:
                    continue
                ts = times[f"{deck}-{v}"]
                ncopy = copies[f"{deck}-{v}"]
                row: dict[str, Any] = {
                    "N": n, "deck": deck, "driver": v, "copies": ncopy, "steps": ts[0].steps,
                    "cpu_ns": median(t.cpu_ns for t in ts), "wall_ns": median(t.wall_ns for t in ts),
                    "modify_frac": median(t.sections.get("Modify", math.nan) / t.loop_s for t in ts),
                }
                if ref is not None:
                    ratios = paired_ratios(ts, ref)
                    row["ratio_vs_propel_self"] = median(ratios)
                    row["ratio_range"] = spread(ratios)
                if base is not None and v != "none":
                    drive = [(t.cpu_ns - b.cpu_ns) / ncopy for t, b in zip(ts, base, strict=True)]
                    row["drive_cpu_ns"] = median(drive)
                    if ref is not None:
                        rc = copies[f"{deck}-propel_self"]
                        ref_drive = [(t.cpu_ns - b.cpu_ns) / rc for t, b in zip(ref, base, strict=True)]
                        dr = [x / y if y > 0 else math.nan for x, y in zip(drive, ref_drive, strict=True)]
                        row["drive_ratio_vs_propel_self"] = median(dr)
                        row["drive_ratio_range"] = spread(dr)
                rows.append(row)
        if "selfprop" in variants and "none" in variants:
            rows += _alternating_rows(n, "full-alt", alt_times, full_alt)
    res["rows"] = rows
    res["repeats"] = repeats
    res["v_rms"] = v_rms
    return finish(res)
