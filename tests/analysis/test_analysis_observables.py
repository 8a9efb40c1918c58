"""Observables on constructed cases whose answers are exact (or known to a stated error)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special, stats

from selfprop.analysis import observables as ob

CENTRE = (5.0, 5.0)


def ring_config(n: int = 60, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(0.5, 9.5, size=(n, 2))


def rotate(x: np.ndarray, omega: float, centre: tuple[float, float] = CENTRE) -> np.ndarray:
    d = x - np.asarray(centre)
    return omega * np.column_stack([-d[:, 1], d[:, 0]])


# ------------------------------------------------------------ order, momentum
@pytest.mark.parametrize("omega", [0.3, 2.0])
def test_rigid_rotation_has_order_one_and_known_momentum(omega: float) -> None:
    x = ring_config()
    v = rotate(x, omega)
    assert ob.order_parameter(x, v, CENTRE) == pytest.approx(1.0, abs=1e-12)
    assert ob.order_parameter(x, -v, CENTRE) == pytest.approx(-1.0, abs=1e-12)
    d2 = np.sum((x - np.asarray(CENTRE)) ** 2)
    assert ob.kinetic_momentum(x, v, CENTRE) == pytest.approx(omega * d2, rel=1e-12)


def test_uniform_translation_of_a_symmetric_set_has_no_momentum() -> None:
    x = np.array([[4.0, 5.0], [6.0, 5.0], [5.0, 4.0], [5.0, 6.0]])
    v = np.tile([1.0, 0.5], (4, 1))
    assert ob.kinetic_momentum(x, v, CENTRE) == pytest.approx(0.0, abs=1e-12)
    assert ob.order_parameter(x, v, CENTRE) == pytest.approx(0.0, abs=1e-12)


def test_random_directions_give_zero_order_within_its_stated_error() -> None:
    rng = np.random.default_rng(42)
    x = rng.uniform(0, 10, size=(400, 2))
    speed = rng.uniform(0.5, 2.0, size=400)
    orders = []
    for _ in range(400):
        th = rng.uniform(0, 2 * np.pi, size=400)
        v = speed[:, None] * np.column_stack([np.cos(th), np.sin(th)])
        orders.append(ob.order_parameter(x, v, CENTRE))
    noise = ob.order_parameter_noise(x, v, CENTRE)
    assert abs(orders[0]) < 4 * noise
    # the stated error is the true spread: compare within the spread's own uncertainty (3 sigma)
    spread = float(np.std(orders, ddof=1))
    assert spread == pytest.approx(noise, rel=3 / math.sqrt(2 * 399))
    assert abs(float(np.mean(orders))) < 4 * noise / math.sqrt(400)


def test_shapes_are_checked() -> None:
    with pytest.raises(ValueError, match=r"\(n, 2\)"):
        ob.order_parameter(np.zeros((3, 3)), np.zeros((3, 2)), CENTRE)


# --------------------------------------------------------------------- energy
def test_kinetic_energy_with_masses() -> None:
    v = np.array([[1.0, 0.0], [0.0, 2.0]])
    assert ob.kinetic_energy(v) == pytest.approx(2.5)
    assert ob.kinetic_energy(v, mass=np.array([2.0, 0.5])) == pytest.approx(0.5 * 2 + 0.5 * 0.5 * 4)


def test_elastic_energy_of_one_pair_and_one_wall_contact() -> None:
    Y, m, delta = 1.0e5, 2.0, 0.01
    pair = np.array([[3.0, 3.0], [3.0 + 1.0 - delta, 3.0]])
    assert ob.elastic_energy(pair, 0.5, Y, m, box=(10.0, 10.0)) == pytest.approx(0.5 * Y * m * delta**2)
    wall = np.array([[0.5 - delta, 5.0]])
    assert ob.elastic_energy(wall, 0.5, Y, m, box=(10.0, 10.0)) == pytest.approx(0.5 * Y * m * delta**2)
    corner = np.array([[10.0 - 0.5 + delta, 0.5 - delta]])
    assert ob.elastic_energy(corner, 0.5, Y, m, box=(10.0, 10.0)) == pytest.approx(Y * m * delta**2)
    apart = np.array([[3.0, 3.0], [4.1, 3.0]])
    assert ob.elastic_energy(apart, 0.5, Y, m, box=(10.0, 10.0)) == 0.0


def test_elastic_energy_across_a_periodic_boundary() -> None:
    Y, delta = 1.0e4, 0.02
    x = np.array([[0.2, 5.0], [10.0 - 0.8 + delta, 5.0]])  # 1 - delta apart through x = 0
    e = ob.elastic_energy(x, 0.5, Y, box=(10.0, 10.0), walls=(False, True))
    assert e == pytest.approx(0.5 * Y * delta**2)
    # with walls in x the pair does not touch, but the first disk overlaps its wall by 0.3
    e_walls = ob.elastic_energy(x, 0.5, Y, box=(10.0, 10.0), walls=(True, True))
    assert e_walls == pytest.approx(0.5 * Y * 0.3**2)


@pytest.mark.parametrize("walls", [(True, True), (False, False), (False, True)])
def test_elastic_energy_matches_brute_force(walls: tuple[bool, bool]) -> None:
    rng = np.random.default_rng(3)
    L = (8.0, 6.0)
    x = rng.uniform(0, 1, size=(150, 2)) * L
    r = rng.uniform(0.4, 0.6, size=150)
    Y = 100.0
    brute = 0.0
    for i in range(150):
        for j in range(i + 1, 150):
            d = x[i] - x[j]
            for k in range(2):
                if not walls[k]:
                    d[k] -= L[k] * round(d[k] / L[k])
            ov = r[i] + r[j] - math.hypot(*d)
            brute += 0.5 * Y * ov * ov if ov > 0 else 0.0
        for k in range(2):
            if walls[k]:
                for gap in (x[i, k], L[k] - x[i, k]):
                    ov = r[i] - gap
                    brute += 0.5 * Y * ov * ov if ov > 0 else 0.0
    assert ob.elastic_energy(x, r, Y, box=L, walls=walls) == pytest.approx(brute, rel=1e-12)


# ------------------------------------------------------- velocity distribution
def gaussian_velocities(n: int, rng: np.random.Generator, sigma: float = 1.7) -> np.ndarray:
    return rng.normal(0.0, sigma, size=(n, 2))


def test_ks_distance_agrees_with_scipy() -> None:
    rng = np.random.default_rng(5)
    s = ob.speeds(gaussian_velocities(300, rng))
    res = ob.maxwell_ks(s)
    ref = stats.kstest(s, lambda v: ob.maxwell_cdf(v, res.s2))
    assert res.D == pytest.approx(ref.statistic, rel=1e-12)


def test_maxwell_samples_pass_at_the_stated_rate() -> None:
    """The 5 % critical value (Stephens) is right for speeds with a fitted s^2: Monte Carlo."""
    rng = np.random.default_rng(8)
    trials, n = 2000, 80
    rejected = sum(ob.maxwell_ks(ob.speeds(gaussian_velocities(n, rng))).rejects(0.05) for _ in range(trials))
    rate = rejected / trials
    assert rate == pytest.approx(0.05, abs=4 * math.sqrt(0.05 * 0.95 / trials))


@pytest.mark.parametrize(
    "make",
    [
        lambda rng, n: np.full(n, 1.3),  # every disk at the same speed (a driven, undamped gas)
        lambda rng, n: rng.uniform(0.0, 2.0, n),  # flat speed distribution
        lambda rng, n: np.abs(rng.normal(2.0, 0.3, n)),  # peaked away from zero
    ],
)
def test_non_maxwell_samples_fail(make: object) -> None:
    rng = np.random.default_rng(9)
    s = make(rng, 400)  # type: ignore[operator]
    assert ob.maxwell_ks(s).rejects(0.01)


def test_kurtosis_is_three_for_maxwell_and_one_and_a_half_for_one_speed() -> None:
    rng = np.random.default_rng(11)
    v = gaussian_velocities(200_000, rng)
    # the sample kurtosis of a Gaussian has standard deviation sqrt(24 / n)
    assert ob.velocity_kurtosis(v) == pytest.approx(3.0, abs=4 * math.sqrt(24 / 400_000))
    th = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ring = 2.5 * np.column_stack([np.cos(th), np.sin(th)])
    assert ob.velocity_kurtosis(ring) == pytest.approx(1.5, rel=1e-12)


def test_maxwell_pdf_is_normalised() -> None:
    v = np.linspace(0, 40, 200_001)
    assert np.trapezoid(ob.maxwell_pdf(v, 3.0), v) == pytest.approx(1.0, rel=1e-8)


# ------------------------------------------------------------ density profile
def test_disk_rectangle_area_exact_cases() -> None:
    a, b = 3.0, 2.0
    assert ob.disk_rectangle_area(np.array([1.5]), a, b)[0] == pytest.approx(math.pi * 1.5**2)
    assert ob.disk_rectangle_area(np.array([10.0]), a, b)[0] == pytest.approx(4 * a * b)
    # a square's inscribed-to-circumscribed range: disk minus four circular segments
    h, r = 2.0, 2.5
    segment = r * r * math.acos(h / r) - h * math.sqrt(r * r - h * h)
    assert ob.disk_rectangle_area(np.array([r]), h, h)[0] == pytest.approx(math.pi * r * r - 4 * segment, rel=1e-12)


def test_uniform_density_gives_a_flat_profile() -> None:
    rng = np.random.default_rng(13)
    box = (15.0, 10.0)
    n = 200_000
    x = rng.uniform(0, 1, size=(n, 2)) * box
    prof = ob.radial_density(x, box)
    ok = prof.area > 1.0  # the corner annuli are tiny; their counts are few but still Poisson
    expected = n / (box[0] * box[1])
    pull = (prof.density[ok] - expected) / prof.err[ok]
    # chi^2 of a flat profile with Poisson errors: mean 1 per bin
    assert float(np.mean(pull**2)) == pytest.approx(1.0, abs=4 * math.sqrt(2 / ok.sum()))
    assert np.all(np.abs(pull) < 5)


def test_lattice_density_is_flat_out_to_the_corners() -> None:
    h = 0.05
    g = np.arange(h / 2, 10.0, h)
    x = np.array(np.meshgrid(g, g)).reshape(2, -1).T
    prof = ob.radial_density(x, (10.0, 10.0), edges=np.linspace(0, 7.0, 15))
    assert prof.density == pytest.approx(np.full(14, 1 / h**2), rel=0.01)


# ------------------------------------------------------------ velocity field
def test_velocity_field_of_a_rotation_is_the_rotation_at_each_cell_mean() -> None:
    x = ring_config(500, seed=2)
    v = rotate(x, 1.5)
    field = ob.velocity_field(x, v, (10.0, 10.0), (5, 4))
    ix = np.clip((x[:, 0] / 10 * 5).astype(int), 0, 4)
    iy = np.clip((x[:, 1] / 10 * 4).astype(int), 0, 3)
    for j in range(4):
        for i in range(5):
            sel = (ix == i) & (iy == j)
            assert field.count[j, i] == sel.sum()
            if sel.any():
                want = rotate(x[sel].mean(axis=0, keepdims=True), 1.5)[0]
                assert (field.u[j, i], field.v[j, i]) == pytest.approx(tuple(want), abs=1e-12)
            else:
                assert math.isnan(field.u[j, i])
    assert field.x == pytest.approx([1, 3, 5, 7, 9])


# ------------------------------------------------------ velocity correlations
def test_uniform_flow_is_correlated_everywhere() -> None:
    x = ring_config(200, seed=4)
    v = np.tile([0.3, -0.4], (200, 1))
    vc = ob.velocity_correlation(x, v, np.linspace(0, 5, 11))
    assert vc.C[vc.pairs > 0] == pytest.approx(1.0)
    assert math.isnan(ob.correlation_length(vc.r, vc.C))


def test_three_disks_by_hand() -> None:
    x = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 3.0]])
    v = np.array([[1.0, 0.0], [1.0, 0.0], [-1.0, 0.0]])
    vc = ob.velocity_correlation(x, v, np.array([0.0, 2.0, 4.0]))
    # pairs: (0,1) at 1 with v.v = 1; (0,2) at 3 and (1,2) at sqrt(10) with v.v = -1; <v^2> = 1
    assert vc.pairs.tolist() == [1, 2]
    assert vc.C == pytest.approx([1.0, -1.0])


def test_plane_wave_gives_bessel_j0() -> None:
    """v = cos(k x) y-hat on a fine periodic lattice: C(r) = <cos(k r cos phi)>_phi = J0(k r)."""
    L, h = 20.0, 0.25
    k = 2 * np.pi / 10.0
    g = np.arange(0, L, h)
    x = np.array(np.meshgrid(g, g)).reshape(2, -1).T
    v = np.column_stack([np.zeros(len(x)), np.cos(k * x[:, 0])]) * math.sqrt(2)
    edges = np.linspace(0.5, 4.0, 8)
    vc = ob.velocity_correlation(x, v, edges, box=(L, L), periodic=(True, True))
    assert vc.C == pytest.approx(special.j0(k * vc.r), abs=0.03)


def test_correlation_length_of_an_exponential() -> None:
    r = np.linspace(0.05, 10, 200)
    assert ob.correlation_length(r, np.exp(-r / 2.3)) == pytest.approx(2.3, rel=1e-3)
    # neighbours already uncorrelated: the length falls between 0 and the first bin
    assert 0 < ob.correlation_length(np.array([1.0, 2.0]), np.array([0.1, 0.0])) < 1.0


def test_velocity_correlation_input_errors() -> None:
    x = ring_config(10)
    with pytest.raises(ValueError, match="increasing"):
        ob.velocity_correlation(x, x, np.array([1.0, 0.5]))
    with pytest.raises(ValueError, match="box"):
        ob.velocity_correlation(x, x, np.array([0.0, 1.0]), periodic=(True, True))
