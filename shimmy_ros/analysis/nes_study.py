"""NES design studies on the single wheel: ε (Eq. 23) over (K_NES, C_NES) at one speed (the paper's
optimisation of Sect. 3.2.1 / 3.3, Figs. 10-11) and its robustness to the linear stiffness and damping
uncertainties δk_s, δζ_s of Eq. 25 (Sect. 3.4, Fig. 12).

ε of one run = its steady amplitude (Eq. 24, transient rule of
:class:`shimmy_ros.analysis.steady_state.SteadyStateRule`) over the steady amplitude of the same
wheel without NES at the same speed (the LCO, which does not depend on the initial condition).
Because the NES system has coexisting attractors, ε depends on the initial condition: every study
runs a set ``theta0s`` (θ'(0) = 0, e_y(0) = 0) and reports ε per θ0, plus the fraction of those θ0
that reach a low-amplitude solution (ε < ``eps_good``) — a one-dimensional stand-in for the basin
size A_BOA of Fig. 10. Grids are small by default; pass your own arrays for finer ones.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shimmy_ros.analysis.progress import progress_bar
from shimmy_ros.analysis.steady_state import FloatSeq, SteadyStateRule, settle
from shimmy_ros.analysis.tables import Table, write_json
from shimmy_ros.core.model import sws_initial, sws_params
from shimmy_ros.core.params import Config

DEFAULT_OMEGA_S2 = tuple(float(x) for x in np.logspace(8.0, 9.5, 7))  # 1/(m s)^2
DEFAULT_ZETA_S = (1.0, 2.0, 3.9, 6.0, 9.0, 12.0, 18.0)  # 1/s
DEFAULT_DELTA_K = tuple(float(x) for x in np.linspace(0.0, 3000.0, 13))  # 1/s^2
DEFAULT_DELTA_ZETA = tuple(float(x) for x in np.linspace(-5.0, 5.0, 11))  # 1/s
DEFAULT_STUDY_THETA0 = (1e-3, 3e-3, 0.01)
EPS_GOOD = 0.5


def reference_amplitude(cfg: Config, u: float, rule: SteadyStateRule, theta0: float = 0.01) -> float:
    """Steady amplitude without NES at speed ``u`` (Eq. 24) [rad]: the denominator of Eq. 23."""
    X = sws_initial(theta0, 0.0, 0.0, cfg.nes.l)[None, :]
    P = sws_params(cfg, u, False)[None, :]
    st, cls = settle(X, P, rule.t_end, rule, rule.step(cfg), cfg.simulation.divergence_limit)
    return 0.0 if cls[0][0] == "equilibrium" else float(st.amplitude[0])


def _runs(cfgs: Sequence[Config], u: float, theta0s: FloatSeq, rule: SteadyStateRule,
          chunk: int, desc: str, progress: bool) -> tuple[np.ndarray, list[str], np.ndarray, np.ndarray]:
    """Fresh NES runs for every (config, θ0); batched ``chunk`` systems at a time."""
    X, P = [], []
    for c in cfgs:
        for th in theta0s:
            X.append(sws_initial(float(th), 0.0, 0.0, c.nes.l))
            P.append(sws_params(c, u, True))
    Xa, Pa = np.array(X), np.array(P)
    n = len(X)
    amp = np.zeros(n)
    stroke = np.zeros(n)
    conv = np.zeros(n, dtype=bool)
    kinds: list[str] = [""] * n
    cfg0 = cfgs[0]
    bar = progress_bar(-(-n // chunk), desc, progress)
    for s in range(0, n, chunk):
        sl = slice(s, min(n, s + chunk))
        st, cls = settle(Xa[sl], Pa[sl], rule.t_end, rule, rule.step(cfg0), cfg0.simulation.divergence_limit)
        amp[sl] = [0.0 if c[0] == "equilibrium" else a for a, c in zip(st.amplitude, cls, strict=True)]
        stroke[sl] = st.max_stroke
        conv[sl] = [c[2] for c in cls]
        kinds[sl] = [c[0] for c in cls]
        bar.update(1)
    bar.close()
    return amp, kinds, conv, stroke


@dataclass
class NesGrid:
    """ε (Eq. 23) over a grid of K_NES × C_NES at speed ``speed`` for each θ0."""

    speed: float
    K_NES: np.ndarray  # (nK,) N/m^3
    C_NES: np.ndarray  # (nC,) N s/m
    m_s: float
    theta0s: np.ndarray  # (n_ic,) rad
    amplitude: np.ndarray  # (nK, nC, n_ic) rad
    kind: np.ndarray  # (nK, nC, n_ic)
    converged: np.ndarray  # (nK, nC, n_ic)
    max_stroke: np.ndarray  # (nK, nC, n_ic) m
    amplitude_ref: float  # without NES, rad
    eps_good: float = EPS_GOOD

    @property
    def omega_s2(self) -> np.ndarray:
        """ω_s² = K_NES/m_s (Eq. 20) [1/(m s)²]."""
        return self.K_NES / self.m_s

    @property
    def zeta_s(self) -> np.ndarray:
        """ζ_s = C_NES/m_s (Eq. 20) [1/s]."""
        return self.C_NES / self.m_s

    @property
    def epsilon(self) -> np.ndarray:
        """ε per grid point and θ0 (Eq. 23)."""
        return self.amplitude / self.amplitude_ref if self.amplitude_ref > 0 else np.full_like(
            self.amplitude, np.nan)

    @property
    def low_fraction(self) -> np.ndarray:
        """(nK, nC): fraction of the θ0 set that ends on a low solution (ε < eps_good)."""
        return np.mean(self.epsilon < self.eps_good, axis=2)

    def best(self, ic: int = 0) -> dict[str, float]:
        """Grid point of minimal ε for the θ0 with index ``ic`` (ties: larger low_fraction)."""
        e = self.epsilon[:, :, ic]
        key = np.where(np.isfinite(e), e, np.inf) - 1e-9 * self.low_fraction
        i, j = np.unravel_index(int(np.argmin(key)), e.shape)
        return {"K_NES": float(self.K_NES[i]), "C_NES": float(self.C_NES[j]),
                "omega_s": math.sqrt(float(self.omega_s2[i])), "omega_s2": float(self.omega_s2[i]),
                "zeta_s": float(self.zeta_s[j]), "epsilon": float(e[i, j]), "theta0": float(self.theta0s[ic]),
                "low_fraction": float(self.low_fraction[i, j])}

    def table(self) -> Table:
        rows = []
        eps = self.epsilon
        for i, K in enumerate(self.K_NES):
            for j, C in enumerate(self.C_NES):
                for k, th in enumerate(self.theta0s):
                    rows.append({"K_NES": float(K), "C_NES": float(C), "omega_s2": float(K / self.m_s),
                                 "zeta_s": float(C / self.m_s), "theta0": float(th),
                                 "amplitude": float(self.amplitude[i, j, k]), "epsilon": float(eps[i, j, k]),
                                 "kind": str(self.kind[i, j, k]), "converged": bool(self.converged[i, j, k]),
                                 "max_stroke": float(self.max_stroke[i, j, k])})
        return Table.from_rows(rows, {"K_NES": "N/m^3", "C_NES": "N s/m", "omega_s2": "1/(m s)^2",
                                      "zeta_s": "1/s", "theta0": "rad", "amplitude": "rad", "max_stroke": "m"})

    def to_csv(self, path: str | Path) -> Path:
        return self.table().to_csv(path)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "nes_grid", "speed": self.speed, "m_s": self.m_s, "K_NES": self.K_NES,
                "C_NES": self.C_NES, "theta0s": self.theta0s, "amplitude_ref": self.amplitude_ref,
                "epsilon": self.epsilon, "low_fraction": self.low_fraction, "kinds": self.kind,
                "best": [self.best(k) for k in range(len(self.theta0s))], "eps_good": self.eps_good}

    def to_json(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())


def nes_grid(cfg: Config, omega_s2: FloatSeq = DEFAULT_OMEGA_S2, zeta_s: FloatSeq = DEFAULT_ZETA_S,
             speed: float = 20.0, theta0s: FloatSeq = DEFAULT_STUDY_THETA0,
             rule: SteadyStateRule | None = None, chunk: int = 64, progress: bool = True,
             engine: Any = None) -> NesGrid:
    """ε (Eq. 23) over ω_s² × ζ_s (Eq. 20: K_NES = m_s ω_s², C_NES = m_s ζ_s) at ``speed``, one fresh
    run per grid point and θ0. The paper's optimum (Sect. 3.2.1): ω_s ≈ 2.4e4, ζ_s = 9, ε_min = 0.09;
    Sect. 3.3: ω_s² ≈ 556e6 with ζ_s = 3.9 (basin) or 12.0 (isola).

    ``engine`` (a :class:`shimmy_ros.analysis.sweep.SweepEngine`): one tile per ω_s² row on Dask or
    serial, cached (same numbers as without an engine)."""
    rule = rule or SteadyStateRule()
    m_s = cfg.nes.m_s
    K = np.asarray(omega_s2, dtype=float) * m_s
    C = np.asarray(zeta_s, dtype=float) * m_s
    if K.size == 0 or C.size == 0:
        from shimmy_ros.analysis.sweep import SweepError

        raise SweepError(f"NES grid is empty: {K.size} omega_s2 x {C.size} zeta_s values; give at least one each")
    if engine is None:
        cfgs = [cfg.replace(**{"nes.K_NES": float(k), "nes.C_NES": float(c)}) for k in K for c in C]
        amp, kinds, conv, stroke = _runs(cfgs, speed, theta0s, rule, chunk, "NES grid", progress)
    else:
        tiles = [{"cfg": cfg, "K_NES": float(k), "C_NES": C.tolist(), "speed": float(speed),
                  "theta0s": [float(t) for t in theta0s], "rule": rule} for k in K]
        res = engine.map("shimmy_ros.analysis.nes_study:grid_tile", tiles, desc="NES grid")
        amp = np.concatenate([r["amp"] for r in res])
        kinds = [k for r in res for k in r["kinds"]]
        conv = np.concatenate([r["conv"] for r in res])
        stroke = np.concatenate([r["stroke"] for r in res])
    shape = (K.size, C.size, len(theta0s))
    a_ref = reference_amplitude(cfg, speed, rule)
    return NesGrid(float(speed), K, C, m_s, np.asarray(theta0s, dtype=float), amp.reshape(shape),
                   np.array(kinds).reshape(shape), conv.reshape(shape), stroke.reshape(shape), a_ref)


def grid_tile(cfg: Config, K_NES: float, C_NES: list[float], speed: float, theta0s: list[float],
              rule: SteadyStateRule) -> dict[str, Any]:
    """One ω_s² row of :func:`nes_grid` (a tile of the sweep engine)."""
    cfgs = [cfg.replace(**{"nes.K_NES": float(K_NES), "nes.C_NES": float(c)}) for c in C_NES]
    amp, kinds, conv, stroke = _runs(cfgs, speed, theta0s, rule, 10**9, "", False)
    return {"amp": amp, "kinds": kinds, "conv": conv, "stroke": stroke}


@dataclass
class Robustness:
    """ε (Eq. 23) versus the uncertainties δk_s and δζ_s of Eq. 25 (Fig. 12), per θ0."""

    speed: float
    runs: Table  # parameter, value, theta0, amplitude, epsilon, kind, converged
    amplitude_ref: float
    eps_good: float = EPS_GOOD

    def curve(self, parameter: str, theta0: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(values, ε) of one parameter ('delta_k_s' or 'delta_zeta_s') for one θ0 (default: first)."""
        r = self.runs
        m = r["parameter"] == parameter
        th = float(r["theta0"][m][0]) if theta0 is None else theta0
        m &= np.isclose(r["theta0"], th)
        order = np.argsort(r["value"][m])
        return r["value"][m][order], r["epsilon"][m][order]

    def tolerance(self, parameter: str, theta0: float | None = None) -> tuple[float, float]:
        """The contiguous range of the parameter around 0 (grid values) where ε < eps_good: the
        tolerance of Sect. 3.4 (paper: δk_s < 1.75e3 1/s², δζ_s in (−3.7, 5)). NaN where none."""
        v, e = self.curve(parameter, theta0)
        ok = e < self.eps_good
        if v.size == 0:
            return float("nan"), float("nan")
        i0 = int(np.argmin(np.abs(v)))
        if not ok[i0]:
            return float("nan"), float("nan")
        lo = hi = i0
        while lo - 1 >= 0 and ok[lo - 1]:
            lo -= 1
        while hi + 1 < v.size and ok[hi + 1]:
            hi += 1
        return float(v[lo]), float(v[hi])

    def critical(self, parameter: str, theta0: float | None = None) -> tuple[float, float]:
        """(last good, first bad) grid values above the tolerance range (NaN if ε stays good)."""
        v, e = self.curve(parameter, theta0)
        lo, hi = self.tolerance(parameter, theta0)
        if not math.isfinite(hi):
            return float("nan"), float("nan")
        above = v > hi
        return hi, (float(v[above][0]) if np.any(above) else float("nan"))

    def to_csv(self, path: str | Path) -> Path:
        return self.runs.to_csv(path)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": "nes_robustness", "speed": self.speed, "amplitude_ref": self.amplitude_ref,
                               "eps_good": self.eps_good, "runs": self.runs.to_dict(), "tolerance": {}}
        for p in ("delta_k_s", "delta_zeta_s"):
            if np.any(self.runs["parameter"] == p):
                out["tolerance"][p] = self.tolerance(p)
        return out

    def to_json(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())


