"""The layout of the full-vehicle state vector (Eq. 26-29 with four SWS+NES, Eq. 1/6/17/18):
the one home of the indices, free of numba so that nodes which only read states (the recorder,
the message conversion) start without loading the compiler.

State ``x`` (25,): body ``v_y, ω_z (yaw rate), X, Y, ψ (heading)`` at 0..4, then per wheel
(FL, FR, RL, RR) ``θ, θ', α, y, y'`` (steer angle, steer rate, tyre slip angle, NES mass position,
its rate) at ``WHEEL_OFFSET + 5 i`` .. ``+ 4``. SI units: m/s, rad/s, m, rad.
"""

from __future__ import annotations

N_SWS = 5  # states of one wheel (single-wheel system with NES)
N_FVM = 25  # states of the full vehicle
WHEEL_OFFSET = 5  # FVM index of wheel 0's theta; wheel i starts at 5 + 5 i

STEER_ANGLE = slice(WHEEL_OFFSET, WHEEL_OFFSET + 20, 5)  # θ per wheel (FL, FR, RL, RR) [rad]
STEER_RATE = slice(WHEEL_OFFSET + 1, WHEEL_OFFSET + 20, 5)  # θ' [rad/s]
SLIP_ANGLE = slice(WHEEL_OFFSET + 2, WHEEL_OFFSET + 20, 5)  # α [rad]
NES_Y = slice(WHEEL_OFFSET + 3, WHEEL_OFFSET + 20, 5)  # NES mass position y [m]
NES_Y_RATE = slice(WHEEL_OFFSET + 4, WHEEL_OFFSET + 20, 5)  # y' [m/s]
V_Y, YAW_RATE, POS_X, POS_Y, HEADING = range(5)  # body states [m/s, rad/s, m, m, rad]
