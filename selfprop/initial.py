"""Initial states: random sequential adsorption, lattices, explicit states; data files.

Every random choice comes from one ``numpy.random.Generator`` seeded by the scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from selfprop.errors import SceneError
from selfprop.mapping import LammpsParams
from selfprop.scene import Scene

Array = NDArray[np.float64]


@dataclass(frozen=True)
class State:
    positions: Array  # (N, 2)
    velocities: Array  # (N, 2)


class _Grid:
    """Cell list of side >= 2R holding at most 4 non-overlapping centres per cell."""

    SLOTS = 4

    def __init__(self, lx: float, ly: float, R: float, periodic: bool) -> None:
        self.lx, self.ly, self.periodic = lx, ly, periodic
        self.nx = max(1, int(lx // (2 * R)))
        self.ny = max(1, int(ly // (2 * R)))
        self.cx, self.cy = lx / self.nx, ly / self.ny
        # padded by one cell on each side so that neighbour look-ups need no bounds checks
        self.cells = np.full((self.nx + 2, self.ny + 2, self.SLOTS), -1, dtype=np.int64)
        self.fill = np.zeros((self.nx + 2, self.ny + 2), dtype=np.int64)

    def cell_of(self, p: Array) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        ix = np.minimum((p[:, 0] // self.cx).astype(np.int64), self.nx - 1) + 1
        iy = np.minimum((p[:, 1] // self.cy).astype(np.int64), self.ny - 1) + 1
        return ix, iy

    def insert(self, idx: int, ix: int, iy: int) -> None:
        k = self.fill[ix, iy]
        self.cells[ix, iy, k] = idx
        self.fill[ix, iy] = k + 1
        if self.periodic:
            # mirror into the padding so that wrapped neighbours are found directly
            for jx in {ix} | ({self.nx + 1} if ix == 1 else set()) | ({0} if ix == self.nx else set()):
                for jy in {iy} | ({self.ny + 1} if iy == 1 else set()) | ({0} if iy == self.ny else set()):
                    if (jx, jy) != (ix, iy):
                        kk = self.fill[jx, jy]
                        self.cells[jx, jy, kk] = idx
                        self.fill[jx, jy] = kk + 1

    def neighbours(self, ix: NDArray[np.int64], iy: NDArray[np.int64]) -> NDArray[np.int64]:
        """Indices (or -1) of the disks in the 3x3 cells around each candidate: (K, 36)."""
        off = np.array([-1, 0, 1])
        jx = (ix[:, None, None] + off[None, :, None]).repeat(3, axis=2)
        jy = (iy[:, None, None] + off[None, None, :]).repeat(3, axis=1)
        return self.cells[jx, jy].reshape(len(ix), -1)


def _min_image(d: Array, lx: float, ly: float) -> Array:
    d = d.copy()
    d[..., 0] -= lx * np.round(d[..., 0] / lx)
    d[..., 1] -= ly * np.round(d[..., 1] / ly)
    return d


def rsa_positions(
    n: int, lx: float, ly: float, R: float, rng: np.random.Generator, *,
    periodic: bool = False, max_attempts: int | None = None,
) -> Array:
    """Random sequential adsorption of n disks of radius R.

    Candidates are drawn in batches and tested against the placed disks through a cell
    list (vectorised), then against earlier candidates of the same batch in order, so the
    result is exactly sequential RSA on the candidate stream.
    """
    if periodic and (lx < 4 * R or ly < 4 * R):
        raise SceneError("box.L", min(lx, ly), "is too small for a periodic RSA box", "use a box of at least 4R")
    lo = 0.0 if periodic else R
    wx, wy = (lx, ly) if periodic else (lx - 2 * R, ly - 2 * R)
    if wx < 0 or wy < 0:
        raise SceneError("box.L", min(lx, ly), "leaves no room for a disk", "make the box larger than 2R")
    grid = _Grid(lx, ly, R, periodic)
    pos = np.empty((n, 2))
    placed = 0
    attempts = 0
    max_attempts = max_attempts if max_attempts is not None else 2000 * n + 100_000
    d2min = (2 * R) ** 2
    # positions of placed disks, with a far-away sentinel at index -1 for empty slots
    store = np.full((n + 1, 2), 1e30)
    while placed < n:
        if attempts > max_attempts:
            C = placed * math.pi * R * R / (lx * ly)
            raise SceneError(
                "disks.C", n * math.pi * R * R / (lx * ly),
                f"could not be reached by RSA ({placed} of {n} disks placed, C = {C:.3f}, after {attempts} trials)",
                'use init = "square" or "triangular", or lower C',
            )
        k = int(min(max(64, 2 * (n - placed)), 200_000))
        cand = np.column_stack([lo + wx * rng.random(k), lo + wy * rng.random(k)])
        attempts += k
        ix, iy = grid.cell_of(cand)
        nb = grid.neighbours(ix, iy)
        d = store[nb] - cand[:, None, :]
        if periodic:
            d = _min_image(d, lx, ly)
        ok = np.all(np.einsum("kjd,kjd->kj", d, d) >= d2min, axis=1)
        surv = np.flatnonzero(ok)
        if len(surv) == 0:
            continue
        sp = cand[surv]
        # conflicts among the survivors of this batch, resolved in candidate order
        from scipy.spatial import cKDTree

        box = (lx, ly) if periodic else None
        tree = cKDTree(np.mod(sp, (lx, ly)) if periodic else sp, boxsize=box)
        pairs = tree.query_pairs(2 * R, output_type="ndarray")
        accepted = np.ones(len(sp), dtype=bool)
        if len(pairs):
            later: dict[int, list[int]] = {}
            for a, b in pairs:
                i, j = (a, b) if a < b else (b, a)
                later.setdefault(int(j), []).append(int(i))
            for j in sorted(later):
                if any(accepted[i] for i in later[j]):
                    accepted[j] = False
        for p, pix, piy in zip(sp[accepted], ix[surv][accepted], iy[surv][accepted], strict=True):
            if placed >= n:
                break
            pos[placed] = p
            store[placed] = p
            grid.insert(placed, int(pix), int(piy))
            placed += 1
    return pos


def square_positions(n: int, lx: float, ly: float, R: float) -> Array:
    """n centres on a square lattice filling the box (rows of equal spacing)."""
    nx = math.ceil(math.sqrt(n * lx / ly))
    ny = math.ceil(n / nx)
    sx, sy = lx / nx, ly / ny
    if min(sx, sy) < 2 * R * (1 - 1e-12):
        raise SceneError("disks.N", n, f"does not fit a {nx}x{ny} square lattice in this box",
                         'lower C or use init = "triangular"')
    ii = np.arange(n)
    return np.column_stack([(ii % nx + 0.5) * sx, (ii // nx + 0.5) * sy])


def triangular_positions(n: int, lx: float, ly: float, R: float) -> Array:
    """n centres on a triangular lattice (rows along x, odd rows shifted by half a
    spacing), stretched to touch the walls; the fewest rows that fit are used."""
    for nrow in range(1, int(ly // (math.sqrt(3) * R)) + 2):
        ncol = math.ceil(n / nrow)
        a = (lx - 2 * R) / (ncol - 0.5) if ncol > 1 else math.inf
        h = (ly - 2 * R) / (nrow - 1) if nrow > 1 else math.inf
        if a < 2 * R * (1 - 1e-12):
            continue
        # nearest neighbours in adjacent rows are (a/2, h) apart
        if nrow > 1 and (min(a, lx) / 2) ** 2 + h**2 < (2 * R) ** 2 * (1 - 1e-12):
            break
        ii = np.arange(n)
        row, col = ii // ncol, ii % ncol
        ax = a if ncol > 1 else 0.0
        x = R + (col + 0.5 * (row % 2)) * ax if ncol > 1 else np.full(n, lx / 2)
        y = R + row * h if nrow > 1 else np.full(n, ly / 2)
        return np.column_stack([x, y])
    raise SceneError("disks.N", n, "does not fit a triangular lattice in this box", "lower C")


def initial_velocities(scene: Scene, n: int, rng: np.random.Generator) -> Array:
    """Random directions at the scene's speed, all at rest, or all identical (+x)."""
    mode, v0 = scene.disks.init_velocity, scene.disks.init_speed
    if mode == "rest":
        return np.zeros((n, 2))
    if mode == "uniform":
        return np.tile([v0, 0.0], (n, 1))
    phi = rng.uniform(0.0, 2.0 * math.pi, n)
    return v0 * np.column_stack([np.cos(phi), np.sin(phi)])


