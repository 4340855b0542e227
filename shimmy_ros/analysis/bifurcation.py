"""Bifurcation diagrams by direct simulation (no ROS): paper Fig. 4, Fig. 7a and Fig. 14a-c.

What is computed
----------------
For every speed ``u`` of a grid and every *variant* (``"no_nes"``: the SWS of Eq. 1/6 with the NES
locked; ``"nes"``: Eq. 17-18 with the sign corrections of docs/model.md) the steady-state
amplitude ``A_θ`` (Eq. 24: mean ``|θ|`` over the peaks ``|θ_m| > max(|θ_{m−1}|, |θ_{m+1}|)``) is
measured from

* an **initial-condition set** per speed: ``θ0`` log-spaced (default 1e-4 … 0.3 rad) times a set of
  initial NES strokes ``e_y(0)`` (default 0 and 5 mm; the variant without NES takes stroke 0 only),
  each started afresh;
* **continuation chains**: sweeps up and down in speed, each step starting from the final state of
  the previous speed. A chain whose carried state has come to rest (window amplitude below
  ``rule.a_eq``) gets a *rest kick* (``ChainSpec.rest_kick`` added to θ) before the next speed, the
  numerical form of the small disturbance that is always present; a large rest kick makes the chain
  a finite-disturbance probe (it finds an upper attractor that coexists with a stable equilibrium).

Transient rule (:class:`~shimmy_ros.analysis.steady_state.SteadyStateRule`)
-----------------------------------------------------------------------------
Steady-state detection lives in :mod:`shimmy_ros.analysis.steady_state`: a fresh run lasts ``t_end``
(60 s), a continuation step ``t_step`` (30 s); the final ``window`` (20 s) is measured in two halves
and a run that has not converged is extended (at most twice by 40 s). Kinds: ``diverged``,
``equilibrium``, ``transient`` (not converged after the extensions: critical slowing down near a
Hopf speed), ``periodic`` or ``modulated``. Only converged runs enter clusters, branches, ε and the
hysteresis test.

How it is fast
--------------
Every call of :func:`shimmy_ros.core.integrate.batch_sws` advances a batch of independent systems in
parallel (numba ``prange``). The carry-over forbids batching one chain over its speeds, but the
chains are independent of each other and the initial-condition runs are independent of everything:
step ``k`` batches the up-chains at ``u_k``, the down-chains at ``u_{n−1−k}`` and the whole IC set at
``u_k``, for all variants at once — ``n`` calls, each large enough to keep both cores busy.

Branches
--------
Clustering, branch linking, branch-end classification and hysteresis intervals live in
:mod:`shimmy_ros.analysis.branches`. :func:`basin_boundary` bisects θ0 between the two attractors
(the procedure S-1..S-3 of Sect. 3.2.3, the red dotted line of Fig. 7a).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from shimmy_ros.analysis.branches import (
    VARIANTS,
    Branch,
    branches_of,
    cluster_amplitudes,
    cluster_table,
    hysteresis_intervals,
    link_branches,
)
from shimmy_ros.analysis.errors import AnalysisError
from shimmy_ros.analysis.progress import progress_bar
from shimmy_ros.analysis.steady_state import (
    KINDS,
    STEADY_KINDS,
    FloatSeq,
    RunStats,
    SteadyStateRule,
    classify,
    run_batch,
    settle,
)
from shimmy_ros.analysis.tables import Table, write_json
from shimmy_ros.core.integrate import OK, integrate_fvm
from shimmy_ros.core.model import N_SWS, fvm_params, sws_initial, sws_params
from shimmy_ros.core.params import WHEELS, Config
from shimmy_ros.core.signals import amplitude as peak_amplitude
from shimmy_ros.core.signals import dominant_frequency
from shimmy_ros.core.stability import hopf_points
from shimmy_ros.core.vehicle import initial_state, state_views

# Re-exported: the steady-state rule and the branch tools used to live here.
__all__ = ["KINDS", "STEADY_KINDS", "VARIANTS", "Branch", "BifurcationDiagram", "ChainSpec", "FloatSeq",
           "RunStats", "SteadyStateRule", "VehicleBifurcation", "basin_boundary", "classify",
           "cluster_amplitudes", "direct_runs", "hysteresis_intervals", "link_branches", "sws_bifurcation",
           "vehicle_bifurcation", "vehicle_signals", "vehicle_step_check", "vehicle_tile"]


# ---------------------------------------------------------------------------------------------
# single wheel
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ChainSpec:
    """A continuation chain: sweep ``direction`` ('up'/'down') starting from ``θ0``, ``e_y(0)`` at the
    first speed; ``rest_kick`` [rad] is added to θ whenever the carried state has come to rest."""

    direction: str
    theta0: float
    stroke0: float = 0.0
    rest_kick: float = 0.0

    @property
    def label(self) -> str:
        return f"{self.direction}:{self.theta0:g}"


DEFAULT_CHAINS = (ChainSpec("up", 1e-3, 0.0, 1e-4), ChainSpec("up", 0.1, 0.0, 0.1),
                  ChainSpec("down", 1e-3, 0.0, 1e-4), ChainSpec("down", 0.1, 0.0, 0.1))
DEFAULT_SPEEDS = tuple(float(u) for u in np.arange(8.0, 36.01, 1.0))
DEFAULT_THETA0 = tuple(float(x) for x in np.logspace(-4, math.log10(0.3), 8))
DEFAULT_STROKES = (0.0, 0.005)


@dataclass
class BifurcationDiagram:
    """Single-wheel bifurcation diagram (Fig. 4, Fig. 7a).

    ``runs``: one row per run (columns in :data:`RUN_COLUMNS`); ``clusters``: one row per coexisting
    solution per (variant, speed); ``branches``; ``hopf``: linear Hopf speeds per variant;
    ``basin``: the basin-boundary estimate (:func:`basin_boundary`) or None."""

    runs: Table
    clusters: Table
    branches: list[Branch]
    hopf: dict[str, list[dict[str, Any]]]
    settings: dict[str, Any]
    basin: Table | None = None

    def hysteresis(self, variant: str = "nes", rtol: float = 0.5) -> list[dict[str, Any]]:
        """Hysteresis intervals per pair of chains with the same start (up vs down), Eq. 24 amplitudes."""
        r = self.runs
        out: list[dict[str, Any]] = []
        m = (r["variant"] == variant) & (r["source"] != "ic")
        if not np.any(m):
            return out
        th = sorted({float(x) for x in r["theta0"][m]})
        for t0 in th:
            mu = m & (r["source"] == "up") & (r["theta0"] == t0)
            md = m & (r["source"] == "down") & (r["theta0"] == t0)
            if not np.any(mu) or not np.any(md):
                continue
            grid = np.intersect1d(r["speed"][mu], r["speed"][md])
            au = np.array([_one(r, mu, u) for u in grid])
            ad = np.array([_one(r, md, u) for u in grid])
            for a, b in hysteresis_intervals(grid, au, ad, rtol, self.settings["rule"]["a_eq"]):
                out.append({"variant": variant, "theta0": t0, "u_start": a, "u_end": b})
        return out

    def epsilon(self) -> Table:
        """ε (Eq. 23) per coexisting NES solution and speed: cluster amplitude with NES over the
        largest steady amplitude without NES at the same speed.

        ε = 0 where the NES solution is the equilibrium and the wheel without NES oscillates. Where the
        wheel without NES is at rest too, ε = 0/0 is undefined: NaN (``defined`` False); where only
        the NES solution oscillates, ε = inf."""
        c = self.clusters
        rows = []
        for u in np.unique(c["speed"]) if len(c) else []:
            at_u = (c["variant"] == "no_nes") & (c["speed"] == u)
            if not np.any(at_u):
                continue  # no converged run without NES at this speed: nothing to compare with
            ref = at_u & (c["kind"] != "equilibrium")
            a_ref = float(np.max(c["amplitude"][ref])) if np.any(ref) else 0.0
            for i in np.nonzero((c["variant"] == "nes") & (c["speed"] == u))[0]:
                a = float(c["amplitude"][i]) if c["kind"][i] != "equilibrium" else 0.0
                if a_ref > 0.0:
                    eps = a / a_ref
                else:
                    eps = float("nan") if a == 0.0 else float("inf")
                rows.append({"speed": float(u), "branch": int(c["branch"][i]), "kind": str(c["kind"][i]),
                             "amplitude_nes": a, "amplitude_no_nes": a_ref, "epsilon": eps,
                             "defined": bool(math.isfinite(eps)), "n_runs": int(c["n_runs"][i])})
        return Table.from_rows(rows, {"speed": "m/s", "amplitude_nes": "rad", "amplitude_no_nes": "rad"})

    def amplitudes_at(self, variant: str, speed: float) -> np.ndarray:
        """Amplitudes of the coexisting steady solutions at one grid speed (ascending) [rad]."""
        c = self.clusters
        m = (c["variant"] == variant) & np.isclose(c["speed"], speed)
        return np.sort(c["amplitude"][m])

    def to_csv(self, path: str | Path) -> Path:
        """Every run, one row each (cluster and branch ids included)."""
        return self.runs.to_csv(path)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "sws_bifurcation", "settings": self.settings, "hopf": self.hopf,
                "runs": self.runs.to_dict(), "clusters": self.clusters.to_dict(),
                "branches": [b.to_dict() for b in self.branches],
                "hysteresis": self.hysteresis("nes") + self.hysteresis("no_nes"),
                "epsilon": self.epsilon().to_dict(),
                "basin": None if self.basin is None else self.basin.to_dict()}

    def to_json(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())


def _one(r: Table, mask: np.ndarray, u: float) -> float:
    m = mask & (r["speed"] == u)
    i = np.nonzero(m)[0]
    if i.size == 0:
        return float("nan")
    j = i[-1]
    if not r["converged"][j]:
        return float("nan")  # a transient run says nothing about hysteresis
    return 0.0 if r["kind"][j] == "equilibrium" else float(r["amplitude"][j])


RUN_COLUMNS = ("variant", "source", "chain", "speed", "theta0", "stroke0", "kicked", "amplitude",
               "amplitude_1", "amplitude_2", "max_steer_angle", "modulation", "max_stroke", "frequency",
               "n_peaks", "status", "trend", "kind", "converged", "t_sim", "cluster", "branch")
RUN_UNITS = {"speed": "m/s", "theta0": "rad", "stroke0": "m", "amplitude": "rad", "amplitude_1": "rad",
             "amplitude_2": "rad", "max_steer_angle": "rad", "max_stroke": "m", "frequency": "Hz", "t_sim": "s"}


def sws_bifurcation(cfg: Config, speeds: FloatSeq = DEFAULT_SPEEDS,
                    theta0s: FloatSeq = DEFAULT_THETA0, strokes: FloatSeq = DEFAULT_STROKES,
                    variants: Sequence[str] = VARIANTS, chains: Sequence[ChainSpec] = DEFAULT_CHAINS,
                    rule: SteadyStateRule | None = None, cluster_gap: float = 2.0, link_factor: float = 2.5,
                    basin_iterations: int = 0, progress: bool = True, engine: Any = None) -> BifurcationDiagram:
    """Bifurcation diagram of the single wheel with and without NES (Eq. 1, 6, 17-18; amplitude by
    Eq. 24) over ``speeds`` [m/s] from an IC set (``theta0s`` × ``strokes``) and continuation chains.

    ``basin_iterations`` > 0 adds :func:`basin_boundary` for the NES variant at the speeds where two
    oscillating solutions coexist (that many bisection steps).

    ``engine`` (a :class:`shimmy_ros.analysis.sweep.SweepEngine`): the runs go to the tile engine
    (Dask or serial, cached per tile) — one tile per (variant, chain) (:func:`chain_tile`, a chain is
    sequential in the speed) and one per speed for the IC set (:func:`ic_tile`); the rows are put
    back in the order of the in-process loop, so the diagram has identical numbers. The basin
    boundary (a few batched bisection steps) runs in this process."""
    rule = rule or SteadyStateRule()
    for v in variants:
        if v not in VARIANTS:
            raise AnalysisError(f"variant {v!r} is not allowed: one of {VARIANTS}")
    for c in chains:
        if c.direction not in ("up", "down"):
            raise AnalysisError(f"chain direction {c.direction!r} is not allowed: 'up' or 'down'")
    us = np.sort(np.asarray(speeds, dtype=float))
    if us.size == 0:
        raise AnalysisError("speeds is empty")
    dt = rule.step(cfg)
    limit = cfg.simulation.divergence_limit
    l = cfg.nes.l
    n = us.size
    # chain state: (variant, chain) -> state
    chain_state: dict[tuple[str, int], np.ndarray] = {}
    rows: list[dict[str, Any]] = []
    if engine is not None:
        rows = _rows_on_engine(engine, cfg, us, theta0s, strokes, variants, chains, rule)
    bar = progress_bar(0 if engine is not None else n, "SWS bifurcation", progress and engine is None)
    for k in range(n if engine is None else 0):
        X: list[np.ndarray] = []
        P: list[np.ndarray] = []
        meta: list[dict[str, Any]] = []
        for v in variants:
            nes = v == "nes"
            for ci, c in enumerate(chains):
                u = us[k] if c.direction == "up" else us[n - 1 - k]
                key = (v, ci)
                kicked = False
                if key not in chain_state:
                    x = sws_initial(c.theta0, 0.0, c.stroke0 if nes else 0.0, l)
                else:
                    prev = chain_state[key]
                    x = prev[:N_SWS].copy()
                    if _at_rest(prev, rule) and c.rest_kick:
                        x[0] += c.rest_kick
                        x[3] += l * c.rest_kick
                        kicked = True
                X.append(x)
                P.append(sws_params(cfg, float(u), nes))
                meta.append({"variant": v, "source": c.direction, "chain": c.label, "speed": float(u),
                             "theta0": c.theta0, "stroke0": c.stroke0 if nes else 0.0, "kicked": kicked,
                             "_key": key, "_t": rule.t_step if key in chain_state else rule.t_end})
        n_chain = len(X)
        for v in variants:
            nes = v == "nes"
            for th in theta0s:
                for s in (strokes if nes else (0.0,)):
                    X.append(sws_initial(float(th), 0.0, float(s), l))
                    P.append(sws_params(cfg, float(us[k]), nes))
                    meta.append({"variant": v, "source": "ic", "chain": "", "speed": float(us[k]),
                                 "theta0": float(th), "stroke0": float(s), "kicked": False,
                                 "_key": None, "_t": rule.t_end})
        Xa, Pa = np.array(X), np.array(P)
        # chains after the first step run t_step, everything else t_end: two batches
        t_runs = np.array([m["_t"] for m in meta])
        results: dict[int, tuple[RunStats, list[tuple[str, str, bool]], np.ndarray]] = {}
        for t_run in np.unique(t_runs):
            idx = np.nonzero(t_runs == t_run)[0]
            st, cls = settle(Xa[idx], Pa[idx], float(t_run), rule, dt, limit)
            results[int(round(t_run * 1e6))] = (st, cls, idx)
        for st, cls, idx in results.values():
            for j, i in enumerate(idx):
                m = meta[i]
                kind = cls[j][0]
                a = float(st.amplitude[j])
                rows.append(_run_row(m, st, cls, j))
                if i < n_chain:  # carry the state over (a diverged chain restarts at rest)
                    x_end = st.final[j] if st.status[j] == OK else sws_initial(0.0, 0.0, 0.0, l)
                    chain_state[m["_key"]] = _with_amplitude(x_end, 0.0 if kind == "equilibrium" else a)
        bar.update(1)
    bar.close()
    runs = Table({k: np.array([r[k] for r in rows]) for k in RUN_COLUMNS if k not in ("cluster", "branch")},
                 RUN_UNITS)
    hopf = _hopf_table(cfg, variants)
    clusters, _ = cluster_table(runs, cluster_gap, link_factor)
    branches = branches_of(clusters, hopf)
    settings = {"speeds": us, "theta0s": list(theta0s), "strokes": list(strokes), "variants": list(variants),
                "chains": [asdict(c) for c in chains], "rule": rule.to_dict(), "dt": dt,
                "cluster_gap": cluster_gap, "link_factor": link_factor, "config_source": cfg.source,
                "mu_Fz": cfg.tyre.mu * cfg.tyre.F_z}
    diag = BifurcationDiagram(runs, clusters, branches, hopf, settings)
    if basin_iterations > 0 and "nes" in variants:
        co = [float(u) for u in us if np.sum(diag.amplitudes_at("nes", u) > 0) >= 2]
        if co:
            diag.basin = basin_boundary(cfg, co, n_iter=basin_iterations, rule=rule, progress=progress)
    return diag


def _run_row(m: dict[str, Any], st: RunStats, cls: list[tuple[str, str, bool]], j: int) -> dict[str, Any]:
    """One row of the diagram's run table from run ``j`` of a :func:`settle` batch."""
    kind, trend, conv = cls[j]
    a = float(st.amplitude[j])
    return {"variant": m["variant"], "source": m["source"], "chain": m["chain"],
            "speed": m["speed"], "theta0": m["theta0"], "stroke0": m["stroke0"],
            "kicked": m["kicked"], "amplitude": a, "amplitude_1": float(st.a1[j]),
            "amplitude_2": float(st.a2[j]), "max_steer_angle": float(st.max_steer[j]),
            "modulation": float(st.max_steer[j] / a - 1.0) if a > 0 else 0.0,
            "max_stroke": float(st.max_stroke[j]), "frequency": float(st.frequency[j]),
            "n_peaks": int(st.n_peaks[j]), "status": int(st.status[j]), "trend": trend,
            "kind": kind, "converged": conv, "t_sim": float(st.t_sim[j])}


