"""The `shimmy` command line: JSON output, files written, errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shimmy_ros.cli import main


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:  # type: ignore[type-arg]
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_stability_json_and_chart(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = run_json(capsys, "stability", "--model", "sws", "--chart", "simulation.speed:5:40:8",
                 "--chart", "wheel.C_w:10:80:4", "--out", str(tmp_path))
    speeds = [p["speed"] for p in d["models"]["sws"]]
    assert len(speeds) == 2 and 12 < speeds[0] < 14 and 28 < speeds[1] < 31
    assert Path(d["chart"]["png"]).stat().st_size > 10_000
    chart = json.loads(Path(d["chart"]["json"]).read_text())
    assert len(chart["abscissa"]) == 4 and len(chart["abscissa"][0]) == 8


def test_simulate_sws_both_and_overrides(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = run_json(capsys, "simulate", "--model", "sws", "--duration", "30", "--window", "5",
                 "--set", "simulation.speed=20", "--out", str(tmp_path))
    a0 = d["runs"]["no_nes"]["wheels"]["wheel"]["amplitude_rad"]
    a1 = d["runs"]["nes"]["wheels"]["wheel"]["amplitude_rad"]
    assert 0.05 < a0 < 0.08  # limit cycle without NES
    assert a1 < 0.2 * a0  # low branch with NES from the small default start
    assert d["energy_ratio_eps"]["wheel"] == pytest.approx(a1 / a0)
    header = Path(d["runs"]["nes"]["csv"]).read_text().splitlines()[0]
    assert header == "t,steer_angle,steer_rate,slip_angle,nes_stroke"
    # stable speed: decays
    d = run_json(capsys, "simulate", "--model", "sws", "--nes", "no_nes", "--duration", "10",
                 "--set", "simulation.speed=8", "--out", str(tmp_path))
    assert d["runs"]["no_nes"]["wheels"]["wheel"]["amplitude_rad"] < 1e-3


def test_calibrate_and_config(capsys: pytest.CaptureFixture[str]) -> None:
    d = run_json(capsys, "calibrate", "--method", "lower")
    assert d["hopf_speeds"][0] == pytest.approx(14.0, abs=1e-6)
    d = run_json(capsys, "config", "--set", "nes.omega_s=1e4")
    row = {r["key"]: r for r in d["parameters"]}["nes.K_NES"]
    assert row["value"] == pytest.approx(1e8) and row["unit"] == "N/m^3"


def test_errors_name_key_value_and_range(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--set", "tyre.B=-3"]) == 2
    err = capsys.readouterr().err
    assert "tyre.B = -3 is out of range: allowed (0, 100] 1/rad" in err
    assert main(["stability", "--chart", "nonsense", "--chart", "x:1:2:3"]) == 2
    assert "expected KEY:LO:HI:N" in capsys.readouterr().err
    with pytest.raises(SystemExit) as ex:
        main(["--help"])
    assert ex.value.code == 0
    assert "simulate" in capsys.readouterr().out
