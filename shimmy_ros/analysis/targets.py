"""The paper's NES optimisation targets (Sect. 3.2-3.4, Figs. 9-12), computed on the single wheel.

Definitions (docs/nes_design.md has them next to the paper's words). At a NES design (ω_s², ζ_s)
and the design speed u_d (20 m/s):

* **low / high run**: fresh runs from θ0 = ``rule.theta_low`` (1 mrad) and θ0 = ``rule.theta_high``
  (0.1 rad), θ'(0) = 0, e_y(0) = 0 (y = lθ). Amplitudes by Eq. 24 over the final ``rule.window``,
  split in two halves A1, A2.
* **A_s** [rad]: the Eq. 24 amplitude of the low run at u_d: the desired low response. It *exists*
  when ε = A_s / A_ref < ``rule.eps_good`` (A_ref: the LCO without NES at u_d, Eq. 23).
* **high attractor at u** (the isola's stable branch): the high run at u ends on an oscillation with
  A2 ≥ thr = max(``a_floor``, ``gap`` · A_s) (A_s only when the low response exists) that is not
  decaying (A2 ≥ (1 − ``rtol_trend``) A1), or it diverges.
* **A_BOA** [rad]: the basin range along θ (Sect. 3.2.3, S-1..S-3): bisection of θ0 between
  A_lb = A_s (S-1: from the quasi-periodic oscillation) and A_ub = the high run's amplitude (S-1:
  from the large stable LCO) — each midpoint run (S-2) is classified low/high and replaces the bound
  of its kind (S-3), ``n_bisect`` times. The midpoint is geometric (√(A_lb A_ub)) instead of the
  paper's arithmetic mean so that the relative precision is the same at every amplitude: 9 steps give
  (A_ub/A_lb)^(1/512), < 1 % for a bracket ratio below 160. A_BOA is the final lower bound: every
  θ0 ≤ A_BOA that was tried reaches the low response. No high attractor at u: A_BOA = theta_high
  (censored, ``boa_censored``); no low response: A_BOA = 0.
* **A_dis** [rad] = A_BOA − A_s: the distance along θ from the low response to the basin boundary
  (the unstable solution / the isola of Fig. 9).
* **u_is,min, u_is,max** [m/s]: the ends of the speed range where the high attractor exists (folds
  of the isola). Brute force: the high-attractor test on the scan speeds ``rule.u_scan``, then
  bisection of both ends between the last scan speed without and the first with a high attractor to
  ``rule.u_tol``. An end at the scan edge is censored (flag). No high attractor on the scan: NaN and
  Δu_is = 0. **From the continuation** (:func:`isola_continuation`, ``shimmy nes-optimise --isola
  continuation``): the speed extremes of the closed branches of limit cycles reached from the
  periodic high attractors at the scan speeds (folds located by a root solve, not a grid).
* **Δu_is** = u_is,max − u_is,min.

Everything is batched: :func:`compute_targets` advances every grid point of a tile (and every scan
speed) in one :func:`~shimmy_ros.core.integrate.batch_sws` call per step. Results per system do
not depend on the batch they ran in, so tiles, workers and the serial path give identical numbers.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from shimmy_ros.analysis.errors import AnalysisError
from shimmy_ros.analysis.steady_state import RunStats, half_window_stats
from shimmy_ros.core.integrate import OK
from shimmy_ros.core.model import sws_initial, sws_params
from shimmy_ros.core.params import Config

TARGETS = ("A_s", "A_dis", "A_BOA", "u_is_min", "u_is_max", "du_is")
"""The six targets of Figs. 10-11, in that order."""
TARGET_UNITS = {"A_s": "rad", "A_dis": "rad", "A_BOA": "rad", "u_is_min": "m/s", "u_is_max": "m/s",
                "du_is": "m/s", "epsilon": "", "omega_s2": "1/(m s)^2", "zeta_s": "1/s"}
SENSE = {"A_s": "min", "A_dis": "max", "A_BOA": "max", "u_is_min": "max", "u_is_max": "min", "du_is": "min"}
"""Optimisation sense of each target: small shimmy, far and wide basin, isola small and late."""
PAPER_OPTIMA = {"eps": {"omega_s2": 2.4e4 ** 2, "zeta_s": 9.0, "epsilon": 0.09},
                "fig10": {"omega_s2": 556e6, "zeta_s": 3.9}, "fig11": {"omega_s2": 556e6, "zeta_s": 12.0}}
"""The paper's optima: Sect. 3.2.1 (ε_min), Sect. 3.3 Fig. 10 (A_s, A_dis, A_BOA), Fig. 11 (isola)."""