def chain_tile(cfg: Config, speeds: list[float], variant: str, chain: ChainSpec,
               rule: SteadyStateRule) -> list[dict[str, Any]]:
    """One continuation chain of :func:`sws_bifurcation` over the sorted ``speeds`` (a tile of the
    sweep engine): row ``k`` is its step ``k`` (speed ``speeds[k]`` up, ``speeds[n-1-k]`` down), with
    the run's duration in ``"_t"``."""
    us = np.asarray(speeds, dtype=float)
    n = us.size
    nes = variant == "nes"
    l = cfg.nes.l
    dt = rule.step(cfg)
    limit = cfg.simulation.divergence_limit
    state: np.ndarray | None = None
    out: list[dict[str, Any]] = []
    for k in range(n):
        u = float(us[k] if chain.direction == "up" else us[n - 1 - k])
        kicked = False
        if state is None:
            x = sws_initial(chain.theta0, 0.0, chain.stroke0 if nes else 0.0, l)
            t_run = rule.t_end
        else:
            x = state[:N_SWS].copy()
            if _at_rest(state, rule) and chain.rest_kick:
                x[0] += chain.rest_kick
                x[3] += l * chain.rest_kick
                kicked = True
            t_run = rule.t_step
        st, cls = settle(x[None, :], sws_params(cfg, u, nes)[None, :], float(t_run), rule, dt, limit)
        m = {"variant": variant, "source": chain.direction, "chain": chain.label, "speed": u,
             "theta0": chain.theta0, "stroke0": chain.stroke0 if nes else 0.0, "kicked": kicked}
        out.append({**_run_row(m, st, cls, 0), "_t": float(t_run)})
        x_end = st.final[0] if st.status[0] == OK else sws_initial(0.0, 0.0, 0.0, l)
        state = _with_amplitude(x_end, 0.0 if cls[0][0] == "equilibrium" else float(st.amplitude[0]))
    return out