def check_overlaps(pos: Array, scene: Scene) -> None:
    """Explicit states: no disk may overlap a wall or another disk."""
    R, lx, ly = scene.disks.R, scene.box.lx, scene.box.ly
    periodic = scene.box.walls == "periodic"
    if not periodic:
        bad = np.flatnonzero((pos[:, 0] < R) | (pos[:, 0] > lx - R) | (pos[:, 1] < R) | (pos[:, 1] > ly - R))
        if len(bad):
            i = int(bad[0])
            raise SceneError(f"disks.positions[{i}]", pos[i].tolist(), f"overlaps a wall (R = {R:g}, box {lx:g} x {ly:g})",
                             "keep centres at least R from every wall")
    else:
        bad = np.flatnonzero((pos[:, 0] < 0) | (pos[:, 0] >= lx) | (pos[:, 1] < 0) | (pos[:, 1] >= ly))
        if len(bad):
            i = int(bad[0])
            raise SceneError(f"disks.positions[{i}]", pos[i].tolist(), "is outside the box", "give centres inside [0, L)")
    from scipy.spatial import cKDTree

    tree = cKDTree(np.mod(pos, (lx, ly)) if periodic else pos, boxsize=(lx, ly) if periodic else None)
    pairs = tree.query_pairs(2 * R * (1 - 1e-9), output_type="ndarray")
    if len(pairs):
        i, j = (int(x) for x in pairs[0])
        raise SceneError(f"disks.positions[{j}]", pos[j].tolist(), f"overlaps disk {i} at {pos[i].tolist()}",
                         f"keep centres at least 2R = {2 * R:g} apart")