@dataclass(frozen=True)
class TargetRule:
    """How the targets are measured (see the module docstring). Times s, angles rad, speeds m/s."""

    dt: float = 5e-4
    t_end: float = 30.0
    window: float = 10.0
    theta_low: float = 1e-3
    theta_high: float = 0.1
    gap: float = 3.0
    a_floor: float = 3e-3
    rtol_trend: float = 0.03
    eps_good: float = 0.5
    n_bisect: int = 9
    u_scan: tuple[float, ...] = (12.0, 16.0, 24.0, 28.0, 32.0)
    u_tol: float = 0.25
    limit: float = 1.5

    def __post_init__(self) -> None:
        if not 0 < self.dt <= 0.01:
            raise AnalysisError(f"dt = {self.dt} s is out of range: allowed (0, 0.01] s")
        if not 0 < self.window < self.t_end:
            raise AnalysisError(f"window = {self.window} s must be in (0, t_end = {self.t_end}) s")
        if not 0 < self.theta_low < self.theta_high:
            raise AnalysisError(f"theta_low = {self.theta_low} rad and theta_high = {self.theta_high} rad: "
                                "need 0 < theta_low < theta_high")
        if len(self.u_scan) < 2 or any(u <= 0 for u in self.u_scan) or list(self.u_scan) != sorted(self.u_scan):
            raise AnalysisError(f"u_scan = {list(self.u_scan)} m/s: need at least 2 increasing speeds > 0")
        if self.n_bisect < 1 or self.u_tol <= 0:
            raise AnalysisError(f"n_bisect = {self.n_bisect} (>= 1) and u_tol = {self.u_tol} m/s (> 0)")

    def half_step(self) -> TargetRule:
        return replace(self, dt=0.5 * self.dt)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["u_scan"] = list(self.u_scan)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TargetRule:
        d = dict(d)
        d["u_scan"] = tuple(d.get("u_scan", cls.u_scan))
        return cls(**d)


Steady = RunStats
"""The statistics of a batch of target runs (:class:`shimmy_ros.analysis.steady_state.RunStats`:
Eq. 24 amplitude over the final window and its two halves ``a1``, ``a2`` [rad], status, max stroke
[m], final state, ...)."""


def settle(X: np.ndarray, P: np.ndarray, rule: TargetRule) -> RunStats:
    """Run every system for ``rule.t_end``; statistics over the two halves of the final window
    (:func:`shimmy_ros.analysis.steady_state.half_window_stats`, shared with the model sweeps;
    the targets keep their own times and thresholds in :class:`TargetRule`)."""
    return half_window_stats(X, P, rule.t_end, rule.window, rule.dt, rule.limit)


def high_threshold(A_s: np.ndarray | float, low_exists: np.ndarray | bool, a_ref: float,
                   rule: TargetRule) -> np.ndarray:
    """The amplitude [rad] from which a run counts as on a high attractor: ``gap · A_s`` where the
    low response exists, never below ``a_floor``, and — where a reference LCO exists (``a_ref > 0``)
    — never above the geometric mean ``sqrt(A_s · a_ref)`` of the low response and the LCO. The cap
    matters only where the low response is itself large (ε near ``eps_good``): there ``gap · A_s``
    would lie above the large cycle and no run would count as high (the one-column artefact of the
    30 × 30 map at ζ_s = 5.69, docs/nes_design.md)."""
    a = np.nan_to_num(np.asarray(A_s, dtype=float))
    thr = rule.gap * a
    if a_ref > 0:
        thr = np.minimum(thr, np.sqrt(a * a_ref))
    return np.where(low_exists, np.maximum(rule.a_floor, thr), rule.a_floor)