def ic_tile(cfg: Config, speed: float, theta0s: list[float], strokes: list[float], variants: list[str],
            rule: SteadyStateRule) -> list[dict[str, Any]]:
    """The fresh initial-condition runs of :func:`sws_bifurcation` at one speed (a tile), batched."""
    l = cfg.nes.l
    X, P, meta = [], [], []
    for v in variants:
        nes = v == "nes"
        for th in theta0s:
            for s in (strokes if nes else [0.0]):
                X.append(sws_initial(float(th), 0.0, float(s), l))
                P.append(sws_params(cfg, float(speed), nes))
                meta.append({"variant": v, "source": "ic", "chain": "", "speed": float(speed),
                             "theta0": float(th), "stroke0": float(s), "kicked": False})
    if not X:
        return []
    st, cls = settle(np.array(X), np.array(P), rule.t_end, rule, rule.step(cfg), cfg.simulation.divergence_limit)
    return [_run_row(m, st, cls, j) for j, m in enumerate(meta)]


def _rows_on_engine(engine: Any, cfg: Config, us: np.ndarray, theta0s: FloatSeq, strokes: FloatSeq,
                    variants: Sequence[str], chains: Sequence[ChainSpec], rule: SteadyStateRule
                    ) -> list[dict[str, Any]]:
    """The run rows of :func:`sws_bifurcation` computed as tiles on ``engine``, in the in-process
    loop's order (per speed step: by run duration, then chains before the IC set)."""
    speeds = [float(u) for u in us]
    ckeys = [(v, c) for v in variants for c in chains]
    tiles: list[dict[str, Any]] = [{"cfg": cfg, "speeds": speeds, "variant": v, "chain": c, "rule": rule}
                                   for v, c in ckeys]
    fn_chain = "shimmy_ros.analysis.bifurcation:chain_tile"
    fn_ic = "shimmy_ros.analysis.bifurcation:ic_tile"
    chain_rows = engine.map(fn_chain, tiles, desc="SWS bifurcation chains") if tiles else []
    ic_rows = engine.map(fn_ic, [{"cfg": cfg, "speed": u, "theta0s": [float(t) for t in theta0s],
                                  "strokes": [float(s) for s in strokes], "variants": list(variants),
                                  "rule": rule} for u in speeds], desc="SWS bifurcation IC set")
    rows: list[dict[str, Any]] = []
    for k in range(len(speeds)):
        step = [(r[k]["_t"], i, r[k]) for i, r in enumerate(chain_rows)]
        step += [(float(rule.t_end), len(step) + j, r) for j, r in enumerate(ic_rows[k])]
        for _, _, r in sorted(step, key=lambda e: (e[0], e[1])):
            rows.append({key: val for key, val in r.items() if key != "_t"})
    return rows


