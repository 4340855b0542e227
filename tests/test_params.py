"""Configuration: defaults, YAML, range checks and messages."""

from __future__ import annotations

from pathlib import Path

import pytest

from shimmy_ros.core.calibrate import calibrate
from shimmy_ros.core.errors import ConfigError
from shimmy_ros.core.params import SCHEMA, default_config, load_config, parse_set

ROOT = Path(__file__).resolve().parents[1]


def test_yaml_equals_builtin_defaults() -> None:
    assert load_config(ROOT / "config" / "shimmy.yaml") == default_config()


def test_table1_values() -> None:
    c = default_config()
    assert (c.wheel.m_w, c.wheel.J_wz, c.wheel.J_wy, c.wheel.C_w, c.wheel.K_w, c.wheel.K_t) == (
        30.0, 6.0, 1.5, 36.0, 8820.0, 40000.0)
    assert (c.tyre.sigma, c.tyre.a, c.tyre.e, c.tyre.B, c.tyre.C, c.tyre.E) == (0.6, 0.2, 0.1, 13.0, 1.2, -1.0)
    assert (c.vehicle.m_v, c.vehicle.J_v, c.vehicle.l_f, c.vehicle.l_r) == (1230.0, 2150.0, 1.3, 1.5)
    assert c.nes.omega_s == pytest.approx(2.4e4)
    assert c.nes.zeta_s == pytest.approx(9.0)
    # static front load m_v g l_r / (2 (l_f + l_r))
    assert c.tyre.F_z == pytest.approx(1230 * 9.81 * 1.5 / 5.6)
    fl, fr, rl, rr = c.wheel_loads()
    assert fl == fr == pytest.approx(c.tyre.F_z) and rl == rr == pytest.approx(1230 * 9.81 * 1.3 / 5.6)


def test_default_mu_is_the_calibration() -> None:
    cal = calibrate(default_config())
    assert default_config().tyre.mu == pytest.approx(cal.mu, abs=5e-7)


@pytest.mark.parametrize(("key", "value", "fragment"), [
    ("wheel.m_w", -1.0, "wheel.m_w = -1.0 is out of range: allowed (0, 1000] kg"),
    ("tyre.sigma", 0.0, "tyre.sigma = 0.0 is out of range: allowed (0, 10] m"),
    ("simulation.dt", 0.5, "simulation.dt = 0.5 is out of range: allowed [1e-05, 0.01] s"),
    ("nes.K_NES", float("nan"), "nes.K_NES = nan is out of range"),
    ("tyre.moment_arm", "x", "tyre.moment_arm = 'x' is not allowed: one of 'e', 'e+R*gamma'"),
    ("nes.enabled", [True, False], "nes.enabled = [True, False] has 2 entries"),
    ("nes.enabled", [True, 1, True, True], "nes.enabled[1] = 1 is not a boolean"),
    ("simulation.speed", "fast", "simulation.speed = 'fast' is not a number"),
    ("simulation.initial_steer_angle", [0, 0, 2.0, 0], "simulation.initial_steer_angle[2] = 2.0 is out of range"),
])
def test_bad_values_name_key_value_and_range(key: str, value: object, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        default_config().replace(**{key: value})
    assert fragment in str(err.value)


def test_unknown_key_suggests_the_closest() -> None:
    with pytest.raises(ConfigError, match=r"unknown configuration key 'wheel.m_ww' \(did you mean 'wheel.m_w'\?\)"):
        load_config(None, {"wheel.m_ww": 3})


def test_yaml_errors_name_the_file(tmp_path: Path) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text("wheel:\n  C_w: -5\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: wheel.C_w = -5 is out of range: allowed \[0, 100000\]"):
        load_config(f)
    f.write_text("tyre:\n  sigmaa: 0.5\n")
    with pytest.raises(ConfigError, match="unknown configuration key 'tyre.sigmaa'"):
        load_config(f)
    f.write_text("chassis_sim:\n  ros__parameters:\n    publish_rate: 200.0\n    tyre:\n      sigmaa: 1\n")
    with pytest.raises(ConfigError, match="tyre.sigmaa"):
        load_config(f)


def test_aliases_and_set_parsing() -> None:
    c = load_config(None, parse_set(["nes.omega_s=1.0e4", "nes.zeta_s=3.9", "nes.enabled=[true,false,true,true]"]))
    assert c.nes.K_NES == pytest.approx(1e8) and c.nes.C_NES == pytest.approx(3.9)
    assert c.nes.enabled == (True, False, True, True)
    with pytest.raises(ConfigError, match="both given"):
        load_config(None, {"nes.omega_s": 1e4, "nes.K_NES": 1e8})
    with pytest.raises(ConfigError, match="expected key=value"):
        parse_set(["simulation.speed"])


def test_config_is_immutable_and_every_key_documented() -> None:
    c = default_config()
    with pytest.raises(AttributeError):
        c.wheel.m_w = 3.0  # type: ignore[misc]
    for s in SCHEMA:
        assert s.description and s.range_text()
