"""Bifurcation diagrams by direct simulation (no ROS): paper Fig. 4, Fig. 7a and Fig. 14a-c.

What is computed
----------------
For every speed ``u`` of a grid and every *variant* (``"no_nes"``: the SWS of Eq. 1/6 with the NES
locked; ``"nes"``: Eq. 17-18 with the sign corrections of the model notes) the steady-state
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

Transient rule (:class:`SteadyStateRule`)
-----------------------------------------
A fresh run lasts ``t_end`` (60 s), a continuation step ``t_step`` (30 s); everything before the
final ``window`` (20 s) is discarded as transient. The window is split in two halves with Eq. 24
amplitudes ``A1``, ``A2``. The run is *converged* when ``|A1 − A2| ≤ rtol_trend · max(A1, A2)``
(3 %: a drift slower than about 0.003 1/s passes, i.e. only within ~0.1 m/s of a Hopf speed).
Otherwise it is continued by ``t_extend`` (40 s) and measured again, at most ``max_extend`` (2)
times; it is then also converged when its last three half-window amplitudes are not monotone (the
envelope fluctuates instead of drifting, as the NES's modulated low branch does by about ±10 %
between 10 s windows) and agree within ``rtol`` (20 %). Classification: ``diverged`` (integrator
status), ``equilibrium`` (``A2 < a_eq`` = 1e-5 rad), ``transient`` (not converged after the
extensions: critical slowing down near a Hopf speed), ``periodic`` (``max|θ| / A − 1 <
modulation_tol`` = 5 %) or ``modulated``. Only converged runs enter clusters, branches, ε and the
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
Per (variant, speed) the converged amplitudes are clustered (sorted; a new cluster where consecutive
amplitudes differ by more than the factor ``cluster_gap``; equilibria form their own cluster), and
clusters at adjacent speeds are linked into branches when their amplitudes differ by less than
``link_factor``. A branch end within one grid step of a linear Hopf speed
(:func:`shimmy_ros.core.stability.hopf_points`) where the branch is the lowest oscillating solution
is a Hopf end, otherwise a fold (or the grid edge when the grid ends there); a branch
with folds at both ends is detached from the trivial solution (an isola in the paper's sense,
closed by an unstable branch). :func:`hysteresis_intervals` gives the speed ranges where up- and
down-sweeps disagree; :func:`basin_boundary` bisects θ0 between the two attractors (the procedure
S-1..S-3 of Sect. 3.2.3, the red dotted line of Fig. 7a).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shimmy_ros.analysis.errors import AnalysisError
from shimmy_ros.analysis.progress import progress_bar
from shimmy_ros.analysis.tables import Table, write_json
from shimmy_ros.core.integrate import OK, batch_sws, integrate_fvm
from shimmy_ros.core.model import N_SWS, fvm_params, sws_initial, sws_params
from shimmy_ros.core.params import WHEELS, Config
from shimmy_ros.core.signals import amplitude as peak_amplitude
from shimmy_ros.core.signals import dominant_frequency
from shimmy_ros.core.stability import hopf_points
from shimmy_ros.core.vehicle import initial_state, state_views

FloatSeq = Sequence[float] | np.ndarray
"""A sequence of floats or a 1-D numpy array."""
VARIANTS = ("no_nes", "nes")
KINDS = ("equilibrium", "periodic", "modulated", "transient", "diverged")
STEADY_KINDS = ("equilibrium", "periodic", "modulated")


_progress = progress_bar  # kept for callers that have not moved to analysis.progress yet


@dataclass(frozen=True)
class SteadyStateRule:
    """Transient rule of the model sweeps (see the module docstring). Times in s, amplitudes in rad."""

    t_end: float = 60.0
    t_step: float = 30.0
    window: float = 20.0
    rtol: float = 0.2
    rtol_trend: float = 0.03
    a_eq: float = 1e-5
    max_extend: int = 2
    t_extend: float = 40.0
    modulation_tol: float = 0.05
    dt: float | None = None  # integrator step; None: cfg.simulation.dt

    def __post_init__(self) -> None:
        if not 0 < self.window <= min(self.t_end, self.t_step):
            raise AnalysisError(f"window = {self.window} s must be in (0, min(t_end, t_step)] "
                                f"= (0, {min(self.t_end, self.t_step)}] s")
        if self.t_extend < self.window:
            raise AnalysisError(f"t_extend = {self.t_extend} s must be >= window = {self.window} s")
        if self.rtol <= 0 or self.rtol_trend <= 0 or self.a_eq <= 0:
            raise AnalysisError("rtol, rtol_trend and a_eq must be > 0")

    def step(self, cfg: Config) -> float:
        return float(self.dt if self.dt is not None else cfg.simulation.dt)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def classify(halves: Sequence[float], max_steer: float, status: int,
             rule: SteadyStateRule) -> tuple[str, str, bool]:
    """(kind, trend, converged) of one run (the transient rule of the module docstring).

    ``halves`` are the Eq. 24 amplitudes of the half-windows measured so far, oldest first (two per
    measurement; an extended run has four, six, ...), ``max_steer`` the max |θ| of the last window.
    Steady when the last two halves agree within ``rule.rtol_trend``, or when the last three are not
    monotone (the envelope fluctuates instead of drifting) and agree within ``rule.rtol``."""
    if status != OK:
        return "diverged", "growing", False
    s = [float(x) for x in halves]
    a1, a2 = s[-2], s[-1]
    hi = max(a1, a2)
    if hi < rule.a_eq or (a2 < rule.a_eq and a2 <= a1):
        return "equilibrium", "steady" if hi < rule.a_eq else "decaying", True
    steady = abs(a1 - a2) <= rule.rtol_trend * hi
    if not steady and len(s) >= 3:
        d1, d2 = s[-2] - s[-3], s[-1] - s[-2]
        steady = d1 * d2 < 0 and max(s[-3:]) <= (1 + rule.rtol) * min(s[-3:])
    if not steady:
        return "transient", "growing" if a2 > a1 else "decaying", False
    a = 0.5 * (a1 + a2)
    mod = max_steer / a - 1.0 if a > 0 else 0.0
    return ("periodic" if mod < rule.modulation_tol else "modulated"), "steady", True


# ---------------------------------------------------------------------------------------------
# batched runs with the half-window convergence check
# ---------------------------------------------------------------------------------------------
@dataclass
class _Stats:
    amplitude: np.ndarray
    a1: np.ndarray
    a2: np.ndarray
    max_steer: np.ndarray
    max_stroke: np.ndarray
    frequency: np.ndarray
    n_peaks: np.ndarray
    status: np.ndarray
    final: np.ndarray
    t_sim: np.ndarray


def _run_batch(X: np.ndarray, P: np.ndarray, t_run: float, rule: SteadyStateRule, dt: float,
               limit: float) -> _Stats:
    """Run ``t_run`` seconds; statistics over the two halves of the final window."""
    h = 0.5 * rule.window
    r1 = batch_sws(X, P, dt, t_run - h, h, limit=limit)
    r2 = batch_sws(r1.final_state, P, dt, h, h, limit=limit)
    n1, n2 = r1.n_peaks.astype(float), r2.n_peaks.astype(float)
    amp = np.where(n1 + n2 > 0, (r1.amplitude * n1 + r2.amplitude * n2) / np.maximum(n1 + n2, 1), 0.0)
    status = np.where(r1.status != OK, r1.status, r2.status)
    return _Stats(amp, r1.amplitude, r2.amplitude, np.maximum(r1.max_steer_angle, r2.max_steer_angle),
                  np.maximum(r1.max_stroke, r2.max_stroke), 0.5 * (r1.frequency + r2.frequency),
                  (n1 + n2).astype(int), status.astype(int), r2.final_state, np.full(X.shape[0], t_run))


def _settle(X: np.ndarray, P: np.ndarray, t_run: float, rule: SteadyStateRule, dt: float,
            limit: float) -> tuple[_Stats, list[tuple[str, str, bool]]]:
    """Run, then extend the unconverged runs (at most ``rule.max_extend`` times)."""
    st = _run_batch(X, P, t_run, rule, dt, limit)
    halves = [[float(st.a1[i]), float(st.a2[i])] for i in range(len(X))]
    cls = [classify(halves[i], st.max_steer[i], st.status[i], rule) for i in range(len(X))]
    for _ in range(rule.max_extend):
        redo = np.array([i for i, c in enumerate(cls) if c[0] == "transient"], dtype=int)
        if redo.size == 0:
            break
        s2 = _run_batch(st.final[redo], P[redo], rule.t_extend, rule, dt, limit)
        for name in ("amplitude", "a1", "a2", "max_steer", "max_stroke", "frequency", "n_peaks", "status"):
            getattr(st, name)[redo] = getattr(s2, name)
        st.final[redo] = s2.final
        st.t_sim[redo] += rule.t_extend
        for j, i in enumerate(redo):
            halves[i] += [float(s2.a1[j]), float(s2.a2[j])]
            cls[i] = classify(halves[i], s2.max_steer[j], s2.status[j], rule)
    return st, cls


# ---------------------------------------------------------------------------------------------
# clustering, branches, hysteresis
# ---------------------------------------------------------------------------------------------
def cluster_amplitudes(amplitudes: FloatSeq, kinds: Sequence[str] | np.ndarray | None = None,
                       gap: float = 2.0) -> np.ndarray:
    """Cluster labels (0, 1, … in increasing amplitude) of the steady amplitudes at one speed.

    Runs of kind ``equilibrium`` form cluster 0 with amplitude 0; the others are sorted and a new
    cluster starts where two consecutive amplitudes differ by more than the factor ``gap``.
    Labels −1 mark runs not clustered (kind not steady)."""
    a = np.asarray(amplitudes, dtype=float)
    k = np.asarray(kinds if kinds is not None else ["periodic"] * a.size)
    lab = np.full(a.size, -1, dtype=int)
    eq = k == "equilibrium"
    osc = np.isin(k, ("periodic", "modulated")) & (a > 0)
    nxt = 0
    if np.any(eq):
        lab[eq] = 0
        nxt = 1
    idx = np.nonzero(osc)[0]
    if idx.size:
        order = idx[np.argsort(a[idx])]
        c = nxt
        lab[order[0]] = c
        for prev, cur in zip(order[:-1], order[1:], strict=False):
            if a[cur] > gap * a[prev]:
                c += 1
            lab[cur] = c
    return lab


@dataclass
class Branch:
    """A chain of clusters at adjacent speeds (one attractor family)."""

    variant: str
    id: int
    kind: str  # equilibrium | periodic | modulated | mixed
    speeds: np.ndarray
    amplitude: np.ndarray  # mean of the cluster [rad]
    amplitude_min: np.ndarray
    amplitude_max: np.ndarray
    start: str = "edge"  # 'hopf' | 'fold' | 'edge' (grid edge)
    end: str = "edge"

    @property
    def detached(self) -> bool:
        """Bounded by folds at both ends (not connected to a Hopf point): an isola-like branch."""
        return self.kind != "equilibrium" and self.start == "fold" and self.end == "fold"

    def to_dict(self) -> dict[str, Any]:
        return {"variant": self.variant, "id": self.id, "kind": self.kind, "speeds": self.speeds,
                "amplitude": self.amplitude, "amplitude_min": self.amplitude_min,
                "amplitude_max": self.amplitude_max, "start": self.start, "end": self.end,
                "detached": self.detached, "u_min": float(self.speeds.min()), "u_max": float(self.speeds.max())}


def link_branches(clusters: Table, link_factor: float = 2.5) -> np.ndarray:
    """Branch ids for the rows of a cluster table (columns variant, speed, amplitude, kind).

    Equilibrium clusters get branch 0 of their variant; an oscillating cluster joins the branch of
    the closest (in log amplitude) unmatched cluster at the previous grid speed if the amplitudes
    differ by less than ``link_factor``, else it starts a new branch."""
    bid = np.full(len(clusters), -1, dtype=int)
    if len(clusters) == 0:
        return bid
    var, spd, amp, kind = clusters["variant"], clusters["speed"], clusters["amplitude"], clusters["kind"]
    for v in np.unique(var):
        rows_v = np.nonzero(var == v)[0]
        grid = np.unique(spd[rows_v])
        next_id = 1
        prev: list[Any] = []
        for u in grid:
            here = [i for i in rows_v if spd[i] == u]
            cur: list[Any] = []
            for i in here:
                if kind[i] == "equilibrium":
                    bid[i] = 0
            osc = [i for i in here if kind[i] != "equilibrium"]
            pairs = sorted(((abs(math.log(amp[i] / amp[j])), i, j) for i in osc for j in prev),
                           key=lambda x: x[0])
            used_i: set[Any] = set()
            used_j: set[Any] = set()
            for dist, i, j in pairs:
                if i in used_i or j in used_j or dist > math.log(link_factor):
                    continue
                bid[i] = bid[j]
                used_i.add(i)
                used_j.add(j)
            for i in sorted(osc, key=lambda i: amp[i]):
                if bid[i] < 0:
                    bid[i] = next_id
                    next_id += 1
                cur.append(i)
            prev = cur
    return bid


def hysteresis_intervals(speeds: FloatSeq, a_up: FloatSeq, a_down: FloatSeq,
                         rtol: float = 0.5, a_eq: float = 1e-5) -> list[tuple[float, float]]:
    """Speed intervals ``[u_start, u_end]`` where the up-sweep and the down-sweep amplitudes at the
    same speed disagree: ``|ln(max(a_up, a_eq) / max(a_down, a_eq))| > ln(1 + rtol)``.

    Inputs are on a common speed grid (sorted here); NaN entries (no value) never count."""
    u = np.asarray(speeds, dtype=float)
    order = np.argsort(u)
    u = u[order]
    up = np.maximum(np.asarray(a_up, dtype=float)[order], a_eq)
    dn = np.maximum(np.asarray(a_down, dtype=float)[order], a_eq)
    with np.errstate(invalid="ignore"):
        diff = np.abs(np.log(up / dn)) > math.log1p(rtol)
    diff &= np.isfinite(up) & np.isfinite(dn)
    out: list[tuple[float, float]] = []
    i = 0
    while i < u.size:
        if diff[i]:
            j = i
            while j + 1 < u.size and diff[j + 1]:
                j += 1
            out.append((float(u[i]), float(u[j])))
            i = j + 1
        else:
            i += 1
    return out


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
        largest steady amplitude without NES at the same speed (where that is > 0)."""
        c = self.clusters
        rows = []
        for u in np.unique(c["speed"]) if len(c) else []:
            ref = (c["variant"] == "no_nes") & (c["speed"] == u) & (c["kind"] != "equilibrium")
            if not np.any(ref):
                continue
            a_ref = float(np.max(c["amplitude"][ref]))
            for i in np.nonzero((c["variant"] == "nes") & (c["speed"] == u))[0]:
                rows.append({"speed": float(u), "branch": int(c["branch"][i]), "kind": str(c["kind"][i]),
                             "amplitude_nes": float(c["amplitude"][i]), "amplitude_no_nes": a_ref,
                             "epsilon": float(c["amplitude"][i]) / a_ref, "n_runs": int(c["n_runs"][i])})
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