# A chain's carried state holds one extra slot: the window amplitude of its last run (rest test).
def _with_amplitude(x: np.ndarray, amp: float) -> np.ndarray:
    out = np.empty(N_SWS + 1)
    out[:N_SWS] = x[:N_SWS]
    out[N_SWS] = amp
    return out


def _at_rest(x: np.ndarray, rule: SteadyStateRule) -> bool:
    return x.size > N_SWS and x[N_SWS] < rule.a_eq


def _hopf_table(cfg: Config, variants: Iterable[str]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for v in variants:
        model = "sws" if v == "no_nes" else "sws_nes"
        out[v] = [{"speed": h.speed, "frequency": h.frequency, "direction": h.direction}
                  for h in hopf_points(cfg, model)]
    return out


def basin_boundary(cfg: Config, speeds: FloatSeq, theta_low: float = 1e-3, theta_high: float = 0.3,
                   n_iter: int = 8, rule: SteadyStateRule | None = None, gap: float = 2.0,
                   progress: bool = True) -> Table:
    """θ0 on the boundary between the basins of the low and the high NES attractor (Sect. 3.2.3,
    steps S-1..S-3; Fig. 7a red dotted line): bisection in ``ln θ0`` between ``theta_low`` and
    ``theta_high`` (θ'(0) = 0, e_y(0) = 0), all speeds batched per step. A speed where both ends
    reach the same attractor gets ``found = False``. The result is an upper estimate of the
    distance to the unstable solution that separates the two (the paper's caveat applies)."""
    rule = rule or SteadyStateRule()
    dt = rule.step(cfg)
    limit = cfg.simulation.divergence_limit
    us = np.asarray(speeds, dtype=float)
    P = np.array([sws_params(cfg, float(u), True) for u in us])
    l = cfg.nes.l

    def amps(th: np.ndarray) -> np.ndarray:
        X = np.array([sws_initial(float(t), 0.0, 0.0, l) for t in th])
        st, cls = settle(X, P, rule.t_end, rule, dt, limit)
        return np.array([0.0 if c[0] in ("equilibrium", "diverged") else a
                         for a, c in zip(st.amplitude, cls, strict=True)])

    bar = progress_bar(n_iter + 1, "basin boundary", progress)
    lo = np.full(us.size, float(theta_low))
    hi = np.full(us.size, float(theta_high))
    a_lo, a_hi = amps(lo), amps(hi)
    bar.update(1)
    found = (a_hi > gap * np.maximum(a_lo, rule.a_eq))
    for _ in range(n_iter):
        mid = np.sqrt(lo * hi)
        a_mid = amps(mid)
        go_high = np.abs(np.log(np.maximum(a_mid, rule.a_eq) / np.maximum(a_hi, rule.a_eq))) < \
            np.abs(np.log(np.maximum(a_mid, rule.a_eq) / np.maximum(a_lo, rule.a_eq)))
        hi = np.where(found & go_high, mid, hi)
        lo = np.where(found & ~go_high, mid, lo)
        bar.update(1)
    bar.close()
    return Table({"speed": us, "theta_low": lo, "theta_high": hi, "boundary": np.sqrt(lo * hi),
                  "amplitude_low": a_lo, "amplitude_high": a_hi, "found": found},
                 {"speed": "m/s", "theta_low": "rad", "theta_high": "rad", "boundary": "rad",
                  "amplitude_low": "rad", "amplitude_high": "rad"})


def direct_runs(cfg: Config, speeds: FloatSeq, theta0: float, nes: bool, stroke0: float = 0.0,
                rule: SteadyStateRule | None = None) -> RunStats:
    """Fresh runs (one per speed) under the same transient rule, without extension: the reference
    the tests compare the diagram with (Eq. 24 amplitudes in ``.amplitude``)."""
    rule = rule or SteadyStateRule()
    X = np.array([sws_initial(theta0, 0.0, stroke0 if nes else 0.0, cfg.nes.l) for _ in speeds])
    P = np.array([sws_params(cfg, float(u), nes) for u in speeds])
    return run_batch(X, P, rule.t_end, rule, rule.step(cfg), cfg.simulation.divergence_limit)


# ---------------------------------------------------------------------------------------------
# full vehicle (Fig. 14a-c)
# ---------------------------------------------------------------------------------------------
DEFAULT_VEHICLE_SPEEDS = tuple(float(x) for x in np.arange(10.0, 34.01, 2.0))
VEHICLE_SIGNALS = tuple(f"theta_{w}" for w in WHEELS) + ("v_y", "yaw_rate") + tuple(
    f"stroke_{w}" for w in WHEELS)
VEHICLE_UNITS = {**{f"theta_{w}": "rad" for w in WHEELS}, "v_y": "m/s", "yaw_rate": "rad/s",
                 **{f"stroke_{w}": "m" for w in WHEELS}}


def vehicle_signals(states: np.ndarray, l: float) -> dict[str, np.ndarray]:
    """Named signals of an FVM history (n, 25): θ per wheel, v_y, ω_z, NES stroke e_y = y − lθ."""
    v = state_views(states, l)
    out: dict[str, np.ndarray] = {}
    for i, w in enumerate(WHEELS):
        out[f"theta_{w}"] = v.steer_angle[:, i]
        out[f"stroke_{w}"] = v.nes_stroke[:, i]
    out["v_y"] = v.v_y
    out["yaw_rate"] = v.yaw_rate
    return out


@dataclass
class VehicleBifurcation:
    """Full-vehicle diagram (Fig. 14a-c): per run, Eq. 24 amplitudes of θ per wheel, v_y, ω_z and the
    NES strokes over the final window, from a fresh start ``θ0`` on one wheel at each speed."""

    runs: Table
    settings: dict[str, Any]
    hopf: dict[str, list[dict[str, Any]]] = field(default_factory=dict)

    def to_csv(self, path: str | Path) -> Path:
        return self.runs.to_csv(path)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "fvm_bifurcation", "settings": self.settings, "hopf": self.hopf,
                "runs": self.runs.to_dict()}

    def to_json(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())


