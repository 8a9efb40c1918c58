"""Initial states: random sequential adsorption, lattices, explicit states; data files.

Every random choice is seeded by the scene. Positions and velocities draw from two
independent streams spawned from ``disks.seed``, so the velocities do not depend on
how many RSA candidates the positions consumed.

Reach of each generator in a box with walls (centres at least R from every wall):

* RSA saturates near C = 0.547 in an infinite plane and approaches it algebraically
  slowly; a scene may ask for up to ``RSA_MAX_C`` = 0.52 (reached for 5 of 5 seeds at
  L = 20, 25 and 40, in under a second each). Walls lower the reach of small boxes
  (about 0.50 at L = 10-15): there :func:`rsa_positions` fails with the C it reached;
* the square lattice holds floor(Lx/2R) * floor(Ly/2R) disks: C = pi/4 exactly when
  L/2R is an integer, less otherwise (:func:`selfprop.packing.square_capacity`);
* the triangular lattice approaches 0.907 only in large boxes (:func:`selfprop.packing.triangular_capacity`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from selfprop.errors import SceneError
from selfprop.files import write_text
from selfprop.layout import DUMP_NAME
from selfprop.mapping import LammpsParams
from selfprop.packing import check_overlaps, square_positions, triangular_positions
from selfprop.scene import Scene, plain_text

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: relative slack on lattice spacing tests: a lattice of disks exactly in contact is allowed


@dataclass(frozen=True)
class State:
    positions: Array  # (N, 2)
    velocities: Array  # (N, 2)


def _streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent generators for positions and velocities."""
    pos_seq, vel_seq = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(pos_seq), np.random.default_rng(vel_seq)


# ------------------------------------------------------------------------ RSA
#: slots per RSA cell to start with (a dense box of cells of side 2R never needs more than 4)
_START_SLOTS = 4


def grid_cells(n: int) -> int:
    """Most cells of the RSA grid for n disks."""
    return 4 * max(n, 1) + 16


