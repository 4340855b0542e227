"""Every model key at the ends of its range, offline (no ROS): Config, a short run, `shimmy simulate`.

Fixed seed. Both ends of each range, the smallest/largest floats inside it and two log-uniform
values go through ``Config.replace`` and a 20-step full-vehicle run (a diverged or non-finite run
is a status, never an exception); ``shimmy simulate`` runs at both ends of ``simulation.dt`` and
refuses a step below the smallest one with one line and exit status 2.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shimmy_ros.core.errors import ConfigError
from shimmy_ros.core.params import SCHEMA, ParamSpec


def probe_values(spec: ParamSpec, rng: np.random.Generator) -> list[Any]:
    """Both ends (closed), the smallest/largest floats inside, two random values inside."""
    if spec.kind == "bool4":
        return [[bool(b) for b in rng.integers(0, 2, 4)] for _ in range(2)] + [[True] * 4, [False] * 4]
    if spec.kind == "choice":
        return list(spec.choices)
    if spec.kind in ("str", "str_list", "bool"):
        return [spec.default]
    lo, hi = spec.smallest(), spec.largest()
    lo = -1e300 if lo is None else lo
    hi = 1e300 if hi is None else hi
    if spec.kind == "int":
        return sorted({int(lo), int(hi)})
    vals = [lo, hi, math.nextafter(lo, math.inf), math.nextafter(hi, -math.inf)]
    vals += list(np.exp(rng.uniform(math.log(lo), math.log(hi), 2))) if lo > 0 else list(rng.uniform(lo, hi, 2))
    if spec.kind == "float4":
        return [[float(v)] * 4 for v in vals]
    return [float(v) for v in vals]


def test_every_model_key_at_the_ends_of_its_range() -> None:
    from shimmy_ros.core.integrate import integrate_fvm
    from shimmy_ros.core.model import fvm_params
    from shimmy_ros.core.params import default_config
    from shimmy_ros.core.vehicle import initial_state

    rng = np.random.default_rng(7)
    base = default_config()
    runs = 0
    for spec in SCHEMA:
        for value in probe_values(spec, rng):
            try:
                cfg = base.replace(**{spec.key: value})
            except ConfigError as err:  # only the documented cross-field rule may refuse
                assert "must be > 0" in str(err), (spec.key, value, err)
                continue
            t, _h, status = integrate_fvm(initial_state(cfg, cfg.simulation.initial_steer_angle), fvm_params(cfg),
                                          cfg.simulation.dt, 20 * cfg.simulation.dt, None,
                                          cfg.simulation.divergence_limit)
            assert t.size >= 1 and status in (0, 1, 2), (spec.key, value)
            runs += 1
    assert runs > 150


@pytest.mark.parametrize(("model", "dt"), [("sws", "0.01"), ("fvm", "1e-05")])  # 0.01 gave an IndexError
def test_simulate_at_both_ends_of_the_step(dt: str, model: str, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    from shimmy_ros.cli import main

    rc = main(["simulate", "--model", model, "--set", f"simulation.dt={dt}", "--duration", "0.2", "--window", "0.1",
               "--nes", "nes", "--out", str(tmp_path), "--json"])
    assert rc == 0, capsys.readouterr().err


def test_simulate_refuses_a_step_below_the_smallest(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from shimmy_ros.cli import main

    rc = main(["simulate", "--set", "simulation.dt=1e-300", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.strip().splitlines() == ["shimmy simulate: error: simulation.dt = 1e-300 is out of range: "
                                        "allowed [1e-05, 0.01] s"]