def _cluster_table(runs: Table, gap: float, link_factor: float) -> tuple[Table, np.ndarray]:
    rows: list[dict[str, Any]] = []
    run_cluster = np.full(len(runs), -1, dtype=int)
    run_ci = np.full(len(runs), -1, dtype=int)  # row of the cluster table
    for v in VARIANTS:
        for u in np.unique(runs["speed"]):
            m = np.nonzero((runs["variant"] == v) & (runs["speed"] == u))[0]
            if m.size == 0:
                continue
            lab = cluster_amplitudes(runs["amplitude"][m], runs["kind"][m], gap)
            run_cluster[m] = lab
            for c in sorted(set(lab.tolist()) - {-1}):
                mm = m[lab == c]
                kinds = list(runs["kind"][mm])
                kind = max(set(kinds), key=kinds.count) if len(set(kinds)) == 1 else (
                    "equilibrium" if "equilibrium" in kinds else "mixed")
                a = runs["amplitude"][mm]
                eq = kind == "equilibrium"
                run_ci[mm] = len(rows)
                rows.append({"variant": v, "speed": float(u), "cluster": int(c),
                             "amplitude": 0.0 if eq else float(np.mean(a)),
                             "amplitude_min": 0.0 if eq else float(np.min(a)),
                             "amplitude_max": 0.0 if eq else float(np.max(a)),
                             "max_steer_angle": float(np.max(runs["max_steer_angle"][mm])),
                             "max_stroke": float(np.mean(runs["max_stroke"][mm])),
                             "frequency": float(np.mean(runs["frequency"][mm])),
                             "kind": kind, "n_runs": int(mm.size),
                             "sources": ",".join(sorted(set(runs["source"][mm].tolist())))})
    ct = Table.from_rows(rows, {"speed": "m/s", "amplitude": "rad", "amplitude_min": "rad",
                                "amplitude_max": "rad", "max_steer_angle": "rad", "max_stroke": "m",
                                "frequency": "Hz"})
    if len(ct):
        ct.columns["branch"] = link_branches(ct, link_factor)
    run_branch = np.where(run_ci >= 0, ct["branch"][np.maximum(run_ci, 0)] if len(ct) else -1, -1)
    runs.columns["cluster"] = run_cluster
    runs.columns["branch"] = np.asarray(run_branch, dtype=int)
    return ct, run_cluster


