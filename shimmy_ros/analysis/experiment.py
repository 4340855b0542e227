"""Scripted experiments: the schedule of speeds, NES states and kicks read from
``config/experiment.yaml`` (ROS-free).

File layout (``default`` names the experiment run when none is given)::

    default: demo
    experiments:
      demo:
        description: ...
        speeds: {start: 14, stop: 26, step: 4, return: true}   # or a list: [14, 18, 22]
        dwell: 12.0        # simulation seconds per step
        transient: 6.0     # seconds the analysis discards after each step's kick
        kick: {wheel: FL, d_steer_angle: 0.02, d_steer_rate: 0.0, every_step: true}
        runs:              # each run sweeps the whole speed list
          - {name: nes, nes: true, kick: {d_steer_angle: 0.002}}
          - {name: no_nes, nes: false}
        reset_between_runs: true
        sim: {publish_rate: 100.0, max_real_time_factor: 10.0}
        parameters: {}     # model keys for chassis_sim (see config/shimmy.yaml)

A run's ``nes`` is a boolean (all four wheels) or four booleans (FL, FR, RL, RR); its ``kick``
entries override the experiment's. Each step of a run: reset the state (first step, when
``reset_between_runs``), set ``simulation.speed`` and ``nes.enabled``, kick (every step, or only
the first when ``every_step: false``; ``d_steer_angle: 0`` disables it), then dwell.

:func:`simulate_offline` runs the same schedule on the model directly (chassis_sim's
:class:`~shimmy_ros.core.vehicle.VehicleSim`, no ROS) and returns arrays in the layout of a
recording: the *model twin* of an experiment, which the tests compare with a real recording.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shimmy_ros.analysis.errors import ExperimentError
from shimmy_ros.core.errors import KickRefused
from shimmy_ros.core.params import WHEELS, Config
from shimmy_ros.core.vehicle import VehicleSim
from shimmy_ros.paths import default_experiment_file


@dataclass(frozen=True)
class Kick:
    wheel: int = 0
    d_steer_angle: float = 0.02  # rad
    d_steer_rate: float = 0.0  # rad/s
    every_step: bool = True

    @property
    def active(self) -> bool:
        return self.d_steer_angle != 0.0 or self.d_steer_rate != 0.0


@dataclass(frozen=True)
class Run:
    name: str
    nes: tuple[bool, bool, bool, bool]
    kick: Kick


@dataclass(frozen=True)
class Step:
    run: str
    index: int  # within the run
    speed: float  # m/s
    nes: tuple[bool, bool, bool, bool]
    kick: Kick | None
    reset: bool
    dwell: float  # s


@dataclass(frozen=True)
class Experiment:
    name: str
    description: str
    speeds: tuple[float, ...]
    dwell: float
    transient: float
    runs: tuple[Run, ...]
    reset_between_runs: bool = True
    publish_rate: float = 100.0
    max_real_time_factor: float = 10.0
    parameters: Mapping[str, Any] = field(default_factory=dict)
    source: str = ""

    def steps(self) -> list[Step]:
        """The schedule, run after run, speed after speed."""
        out = []
        for r_i, r in enumerate(self.runs):
            for i, u in enumerate(self.speeds):
                kick = r.kick if r.kick.active and (r.kick.every_step or i == 0) else None
                out.append(Step(r.name, i, float(u), r.nes, kick, i == 0 and (self.reset_between_runs or r_i == 0),
                                self.dwell))
        return out

    @property
    def sim_duration(self) -> float:
        """Total simulation time of the schedule [s]."""
        return self.dwell * len(self.speeds) * len(self.runs)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["parameters"] = dict(self.parameters)
        return d


def _num(d: Mapping[str, Any], key: str, where: str, default: float | None = None, lo: float | None = None,
         lo_open: bool = False) -> float:
    if key not in d:
        if default is None:
            raise ExperimentError(f"{where}: missing key {key!r}")
        return default
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise ExperimentError(f"{where}.{key} = {v!r} is not a finite number")
    if lo is not None and (float(v) <= lo if lo_open else float(v) < lo):
        raise ExperimentError(f"{where}.{key} = {v!r} is out of range: must be {'>' if lo_open else '>='} {lo:g}")
    return float(v)


def _speeds(spec: Any, where: str) -> tuple[float, ...]:
    if isinstance(spec, (list, tuple)):
        vals = [_num({"v": x}, "v", f"{where}.speeds[{i}]", lo=0.0, lo_open=True) for i, x in enumerate(spec)]
    elif isinstance(spec, Mapping):
        a = _num(spec, "start", f"{where}.speeds", lo=0.0, lo_open=True)
        b = _num(spec, "stop", f"{where}.speeds", lo=0.0, lo_open=True)
        s = _num(spec, "step", f"{where}.speeds", lo=0.0, lo_open=True)
        n = int(math.floor(abs(b - a) / s + 1e-9))
        sign = 1.0 if b >= a else -1.0
        vals = [a + sign * s * k for k in range(n + 1)]
        if spec.get("return", False):
            vals += vals[-2::-1]
    else:
        raise ExperimentError(f"{where}.speeds = {spec!r}: expected a list or {{start, stop, step, return}}")
    if not vals:
        raise ExperimentError(f"{where}.speeds is empty")
    if max(vals) > 150.0:
        raise ExperimentError(f"{where}.speeds: {max(vals):g} m/s is above simulation.speed's limit 150 m/s")
    return tuple(round(v, 9) for v in vals)


def _kick(d: Any, base: Kick, where: str) -> Kick:
    if d is None:
        return base
    if not isinstance(d, Mapping):
        raise ExperimentError(f"{where} = {d!r}: expected a mapping")
    unknown = set(d) - {"wheel", "d_steer_angle", "d_steer_rate", "every_step"}
    if unknown:
        raise ExperimentError(f"{where}: unknown keys {sorted(unknown)}")
    w = d.get("wheel", base.wheel)
    if isinstance(w, str):
        if w not in WHEELS:
            raise ExperimentError(f"{where}.wheel = {w!r}: one of {WHEELS}")
        w = WHEELS.index(w)
    if not isinstance(w, int) or not 0 <= w < 4:
        raise ExperimentError(f"{where}.wheel = {w!r}: 0..3 or one of {WHEELS}")
    da = _num(d, "d_steer_angle", where, base.d_steer_angle)
    if abs(da) > 1.0:
        raise ExperimentError(f"{where}.d_steer_angle = {da!r} rad: allowed |value| <= 1 rad")
    return Kick(w, da, _num(d, "d_steer_rate", where, base.d_steer_rate),
                bool(d.get("every_step", base.every_step)))


def _nes(v: Any, where: str) -> tuple[bool, bool, bool, bool]:
    if isinstance(v, bool):
        return (v, v, v, v)
    if isinstance(v, (list, tuple)) and len(v) == 4 and all(isinstance(x, bool) for x in v):
        return (bool(v[0]), bool(v[1]), bool(v[2]), bool(v[3]))
    raise ExperimentError(f"{where}.nes = {v!r}: expected a boolean or 4 booleans (FL, FR, RL, RR)")


def experiment_from_dict(name: str, d: Mapping[str, Any], source: str = "") -> Experiment:
    """Validate one experiment's mapping (layout in the module docstring)."""
    where = f"experiments.{name}"
    if not isinstance(d, Mapping):
        raise ExperimentError(f"{where} must be a mapping")
    known = {"description", "speeds", "dwell", "transient", "kick", "runs", "reset_between_runs", "sim",
             "parameters"}
    unknown = set(d) - known
    if unknown:
        raise ExperimentError(f"{where}: unknown keys {sorted(unknown)} (allowed: {sorted(known)})")
    speeds = _speeds(d.get("speeds"), where)
    dwell = _num(d, "dwell", where, 15.0, lo=0.0, lo_open=True)
    transient = _num(d, "transient", where, min(8.0, dwell / 2), lo=0.0)
    if transient >= dwell:
        raise ExperimentError(f"{where}.transient = {transient:g} s must be below dwell = {dwell:g} s")
    base = _kick(d.get("kick", {}), Kick(), f"{where}.kick")
    runs_spec = d.get("runs", [{"name": "nes", "nes": True}, {"name": "no_nes", "nes": False}])
    if not isinstance(runs_spec, list) or not runs_spec:
        raise ExperimentError(f"{where}.runs must be a non-empty list")
    runs = []
    for i, r in enumerate(runs_spec):
        rw = f"{where}.runs[{i}]"
        if not isinstance(r, Mapping):
            raise ExperimentError(f"{rw} must be a mapping")
        rn = str(r.get("name", f"run{i}"))
        runs.append(Run(rn, _nes(r.get("nes", True), rw), _kick(r.get("kick"), base, f"{rw}.kick")))
    if len({r.name for r in runs}) != len(runs):
        raise ExperimentError(f"{where}.runs: names must be unique, got {[r.name for r in runs]}")
    sim = d.get("sim", {}) or {}
    if not isinstance(sim, Mapping):
        raise ExperimentError(f"{where}.sim must be a mapping")
    params = d.get("parameters", {}) or {}
    if not isinstance(params, Mapping):
        raise ExperimentError(f"{where}.parameters must be a mapping of configuration keys")
    from shimmy_ros.core.params import default_config, flatten_yaml

    flat = flatten_yaml(params)
    try:
        default_config().replace(**flat)
    except Exception as err:  # ConfigError names key and range
        raise ExperimentError(f"{where}.parameters: {err}") from err
    return Experiment(name, str(d.get("description", "")), speeds, dwell, transient, tuple(runs),
                      bool(d.get("reset_between_runs", True)),
                      _num(sim, "publish_rate", f"{where}.sim", 100.0, lo=0.0, lo_open=True),
                      _num(sim, "max_real_time_factor", f"{where}.sim", 10.0, lo=0.0), flat, source)