def is_high(st: Steady, thr: np.ndarray | float, rule: TargetRule) -> np.ndarray:
    """The high-attractor test: A2 ≥ thr and not decaying, or diverged."""
    steady = st.a2 >= (1.0 - rule.rtol_trend) * st.a1
    return (st.status != OK) | ((st.a2 >= thr) & steady)


def bisect(high: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray, n: int,
           geometric: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Batched bisection of a low/high boundary: ``high(x)`` classifies a vector of points (True:
    high side); ``lo`` are on the low side, ``hi`` on the high side (either may be the larger
    value). ``n`` steps; returns the final (lo, hi) brackets."""
    lo = np.array(lo, dtype=float)
    hi = np.array(hi, dtype=float)
    for _ in range(n):
        mid = np.sqrt(lo * hi) if geometric else 0.5 * (lo + hi)
        h = np.asarray(high(mid), dtype=bool)
        hi = np.where(h, mid, hi)
        lo = np.where(h, lo, mid)
    return lo, hi


def n_speed_steps(rule: TargetRule) -> int:
    """Bisection steps that bring the widest scan interval down to ``rule.u_tol``."""
    w = float(np.max(np.diff(rule.u_scan)))
    return max(1, math.ceil(math.log2(w / rule.u_tol)))


# ---------------------------------------------------------------------------------------------
def design_config(cfg: Config, omega_s2: float, zeta_s: float, **extra: float) -> Config:
    """The configuration with the NES at (ω_s², ζ_s): K_NES = m_s ω_s², C_NES = m_s ζ_s (Eq. 20)."""
    if not (math.isfinite(omega_s2) and omega_s2 > 0):
        raise AnalysisError(f"omega_s2 = {omega_s2} 1/(m s)^2 is out of range: allowed > 0")
    if not (math.isfinite(zeta_s) and zeta_s >= 0):
        raise AnalysisError(f"zeta_s = {zeta_s} 1/s is out of range: allowed >= 0")
    m_s = cfg.nes.m_s
    return cfg.replace(**{"nes.K_NES": m_s * float(omega_s2), "nes.C_NES": m_s * float(zeta_s)}, **extra)


def reference_amplitude(cfg: Config, speed: float, rule: TargetRule) -> float:
    """A_ref: the steady amplitude without NES at ``speed`` from θ0 = theta_high (Eq. 23's denominator)."""
    X = sws_initial(rule.theta_high, 0.0, 0.0, cfg.nes.l)[None, :]
    st = settle(X, sws_params(cfg, speed, False)[None, :], rule)
    return float(st.amplitude[0])


@dataclass
class TargetResult:
    """Targets of a set of designs (arrays of length N; flags per design)."""

    omega_s2: np.ndarray
    zeta_s: np.ndarray
    values: dict[str, np.ndarray]  # the six TARGETS + epsilon, A_high
    flags: dict[str, np.ndarray] = field(default_factory=dict)  # low_exists, boa_censored, u_min/max_censored

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {"omega_s2": self.omega_s2, "zeta_s": self.zeta_s, **self.values}
        out.update({k: v.astype(float) for k, v in self.flags.items()})
        return out


def compute_targets(cfg: Config, omega_s2: Sequence[float] | np.ndarray, zeta_s: Sequence[float] | np.ndarray,
                    speed: float = 20.0, rule: TargetRule | None = None, a_ref: float | None = None,
                    which: Sequence[str] = TARGETS) -> TargetResult:
    """The six targets (and ε) for the designs ``(omega_s2[i], zeta_s[i])`` at design speed ``speed``.

    ``which`` may omit the isola targets (their speed scan is the expensive part)."""
    rule = rule or TargetRule()
    w2 = np.asarray(omega_s2, dtype=float).ravel()
    zs = np.asarray(zeta_s, dtype=float).ravel()
    if w2.size == 0 or w2.size != zs.size:
        raise AnalysisError(f"designs: omega_s2 has {w2.size} values, zeta_s {zs.size}; need the same number > 0")
    cfgs = [design_config(cfg, float(a), float(b)) for a, b in zip(w2, zs, strict=True)]
    n = len(cfgs)
    l = cfg.nes.l
    if a_ref is None:
        a_ref = reference_amplitude(cfg, speed, rule)
    Pd = np.array([sws_params(c, speed, True) for c in cfgs])

    def x0(th: np.ndarray) -> np.ndarray:
        return np.array([sws_initial(float(t), 0.0, 0.0, l) for t in th])

    # low and high runs at the design speed, one batch
    st = settle(x0(np.r_[np.full(n, rule.theta_low), np.full(n, rule.theta_high)]), np.r_[Pd, Pd], rule)
    A_s = st.amplitude[:n].copy()
    A_s[st.status[:n] != OK] = np.nan
    eps = A_s / a_ref if a_ref > 0 else np.full(n, np.nan)
    # without an LCO to compare with (a_ref = 0: below/above the Hopf band) the rest is the low response
    if a_ref > 0:
        low_exists = np.isfinite(eps) & (eps < rule.eps_good)
    else:
        low_exists = np.nan_to_num(A_s, nan=1.0) < rule.a_floor
    thr = high_threshold(A_s, low_exists, a_ref, rule)
    hi_run = st.take(slice(n, None))
    high_at_d = is_high(hi_run, thr, rule) & low_exists
    A_high = np.where(hi_run.status == OK, hi_run.amplitude, np.nan)

    # A_BOA by S-1..S-3 where both attractors coexist
    A_boa = np.where(low_exists, rule.theta_high, 0.0)
    idx = np.nonzero(high_at_d)[0]
    if idx.size:
        Pi = Pd[idx]

        def high_theta(th: np.ndarray) -> np.ndarray:
            return is_high(settle(x0(th), Pi, rule), thr[idx], rule)

        lo0 = np.maximum(A_s[idx], 1e-6)
        hi0 = np.maximum(np.nan_to_num(A_high[idx], nan=rule.theta_high), lo0 * 1.0001)
        lo, _ = bisect(high_theta, lo0, hi0, rule.n_bisect)
        A_boa[idx] = lo
    A_dis = np.where(low_exists, A_boa - np.nan_to_num(A_s), 0.0)
    values: dict[str, np.ndarray] = {"A_s": A_s, "A_dis": A_dis, "A_BOA": A_boa, "epsilon": eps, "A_high": A_high}
    flags = {"low_exists": low_exists, "boa_censored": low_exists & ~high_at_d}

    if any(t in which for t in ("u_is_min", "u_is_max", "du_is")):
        u_min, u_max, c_lo, c_hi = isola_range_bruteforce(cfgs, thr, rule)
        values.update({"u_is_min": u_min, "u_is_max": u_max,
                       "du_is": np.where(np.isfinite(u_min), u_max - u_min, 0.0)})
        flags.update({"u_min_censored": c_lo, "u_max_censored": c_hi})
    return TargetResult(w2, zs, values, flags)


def isola_range_bruteforce(cfgs: Sequence[Config], thr: np.ndarray, rule: TargetRule
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(u_is,min, u_is,max, min censored, max censored) per configuration: the speed range where the
    high run ends on a high attractor (amplitude ≥ ``thr[i]``), by a scan over ``rule.u_scan`` and a
    bisection of both ends to ``rule.u_tol`` (the documented fallback for the continuation's folds)."""
    us = np.asarray(rule.u_scan, dtype=float)
    n, m = len(cfgs), us.size
    l = cfgs[0].nes.l
    thr = np.asarray(thr, dtype=float)

    def high_at(ci: np.ndarray, u: np.ndarray) -> np.ndarray:
        X = np.repeat(sws_initial(rule.theta_high, 0.0, 0.0, l)[None, :], ci.size, axis=0)
        P = np.array([sws_params(cfgs[int(c)], float(v), True) for c, v in zip(ci, u, strict=True)])
        return is_high(settle(X, P, rule), thr[ci], rule)

    ci = np.repeat(np.arange(n), m)
    hs = high_at(ci, np.tile(us, n)).reshape(n, m)
    u_min = np.full(n, np.nan)
    u_max = np.full(n, np.nan)
    c_lo = np.zeros(n, dtype=bool)
    c_hi = np.zeros(n, dtype=bool)
    have = np.nonzero(hs.any(axis=1))[0]
    if have.size == 0:
        return u_min, u_max, c_lo, c_hi
    first = np.array([int(np.argmax(hs[i])) for i in have])
    last = np.array([m - 1 - int(np.argmax(hs[i, ::-1])) for i in have])
    c_lo[have] = first == 0
    c_hi[have] = last == m - 1
    u_min[have] = us[first]
    u_max[have] = us[last]
    k = n_speed_steps(rule)
    # lower end: low side = the scan speed below (no high attractor), high side = first high speed
    a = have[first > 0]
    b = have[last < m - 1]
    ends: list[tuple[np.ndarray, np.ndarray, np.ndarray, str]] = []
    if a.size:
        fa = first[first > 0]
        ends.append((a, us[fa - 1], us[fa], "min"))
    if b.size:
        lb = last[last < m - 1]
        ends.append((b, us[lb + 1], us[lb], "max"))
    if ends:
        # both ends of every configuration bisected together: one batch per step
        ci_all = np.concatenate([e[0] for e in ends])
        lo_all = np.concatenate([e[1] for e in ends])
        hi_all = np.concatenate([e[2] for e in ends])
        _, hi_b = bisect(lambda u: high_at(ci_all, u), lo_all, hi_all, k, geometric=False)
        s = 0
        for idx, _lo, _hi, kind in ends:
            (u_min if kind == "min" else u_max)[idx] = hi_b[s:s + idx.size]
            s += idx.size
    return u_min, u_max, c_lo, c_hi


def boa_curve(cfg: Config, speeds: Sequence[float], rule: TargetRule | None = None) -> list[dict[str, Any]]:
    """A_s, A_BOA (S-1..S-3) and A_dis of the configuration's NES at every speed (Sect. 3.2.3: "a point
    of the boundary … for each speed u value", the red dotted line of Fig. 7a)."""
    rule = rule or TargetRule()
    if len(speeds) == 0:
        raise AnalysisError("speeds is empty: give at least one speed [m/s]")
    m_s = cfg.nes.m_s
    w2, zs = cfg.nes.K_NES / m_s, cfg.nes.C_NES / m_s
    rows = []
    for u in speeds:
        r = compute_targets(cfg, [w2], [zs], float(u), rule, which=("A_s", "A_dis", "A_BOA"))
        rows.append({"speed": float(u), **{k: float(r.values[k][0]) for k in ("A_s", "A_BOA", "A_dis", "A_high",
                                                                              "epsilon")},
                     "low_exists": bool(r.flags["low_exists"][0]), "boa_censored": bool(r.flags["boa_censored"][0]),
                     "dt": rule.dt})
    return rows


def isola_range_continuation(cfg: Config) -> tuple[float, float] | None:
    """(u_is,min, u_is,max) from the periodic-orbit continuation's folds of cycles
    (:func:`shimmy_ros.analysis.continuation.isola_range`); None when that module is not there."""
    try:
        from shimmy_ros.analysis.continuation import isola_range
    except ImportError:  # pragma: no cover
        return None
    lo, hi = isola_range(cfg)
    return float(lo), float(hi)


ISOLA_CONT_FIELDS = ("u_is_min", "u_is_max", "du_is", "u_stable_min", "u_stable_max", "n_closed", "n_open")
"""Per-design results of :func:`isola_continuation` (the continuation's isola targets and counts)."""


def isola_continuation(cfg: Config, u_probe: Sequence[float], theta0: Sequence[float] = (0.1,),
                       u_range: Sequence[float] = (3.0, 60.0), ds_max: float = 0.06) -> dict[str, float]:
    """u_is,min, u_is,max, Δu_is of one design **from the periodic-orbit continuation** (§1): the
    brute-force attractors from ``theta0`` (the rule's θ0 of the high run) at the speeds ``u_probe``
    (the brute-force scan speeds and the design speed) that are periodic seed
    :func:`~shimmy_ros.analysis.continuation.continue_cycles` (SWS + NES, no Hopf starts); of the
    closed branches reached (isolas, not connected to a Hopf point) u_is,min is the smallest and
    u_is,max the largest speed extreme — located folds of cycles (or, at the outer branch's ends
    with the linear law, symmetry-breaking pitchforks of cycles, see docs/global_dynamics.md),
    exact to the solver tolerance. The union of the closed branches, because the brute-force
    target is the union of the speeds with a high attractor. NaN (Δu_is = 0) when no seed is a
    periodic orbit on a closed branch: the high attractor is quasi-periodic at every probe speed,
    or there is none. Also the counts ``n_closed`` and ``n_open`` (traced branches that did not
    close: they end at a Hopf point or the speed range); both 0: no periodic seed. ``u_stable_min``,
    ``u_stable_max``: the extreme speeds of the *stable* points of those branches (the range in which
    a stable large periodic orbit exists: what a brute-force run can land on)."""
    from shimmy_ros.analysis.continuation import branch_extremes, closed_branches, continue_cycles

    lo, hi = float(u_range[0]), float(u_range[1])
    probes = sorted({float(u) for u in u_probe if lo <= float(u) <= hi})
    if not probes:
        raise AnalysisError(f"u_probe = {list(u_probe)} m/s: none inside u_range [{lo:g}, {hi:g}] m/s")
    brs = continue_cycles(cfg, True, (lo, hi), seeds=probes, seed_theta0=list(theta0), from_hopf=False,
                          ds_max=ds_max)
    loops = closed_branches(brs)
    out = {"u_is_min": float("nan"), "u_is_max": float("nan"), "du_is": 0.0, "u_stable_min": float("nan"),
           "u_stable_max": float("nan"), "n_closed": float(len(loops)), "n_open": float(len(brs) - len(loops))}
    if loops:
        ext = [branch_extremes(b) for b in loops]
        out["u_is_min"] = min(e[0] for e in ext)
        out["u_is_max"] = max(e[1] for e in ext)
        out["du_is"] = out["u_is_max"] - out["u_is_min"]
        us = np.concatenate([b.u[b.stable] for b in loops])
        if us.size:
            out["u_stable_min"], out["u_stable_max"] = float(us.min()), float(us.max())
    return out


def isola_probe_speeds(rule: TargetRule, speed: float) -> tuple[float, ...]:
    """The continuation's seed speeds for a map: the brute-force scan ``rule.u_scan`` and ``speed``."""
    return tuple(sorted(set(rule.u_scan) | {float(speed)}))


# ---------------------------------------------------------------------------------------------
def epsilon_at(cfg: Config, omega_s2: float, zeta_s: float, speed: float, rule: TargetRule,
               a_ref: float) -> float:
    """ε (Eq. 23) of the low run at one design (θ0 = theta_low)."""
    c = design_config(cfg, omega_s2, zeta_s)
    st = settle(sws_initial(rule.theta_low, 0.0, 0.0, cfg.nes.l)[None, :], sws_params(c, speed, True)[None, :], rule)
    return float(st.amplitude[0]) / a_ref if st.status[0] == OK and a_ref > 0 else float("inf")


@dataclass
class EpsilonOptimum:
    start: tuple[float, float]  # (ω_s, ζ_s)
    omega_s: float
    zeta_s: float
    epsilon: float
    n_eval: int
    converged: bool

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "omega_s2": self.omega_s ** 2}


def minimise_epsilon(cfg: Config, starts: Sequence[tuple[float, float]], speed: float = 20.0,
                     rule: TargetRule | None = None, max_eval: int = 60, xatol: float = 0.01,
                     fatol: float = 1e-3) -> list[EpsilonOptimum]:
    """Nelder-Mead (scipy, the paper's ``fminsearch``) on ε(ω_s, ζ_s) at ``speed`` from each start
    (ω_s [1/(m s)], ζ_s [1/s]). Searched in (ln ω_s, ln ζ_s) so that both axes have relative steps
    (``xatol`` relative); ε is that of the low run (the paper's Case I)."""
    from scipy.optimize import minimize

    rule = rule or TargetRule()
    a_ref = reference_amplitude(cfg, speed, rule)
    out = []
    for w0, z0 in starts:
        if w0 <= 0 or z0 <= 0:
            raise AnalysisError(f"start (omega_s, zeta_s) = ({w0}, {z0}): both must be > 0")
        n_eval = 0

        def f(x: np.ndarray) -> float:
            nonlocal n_eval
            n_eval += 1
            return epsilon_at(cfg, math.exp(2 * x[0]), math.exp(x[1]), speed, rule, a_ref)

        r = minimize(f, np.array([math.log(w0), math.log(z0)]), method="Nelder-Mead",
                     options={"maxfev": max_eval, "xatol": xatol, "fatol": fatol,
                              "initial_simplex": np.array([[math.log(w0), math.log(z0)],
                                                           [math.log(w0) + 0.15, math.log(z0)],
                                                           [math.log(w0), math.log(z0) + 0.3]])})
        out.append(EpsilonOptimum((float(w0), float(z0)), math.exp(float(r.x[0])), math.exp(float(r.x[1])),
                                  float(r.fun), n_eval, bool(r.success)))
    return out


def refine_target(cfg: Config, target: str, omega_s2: float, zeta_s: float, speed: float = 20.0,
                  rule: TargetRule | None = None, max_eval: int = 30,
                  bounds: tuple[tuple[float, float], tuple[float, float]] | None = None) -> dict[str, Any]:
    """Local Nelder-Mead refinement of one target from a grid optimum (ln ω_s², ln ζ_s; the sense of
    :data:`SENSE`). ``bounds`` (ω_s² and ζ_s ranges) clip the search to the map."""
    from scipy.optimize import minimize

    if target not in TARGETS:
        raise AnalysisError(f"target {target!r} is not one of {TARGETS}")
    rule = rule or TargetRule()
    a_ref = reference_amplitude(cfg, speed, rule)
    sign = 1.0 if SENSE[target] == "min" else -1.0
    isola = target in ("u_is_min", "u_is_max", "du_is")
    n_eval = 0

    def f(x: np.ndarray) -> float:
        nonlocal n_eval
        w2, z = math.exp(x[0]), math.exp(x[1])
        if bounds is not None:
            w2 = min(max(w2, bounds[0][0]), bounds[0][1])
            z = min(max(z, bounds[1][0]), bounds[1][1])
        n_eval += 1
        r = compute_targets(cfg, [w2], [z], speed, rule, a_ref,
                            which=TARGETS if isola else ("A_s", "A_dis", "A_BOA"))
        v = float(r.values[target][0])
        return sign * v if math.isfinite(v) else 1e9

    x0 = np.array([math.log(omega_s2), math.log(max(zeta_s, 1e-6))])
    f0 = f(x0)
    r = minimize(f, x0, method="Nelder-Mead",
                 options={"maxfev": max_eval, "xatol": 0.01, "fatol": 1e-6,
                          "initial_simplex": np.array([x0, x0 + [0.1, 0.0], x0 + [0.0, 0.1]])})
    w2, z = math.exp(float(r.x[0])), math.exp(float(r.x[1]))
    if bounds is not None:
        w2 = min(max(w2, bounds[0][0]), bounds[0][1])
        z = min(max(z, bounds[1][0]), bounds[1][1])
    best = float(r.fun) if r.fun <= f0 else f0
    if r.fun > f0:
        w2, z = omega_s2, zeta_s
    return {"target": target, "omega_s2": w2, "zeta_s": z, "value": sign * best, "grid_value": sign * f0,
            "n_eval": n_eval, "sense": SENSE[target]}


# ---------------------------------------------------------------------------------------------
def critical_uncertainty(cfg: Config, parameter: str, speeds: Sequence[float], rule: TargetRule | None = None,
                         bracket: tuple[float, float] | None = None, rel_tol: float = 0.01
                         ) -> list[dict[str, Any]]:
    """Critical δk_s [1/s²] (``parameter = "delta_k_s"``, searched upwards) or δζ_s [1/s]
    (``"delta_zeta_s"``, searched downwards) of Eq. 25 per speed: the value where the low run stops
    reaching a low response (ε ≥ eps_good; Sect. 3.4, Fig. 12), by bisection until the bracket is
    below ``rel_tol`` of its value (1 %). All speeds are bisected together (one batch per step)."""
    rule = rule or TargetRule()
    if parameter not in ("delta_k_s", "delta_zeta_s"):
        raise AnalysisError(f"parameter {parameter!r} is not 'delta_k_s' or 'delta_zeta_s'")
    if bracket is None:
        bracket = (0.0, 1.0e4) if parameter == "delta_k_s" else (0.0, -0.999 * cfg.nes.zeta_s)
    us = np.asarray(speeds, dtype=float)
    if us.size == 0:
        raise AnalysisError("speeds is empty")
    refs = np.array([reference_amplitude(cfg, float(u), rule) for u in us])
    key = f"nes.{parameter}"
    l = cfg.nes.l

    def lost(v: np.ndarray, ix: np.ndarray) -> np.ndarray:
        P = np.array([sws_params(cfg.replace(**{key: float(x)}), float(us[i]), True)
                      for x, i in zip(v, ix, strict=True)])
        st = settle(np.repeat(sws_initial(rule.theta_low, 0.0, 0.0, l)[None, :], ix.size, axis=0), P, rule)
        eps = np.where(st.status == OK, st.amplitude / np.maximum(refs[ix], 1e-12), np.inf)
        return ~(eps < rule.eps_good)

    allix = np.arange(us.size)
    good = np.full(us.size, float(bracket[0]))
    bad = np.full(us.size, float(bracket[1]))
    l0, l1 = lost(good, allix), lost(bad, allix)
    ok = ~l0 & l1
    # batched bisection of the speeds whose bracket is still wider than rel_tol of its value
    for _ in range(60):
        todo = np.nonzero(ok & (np.abs(bad - good) > rel_tol * np.maximum(np.abs(bad), 1e-9)))[0]
        if todo.size == 0:
            break
        mid = 0.5 * (good[todo] + bad[todo])
        h = lost(mid, todo)
        bad[todo] = np.where(h, mid, bad[todo])
        good[todo] = np.where(h, good[todo], mid)
    rows = []
    for i, u in enumerate(us):
        a, b = float(good[i]), float(bad[i])
        rows.append({"parameter": parameter, "speed": float(u), "last_good": a if ok[i] else float("nan"),
                     "first_bad": b if ok[i] else float("nan"),
                     "critical": 0.5 * (a + b) if ok[i] else float("nan"),
                     "found": bool(ok[i]), "lost_at_start": bool(l0[i]), "dt": rule.dt})
    return rows
