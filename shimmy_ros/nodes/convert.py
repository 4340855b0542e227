"""Every message <-> array conversion of the nodes, in one place.

Wheel order of every per-wheel array: FL, FR, RL, RR (``shimmy_ros.core.params.WHEELS``).
State layout of the full vehicle: ``[v_y, ω_z, X, Y, ψ]`` then per wheel ``[θ, θ', α, y, y']``;
the named slices come from ``shimmy_ros.core.vehicle`` (the only home of the layout). The ``fill_*`` functions write
into an existing message (the simulation re-uses one object per topic: no allocation per
publish); the ``*_from_msg`` functions return plain numpy arrays.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped
from rosgraph_msgs.msg import Clock
from shimmy_msgs.msg import BodyState, NesStates, ShimmyEstimate, SteeringCommand, WheelStates

from shimmy_ros.core import layout

# the state layout is the core's (shimmy_ros.core.layout); short local names
THETA, THETA_RATE, ALPHA = layout.STEER_ANGLE, layout.STEER_RATE, layout.SLIP_ANGLE
I_VY, I_WZ, I_X, I_Y, I_PSI = layout.V_Y, layout.YAW_RATE, layout.POS_X, layout.POS_Y, layout.HEADING
NES_Y, NES_Y_RATE = layout.NES_Y, layout.NES_Y_RATE


# --- time ------------------------------------------------------------------------------------
def seconds_to_stamp(t: float, stamp: Time | None = None) -> Time:
    """Seconds (≥ 0) -> builtin_interfaces/Time (rounded to the nanosecond)."""
    ns = int(round(t * 1e9))
    stamp = Time() if stamp is None else stamp
    stamp.sec = ns // 1_000_000_000
    stamp.nanosec = ns % 1_000_000_000
    return stamp


def _stamp(t: float | Time) -> Time:
    """A Time for the ``fill_*`` functions: seconds are converted, a Time is used as it is (the
    simulation converts once per cycle and shares one Time among its messages)."""
    return t if isinstance(t, Time) else seconds_to_stamp(t)


def wall_stamp(stamp: Time | None = None) -> Time:
    """The wall clock (system time, seconds since the Unix epoch) as a Time."""
    ns = time.time_ns()
    stamp = Time() if stamp is None else stamp
    stamp.sec = ns // 1_000_000_000
    stamp.nanosec = ns % 1_000_000_000
    return stamp


def diagnostics_stamp(arr: Any) -> Any:
    """Stamp a ``DiagnosticArray``: the one time base of ``/diagnostics`` is the **wall clock**
    (system time) in every node, whether or not it runs with ``use_sim_time``; the simulation
    time a status refers to is its ``sim_time`` value (docs/nodes.md, "Time bases")."""
    wall_stamp(arr.header.stamp)
    return arr


def stamp_to_seconds(stamp: Time) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def clock_msg(t: float, msg: Clock | None = None) -> Clock:
    msg = Clock() if msg is None else msg
    seconds_to_stamp(t, msg.clock)
    return msg


# --- orientation -----------------------------------------------------------------------------
def yaw_to_quaternion(psi: float) -> tuple[float, float, float, float]:
    """Rotation about z by ``psi`` as (x, y, z, w)."""
    return 0.0, 0.0, math.sin(0.5 * psi), math.cos(0.5 * psi)


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


# --- chassis state -> messages ----------------------------------------------------------------
def fill_wheel_states(msg: WheelStates, t: float | Time, x: np.ndarray, lateral_force: np.ndarray,
                      steer_reference: np.ndarray) -> WheelStates:
    msg.header.stamp = _stamp(t)
    msg.steer_angle = np.array(x[THETA])
    msg.steer_rate = np.array(x[THETA_RATE])
    msg.slip_angle = np.array(x[ALPHA])
    msg.lateral_force = np.array(lateral_force, dtype=float)
    msg.steer_reference = np.array(steer_reference, dtype=float)
    return msg


def nes_stroke(x: np.ndarray, l: float) -> tuple[np.ndarray, np.ndarray]:
    """NES stroke e_y = y − lθ and its rate per wheel."""
    return x[NES_Y] - l * x[THETA], x[NES_Y_RATE] - l * x[THETA_RATE]


def fill_nes_states(msg: NesStates, t: float | Time, x: np.ndarray, l: float, force: np.ndarray,
                    enabled: Sequence[bool]) -> NesStates:
    msg.header.stamp = _stamp(t)
    ey, eyd = nes_stroke(x, l)
    msg.stroke = ey
    msg.stroke_velocity = eyd
    msg.force = np.array(force, dtype=float)
    msg.enabled = [bool(e) for e in enabled]
    return msg


def wrap_angle(a: float) -> float:
    """``a`` wrapped to (−π, π] [rad]."""
    w = math.remainder(float(a), 2.0 * math.pi)
    return math.pi if w <= -math.pi else w


def fill_body_state(msg: BodyState, t: float | Time, x: np.ndarray, u: float, status: int = 0) -> BodyState:
    """Body state; ``heading`` wrapped to (−π, π], ``heading_unwrapped`` as integrated; ``status``
    one of ``BodyState.STATUS_*`` (:class:`shimmy_ros.core.validity.Validity`)."""
    msg.header.stamp = _stamp(t)
    msg.v_x = float(u)
    msg.v_y = float(x[I_VY])
    msg.yaw_rate = float(x[I_WZ])
    msg.x = float(x[I_X])
    msg.y = float(x[I_Y])
    msg.heading = wrap_angle(float(x[I_PSI]))
    msg.heading_unwrapped = float(x[I_PSI])
    msg.status = int(status)
    return msg


def fill_tf(msg: Any, t: float | Time, x: np.ndarray, world_frame: str, body_frame: str) -> Any:
    """``tf2_msgs/TFMessage`` with the one transform ``world_frame`` → ``body_frame``: (X, Y, 0) and
    the yaw ψ as a quaternion (the vehicle pose, like ``/chassis/pose``)."""
    from geometry_msgs.msg import TransformStamped

    tr = TransformStamped()
    tr.header.stamp = _stamp(t)
    tr.header.frame_id = world_frame
    tr.child_frame_id = body_frame
    tr.transform.translation.x = float(x[I_X])
    tr.transform.translation.y = float(x[I_Y])
    q = tr.transform.rotation
    q.x, q.y, q.z, q.w = yaw_to_quaternion(float(x[I_PSI]))
    msg.transforms = [tr]
    return msg


def fill_pose(msg: PoseStamped, t: float | Time, x: np.ndarray) -> PoseStamped:
    msg.header.stamp = _stamp(t)
    msg.pose.position.x = float(x[I_X])
    msg.pose.position.y = float(x[I_Y])
    msg.pose.position.z = 0.0
    q = msg.pose.orientation
    q.x, q.y, q.z, q.w = yaw_to_quaternion(float(x[I_PSI]))
    return msg


def fill_twist(msg: TwistStamped, t: float | Time, x: np.ndarray, u: float) -> TwistStamped:
    """Body-frame twist (frame ``base_link``): linear (u, v_y, 0), angular (0, 0, ω_z)."""
    msg.header.stamp = _stamp(t)
    msg.twist.linear.x = float(u)
    msg.twist.linear.y = float(x[I_VY])
    msg.twist.angular.z = float(x[I_WZ])
    return msg


# --- chassis state -> serialized CDR (the simulation's fast path) -----------------------------
_CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: CDR, little endian
_STAMP = struct.Struct("<iI")


def _header_tail(frame_id: str) -> bytes:
    """CDR of ``std_msgs/Header.frame_id`` plus the padding that aligns the following float64."""
    raw = frame_id.encode() + b"\x00"
    body = struct.pack("<I", len(raw)) + raw
    pad = (-(8 + len(body))) % 8  # offsets count from the end of the encapsulation header
    return body + b"\x00" * pad


def _tf_tail(world_frame: str, body_frame: str) -> bytes:
    """CDR of a one-element ``TFMessage`` after the stamp (offset 12): frame_id, child_frame_id and
    the padding that aligns the transform's float64s."""
    out = b""
    for name in (world_frame, body_frame):
        out += b"\x00" * ((-(12 + len(out))) % 4)
        raw = name.encode() + b"\x00"
        out += struct.pack("<I", len(raw)) + raw
    return out + b"\x00" * ((-(12 + len(out))) % 8)


