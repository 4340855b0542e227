"""Calibration of the tyre's μF_z against the paper's Hopf speeds (Sect. 2.3: 14 and 33 m/s).

The paper gives neither μ nor F_z. No single μF_z reproduces both Hopf speeds (docs/model.md):
the default fits both in the least-squares sense on ``log u`` — it minimises
``(ln(u_1/14))² + (ln(u_2/33))²`` over μF_z with the SWS Hopf speeds of
:func:`shimmy_ros.core.stability.hopf_points` — and ``tyre.mu`` is that value divided by
``tyre.F_z``. ``method="lower"`` matches the lower speed (14 m/s) exactly instead.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass

from scipy.optimize import brentq, minimize_scalar

from shimmy_ros.core.errors import ConfigError
from shimmy_ros.core.params import Config
from shimmy_ros.core.stability import hopf_points

PAPER_HOPF_SPEEDS = (14.0, 33.0)  # m/s, Sect. 2.3 / Fig. 4
PAPER_BAND_HZ = (5.9, 6.2)  # Sect. 2.2


@dataclass(frozen=True)
class Calibration:
    method: str
    mu_Fz: float  # N
    mu: float  # for the configuration's tyre.F_z
    F_z: float  # N
    hopf_speeds: tuple[float, ...]  # m/s, model with the calibrated value
    hopf_frequencies: tuple[float, ...]  # Hz
    paper_hopf_speeds: tuple[float, float] = PAPER_HOPF_SPEEDS
    paper_band_hz: tuple[float, float] = PAPER_BAND_HZ

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def _with_mu_fz(cfg: Config, mu_fz: float) -> Config:
    # bypasses the range check of tyre.mu on purpose: the search may visit large values
    return dataclasses.replace(cfg, tyre=dataclasses.replace(cfg.tyre, mu=mu_fz / cfg.tyre.F_z))


def _hopf(cfg: Config, mu_fz: float) -> list[float]:
    c = _with_mu_fz(cfg, mu_fz)
    return [h.speed for h in hopf_points(c, "sws", 0.5, 150.0, 300)]


def calibrate(cfg: Config, method: str = "lsq") -> Calibration:
    """μF_z for the SWS of ``cfg`` (other parameters as configured)."""
    lo, hi = 200.0, 20000.0

    def cost(m: float) -> float:
        h = _hopf(cfg, m)
        if len(h) < 2:
            return 1e3 + abs(m - 3000.0) * 1e-3  # no unstable band: steer back into the range
        return math.log(h[0] / PAPER_HOPF_SPEEDS[0]) ** 2 + math.log(h[1] / PAPER_HOPF_SPEEDS[1]) ** 2

    if method == "lsq":
        # coarse scan to find the basin, then bounded refinement
        grid = [lo * (hi / lo) ** (i / 60) for i in range(61)]
        best = min(grid, key=cost)
        i = grid.index(best)
        res = minimize_scalar(cost, bounds=(grid[max(i - 1, 0)], grid[min(i + 1, 60)]), method="bounded",
                              options={"xatol": 1e-6})
        m = float(res.x)
    elif method == "lower":
        def g(mm: float) -> float:
            h = _hopf(cfg, mm)
            return (h[0] - PAPER_HOPF_SPEEDS[0]) if len(h) >= 1 else 1e3

        grid = [lo * (hi / lo) ** (i / 400) for i in range(401)]
        vals = [g(x) for x in grid]
        for a, b, va, vb in zip(grid, grid[1:], vals, vals[1:], strict=False):
            if va < 1e3 and vb < 1e3 and va * vb < 0:
                m = float(brentq(g, a, b, xtol=1e-8))
                break
        else:
            raise ConfigError("calibration 'lower': no mu*F_z puts a Hopf speed at 14 m/s")
    else:
        raise ConfigError(f"calibration method = {method!r} is not allowed: one of 'lsq', 'lower'")
    c = _with_mu_fz(cfg, m)
    hp = hopf_points(c, "sws", 0.5, 150.0, 300)
    return Calibration(method, m, m / cfg.tyre.F_z, cfg.tyre.F_z, tuple(h.speed for h in hp),
                       tuple(h.frequency for h in hp))