def _vehicle_run(cfg: Config, variant: str, speed: float, theta0: float, wheel: int, rule: SteadyStateRule,
                 record_dt: float) -> dict[str, Any]:
    """One fresh full-vehicle run of :func:`vehicle_bifurcation`: its row (Eq. 24 amplitudes)."""
    dt = rule.step(cfg)
    init = [0.0, 0.0, 0.0, 0.0]
    init[wheel] = theta0
    x0 = initial_state(cfg, init)
    p = fvm_params(cfg, speed, (variant == "nes",) * 4)
    t, h, st = integrate_fvm(x0, p, dt, rule.t_end, record_dt, cfg.simulation.divergence_limit)
    sig = vehicle_signals(h, cfg.nes.l)
    row: dict[str, Any] = {"variant": variant, "speed": speed, "theta0": theta0, "wheel": WHEELS[wheel],
                           "status": st}
    t0 = rule.t_end - rule.window
    tm = rule.t_end - 0.5 * rule.window
    w1 = (t >= t0) & (t < tm)
    w2 = t >= tm
    conv_all = st == OK
    for name in VEHICLE_SIGNALS:
        x = sig[name]
        a1, a2 = peak_amplitude(x[w1]), peak_amplitude(x[w2])
        row[f"amp_{name}"] = peak_amplitude(x[w1 | w2])
        if name.startswith("theta_"):
            kind, _, conv = classify([a1, a2], float(np.max(np.abs(x[w1 | w2]))) if np.any(w1 | w2) else 0.0,
                                     st, rule)
            row[f"kind_{name}"] = kind
            conv_all = conv_all and conv
    xw = sig[f"theta_{WHEELS[wheel]}"][w1 | w2]
    row["frequency"] = dominant_frequency(xw, record_dt) if xw.size > 8 else 0.0
    row["converged"] = bool(conv_all)
    row["t_sim"] = float(t[-1]) if t.size else 0.0
    return row