class StateEncoder:
    """Serializes the chassis state straight into CDR bytes for ``Publisher.publish(bytes)``.

    Byte-for-byte the layout rclpy's own serializer produces for WheelStates, NesStates,
    BodyState, PoseStamped, TwistStamped, rosgraph_msgs/Clock and tf2_msgs/TFMessage
    (tests/test_convert_cdr.py deserializes every one with rclpy and compares field by field). It skips building Python
    message objects, which is most of the cost of publishing at 200 Hz in fast mode. Each message
    is written into a buffer made once (the frame names and the CDR padding never change; per
    cycle only the stamp and the numbers are packed in), then copied out as ``bytes``.
    """

    def __init__(self, world_frame: str, body_frame: str) -> None:
        self.world_tail = _header_tail(world_frame)
        self.body_tail = _header_tail(body_frame)
        self.tf_tail = _tf_tail(world_frame, body_frame)
        wb = _CDR_LE + bytes(8) + self.body_tail
        ww = _CDR_LE + bytes(8) + self.world_tail
        tf = _CDR_LE + b"\x01\x00\x00\x00" + bytes(8) + self.tf_tail
        self._wb, self._ww, self._tf = len(wb), len(ww), len(tf)  # payload offsets
        self._wheels = bytearray(wb + bytes(8 * 20))
        self._nes = bytearray(wb + bytes(8 * 12 + 4))
        self._body = bytearray(ww + bytes(7 * 8 + 1))
        self._pose = bytearray(ww + bytes(7 * 8))
        self._tfb = bytearray(tf + bytes(7 * 8))
        self._twist = bytearray(wb + bytes(6 * 8))
        self._clock = bytearray(_CDR_LE + bytes(8))
        self._enabled: tuple[bool, ...] | None = None

    def encode(self, t: float, x: np.ndarray, lateral_force: np.ndarray, steer_reference: np.ndarray,
               nes_l: float, nes_force: np.ndarray, enabled: Sequence[bool], u: float,
               status: int = 0, mirrors: bool = True, clock: bool = True) -> dict[str, bytes]:
        """Bytes per message kind: wheels, nes, body (with ``status``); pose, twist and tf if
        ``mirrors``; clock if ``clock`` (what is not published this cycle is not packed)."""
        sec, nsec = divmod(int(round(t * 1e9)), 1_000_000_000)
        pack_stamp = _STAMP.pack_into
        wheels, nes, body = self._wheels, self._nes, self._body
        for buf in (wheels, nes, body):
            pack_stamp(buf, 4, sec, nsec)
        # plain floats and struct: for 4-element fields faster than numpy operations
        xl = x.tolist()
        _WHEELS.pack_into(wheels, self._wb, *xl[THETA], *xl[THETA_RATE], *xl[ALPHA], *_floats(lateral_force),
                          *_floats(steer_reference))
        ey, eyd = nes_stroke(x, float(nes_l))
        _NES.pack_into(nes, self._wb, *ey.tolist(), *eyd.tolist(), *_floats(nes_force))
        en = tuple(enabled)
        if en != self._enabled:
            off = self._wb + 96
            nes[off:off + 4] = bytes(bool(e) for e in en)
            self._enabled = en
        vy, wz, px, py, psi = xl[I_VY], xl[I_WZ], xl[I_X], xl[I_Y], xl[I_PSI]
        u = float(u)
        _BODY.pack_into(body, self._ww, u, vy, wz, px, py, wrap_angle(psi), psi, status)
        out = {"wheels": bytes(wheels), "nes": bytes(nes), "body": bytes(body)}
        if mirrors:
            pose, tf, twist = self._pose, self._tfb, self._twist
            pack_stamp(pose, 4, sec, nsec)
            pack_stamp(twist, 4, sec, nsec)
            pack_stamp(tf, 8, sec, nsec)
            qz, qw = math.sin(0.5 * psi), math.cos(0.5 * psi)
            _POSE.pack_into(pose, self._ww, px, py, 0.0, 0.0, 0.0, qz, qw)
            _POSE.pack_into(tf, self._tf, px, py, 0.0, 0.0, 0.0, qz, qw)
            _TWIST.pack_into(twist, self._wb, u, vy, 0.0, 0.0, 0.0, wz)
            out.update(pose=bytes(pose), tf=bytes(tf), twist=bytes(twist))
        if clock:
            pack_stamp(self._clock, 4, sec, nsec)
            out["clock"] = bytes(self._clock)
        return out