class _Grid:
    """Cell list of placed disks; cells have sides >= 2R, so overlaps lie in the 3x3 block.

    The grid is sized by the number of disks, not by the box: a sparse box (a few disks
    in L = 2e4) gets about 4n cells of side above 2R instead of (L/2R)^2 empty ones
    (11.9 GiB for 30 disks there). Slots per cell grow with the fullest cell, up to the
    geometric bound, so memory stays O(n) whatever the box. The cells only speed up the
    overlap test: which candidates are accepted does not depend on them."""

    def __init__(self, lx: float, ly: float, R: float, periodic: bool, n: int = 0) -> None:
        self.periodic = periodic
        nx, ny = max(1, int(lx // (2 * R))), max(1, int(ly // (2 * R)))
        most = grid_cells(n)
        if nx * ny > most:
            shrink = math.sqrt(nx * ny / most)
            nx, ny = max(1, int(nx / shrink)), max(1, int(ny / shrink))
            # a long thin box: one axis clipped at one cell, the other takes the rest
            nx, ny = min(nx, max(1, most // ny)), min(ny, max(1, most // nx))
        self.nx, self.ny = nx, ny
        self.cx, self.cy = lx / self.nx, ly / self.ny
        # Two centres in one half-open square of side 2R/sqrt(2) are closer than 2R, so a
        # cell holds at most one disk per such sub-square.
        sub = 2 * R / math.sqrt(2)
        self.max_slots = math.ceil(self.cx / sub) * math.ceil(self.cy / sub)
        self.slots = min(self.max_slots, _START_SLOTS)
        self.cells = np.full((self.nx * self.ny, self.slots), -1, dtype=np.int64)
        self.fill = np.zeros(self.nx * self.ny, dtype=np.int64)

    def cell_of(self, p: Array) -> tuple[IntArray, IntArray]:
        ix = np.clip((p[:, 0] // self.cx).astype(np.int64), 0, self.nx - 1)
        iy = np.clip((p[:, 1] // self.cy).astype(np.int64), 0, self.ny - 1)
        return ix, iy

    def clear(self, cand: Array, placed: Array, d2min: float, lx: float, ly: float) -> NDArray[np.bool_]:
        """For each candidate: True if it overlaps no placed disk."""
        ix, iy = self.cell_of(cand)
        ok = np.ones(len(cand), dtype=bool)
        used = int(self.fill.max(initial=0))
        for dx in (-1, 0, 1):
            jx = ix + dx
            # walls: clipping repeats a cell already tested, which is harmless
            jx = jx % self.nx if self.periodic else np.clip(jx, 0, self.nx - 1)
            for dy in (-1, 0, 1):
                jy = iy + dy
                jy = jy % self.ny if self.periodic else np.clip(jy, 0, self.ny - 1)
                cell = jx * self.ny + jy
                for s in range(used):
                    idx = self.cells[cell, s]
                    d = placed[idx] - cand
                    if self.periodic:
                        d[:, 0] -= lx * np.round(d[:, 0] / lx)
                        d[:, 1] -= ly * np.round(d[:, 1] / ly)
                    hit = (idx >= 0) & (np.einsum("kd,kd->k", d, d) < d2min)
                    ok &= ~hit
        return ok

    def insert(self, first: int, p: Array) -> None:
        """Add disks first, first+1, ... at positions p (vectorised over shared cells)."""
        if len(p) == 0:
            return
        ix, iy = self.cell_of(p)
        cid = ix * self.ny + iy
        order = np.argsort(cid, kind="stable")
        cs = cid[order]
        starts = np.flatnonzero(np.r_[True, cs[1:] != cs[:-1]])
        counts = np.diff(np.r_[starts, len(cs)])
        rank = np.arange(len(cs)) - np.repeat(starts, counts)
        slot = self.fill[cs] + rank
        need = int(slot.max()) + 1
        if need > self.max_slots:
            raise RuntimeError("RSA cell list overflow: placed disks overlap (a bug in rsa_positions)")
        if need > self.slots:
            grow = min(self.max_slots, max(need, 2 * self.slots))
            self.cells = np.pad(self.cells, ((0, 0), (0, grow - self.slots)), constant_values=-1)
            self.slots = grow
        self.cells[cs, slot] = first + order
        self.fill[cs[starts]] += counts


def _first_come(sp: Array, R: float, lx: float, ly: float, periodic: bool) -> NDArray[np.bool_]:
    """Which candidates survive, in order, against earlier accepted ones of the same batch."""
    from scipy.spatial import cKDTree

    accepted = np.ones(len(sp), dtype=bool)
    if len(sp) < 2:
        return accepted
    tree = cKDTree(np.mod(sp, (lx, ly)) if periodic else sp, boxsize=(lx, ly) if periodic else None)
    pairs = tree.query_pairs(2 * R * (1 - 1e-15), output_type="ndarray")
    if len(pairs) == 0:
        return accepted
    pairs = np.sort(pairs, axis=1)
    pairs = pairs[np.lexsort((pairs[:, 0], pairs[:, 1]))]
    # walk the later member of each conflicting pair in candidate order: few per batch
    js, starts = np.unique(pairs[:, 1], return_index=True)
    ends = np.r_[starts[1:], len(pairs)]
    for j, a, b in zip(js.tolist(), starts.tolist(), ends.tolist(), strict=True):
        if accepted[pairs[a:b, 0]].any():
            accepted[j] = False
    return accepted


#: survivors per batch, as a fraction of the disks the free area holds: keeps
#: within-batch conflicts (resolved one by one) to a few per cent
_BATCH_FILL = 0.1
_MAX_BATCH = 1 << 17


def rsa_positions(
    n: int, lx: float, ly: float, R: float, rng: np.random.Generator, *,
    periodic: bool = False, max_attempts: int | None = None,
) -> Array:
    """Random sequential adsorption of n disks of radius R.

    Candidates are the rows of ``rng.random((K, 2))`` scaled to the region where centres
    may lie (at least R from each wall, or the whole periodic box). Each is accepted if
    it overlaps no disk accepted before it. Candidates are tested in batches (against the
    placed disks through a cell list, then against earlier accepted candidates of their
    batch), and batching does not change the result: it is exactly sequential RSA on the
    candidate stream. Raises SceneError when n disks are not placed in max_attempts trials.
    """
    if periodic and (lx < 4 * R or ly < 4 * R):
        raise SceneError("box.L", min(lx, ly), "is too small for a periodic RSA box", "use a box of at least 4R")
    lo = 0.0 if periodic else R
    wx, wy = (lx, ly) if periodic else (lx - 2 * R, ly - 2 * R)
    if wx < 0 or wy < 0:
        raise SceneError("box.L", min(lx, ly), "leaves no room for a disk", "make the box larger than 2R")
    max_attempts = max_attempts if max_attempts is not None else 20_000 * n + 2_000_000
    grid = _Grid(lx, ly, R, periodic, n)
    pos = np.zeros((n, 2))
    d2min = (2 * R) ** 2
    per_batch = max(16, int(_BATCH_FILL * max(wx * wy, 1.0) / (math.pi * (2 * R) ** 2)))
    placed = attempts = 0
    p_acc = 1.0
    while placed < n:
        if attempts >= max_attempts:
            c_placed = placed * math.pi * R * R / (lx * ly)
            raise SceneError(
                "disks.C", round(n * math.pi * R * R / (lx * ly), 6),
                f"is out of RSA's reach in this box ({placed} of {n} disks placed, C = {c_placed:.3f}, "
                f"after {attempts} trials)",
                'use init = "square" or "triangular", or lower C',
            )
        want = min(n - placed, per_batch)
        k = int(min(_MAX_BATCH, max_attempts - attempts, max(64, math.ceil(1.2 * want / p_acc))))
        u = rng.random((k, 2))
        cand = np.column_stack([lo + wx * u[:, 0], lo + wy * u[:, 1]])
        attempts += k
        surv = np.flatnonzero(grid.clear(cand, pos, d2min, lx, ly))
        sp = cand[surv]
        new = sp[_first_come(sp, R, lx, ly, periodic)][: n - placed]
        # acceptance rate, floored so that one empty batch does not blow up the next
        p_acc = max(len(new) / k, 0.25 / k)
        pos[placed : placed + len(new)] = new
        grid.insert(placed, new)
        placed += len(new)
    return pos


# ------------------------------------------------------------------ velocities
def two_vortices(positions: Array, lx: float, ly: float, speed: float) -> Array:
    """Two counter-rotating rigid rotations, one about the centre of each half of the box
    along its long axis (x when Lx >= Ly): counter-clockwise in the lower half (x < Lx/2,
    or y < Ly/2), clockwise in the upper one. Each turns at the angular speed that gives
    ``speed`` on the largest circle the half holds (radius half the half's shorter side).

    The senses are those of two meshing gears: along the line between the halves both move
    the same way, so the field has no shear there, and the two angular momenta about the
    box centre cancel for a mirror-symmetric placement."""
    p = np.asarray(positions, dtype=float)
    along_x = lx >= ly
    long_side, short_side = (lx, ly) if along_x else (ly, lx)
    omega = speed / (0.5 * min(0.5 * long_side, short_side))
    axis = 0 if along_x else 1
    upper = p[:, axis] >= 0.5 * long_side
    centre = np.zeros_like(p)
    centre[:, axis] = np.where(upper, 0.75, 0.25) * long_side
    centre[:, 1 - axis] = 0.5 * short_side
    d = p - centre
    sense = np.where(upper, -1.0, 1.0)
    return (omega * sense)[:, None] * np.column_stack([-d[:, 1], d[:, 0]])


def initial_velocities(scene: Scene, n: int, rng: np.random.Generator, positions: Array) -> Array:
    """Random directions at the scene's speed (nonzero), all at rest, all identical (+x), or
    two counter-rotating vortices (:func:`two_vortices`)."""
    mode, v0 = scene.disks.init_velocity, scene.disks.init_speed
    if mode == "rest":
        return np.zeros((n, 2))
    if mode == "uniform":
        return np.tile([v0, 0.0], (n, 1))
    if mode == "two_vortices":
        return two_vortices(positions, scene.box.lx, scene.box.ly, v0)
    phi = rng.uniform(0.0, 2.0 * math.pi, n)
    return v0 * np.column_stack([np.cos(phi), np.sin(phi)])


def last_dump_frame(path: Path) -> tuple[int, State]:
    """The step and the state (positions, velocities, by atom id) of the last frame of a
    selfprop run's dump, read from the end of the file: a run's final state."""
    with open(path, "rb") as fh:
        fh.seek(0, 2)
        end = fh.tell()
        size, tail = 1 << 16, b""
        while True:
            start = max(0, end - size)
            fh.seek(start)
            tail = fh.read(end - start)
            at = tail.rfind(b"ITEM: TIMESTEP")
            if at >= 0 or start == 0:
                break
            size *= 4
    if at < 0:
        raise SceneError("disks.from_run", str(path.parent), f"has a dump without frames ({path.name})",
                         "give a finished run whose dump holds its final frame")
    lines = tail[at:].decode("ascii", errors="replace").splitlines()
    try:
        step, n = int(lines[1]), int(lines[3])
        columns = lines[8].split()[2:]
        rows = np.array([ln.split() for ln in lines[9 : 9 + n]], dtype=float).reshape(n, len(columns))
    except (IndexError, ValueError):
        raise SceneError("disks.from_run", str(path.parent), f"has a last frame in {path.name} that is cut off or "
                         "damaged", "give a run that finished (its last frame complete)") from None
    col = {c: k for k, c in enumerate(columns)}
    order = np.argsort(rows[:, col["id"]], kind="stable")
    rows = rows[order]
    return step, State(rows[:, [col["x"], col["y"]]].copy(), rows[:, [col["vx"], col["vy"]]].copy())


def make_state(scene: Scene) -> State:
    """Positions and velocities of the scene's initial state (validated, seeded)."""
    pos_rng, vel_rng = _streams(scene.disks.seed)
    n, lx, ly, R = scene.N, scene.box.lx, scene.box.ly, scene.disks.R
    init = scene.init
    if init == "from_run":
        assert scene.disks.from_run is not None  # scene.validate
        _, state = last_dump_frame(Path(scene.disks.from_run) / DUMP_NAME)
        if len(state.positions) != n:
            raise SceneError("disks.from_run", scene.disks.from_run, f"ends with {len(state.positions)} disks in its "
                             f"dump where its scene has {n}", "give a run whose dump holds every disk")
        # no overlap check: a running granular system holds contacts (small overlaps) at every step
        return state
    if init == "explicit":
        pos = np.asarray(scene.disks.positions, dtype=float).reshape(-1, 2)
        check_overlaps(pos, R, lx, ly, periodic=scene.box.periodic)
    elif init == "rsa":
        pos = rsa_positions(n, lx, ly, R, pos_rng, periodic=scene.box.periodic)
    elif init == "square":
        pos = square_positions(n, lx, ly, R)
    else:
        pos = triangular_positions(n, lx, ly, R)
    if scene.disks.velocities is not None:
        vel = np.asarray(scene.disks.velocities, dtype=float).reshape(-1, 2)
    else:
        vel = initial_velocities(scene, n, vel_rng, pos)
    return State(pos, vel)


# ------------------------------------------------------------------ data file
def write_data_file(path: Path, state: State, params: LammpsParams, title: str) -> None:
    """LAMMPS data file, atom_style sphere: id type diameter density x y z; velocities."""
    n = len(state.positions)
    lines = [
        f"LAMMPS data file: {plain_text(title)}",
        "",
        f"{n} atoms",
        "1 atom types",
        "",
        f"{params.xlo:.17g} {params.xhi:.17g} xlo xhi",
        f"{params.ylo:.17g} {params.yhi:.17g} ylo yhi",
        "-0.5 0.5 zlo zhi",
        "",
        "Atoms # sphere",
        "",
    ]
    d = params.diameter
    rho = params.density
    # Python floats, not NumPy scalars: formatting those is ten times slower (a fresh
    # sweep step's data file went from 3.3 to 1.0 ms at 400 disks)
    head = f"1 {d:.17g} {rho:.17g}"
    lines += [f"{i} {head} {x:.17g} {y:.17g} 0" for i, (x, y) in enumerate(np.asarray(state.positions).tolist(), 1)]
    lines += ["", "Velocities", ""]
    lines += [f"{i} {vx:.17g} {vy:.17g} 0 0 0 0" for i, (vx, vy) in enumerate(np.asarray(state.velocities).tolist(), 1)]
    write_text(path, "\n".join(lines) + "\n")