def vehicle_tile(cfg: Config, speed: float, theta0s: list[float], variants: list[str], wheel: int,
                 rule: SteadyStateRule, record_dt: float) -> list[dict[str, Any]]:
    """The full-vehicle runs of :func:`vehicle_bifurcation` at one speed (a tile of the sweep engine:
    one speed × the initial-condition set, every variant), rows in (variant, θ0) order."""
    return [_vehicle_run(cfg, v, float(speed), float(th), wheel, rule, record_dt) for v in variants
            for th in theta0s]


def _vehicle_rows(cfg: Config, speeds: FloatSeq, theta0s: FloatSeq, wheel: int,
                  variants: Sequence[str], rule: SteadyStateRule, record_dt: float, engine: Any,
                  progress: bool, desc: str) -> list[dict[str, Any]]:
    """Every (variant, speed, θ0) row in that order: in this process (``engine`` None) or as one tile
    per speed on the sweep engine (same numbers: each run is independent of the others)."""
    us = [float(u) for u in speeds]
    ths = [float(t) for t in theta0s]
    if engine is None:
        combos = [(v, u, th) for v in variants for u in us for th in ths]
        bar = progress_bar(len(combos), desc, progress)
        rows = []
        for v, u, th in combos:
            rows.append(_vehicle_run(cfg, v, u, th, wheel, rule, record_dt))
            bar.update(1)
        bar.close()
        return rows
    tiles = [{"cfg": cfg, "speed": u, "theta0s": ths, "variants": list(variants), "wheel": int(wheel),
              "rule": rule, "record_dt": float(record_dt)} for u in us]
    res = engine.map("shimmy_ros.analysis.bifurcation:vehicle_tile", tiles, desc=desc)
    n_th = len(ths)
    return [res[k][vi * n_th + j] for vi in range(len(variants)) for k in range(len(us)) for j in range(n_th)]