def load_experiment(path: str | Path | None = None, name: str | None = None) -> Experiment:
    """Experiment ``name`` (default: the file's ``default``) of a YAML file (default:
    ``config/experiment.yaml`` of the repository)."""
    p = Path(path) if path is not None else default_experiment_file()
    data = _read_experiment_file(p)
    if not isinstance(data, Mapping) or not isinstance(data.get("experiments"), Mapping):
        raise ExperimentError(f"experiment file {p} must hold a mapping with an 'experiments' mapping")
    exps = data["experiments"]
    key = name or data.get("default") or next(iter(exps))
    if key not in exps:
        raise ExperimentError(f"experiment {key!r} is not in {p}: one of {sorted(exps)}")
    try:
        return experiment_from_dict(str(key), exps[key], str(p))
    except ExperimentError as err:
        raise ExperimentError(f"experiment file {p}: {err}") from None


def _read_experiment_file(p: Path) -> Any:
    """The parsed file; every problem (unreadable, not UTF-8, not YAML, too deep, recursive alias,
    huge integer) is one ExperimentError line naming the file and the place."""
    from shimmy_ros.core.errors import ConfigError
    from shimmy_ros.core.params import read_yaml_file

    try:
        return read_yaml_file(p, "experiment file")
    except ConfigError as err:
        raise ExperimentError(str(err)) from None