def _branches(ct: Table, hopf: dict[str, list[dict[str, Any]]]) -> list[Branch]:
    out: list[Branch] = []
    if len(ct) == 0:
        return out
    for v in VARIANTS:
        mv = ct["variant"] == v
        grid = np.unique(ct["speed"][mv])
        if grid.size == 0:
            continue
        hs = [h["speed"] for h in hopf.get(v, [])]
        for b in np.unique(ct["branch"][mv]):
            m = mv & (ct["branch"] == b)
            order = np.argsort(ct["speed"][m])
            sp = ct["speed"][m][order]
            a = ct["amplitude"][m][order]
            kinds = set(ct["kind"][m].tolist())
            kind = kinds.pop() if len(kinds) == 1 else "mixed"
            br = Branch(v, int(b), kind, sp, a, ct["amplitude_min"][m][order], ct["amplitude_max"][m][order])
            if kind != "equilibrium":
                for side, su, au in (("start", sp[0], a[0]), ("end", sp[-1], a[-1])):
                    gi = int(np.searchsorted(grid, su))
                    nb = gi - 1 if side == "start" else gi + 1
                    if nb < 0 or nb >= grid.size:
                        etype = "edge"
                    else:
                        lo, hi = sorted((float(grid[nb]), float(su)))
                        near_hopf = any(lo - 1e-9 <= h <= hi + 1e-9 for h in hs)
                        here = mv & (ct["speed"] == su) & (ct["kind"] != "equilibrium")
                        lowest = bool(au <= np.min(ct["amplitude"][here]))
                        # the branch born at a Hopf point is the lowest oscillation next to it
                        etype = "hopf" if (near_hopf and lowest) else "fold"
                    setattr(br, side, etype)
            out.append(br)
    return out


