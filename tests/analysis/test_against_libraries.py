"""Each hand-written estimator against the library of the field that does the same job,
on the same series: the integrated autocorrelation time against emcee (the same Sokal
estimator: equal to rounding) and pymbar (another truncation: equal within its scatter),
the KS test of the speeds against scipy.stats (the statistic exactly, the tabulated
critical value against scipy's Monte Carlo null distribution), and the radial density and
the velocity correlation against freud.

Why the hand-written code stays (each library is checked, none replaces it):
* tau: emcee's ``integrated_time`` is the same computation (the tests find it equal to
  1e-12), so swapping it in would change no number and add a runtime dependency;
* the KS critical values: scipy has no closed form for a KS test whose scale is fitted from
  the sample; its ``goodness_of_fit`` finds the critical value by Monte Carlo, thousands of
  fits per call, where the analysis tests every frame of a run;
* the radial density: freud's RDF counts the same distances (equal counts here), but the
  density about the box centre divides by each annulus's area inside a box with walls,
  which freud does not compute;
* the velocity correlation: freud's CorrelationFunction gives the same C(r) in a periodic
  box, but a box with walls needs non-periodic distances and the pair counts per bin,
  which the analysis weights the frames by.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from selfprop.analysis import observables as ob
from selfprop.analysis.stats import integrated_autocorr_time


def ar1(n: int, phi: float, seed: int) -> np.ndarray:
    """An AR(1) series x_t = phi x_{t-1} + noise, of integrated time tau = (1 + phi) / (2 (1 - phi))."""
    rng = np.random.default_rng(seed)
    e = rng.normal(size=n)
    x = np.empty(n)
    x[0] = e[0] / math.sqrt(1 - phi * phi)
    for t in range(1, n):
        x[t] = phi * x[t - 1] + e[t]
    return x


# ------------------------------------------------------------------------------ tau
@pytest.mark.parametrize(("phi", "seed"), [(0.0, 1), (0.5, 2), (0.9, 3), (0.98, 4)])
def test_tau_equals_emcees_integrated_time(phi: float, seed: int) -> None:
    """emcee's tau is 1 + 2 sum rho (ours is 1/2 + sum rho), and its window M >= c tau_emcee
    is ours at c_ours = 2 c_emcee: with that, the two are one estimator. Ours is floored at
    1/2, the value of uncorrelated data, where noise makes the sum dip below it."""
    autocorr = pytest.importorskip("emcee.autocorr")
    x = ar1(20_000, phi, seed)
    ours = integrated_autocorr_time(x, c=5.0)
    theirs = float(autocorr.integrated_time(x, c=2.5, quiet=True)[0])
    assert 2 * ours == pytest.approx(max(theirs, 1.0), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize(("phi", "seed"), [(0.5, 5), (0.9, 6)])
def test_tau_agrees_with_pymbars_statistical_inefficiency(phi: float, seed: int) -> None:
    """pymbar's g = 1 + 2 tau_int, with its own truncation (the first negative C(t)): on
    long AR(1) series of known tau both lie within 5 % of the truth and of each other."""
    timeseries = pytest.importorskip("pymbar.timeseries")
    x = ar1(100_000, phi, seed)
    exact = (1 + phi) / (2 * (1 - phi))
    ours = integrated_autocorr_time(x)
    # fft=False: pymbar's FFT path needs statsmodels
    g = float(timeseries.statistical_inefficiency(x, fft=False))
    assert ours == pytest.approx(exact, rel=0.05)
    assert g / 2 == pytest.approx(exact, rel=0.05)
    assert ours == pytest.approx(g / 2, rel=0.05)


# ------------------------------------------------------------------------ KS test
def _maxwell_speeds(n: int, seed: int, s2: float = 1.7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.hypot(*rng.normal(scale=math.sqrt(s2), size=(2, n)))


@pytest.mark.parametrize(("n", "seed"), [(20, 1), (73, 2), (400, 3)])
def test_ks_statistic_equals_scipys(n: int, seed: int) -> None:
    """|v|^2 of a 2D Maxwell law is exponential, and KS is invariant under v -> v^2: our D
    of the speeds is scipy's KS statistic of |v|^2 against the exponential of the same mean."""
    from scipy import stats

    v = _maxwell_speeds(n, seed)
    ours = ob.maxwell_ks(v)
    theirs = stats.kstest(v**2, stats.expon(scale=float(np.mean(v**2))).cdf)
    assert ours.D == pytest.approx(theirs.statistic, rel=1e-12)