def make_state(scene: Scene) -> State:
    rng = np.random.default_rng(scene.disks.seed)
    n, lx, ly, R = scene.N, scene.box.lx, scene.box.ly, scene.disks.R
    init = scene.init
    if init == "explicit":
        pos = np.asarray(scene.disks.positions, dtype=float)
        check_overlaps(pos, scene)
    elif init == "rsa":
        pos = rsa_positions(n, lx, ly, R, rng, periodic=scene.box.walls == "periodic")
    elif init == "square":
        pos = square_positions(n, lx, ly, R)
    else:
        pos = triangular_positions(n, lx, ly, R)
    if scene.disks.velocities is not None:
        vel = np.asarray(scene.disks.velocities, dtype=float)
    else:
        vel = initial_velocities(scene, n, rng)
    return State(pos, vel)


def write_data_file(path: Path, state: State, params: LammpsParams, title: str) -> None:
    """LAMMPS data file, atom_style sphere: id type diameter density x y z."""
    n = len(state.positions)
    lines = [
        f"LAMMPS data file: {title}",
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
    d, rho = params.diameter, params.density
    lines += [
        f"{i + 1} 1 {d:.17g} {rho:.17g} {x:.17g} {y:.17g} 0" for i, (x, y) in enumerate(state.positions)
    ]
    lines += ["", "Velocities", ""]
    lines += [f"{i + 1} {vx:.17g} {vy:.17g} 0 0 0 0" for i, (vx, vy) in enumerate(state.velocities)]
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)