def robustness(cfg: Config, delta_k_s: FloatSeq = DEFAULT_DELTA_K,
               delta_zeta_s: FloatSeq = DEFAULT_DELTA_ZETA, speed: float = 20.0,
               theta0s: FloatSeq = (1e-3,), rule: SteadyStateRule | None = None,
               progress: bool = True, engine: Any = None) -> Robustness:
    """ε (Eq. 23) with the NES force of Eq. 25, ``F̃ = F_NES + m_s δk_s e_y + m_s δζ_s e_y'``, for each
    δk_s [1/s²] (δζ_s = 0) and each δζ_s [1/s] (δk_s = 0) at ``speed`` (Sect. 3.4, Fig. 12).

    ``engine`` (a :class:`shimmy_ros.analysis.sweep.SweepEngine`): one tile per uncertainty value
    (:func:`robustness_tile`) on Dask or serial, cached (same numbers as without an engine)."""
    rule = rule or SteadyStateRule()
    cfgs, meta = [], []
    for v in delta_k_s:
        cfgs.append(cfg.replace(**{"nes.delta_k_s": float(v), "nes.delta_zeta_s": 0.0}))
        meta.append(("delta_k_s", float(v)))
    for v in delta_zeta_s:
        cfgs.append(cfg.replace(**{"nes.delta_k_s": 0.0, "nes.delta_zeta_s": float(v)}))
        meta.append(("delta_zeta_s", float(v)))
    if engine is None:
        amp, kinds, conv, stroke = _runs(cfgs, speed, theta0s, rule, 64, "NES robustness", progress)
    else:
        if not cfgs:
            from shimmy_ros.analysis.sweep import SweepError

            raise SweepError("robustness has no δk_s and no δζ_s values; give at least one")
        res = engine.map("shimmy_ros.analysis.nes_study:robustness_tile",
                         [{"cfg": c, "speed": float(speed), "theta0s": [float(t) for t in theta0s], "rule": rule}
                          for c in cfgs], desc="NES robustness")
        amp = np.concatenate([r["amp"] for r in res])
        kinds = [k for r in res for k in r["kinds"]]
        conv = np.concatenate([r["conv"] for r in res])
        stroke = np.concatenate([r["stroke"] for r in res])
    a_ref = reference_amplitude(cfg, speed, rule)
    rows = []
    k = 0
    for p, v in meta:
        for th in theta0s:
            rows.append({"parameter": p, "value": v, "theta0": float(th), "amplitude": float(amp[k]),
                         "epsilon": float(amp[k] / a_ref) if a_ref > 0 else float("nan"), "kind": kinds[k],
                         "converged": bool(conv[k]), "max_stroke": float(stroke[k])})
            k += 1
    return Robustness(float(speed), Table.from_rows(rows, {"theta0": "rad", "amplitude": "rad",
                                                            "max_stroke": "m"}), a_ref)


def robustness_tile(cfg: Config, speed: float, theta0s: list[float], rule: SteadyStateRule) -> dict[str, Any]:
    """The runs of :func:`robustness` for one uncertain configuration (a tile of the sweep engine)."""
    amp, kinds, conv, stroke = _runs([cfg], speed, theta0s, rule, 10**9, "", False)
    return {"amp": amp, "kinds": kinds, "conv": conv, "stroke": stroke}
