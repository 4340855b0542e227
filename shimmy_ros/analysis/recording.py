"""Analysis of recordings (bags written by the recorder, or any dict of per-topic arrays in the
layout of :class:`shimmy_ros.recording.reader.Recording.arrays`).

Input topics and fields (wheel order FL, FR, RL, RR; ``t`` = header stamp [s]):
``/chassis/wheel_states``: ``steer_angle`` (N, 4), ``steer_rate``, ``slip_angle``, ``lateral_force``,
``steer_reference``; ``/chassis/nes_states``: ``stroke`` (N, 4), ``stroke_velocity``, ``force``,
``enabled``; ``/chassis/body_state``: ``v_x``, ``v_y``, ``yaw_rate``, ``x``, ``y``, ``heading``.

Rules (:class:`SegmentRule`)
----------------------------
* **Segments** are the plateaus of ``v_x``: maximal runs of samples within ``speed_tol`` of the
  plateau's first sample, split where the NES state (``enabled``) changes or the time runs backwards;
  plateaus shorter than ``min_duration`` are dropped. An ``events`` list (the experiment's steps,
  resets and kicks: mappings with ``t`` [s, simulation time] and ``kind``) also splits at ``reset``
  events. An event acts on the first sample after its time.
* **Transient**: the first ``t_transient`` seconds after the segment start and after every
  disturbing event (reset, parameter change, kick, numerical recovery) inside the segment are
  discarded; the rest (at least ``min_window``) is the measurement window.
* **Amplitude** per wheel: Eq. 24 on the samples (peaks ``|θ_m| > max(|θ_{m−1}|, |θ_{m+1}|)``,
  mean ``|peak|``), with each peak refined by the vertex of the parabola through the three samples
  (the recording's sampling, 100-200 Hz, would otherwise underestimate a 6 Hz amplitude by up to
  1-2 %). **Convergence** (as the model's rule): the amplitudes of the two halves of the window
  agree within ``rtol_trend`` (3 %), or those of its three thirds are not monotone (a fluctuating,
  modulated envelope rather than a drift) and agree within ``rtol`` (20 %).
* **Frequency**: FFT peak (:func:`shimmy_ros.core.signals.dominant_frequency`) over the window.
* **Lost samples** (gaps in the stamps, e.g. a recorder that fell behind): never interpolated —
  peaks are taken within each contiguous block, the frequency from the longest block; each segment
  reports its ``coverage`` (fraction of the window with samples).
* **Runs**: with ``events`` (the experiment runner's log), a plateau belongs to the run of the
  latest disturbing event (reset, parameter change, kick) carrying a ``run`` name at or before its
  start (+ ``run_tol``), else of the first one within ``run_late`` after its start (an action
  that changes nothing visible cannot be aligned and keeps its late logged time); plateaus before
  the first one (the simulation running before the experiment started) are dropped. Event times
  are first moved to when the simulation applied the action (:func:`align_events`).
* **Direction**: ``up``/``down`` when the plateau's speed is above/below the previous plateau's
  of the same run and NES state (the first plateau takes the direction of the next), else ``hold``.
* **ε** (Eq. 23) per wheel: amplitude of a NES segment over that of the no-NES segment at the
  same speed (within ``speed_match_tol``) and direction (any direction if none).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shimmy_ros.analysis.bifurcation import hysteresis_intervals
from shimmy_ros.analysis.errors import RecordingAnalysisError
from shimmy_ros.analysis.tables import Table, write_json
from shimmy_ros.core.params import WHEELS
from shimmy_ros.core.signals import dominant_frequency

TOPIC_WHEELS = "/chassis/wheel_states"
TOPIC_NES = "/chassis/nes_states"
TOPIC_BODY = "/chassis/body_state"
TOPIC_ESTIMATE = "/shimmy/estimate"
TOPICS = (TOPIC_WHEELS, TOPIC_NES, TOPIC_BODY, TOPIC_ESTIMATE)
DISTURBING_EVENTS = ("reset", "params", "kick", "recovery")
"""Event kinds after which the transient is skipped again ('step' and 'done' only mark time)."""

Arrays = Mapping[str, Mapping[str, np.ndarray]]


def load_recording(path: str | Path, topics: Sequence[str] = TOPICS) -> dict[str, dict[str, np.ndarray]]:
    """Per-topic arrays of a recording (bag directory or ``.mcap``) through
    :class:`shimmy_ros.recording.reader.Recording`; topics absent from the bag are left out."""
    from shimmy_ros.recording.reader import Recording

    rec = Recording(path)
    have = set(rec.topics())
    return {t: rec.arrays(t) for t in topics if t in have}


@dataclass(frozen=True)
class SegmentRule:
    """Segmentation and transient rule (module docstring). Times [s], speeds [m/s], angles [rad]."""

    speed_tol: float = 0.05
    min_duration: float = 2.0
    t_transient: float = 5.0
    min_window: float = 2.0
    refine_peaks: bool = True
    rtol: float = 0.2
    rtol_trend: float = 0.03
    a_eq: float = 1e-5
    speed_match_tol: float = 0.25
    run_tol: float = 0.5
    run_late: float = 2.0
    align_window: float = 5.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def peaks(x: np.ndarray, refine: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(indices, |peak| values) of Eq. 24, ``|x_m| > max(|x_{m−1}|, |x_{m+1}|)``; ``refine`` replaces
    each peak sample by the vertex of the parabola through it and its two neighbours (uniform
    sampling; not across a zero crossing, where |x| has a kink)."""
    a = np.abs(np.asarray(x, dtype=float))
    if a.size < 3:
        return np.zeros(0, dtype=int), np.zeros(0)
    m = np.nonzero((a[1:-1] > a[:-2]) & (a[1:-1] > a[2:]))[0] + 1
    pk = a[m]
    if refine and m.size:
        y0, y1, y2 = a[m - 1], a[m], a[m + 1]
        den = y0 - 2 * y1 + y2
        with np.errstate(divide="ignore", invalid="ignore"):
            corr = np.where(den < 0, (y2 - y0) ** 2 / (8 * den), 0.0)
        xs = np.asarray(x, dtype=float)
        same_sign = (np.sign(xs[m - 1]) == np.sign(xs[m])) & (np.sign(xs[m + 1]) == np.sign(xs[m]))
        pk = y1 - np.where(same_sign, corr, 0.0)
    return m, pk