STEP_CHECK_SIGNALS = ("amp_theta_FL", "amp_theta_RL", "amp_v_y", "amp_yaw_rate", "amp_stroke_FL")


def vehicle_step_check(runs: Table, half: list[dict[str, Any]], dt: float, rel_floor: float = 1e-3,
                       attractor_rtol: float = 0.1) -> dict[str, Any]:
    """Differences between the diagram's runs and the same runs at half the step.

    Per amplitude column of :data:`STEP_CHECK_SIGNALS`: the largest absolute difference, and the
    largest relative one over the runs where both steps oscillate (kicked wheel periodic or
    modulated) and the amplitude is at least ``rel_floor`` × the column's largest (a locked NES's
    stroke of 1e-12 m is no reference). ``changed``: the runs whose kicked-wheel kind or convergence
    changes, or where one of those amplitudes (above the floor) differs by more than
    ``attractor_rtol`` (another attractor, e.g. the same wheel amplitude with another NES stroke),
    with the kicked wheel's values and the largest relative difference. ``half``: the half-step
    amplitudes of every run."""
    out: dict[str, Any] = {"dt": dt, "dt_half": 0.5 * dt, "n_runs": len(half)}
    wheel = str(runs["wheel"][0]) if len(runs) else "FL"
    kind, key = f"kind_theta_{wheel}", f"amp_theta_{wheel}"
    osc_kinds = ("periodic", "modulated")
    osc = np.array([runs[kind][i] in osc_kinds and h[kind] in osc_kinds for i, h in enumerate(half)], dtype=bool)
    rel_cols = {}
    for col in STEP_CHECK_SIGNALS:
        full_v = np.asarray(runs[col], dtype=float)
        half_v = np.array([h[col] for h in half], dtype=float)
        d = np.abs(full_v - half_v)
        big = np.maximum(np.abs(full_v), np.abs(half_v))
        above = big >= rel_floor * float(np.max(big)) if big.size else big > 0
        rel_cols[col] = np.where(above, d / np.maximum(big, 1e-300), 0.0)
        rel = np.where(osc, rel_cols[col], 0.0)
        out[col] = {"max_abs": float(np.max(d)) if d.size else 0.0,
                    "max_rel_oscillating": float(np.max(rel)) if rel.size else 0.0}
    worst = np.max(np.vstack(list(rel_cols.values())), axis=0) if half else np.zeros(0)
    changed = []
    for i, h in enumerate(half):
        if (h[kind] != runs[kind][i] or bool(h["converged"]) != bool(runs["converged"][i])
                or worst[i] > attractor_rtol):
            changed.append({"variant": str(runs["variant"][i]), "speed": float(runs["speed"][i]),
                            "theta0": float(runs["theta0"][i]), "kind": str(runs[kind][i]), "kind_half": h[kind],
                            "converged": bool(runs["converged"][i]), "converged_half": bool(h["converged"]),
                            key: float(runs[key][i]), f"{key}_half": float(h[key]),
                            "max_rel_difference": float(worst[i])})
    out["changed"] = changed
    vals: dict[str, list[Any]] = {col: [float(h[col]) for h in half] for col in STEP_CHECK_SIGNALS}
    vals[kind] = [str(h[kind]) for h in half]
    vals["converged"] = [bool(h["converged"]) for h in half]
    out["half"] = vals
    return out


