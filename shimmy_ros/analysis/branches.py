"""Branches of a brute-force bifurcation diagram (no ROS): clustering of the steady amplitudes at one
speed, linking clusters at adjacent speeds into branches, classifying branch ends (Hopf / fold /
grid edge), hysteresis intervals between up- and down-sweeps.

Per (variant, speed) the converged amplitudes are clustered (:func:`cluster_amplitudes`: sorted; a new
cluster where consecutive amplitudes differ by more than the factor ``gap``; equilibria form their own
cluster), and clusters at adjacent speeds are linked into branches (:func:`link_branches`) when their
amplitudes differ by less than ``link_factor``. A branch end within one grid step of a linear Hopf
speed where the branch is the lowest oscillating solution is a Hopf end, otherwise a fold (or the
grid edge); a branch with folds at both ends is detached from the trivial solution (isola-like).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from shimmy_ros.analysis.steady_state import FloatSeq
from shimmy_ros.analysis.tables import Table

VARIANTS = ("no_nes", "nes")
"""The single-wheel variants: NES locked (Eq. 1/6) and NES active (Eq. 17-18)."""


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
    return [(float(u[i]), float(u[j])) for i, j in true_runs(diff)]


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) indices of every run of consecutive True values of ``mask``."""
    m = np.asarray(mask, dtype=bool)
    out: list[tuple[int, int]] = []
    i = 0
    while i < m.size:
        if m[i]:
            j = i
            while j + 1 < m.size and m[j + 1]:
                j += 1
            out.append((i, j))
            i = j + 1
        else:
            i += 1
    return out


def cluster_table(runs: Table, gap: float, link_factor: float,
                  variants: Sequence[str] = VARIANTS) -> tuple[Table, np.ndarray]:
    """Clusters per (variant, speed) of a run table (columns variant, speed, amplitude, kind,
    max_steer_angle, max_stroke, frequency, source), linked into branches; adds the columns
    ``cluster`` and ``branch`` to ``runs``. Returns (cluster table, run cluster labels)."""
    rows: list[dict[str, Any]] = []
    run_cluster = np.full(len(runs), -1, dtype=int)
    run_ci = np.full(len(runs), -1, dtype=int)  # row of the cluster table
    for v in variants:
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


def branches_of(ct: Table, hopf: dict[str, list[dict[str, Any]]],
                variants: Sequence[str] = VARIANTS) -> list[Branch]:
    """The :class:`Branch` objects of a cluster table, each end classified as 'hopf' (within one grid
    step of a linear Hopf speed of ``hopf[variant]`` and the lowest oscillation there), 'fold' or
    'edge' (the grid ends there)."""
    out: list[Branch] = []
    if len(ct) == 0:
        return out
    for v in variants:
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