def experiment_names(path: str | Path | None = None) -> list[str]:
    p = Path(path) if path is not None else default_experiment_file()
    data = _read_experiment_file(p) or {}
    exps = data.get("experiments") if isinstance(data, Mapping) else None
    return sorted(str(k) for k in exps) if isinstance(exps, Mapping) else []


# ---------------------------------------------------------------------------------------------
# model twin of an experiment
# ---------------------------------------------------------------------------------------------
def schedule_events(exp: Experiment) -> list[dict[str, Any]]:
    """The events of an ideal execution of the schedule (every action at the step's start, no
    latency), in the format the experiment runner logs."""
    ev: list[dict[str, Any]] = []
    t = 0.0
    for s in exp.steps():
        ev.append({"t": t, "kind": "step", "run": s.run, "step": s.index, "speed": s.speed, "nes": list(s.nes)})
        if s.reset:
            ev.append({"t": t, "kind": "reset", "run": s.run, "step": s.index})
        ev.append({"t": t, "kind": "params", "run": s.run, "step": s.index, "speed": s.speed, "nes": list(s.nes)})
        if s.kick is not None:
            ev.append({"t": t, "kind": "kick", "run": s.run, "step": s.index, "wheel": s.kick.wheel,
                       "d_steer_angle": s.kick.d_steer_angle, "d_steer_rate": s.kick.d_steer_rate})
        t += s.dwell
    ev.append({"t": t, "kind": "done"})
    return ev


