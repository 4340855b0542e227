# Online shimmy estimate per wheel. Wheel order: FL, FR, RL, RR.
# header.stamp: simulation time of the newest wheel state used; header.frame_id: the body frame
# ("base_link").
std_msgs/Header header

int8 TREND_DECAYING = -1
int8 TREND_STEADY = 0
int8 TREND_GROWING = 1
uint8 ALARM_OK = 0
uint8 ALARM_WARN = 1
uint8 ALARM_SHIMMY = 2

float64[4] amplitude     # mean |peak| of steer_angle over the sliding window (paper Eq. 24) [rad]
float64[4] frequency     # dominant oscillation frequency over the window [Hz], inside the estimator's
                         # plausible band; 0: no oscillation (then amplitude 0, trend steady)
int8[4] trend            # TREND_* : growing / steady / decaying envelope
uint8[4] alarm_level     # ALARM_* with hysteresis
float64 window           # length of the sliding window used [s]