def _floats(a: np.ndarray | Sequence[float]) -> list[float]:
    return a.tolist() if isinstance(a, np.ndarray) else [float(v) for v in a]


_WHEELS = struct.Struct("<20d")
_NES = struct.Struct("<12d")
_BODY = struct.Struct("<7dB")
_POSE = struct.Struct("<7d")
_TWIST = struct.Struct("<6d")


# --- messages -> arrays -----------------------------------------------------------------------
class WheelSample(NamedTuple):
    t: float
    steer_angle: np.ndarray
    steer_rate: np.ndarray
    slip_angle: np.ndarray
    lateral_force: np.ndarray
    steer_reference: np.ndarray


def wheel_states_from_msg(msg: WheelStates) -> WheelSample:
    return WheelSample(stamp_to_seconds(msg.header.stamp), np.asarray(msg.steer_angle, dtype=float),
                       np.asarray(msg.steer_rate, dtype=float), np.asarray(msg.slip_angle, dtype=float),
                       np.asarray(msg.lateral_force, dtype=float),
                       np.asarray(msg.steer_reference, dtype=float))


class NesSample(NamedTuple):
    t: float
    stroke: np.ndarray
    stroke_velocity: np.ndarray
    force: np.ndarray
    enabled: tuple[bool, ...]


