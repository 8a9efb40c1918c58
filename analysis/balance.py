"""The energy balance of a run from its thermo table: what the drive put in, what the
dashpots took out, and the change of the energy between, over a window of rows."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd


@dataclass(frozen=True)
class Balance:
    """Energy bookkeeping of a run from its thermo table."""

    injected: float  # integral of P_in dt
    dissipated: float  # integral of P_diss dt
    delta_E: float  # E(end) - E(start)

    @property
    def residual(self) -> float:
        """(injected - dissipated - delta_E) / throughput: 0 for exact integration.

        The throughput is the larger of the energy injected and dissipated: the two are
        equal in a steady state, and a run that mostly dissipates its initial kinetic
        energy is judged against that energy, not against a small injection."""
        scale = max(self.injected, self.dissipated)
        return (self.injected - self.dissipated - self.delta_E) / scale if scale > 0 else math.nan


def energy_balance(df: pd.DataFrame, t_start: float = 0.0) -> Balance:
    """:func:`balance_of` the thermo rows from t_start on."""
    rows = df[df["time"] >= t_start - 1e-12].reset_index(drop=True)
    if len(rows) < 2:
        raise ValueError(f"fewer than 2 thermo rows after t = {t_start}: run longer or print thermo more often")
    return balance_of(rows["time"].to_numpy(float), rows["E"].to_numpy(float),
                      rows["P_in_avg"].to_numpy(float), rows["P_diss_avg"].to_numpy(float))


def balance_of(time: np.ndarray, E: np.ndarray, p_in: np.ndarray, p_diss: np.ndarray) -> Balance:
    """Integrals of the interval-averaged powers over a window of samples.

    Each row's averages cover the interval since the previous row, so the integral is a
    sum of averages times interval lengths (rows 1.. cover [t_0, t_end]); it is exact
    when ``run.sample_every = 1`` and a sampled estimate otherwise."""
    dt = np.diff(time)
    return Balance(float(np.sum(p_in[1:] * dt)), float(np.sum(p_diss[1:] * dt)), float(E[-1] - E[0]))