def sws_bifurcation(cfg: Config, speeds: FloatSeq = DEFAULT_SPEEDS,
                    theta0s: FloatSeq = DEFAULT_THETA0, strokes: FloatSeq = DEFAULT_STROKES,
                    variants: Sequence[str] = VARIANTS, chains: Sequence[ChainSpec] = DEFAULT_CHAINS,
                    rule: SteadyStateRule | None = None, cluster_gap: float = 2.0, link_factor: float = 2.5,
                    basin_iterations: int = 0, progress: bool = True) -> BifurcationDiagram:
    """Bifurcation diagram of the single wheel with and without NES (Eq. 1, 6, 17-18; amplitude by
    Eq. 24) over ``speeds`` [m/s] from an IC set (``theta0s`` × ``strokes``) and continuation chains.

    ``basin_iterations`` > 0 adds :func:`basin_boundary` for the NES variant at the speeds where two
    oscillating solutions coexist (that many bisection steps)."""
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
    bar = _progress(n, "SWS bifurcation", progress)
    for k in range(n):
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
        results: dict[int, tuple[_Stats, list[tuple[str, str, bool]], np.ndarray]] = {}
        for t_run in np.unique(t_runs):
            idx = np.nonzero(t_runs == t_run)[0]
            st, cls = _settle(Xa[idx], Pa[idx], float(t_run), rule, dt, limit)
            results[int(round(t_run * 1e6))] = (st, cls, idx)
        for st, cls, idx in results.values():
            for j, i in enumerate(idx):
                m = meta[i]
                kind, trend, conv = cls[j]
                a = float(st.amplitude[j])
                rows.append({"variant": m["variant"], "source": m["source"], "chain": m["chain"],
                             "speed": m["speed"], "theta0": m["theta0"], "stroke0": m["stroke0"],
                             "kicked": m["kicked"], "amplitude": a, "amplitude_1": float(st.a1[j]),
                             "amplitude_2": float(st.a2[j]), "max_steer_angle": float(st.max_steer[j]),
                             "modulation": float(st.max_steer[j] / a - 1.0) if a > 0 else 0.0,
                             "max_stroke": float(st.max_stroke[j]), "frequency": float(st.frequency[j]),
                             "n_peaks": int(st.n_peaks[j]), "status": int(st.status[j]), "trend": trend,
                             "kind": kind, "converged": conv, "t_sim": float(st.t_sim[j])})
                if i < n_chain:  # carry the state over (a diverged chain restarts at rest)
                    x_end = st.final[j] if st.status[j] == OK else sws_initial(0.0, 0.0, 0.0, l)
                    chain_state[m["_key"]] = _with_amplitude(x_end, 0.0 if kind == "equilibrium" else a)
        bar.update(1)
    bar.close()
    runs = Table({k: np.array([r[k] for r in rows]) for k in RUN_COLUMNS if k not in ("cluster", "branch")},
                 RUN_UNITS)
    hopf = _hopf_table(cfg, variants)
    clusters, _ = _cluster_table(runs, cluster_gap, link_factor)
    branches = _branches(clusters, hopf)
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
        st, cls = _settle(X, P, rule.t_end, rule, dt, limit)
        return np.array([0.0 if c[0] in ("equilibrium", "diverged") else a
                         for a, c in zip(st.amplitude, cls, strict=True)])

    bar = _progress(n_iter + 1, "basin boundary", progress)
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
                rule: SteadyStateRule | None = None) -> _Stats:
    """Fresh runs (one per speed) under the same transient rule, without extension: the reference
    the tests compare the diagram with (Eq. 24 amplitudes in ``.amplitude``)."""
    rule = rule or SteadyStateRule()
    X = np.array([sws_initial(theta0, 0.0, stroke0 if nes else 0.0, cfg.nes.l) for _ in speeds])
    P = np.array([sws_params(cfg, float(u), nes) for u in speeds])
    return _run_batch(X, P, rule.t_end, rule, rule.step(cfg), cfg.simulation.divergence_limit)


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