def peak_amplitude(x: np.ndarray, refine: bool = True) -> tuple[float, int]:
    """(mean |peak|, number of peaks) of a uniformly sampled signal by Eq. 24 (:func:`peaks`)."""
    _, pk = peaks(x, refine)
    return (float(np.mean(pk)), int(pk.size)) if pk.size else (0.0, 0)


@dataclass(frozen=True)
class Segment:
    index: int
    t_start: float
    t_end: float
    t_measure: float
    speed: float
    nes: str  # 'nes' (all enabled), 'no_nes' (none) or 'mixed:TFTT'
    direction: str
    run: str  # name of the experiment run (from the events), '' without events
    i0: int  # body-sample index range [i0, i1)
    i1: int


def nes_label(enabled: Sequence[bool] | np.ndarray) -> str:
    e = [bool(x) for x in enabled]
    if all(e):
        return "nes"
    if not any(e):
        return "no_nes"
    return "mixed:" + "".join("T" if x else "F" for x in e)


def _state_at(t_query: np.ndarray, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Value of a piecewise-constant signal (latest sample at or before each query time)."""
    idx = np.clip(np.searchsorted(t, t_query, side="right") - 1, 0, len(t) - 1)
    return values[idx]


def segment_by_speed(t: np.ndarray, v_x: np.ndarray, nes_t: np.ndarray | None = None,
                     nes_enabled: np.ndarray | None = None, rule: SegmentRule | None = None,
                     events: Sequence[Mapping[str, Any]] = ()) -> list[Segment]:
    """Plateaus of ``v_x`` (``t`` [s] sorted per recording; a backward jump splits), each with its
    NES state, direction and measurement start (rules in the module docstring)."""
    rule = rule or SegmentRule()
    t = np.asarray(t, dtype=float)
    v = np.asarray(v_x, dtype=float)
    if t.size == 0:
        return []
    if nes_t is not None and nes_enabled is not None and len(nes_t):
        en = np.asarray(nes_enabled, dtype=bool).reshape(len(nes_t), -1)
        lab_rows = np.array([nes_label(r) for r in en])
        labels = _state_at(t, np.asarray(nes_t, dtype=float), lab_rows)
    else:
        labels = np.full(t.size, "unknown")
    # an event acts on the first sample after it (the sample at its own time is the old state)
    ev_t = np.array([float(e["t"]) for e in events])
    ev_idx = np.searchsorted(t, ev_t + 1e-6, side="right")  # 1 µs: stamps are sums of float steps
    reset_idx = {int(i) for i, e in zip(ev_idx, events, strict=True) if e.get("kind") == "reset"}
    disturbs = np.array([e.get("kind") in DISTURBING_EVENTS for e in events], dtype=bool)
    raw: list[tuple[int, int]] = []
    i0 = 0
    for i in range(1, t.size + 1):
        split = i == t.size
        if not split:
            split = (abs(v[i] - v[i0]) > rule.speed_tol or labels[i] != labels[i0] or t[i] < t[i - 1]
                     or i in reset_idx)
        if split:
            raw.append((i0, i))
            i0 = i
    segs: list[dict[str, Any]] = []
    for a, b in raw:
        dur = t[b - 1] - t[a]
        if dur < rule.min_duration:
            continue
        t0, t1 = float(t[a]), float(t[b - 1])
        inside = ev_t[(ev_idx >= a) & (ev_idx < b) & disturbs] if ev_t.size else ev_t
        tm = max([t0] + [float(x) for x in inside]) + rule.t_transient
        if t1 - tm < rule.min_window:
            continue
        acts = [e for e in events if "run" in e and e.get("kind") in DISTURBING_EVENTS]
        before = [e for e in acts if float(e["t"]) <= t0 + rule.run_tol]
        late = [e for e in acts if t0 + rule.run_tol < float(e["t"]) <= min(t1, t0 + rule.run_late)]
        if before:
            run = str(max(before, key=lambda e: float(e["t"]))["run"])
        elif late:  # an action the recording does not show (no change), logged late
            run = str(min(late, key=lambda e: float(e["t"]))["run"])
        else:
            run = ""
        segs.append({"t_start": t0, "t_end": t1, "t_measure": tm, "speed": float(np.median(v[a:b])),
                     "nes": str(labels[a]), "run": run, "i0": a, "i1": b})
    out: list[Segment] = []
    for k, s in enumerate(segs):
        def same(p: dict[str, Any], s: dict[str, Any] = s) -> bool:
            return bool(p["nes"] == s["nes"] and p["run"] == s["run"])

        prev = next((p for p in reversed(segs[:k]) if same(p)), None)
        nxt = next((p for p in segs[k + 1:] if same(p)), None)
        if prev is not None and abs(prev["speed"] - s["speed"]) > rule.speed_tol:
            d = "up" if s["speed"] > prev["speed"] else "down"
        elif prev is None and nxt is not None and abs(nxt["speed"] - s["speed"]) > rule.speed_tol:
            d = "up" if nxt["speed"] > s["speed"] else "down"
        else:
            d = "hold"
        out.append(Segment(k, s["t_start"], s["t_end"], s["t_measure"], s["speed"], s["nes"], d, s["run"],
                           s["i0"], s["i1"]))
    return out


def align_events(events: Sequence[Mapping[str, Any]], data: Arrays, speed_tol: float = 0.05,
                 max_offset: float = 5.0) -> list[dict[str, Any]]:
    """The runner's events with their times moved to when chassis_sim applied them.

    The runner stamps an action with its own view of the simulation clock when the reply arrives;
    in fast mode, and more so on a loaded machine, that can be off by a second of simulation time
    or more (either way). The recording shows each parameter change: the ``params`` events are
    matched, in order, to the changes of (v_x, NES state) in the recording whose new state is the
    event's target, within ``max_offset`` seconds of the logged time; the change was applied at the
    start of the cycle that produced the first changed sample (its time minus one publish period).
    The ``reset`` and ``kick`` of the same step are moved by
    the same offset (kept in the order reset ≤ parameters ≤ kick). Events without a visible change
    keep their logged time; the logged time is kept as ``t_logged``. Idempotent."""
    out = [dict(e) for e in events]
    if TOPIC_BODY not in data:
        return out
    tb = np.asarray(data[TOPIC_BODY]["t"], float)
    vx = np.asarray(data[TOPIC_BODY]["v_x"], float)
    if tb.size < 2:
        return out
    if TOPIC_NES in data and "enabled" in data[TOPIC_NES]:
        tn = np.asarray(data[TOPIC_NES]["t"], float)
        en_rows = np.asarray(data[TOPIC_NES]["enabled"], bool).reshape(len(tn), -1)
        en = _state_at(tb, tn, en_rows)
    else:
        en = np.ones((tb.size, 4), bool)
    period = float(np.median(np.diff(tb)))
    changed = (np.abs(np.diff(vx)) > speed_tol) | np.any(en[1:] != en[:-1], axis=1)
    trans = np.nonzero(changed)[0] + 1  # first sample of each new state
    k = 0
    for e in out:
        if e.get("kind") != "params":
            continue
        if "t_logged" in e:  # aligned already
            k = int(np.searchsorted(trans, np.searchsorted(tb, float(e["t"])) + 1))
            continue
        target_v = float(e["speed"]) if "speed" in e else None
        target_n = np.asarray(e["nes"], bool) if "nes" in e else None
        if target_v is None and target_n is None:
            continue
        found = None
        for i in range(k, trans.size):
            j = int(trans[i])
            if tb[j] > float(e["t"]) + max_offset:
                break
            if tb[j] < float(e["t"]) - max_offset:
                continue
            if target_v is not None and abs(vx[j] - target_v) > speed_tol:
                continue
            if target_n is not None and not np.array_equal(en[j], target_n):
                continue
            found = i
            break
        if found is None:
            continue
        k = found + 1
        j = int(trans[found])  # the cycle that produced the first new sample started at the previous one
        applied = float(tb[j - 1]) if tb[j] - tb[j - 1] <= 1.5 * period else float(tb[j]) - period
        off = float(e["t"]) - applied
        e["t_logged"], e["t"] = float(e["t"]), applied
        for f in out:
            if f is e or f.get("run") != e.get("run") or f.get("step") != e.get("step") or "t_logged" in f:
                continue
            if f.get("kind") == "reset":
                f["t_logged"] = float(f["t"])
                f["t"] = min(float(f["t"]) - off, applied)
            elif f.get("kind") == "kick":
                f["t_logged"] = float(f["t"])
                f["t"] = max(float(f["t"]) - off, applied)
    return out


def blocks(t: np.ndarray, gap_factor: float = 1.5) -> list[slice]:
    """Contiguous runs of samples: a step longer than ``gap_factor`` × the median step (messages
    lost by the transport) starts a new block."""
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        return [slice(0, t.size)]
    dt = float(np.median(np.diff(t)))
    cut = np.nonzero(np.diff(t) > gap_factor * dt)[0] + 1
    edges = [0, *cut.tolist(), t.size]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def window_stats(t: np.ndarray, x: np.ndarray, rule: SegmentRule) -> dict[str, Any]:
    """Amplitude (Eq. 24, refined peaks), half- and third-window amplitudes, frequency, convergence
    and sample coverage of one signal over a window. Samples lost in transport (gaps) are not
    interpolated: peaks are taken within each contiguous block, the frequency from the longest."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    out: dict[str, Any] = {"amplitude": 0.0, "amplitude_1": 0.0, "amplitude_2": 0.0, "frequency": 0.0,
                           "n_peaks": 0, "converged": False, "coverage": 0.0}
    if t.size < 3:
        return out
    dt = float(np.median(np.diff(t)))
    tp_l, ap_l = [], []
    longest = slice(0, 0)
    covered = 0.0
    for b in blocks(t):
        if b.stop - b.start > longest.stop - longest.start:
            longest = b
        covered += (t[b.stop - 1] - t[b.start]) + dt
        m, pk = peaks(x[b], rule.refine_peaks)
        tp_l.append(t[b][m])
        ap_l.append(pk)
    tp, ap = np.concatenate(tp_l), np.concatenate(ap_l)
    span = t[-1] - t[0] + dt
    out["coverage"] = float(min(1.0, covered / span))
    if ap.size == 0:
        out["converged"] = True  # no oscillation at all
        return out

    def part(k: int, n: int) -> float:
        lo, hi = t[0] + k * span / n, t[0] + (k + 1) * span / n
        sel = ap[(tp >= lo) & (tp < hi)]
        return float(np.mean(sel)) if sel.size else 0.0

    a = float(np.mean(ap))
    a1, a2 = part(0, 2), part(1, 2)
    out.update(amplitude=a, amplitude_1=a1, amplitude_2=a2, n_peaks=int(ap.size))
    xl = x[longest]
    if a >= rule.a_eq and xl.size > 8 and (xl.size * dt) >= 2.0:
        out["frequency"] = dominant_frequency(xl, dt)
    hi = max(a1, a2)
    conv = hi < rule.a_eq or abs(a1 - a2) <= rule.rtol_trend * hi
    if not conv:  # fluctuating (thirds not monotone) within rtol: a modulated steady state
        th = [part(k, 3) for k in range(3)]
        conv = (th[1] - th[0]) * (th[2] - th[1]) < 0 and max(th) <= (1 + rule.rtol) * min(th) and min(th) > 0
    out["converged"] = bool(conv)
    return out