def simulate_offline(cfg: Config, exp: Experiment, events: Sequence[Mapping[str, Any]] | None = None,
                     progress: bool = False) -> tuple[dict[str, dict[str, np.ndarray]], list[dict[str, Any]]]:
    """Run the experiment on the full-vehicle model (chassis_sim's VehicleSim, fixed-step RK4) and sample the
    states at ``exp.publish_rate`` in the layout of a recording; returns (arrays, events).

    ``events`` (the runner's log of a real run: kinds ``reset``, ``params``, ``kick``, ``done``,
    simulation time ``t``) are replayed at their times rounded to the publish period — the model twin
    of that recording; without them the ideal schedule (:func:`schedule_events`) is run. It drives
    the same :class:`~shimmy_ros.core.vehicle.VehicleSim` as chassis_sim (reset, parameter swap with
    NES locking/unlocking, kick, recovery policy); the simulation starts at t = 0 from
    ``fvm_initial(cfg)`` at ``cfg.simulation.speed``."""
    from shimmy_ros.analysis.progress import progress_bar

    cfg = cfg.replace(**dict(exp.parameters)) if exp.parameters else cfg
    ev = [dict(e) for e in (events if events is not None else schedule_events(exp))]
    ev.sort(key=lambda e: float(e["t"]))
    dt = cfg.simulation.dt
    spp = max(1, round(1.0 / (exp.publish_rate * dt)))
    period = spp * dt
    vehicle = VehicleSim(cfg)
    rec: dict[str, list[Any]] = {k: [] for k in ("t", "th", "thd", "al", "fy", "st", "std", "fn", "en", "body")}

    def sample() -> None:
        fy, fn = vehicle.outputs()
        rec["t"].append(vehicle.time)
        rec["th"].append(vehicle.steer_angle.copy())
        rec["thd"].append(vehicle.steer_rate.copy())
        rec["al"].append(vehicle.slip_angle.copy())
        rec["fy"].append(fy.copy())
        rec["st"].append(vehicle.nes_stroke)
        rec["std"].append(vehicle.nes_stroke_rate)
        rec["fn"].append(fn.copy())
        rec["en"].append(vehicle.nes_enabled)
        rec["body"].append([vehicle.speed, vehicle.v_y, vehicle.yaw_rate, *vehicle.position, vehicle.heading])

    def apply(e: Mapping[str, Any]) -> None:
        kind = e.get("kind")
        if kind == "reset":
            vehicle.reset()
        elif kind == "params":
            vehicle.apply_config(cfg.replace(**{"simulation.speed": float(e["speed"]),
                                                "nes.enabled": tuple(bool(on) for on in e["nes"])}))
        elif kind == "kick":
            try:
                vehicle.kick(int(e["wheel"]), float(e["d_steer_angle"]), float(e["d_steer_rate"]))
            except KickRefused:
                pass  # chassis_sim refuses it the same way: the state is unchanged

    t_end = max(float(e["t"]) for e in ev) if ev else 0.0
    n_total = int(round(t_end / period))
    cycle_of = [int(round(float(e["t"]) / period)) for e in ev]
    bar = progress_bar(n_total, f"model twin {exp.name}", progress)
    sample()
    j = 0
    for c in range(n_total + 1):
        while j < len(ev) and cycle_of[j] <= c:
            apply(ev[j])
            j += 1
        if c == n_total:
            break
        vehicle.advance(spp)  # as chassis_sim: a numerical failure restarts from the initial state
        sample()
        if c % 1000 == 0:
            bar.update(min(1000, n_total - c))
    bar.close()
    t = np.array(rec["t"])
    body = np.array(rec["body"])
    data = {
        "/chassis/wheel_states": {"t": t, "steer_angle": np.array(rec["th"]), "steer_rate": np.array(rec["thd"]),
                                  "slip_angle": np.array(rec["al"]), "lateral_force": np.array(rec["fy"]),
                                  "steer_reference": np.zeros((t.size, 4))},
        "/chassis/nes_states": {"t": t, "stroke": np.array(rec["st"]), "stroke_velocity": np.array(rec["std"]),
                                "force": np.array(rec["fn"]), "enabled": np.array(rec["en"], dtype=bool)},
        "/chassis/body_state": {"t": t, "v_x": body[:, 0], "v_y": body[:, 1], "yaw_rate": body[:, 2],
                                "x": body[:, 3], "y": body[:, 4], "heading": body[:, 5]},
    }
    return data, ev


def steps_summary(exp: Experiment) -> list[dict[str, Any]]:
    """The schedule as plain rows (what the runner logs)."""
    return [{"run": s.run, "step": s.index, "speed": s.speed, "nes": list(s.nes), "reset": s.reset,
             "kick": None if s.kick is None else asdict(s.kick), "dwell": s.dwell} for s in exp.steps()]


def schedule_text(exp: Experiment) -> str:
    runs = ", ".join(f"{r.name} (NES {''.join('1' if x else '0' for x in r.nes)}, kick "
                     f"{r.kick.d_steer_angle:g} rad on {WHEELS[r.kick.wheel]})" for r in exp.runs)
    return (f"experiment {exp.name!r}: speeds {', '.join(f'{u:g}' for u in exp.speeds)} m/s, dwell {exp.dwell:g} s, "
            f"runs {runs}; {exp.sim_duration:g} s of simulation time")