def vehicle_bifurcation(cfg: Config, speeds: FloatSeq = DEFAULT_VEHICLE_SPEEDS,
                        theta0s: FloatSeq = (1e-3, 0.02), wheel: int = 0,
                        variants: Sequence[str] = VARIANTS, rule: SteadyStateRule | None = None,
                        record_dt: float = 1e-3, cluster_gap: float = 2.0, progress: bool = True) -> VehicleBifurcation:
    """Full vehicle (Eq. 26-29 with four SWS+NES) at each speed, one fresh run per (variant, θ0):
    θ(0) = θ0 on ``wheel`` (0 = FL), all NES on (``"nes"``) or all locked (``"no_nes"``). The transient
    rule is the SWS one (``t_end``, ``window`` halves, ``rtol``; no extension)."""
    rule = rule or SteadyStateRule()
    dt = rule.step(cfg)
    l = cfg.nes.l
    rows: list[dict[str, Any]] = []
    combos = [(v, float(u), float(th)) for v in variants for u in speeds for th in theta0s]
    bar = _progress(len(combos), "FVM bifurcation", progress)
    for v, u, th in combos:
        init = [0.0, 0.0, 0.0, 0.0]
        init[wheel] = th
        x0 = initial_state(cfg, init)
        p = fvm_params(cfg, u, (v == "nes",) * 4)
        t, h, st = integrate_fvm(x0, p, dt, rule.t_end, record_dt, cfg.simulation.divergence_limit)
        sig = vehicle_signals(h, l)
        row: dict[str, Any] = {"variant": v, "speed": u, "theta0": th, "wheel": WHEELS[wheel], "status": st}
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
        rows.append(row)
        bar.update(1)
    bar.close()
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
    settings = {"speeds": list(speeds), "theta0s": list(theta0s), "wheel": WHEELS[wheel],
                "variants": list(variants), "rule": rule.to_dict(), "dt": dt, "record_dt": record_dt,
                "config_source": cfg.source}
    return VehicleBifurcation(runs, settings, hopf)