@dataclass
class RecordingAnalysis:
    """Per-segment steady-state results of a recording, ε between NES and no-NES segments and
    hysteresis between up and down sweeps."""

    segments: Table
    epsilon: Table
    settings: dict[str, Any]

    def hysteresis(self, rtol: float = 0.5) -> list[dict[str, Any]]:
        """Per NES state and wheel: speed intervals where the up- and down-sweep amplitudes differ
        (:func:`shimmy_ros.analysis.bifurcation.hysteresis_intervals`)."""
        s = self.segments
        out: list[dict[str, Any]] = []
        if len(s) == 0:
            return out
        for run, lab in sorted({(str(a), str(b)) for a, b in zip(s["run"], s["nes"], strict=True)}):
            grp = (s["nes"] == lab) & (s["run"] == run)
            up = grp & (s["direction"] == "up")
            dn = grp & (s["direction"] == "down")
            if not np.any(up) or not np.any(dn):
                continue
            grid = np.unique(np.round(s["speed"][up | dn], 1))
            tol = self.settings["rule"]["speed_match_tol"]
            for w in WHEELS:
                amp = np.where(s[f"conv_{w}"], s[f"amp_{w}"], np.nan)  # unconverged: no evidence
                au = [_nearest(s["speed"][up], amp[up], u, tol) for u in grid]
                ad = [_nearest(s["speed"][dn], amp[dn], u, tol) for u in grid]
                for a, b in hysteresis_intervals(grid, au, ad, rtol, self.settings["rule"]["a_eq"]):
                    out.append({"run": run, "nes": lab, "wheel": w, "u_start": a, "u_end": b})
        return out

    def model_points(self, wheel: str = "FL") -> Table:
        """(speed, amplitude, variant, direction) of one wheel, to draw on a bifurcation diagram."""
        s = self.segments
        m = np.isin(s["nes"], ("nes", "no_nes")) if len(s) else np.zeros(0, bool)
        return Table({"speed": s["speed"][m], "amplitude": s[f"amp_{wheel}"][m], "variant": s["nes"][m],
                      "direction": s["direction"][m], "run": s["run"][m]}) if len(s) else Table({})

    def to_csv(self, path: str | Path) -> Path:
        return self.segments.to_csv(path)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "recording_analysis", "settings": self.settings, "segments": self.segments.to_dict(),
                "epsilon": self.epsilon.to_dict(), "hysteresis": self.hysteresis()}

    def to_json(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())