def vehicle_bifurcation(cfg: Config, speeds: FloatSeq = DEFAULT_VEHICLE_SPEEDS,
                        theta0s: FloatSeq = (1e-3, 0.02), wheel: int = 0,
                        variants: Sequence[str] = VARIANTS, rule: SteadyStateRule | None = None,
                        record_dt: float = 1e-3, cluster_gap: float = 2.0, progress: bool = True,
                        engine: Any = None, step_check: bool = False) -> VehicleBifurcation:
    """Full vehicle (Eq. 26-29 with four SWS+NES) at each speed, one fresh run per (variant, θ0):
    θ(0) = θ0 on ``wheel`` (0 = FL), all NES on (``"nes"``) or all locked (``"no_nes"``). The transient
    rule is the SWS one (``t_end``, ``window`` halves, ``rtol``; no extension).

    ``engine`` (a :class:`shimmy_ros.analysis.sweep.SweepEngine`): the runs go to the tile engine, one
    tile per speed (:func:`vehicle_tile`: the IC set × variants; Dask or serial, cached per tile),
    rows in the in-process order, identical numbers. ``step_check``: every run again at half the
    step (on the same engine), differences in ``settings["step_check"]`` (:func:`vehicle_step_check`)."""
    rule = rule or SteadyStateRule()
    for v in variants:
        if v not in VARIANTS:
            raise AnalysisError(f"variant {v!r} is not allowed: one of {VARIANTS}")
    if len(speeds) == 0 or len(theta0s) == 0:
        raise AnalysisError(f"full vehicle: speeds ({len(speeds)}) and theta0s ({len(theta0s)}) must not be empty")
    if not 0 <= wheel < len(WHEELS):
        raise AnalysisError(f"wheel = {wheel} is out of range: allowed 0..{len(WHEELS) - 1} ({', '.join(WHEELS)})")
    dt = rule.step(cfg)
    rows = _vehicle_rows(cfg, speeds, theta0s, wheel, variants, rule, record_dt, engine, progress,
                         "FVM bifurcation")
    units = {"speed": "m/s", "theta0": "rad", "frequency": "Hz", "t_sim": "s",
             **{f"amp_{k}": u for k, u in VEHICLE_UNITS.items()}}
    runs = Table.from_rows(rows, units)
    # clusters per (variant, speed) on the kicked wheel's amplitude
    lab = np.full(len(runs), -1, dtype=int)
    key = f"amp_theta_{WHEELS[wheel]}"
    for v in variants:
        for u in speeds:
            m = np.nonzero((runs["variant"] == v) & (runs["speed"] == u))[0]
            if m.size:
                lab[m] = cluster_amplitudes(runs[key][m], runs[f"kind_theta_{WHEELS[wheel]}"][m], cluster_gap)
    runs.columns["cluster"] = lab
    hopf = {}
    for v in variants:
        model = "fvm" if v == "nes" else "fvm_no_nes"
        hopf[v] = [{"speed": hp.speed, "frequency": hp.frequency, "direction": hp.direction}
                   for hp in hopf_points(cfg, model, 0.5, 80.0, 200)]
    settings: dict[str, Any] = {"speeds": list(speeds), "theta0s": list(theta0s), "wheel": WHEELS[wheel],
                                "variants": list(variants), "rule": rule.to_dict(), "dt": dt,
                                "record_dt": record_dt, "config_source": cfg.source}
    if step_check:
        half = _vehicle_rows(cfg, speeds, theta0s, wheel, variants, replace(rule, dt=0.5 * dt), record_dt,
                             engine, progress, "FVM bifurcation, half step")
        settings["step_check"] = vehicle_step_check(runs, half, dt)
    return VehicleBifurcation(runs, settings, hopf)