def test_ks_critical_value_against_scipys_null_distribution() -> None:
    """The 5 % point of Stephens' table (the scale fitted from the sample) against scipy's
    goodness_of_fit, which fits the exponential's scale to each of its Monte Carlo samples."""
    from scipy import stats

    n = 73  # the disks of the small test runs
    v = _maxwell_speeds(n, 7)
    res = stats.goodness_of_fit(stats.expon, v**2, known_params={"loc": 0.0}, statistic="ks", n_mc_samples=4000,
                                rng=np.random.default_rng(11))
    rn = math.sqrt(n)
    modified = (np.sort(res.null_distribution) - 0.2 / n) * (rn + 0.26 + 0.5 / rn)
    q95 = float(np.quantile(modified, 0.95))
    # the Monte Carlo 95 % point scatters by about 1.5 % at 4000 samples
    assert q95 == pytest.approx(ob.KS_CRITICAL[0.05], rel=0.04)
    # and the decision agrees with scipy's p-value on the same sample
    ours = ob.maxwell_ks(v)
    assert ours.D == pytest.approx(res.statistic, rel=1e-12)
    assert ours.rejects(0.05) == (res.pvalue < 0.05)


# ------------------------------------------------------------ freud: g(r), C(r)
def _gas(n: int, L: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(0, L, (n, 2)), rng.normal(size=(n, 2))


def _freud_points(pos: np.ndarray, L: float) -> np.ndarray:
    # freud's 2D boxes are centred on the origin, with z = 0
    return np.column_stack([pos - L / 2, np.zeros(len(pos))]).astype(np.float64)


def test_radial_density_counts_equal_freuds_rdf_about_the_centre() -> None:
    freud = pytest.importorskip("freud")
    L = 20.0
    pos, _ = _gas(600, L, 1)
    edges = np.linspace(0.0, 9.0, 19)
    prof = ob.radial_density(pos, (L, L), edges)
    box = freud.box.Box.square(L)
    box.periodic = (False, False, False)  # a box with walls
    rdf = freud.density.RDF(bins=len(edges) - 1, r_max=float(edges[-1]))
    rdf.compute(system=(box, _freud_points(pos, L)), query_points=np.zeros((1, 3)), reset=True)
    np.testing.assert_allclose(rdf.bin_edges, edges, atol=1e-5)  # freud keeps them in single precision
    counts = np.rint(prof.density * prof.area).astype(int)
    np.testing.assert_array_equal(counts, rdf.bin_counts)
    # inside the inscribed circle the annulus areas are the plain ones freud normalises by
    inner = edges[1:] <= L / 2
    np.testing.assert_allclose(prof.area[inner], np.pi * np.diff(edges**2)[inner], rtol=1e-12)


def test_annulus_areas_in_the_box_against_a_fine_grid() -> None:
    """The clipped areas (past L/2 the annuli leave the box), by counting grid points."""
    L, k = 10.0, 2000
    g = (np.arange(k) + 0.5) * L / k - L / 2
    r = np.hypot(*np.meshgrid(g, g)).ravel()
    edges = np.linspace(0.0, L / math.sqrt(2), 9)
    counted = np.histogram(r, bins=edges)[0] * (L / k) ** 2
    prof = ob.radial_density(np.array([[1.0, 1.0]]), (L, L), edges)
    np.testing.assert_allclose(prof.area, counted, rtol=2e-3)


def test_velocity_correlation_equals_freuds_correlation_function() -> None:
    """C(r) = <v_i . v_j> / <v^2>: freud correlates each velocity component over the same
    pairs, in a periodic box (minimum image both ways)."""
    freud = pytest.importorskip("freud")
    L = 16.0
    pos, vel = _gas(500, L, 2)
    vel[:, 0] += 0.4 * np.cos(2 * np.pi * pos[:, 1] / L)  # a shear wave: C(r) is not flat
    edges = np.linspace(0.0, 6.0, 13)
    ours = ob.velocity_correlation(pos, vel, edges, box=(L, L), periodic=(True, True))
    box = freud.box.Box.square(L)
    pts = _freud_points(pos, L)
    total = np.zeros(len(edges) - 1)
    for comp in range(2):
        cf = freud.density.CorrelationFunction(bins=len(edges) - 1, r_max=float(edges[-1]))
        cf.compute(system=(box, pts), values=vel[:, comp].astype(np.float64))
        total += np.asarray(cf.correlation, dtype=float)
        # freud counts each pair both ways
        np.testing.assert_array_equal(cf.bin_counts, 2 * ours.pairs)
    v2 = float(np.mean(np.sum(vel**2, axis=1)))
    np.testing.assert_allclose(ours.C, total / v2, rtol=1e-6, atol=1e-9)