def nes_states_from_msg(msg: NesStates) -> NesSample:
    return NesSample(stamp_to_seconds(msg.header.stamp), np.asarray(msg.stroke, dtype=float),
                     np.asarray(msg.stroke_velocity, dtype=float), np.asarray(msg.force, dtype=float),
                     tuple(bool(e) for e in msg.enabled))


class BodySample(NamedTuple):
    t: float
    v_x: float
    v_y: float
    yaw_rate: float
    x: float
    y: float
    heading: float  # wrapped to (−π, π]
    heading_unwrapped: float = 0.0
    status: int = 0  # BodyState.STATUS_*


def body_state_from_msg(msg: BodyState) -> BodySample:
    return BodySample(stamp_to_seconds(msg.header.stamp), msg.v_x, msg.v_y, msg.yaw_rate, msg.x, msg.y,
                      msg.heading, msg.heading_unwrapped, int(msg.status))


# --- steering command -------------------------------------------------------------------------
def steering_command(t: float, reference: Sequence[float] | np.ndarray,
                     frame_id: str = "base_link") -> SteeringCommand:
    msg = SteeringCommand()
    seconds_to_stamp(t, msg.header.stamp)
    msg.header.frame_id = frame_id
    msg.steer_reference = np.array(reference, dtype=float)
    return msg


def steering_from_msg(msg: SteeringCommand) -> tuple[float, np.ndarray]:
    return stamp_to_seconds(msg.header.stamp), np.asarray(msg.steer_reference, dtype=float)


# --- shimmy estimate --------------------------------------------------------------------------
class EstimateSample(NamedTuple):
    t: float
    amplitude: np.ndarray
    frequency: np.ndarray
    trend: np.ndarray
    alarm_level: np.ndarray
    window: float


def estimate_msg(t: float, window: float, estimates: Iterable[tuple[Any, int]],
                 frame_id: str = "base_link") -> ShimmyEstimate:
    """From ``ShimmyEstimator.estimate()``: per wheel (WindowEstimate, alarm level)."""
    est = list(estimates)
    msg = ShimmyEstimate()
    seconds_to_stamp(t, msg.header.stamp)
    msg.header.frame_id = frame_id
    msg.amplitude = np.array([e.amplitude for e, _ in est], dtype=float)
    msg.frequency = np.array([e.frequency for e, _ in est], dtype=float)
    msg.trend = np.array([e.trend for e, _ in est], dtype=np.int8)
    msg.alarm_level = np.array([a for _, a in est], dtype=np.uint8)
    msg.window = float(window)
    return msg


def estimate_from_msg(msg: ShimmyEstimate) -> EstimateSample:
    return EstimateSample(stamp_to_seconds(msg.header.stamp), np.asarray(msg.amplitude, dtype=float),
                          np.asarray(msg.frequency, dtype=float), np.asarray(msg.trend, dtype=int),
                          np.asarray(msg.alarm_level, dtype=int), float(msg.window))


# --- diagnostics ------------------------------------------------------------------------------
LEVELS = {"OK": DiagnosticStatus.OK, "WARN": DiagnosticStatus.WARN, "ERROR": DiagnosticStatus.ERROR,
          "STALE": DiagnosticStatus.STALE}


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def diagnostic_status(name: str, level: str, message: str, values: Mapping[str, Any],
                      hardware_id: str = "") -> DiagnosticStatus:
    st = DiagnosticStatus()
    st.name = name
    st.level = LEVELS[level]
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    return st


def diagnostic_values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}