def _nearest(speeds: np.ndarray, values: np.ndarray, u: float, tol: float) -> float:
    if speeds.size == 0:
        return float("nan")
    i = int(np.argmin(np.abs(speeds - u)))
    return float(values[i]) if abs(speeds[i] - u) <= tol else float("nan")


def _field(data: Arrays, topic: str, name: str) -> np.ndarray:
    if topic not in data:
        raise RecordingAnalysisError(f"the recording has no topic {topic!r} (has: {sorted(data)})")
    if name not in data[topic]:
        raise RecordingAnalysisError(f"topic {topic!r} has no field {name!r} (has: {sorted(data[topic])})")
    return np.asarray(data[topic][name])


def lost_samples(t: np.ndarray) -> int:
    """Samples missing from a stream of stamps at a constant rate (lost in transport)."""
    t = np.asarray(t, dtype=float)
    if t.size < 3:
        return 0
    d = np.diff(t)
    dt = float(np.median(d))
    return int(np.sum(np.maximum(np.round(d / dt) - 1, 0))) if dt > 0 else 0


def analyse_arrays(data: Arrays, rule: SegmentRule | None = None,
                   events: Sequence[Mapping[str, Any]] = ()) -> RecordingAnalysis:
    """Segment a recording by speed and NES state and compute, per segment and wheel, the steady
    amplitude (Eq. 24), the dominant frequency, NES stroke, v_y and yaw-rate amplitudes; then ε
    (Eq. 23) between NES and no-NES segments at the same speed and direction."""
    rule = rule or SegmentRule()
    events = align_events(events, data, rule.speed_tol, rule.align_window)
    tb = _field(data, TOPIC_BODY, "t").astype(float)
    vx = _field(data, TOPIC_BODY, "v_x").astype(float)
    tw = _field(data, TOPIC_WHEELS, "t").astype(float)
    th = _field(data, TOPIC_WHEELS, "steer_angle").astype(float).reshape(len(tw), -1)
    nes_t = nes_en = stroke = None
    if TOPIC_NES in data:
        nes_t = _field(data, TOPIC_NES, "t").astype(float)
        nes_en = _field(data, TOPIC_NES, "enabled").astype(bool).reshape(len(nes_t), -1)
        stroke = _field(data, TOPIC_NES, "stroke").astype(float).reshape(len(nes_t), -1)
    segs = segment_by_speed(tb, vx, nes_t, nes_en, rule, events)
    if any("run" in e for e in events):  # data before the experiment's first step is not part of it
        segs = [s for s in segs if s.run]
    if not segs:
        raise RecordingAnalysisError(
            f"no speed plateau of at least {rule.min_duration:g} s with {rule.min_window:g} s left after the "
            f"{rule.t_transient:g} s transient ({tb.size} body samples over "
            f"{(tb[-1] - tb[0]) if tb.size else 0:.3g} s)")
    rows = []
    body = data[TOPIC_BODY]
    for s in segs:
        row: dict[str, Any] = {"segment": s.index, "run": s.run, "speed": s.speed, "nes": s.nes,
                               "direction": s.direction,
                               "t_start": s.t_start, "t_measure": s.t_measure, "t_end": s.t_end}
        mw = (tw >= s.t_measure) & (tw <= s.t_end)
        # one recording of chassis_sim has monotonic simulation time (a reset keeps the time)
        conv = True
        for i, w in enumerate(WHEELS):
            st = window_stats(tw[mw], th[mw, i], rule) if np.count_nonzero(mw) > 8 else \
                {"amplitude": float("nan"), "amplitude_1": float("nan"), "amplitude_2": float("nan"),
                 "frequency": float("nan"), "n_peaks": 0, "converged": False, "coverage": 0.0}
            row[f"amp_{w}"] = st["amplitude"]
            row[f"freq_{w}"] = st["frequency"]
            row[f"conv_{w}"] = st["converged"]
            row["coverage"] = min(row.get("coverage", 1.0), float(st.get("coverage", 0.0)))
            conv = conv and bool(st["converged"])
        row["converged"] = conv
        if stroke is not None and nes_t is not None:
            mn = (nes_t >= s.t_measure) & (nes_t <= s.t_end)
            for i, w in enumerate(WHEELS):
                row[f"stroke_{w}"] = window_stats(nes_t[mn], stroke[mn, i], rule)["amplitude"] if np.any(mn) else 0.0
        mb = (tb >= s.t_measure) & (tb <= s.t_end)
        for name in ("v_y", "yaw_rate"):
            if name in body:
                row[f"amp_{name}"] = window_stats(tb[mb], np.asarray(body[name], float)[mb], rule)["amplitude"]
        row["n_samples"] = int(np.count_nonzero(mw))
        rows.append(row)
    units = {"speed": "m/s", "t_start": "s", "t_measure": "s", "t_end": "s", "amp_v_y": "m/s",
             "amp_yaw_rate": "rad/s", **{f"amp_{w}": "rad" for w in WHEELS},
             **{f"freq_{w}": "Hz" for w in WHEELS}, **{f"stroke_{w}": "m" for w in WHEELS}}
    seg_table = Table.from_rows(rows, units)
    eps_rows = []
    for r in rows:
        if r["nes"] != "nes":
            continue
        cands = [q for q in rows if q["nes"] == "no_nes" and abs(q["speed"] - r["speed"]) <= rule.speed_match_tol]
        same = [q for q in cands if q["direction"] == r["direction"]]
        ref = (same or cands)
        if not ref:
            continue
        q = ref[0]
        e: dict[str, Any] = {"speed": r["speed"], "direction": r["direction"], "run": r["run"],
                             "run_no_nes": q["run"], "segment_nes": r["segment"], "segment_no_nes": q["segment"]}
        for w in WHEELS:
            a_ref = q[f"amp_{w}"]
            e[f"eps_{w}"] = r[f"amp_{w}"] / a_ref if a_ref >= rule.a_eq and math.isfinite(a_ref) else float("nan")
        eps_rows.append(e)
    settings = {"rule": rule.to_dict(), "events": events, "n_segments": len(rows),
                "lost_samples": lost_samples(tw)}
    return RecordingAnalysis(seg_table, Table.from_rows(eps_rows, {"speed": "m/s"}), settings)


def analyse_recording(path: str | Path, rule: SegmentRule | None = None,
                      events: Sequence[Mapping[str, Any]] = ()) -> RecordingAnalysis:
    """:func:`analyse_arrays` of a bag directory or ``.mcap`` file."""
    data = load_recording(path)
    res = analyse_arrays(data, rule, events)
    res.settings["recording"] = str(path)
    return res
