"""What a scene costs the machine, checked before anything is allocated: the memory of
its initial state and LAMMPS run, and LAMMPS's neighbour bins, whose count follows the
box, not the disks. Scene validation calls :func:`check_memory`; the deck writes the
neighbour skin it assumes."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from selfprop.errors import SceneError

if TYPE_CHECKING:  # annotations only: the scene's validation calls this module
    from selfprop.scene import Scene


def neighbor_skin(scene: Scene) -> float:
    """Skin of the neighbour list: 0.3 disk diameters (see docs/benchmarks.md)."""
    return 0.3 * 2.0 * scene.disks.R


#: bytes per disk while a deck is made and run, the largest of the moments: the
#: initial state as arrays and as Python floats and data-file lines (measured with
#: tracemalloc for 9e4 disks: 680 B), then the LAMMPS atom (287 B, docs/benchmarks.md);
#: rounded up to cover the RSA grid and the allocator
BYTES_PER_DISK = 1200
#: LAMMPS bins the box for its neighbour lists into squares of half the neighbour cutoff
#: (2R + skin), whatever few disks the box holds, and refuses more than 2^31 - 1 bins
#: ("Too many neighbor bins"). Measured: 30 disks take 462 MB more in L = 5000 than in
#: L = 50 (peak RSS of lmp, 5.9e7 bins), 7.8 B per bin
BYTES_PER_BIN = 8
MAX_BINS = 2**31 - 1


def neighbor_bins(scene: Scene) -> tuple[float, float]:
    """(number, side) of the LAMMPS neighbour bins of the scene's box (a float: it may be huge)."""
    size = 0.5 * (2 * scene.disks.R + neighbor_skin(scene))
    # the bins cover the box and a margin of ghost bins on each side
    return (scene.box.lx / size + 4) * (scene.box.ly / size + 4), size


def available_memory() -> int:
    """Bytes of memory this machine can give now (MemAvailable), or its total."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))


def check_memory(scene: Scene) -> None:
    """Refuse, before anything is allocated, a scene whose initial state or LAMMPS run
    needs more memory than this machine has, naming the number and the fix."""
    bins, size = neighbor_bins(scene)
    box_key = "box.L" if scene.box.L is not None else ("box.Lx" if scene.box.lx >= scene.box.ly else "box.Ly")
    box_value = scene.box.L if scene.box.L is not None else max(scene.box.lx, scene.box.ly)
    disks = BYTES_PER_DISK * scene.N
    need = disks + BYTES_PER_BIN * bins
    have = available_memory()
    if need > have:
        if disks >= BYTES_PER_BIN * bins:
            key, value = ("disks.C", scene.disks.C) if scene.disks.N is None else ("disks.N", scene.disks.N)
            what, fix = f"{scene.N} disks", "lower N (or C), or run on a machine with more memory"
        else:
            key, value = box_key, box_value
            what, fix = f"{bins:.3g} neighbour bins of LAMMPS", "use a smaller box, or a machine with more memory"
        raise SceneError(key, value, f"needs about {need / 2**30:.3g} GiB of memory ({what}), more than the "
                         f"{have / 2**30:.3g} GiB available", fix)
    if bins > MAX_BINS:
        raise SceneError(box_key, box_value,
                         f"needs {bins:.3g} neighbour bins of LAMMPS (squares of side {size:g}), "
                         f"more than the {MAX_BINS} it allows", "use a smaller box")
