"""Seeded fuzz of the steady-state solver over plausible designs: a finite result with a finite
error estimate, or a SimulationError.

Each design scales eight parameters of the default robot by log-uniform factors in [0.3, 3]
(cilium length, magnetized length, diameter, Young's modulus, magnetization, disk radius, disk
time constant, field amplitude) and draws the frequency log-uniformly in [0.1, 30] Hz. Draws that
the parameter validation rejects are skipped and counted, so that 200 valid designs always run
(about 25 s on one core, with the default controlled accuracy). benchmarks/bench_accuracy.py
draws its random designs from :func:`_design` too.
"""

import math
import warnings
from dataclasses import fields

import numpy as np
import pytest

from paddlebot.params import ConfigError, Field, Robot, set_dotted, validate
from paddlebot.simulation import SimulationError, steady_state

N_DESIGNS = 200
SEED = 20240607
SCALED = ("cilium.length_m", "cilium.magnetized_length_m", "cilium.diameter_m", "cilium.youngs_modulus_Pa",
          "cilium.magnetization_A_per_m", "disk.radius_m", "disk.time_constant_s")


def _design(rng: np.random.Generator) -> tuple[Robot, Field]:
    """One random design; raises ConfigError when the validation rejects it."""
    base = Robot()
    factors = np.exp(rng.uniform(math.log(0.3), math.log(3.0), size=len(SCALED) + 1))
    changes = {}
    for name, k in zip(SCALED, factors):
        top, attr = name.split(".")
        changes[name] = getattr(getattr(base, top), attr) * k
    robot = set_dotted(base, changes)
    f = float(np.exp(rng.uniform(math.log(0.1), math.log(30.0))))
    field = validate(Field, {"amplitude_T": Field().amplitude_T * factors[-1], "frequency_Hz": f})
    return robot, field


@pytest.mark.slow
def test_random_designs_give_a_finite_speed_or_a_simulation_error():
    rng = np.random.default_rng(SEED)
    ok, failed, rejected = 0, [], 0
    while ok + len(failed) < N_DESIGNS:
        try:
            robot, field = _design(rng)
        except ConfigError:
            rejected += 1
            assert rejected < N_DESIGNS, "the validation rejects almost every draw: the ranges are wrong"
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # tips leaving (0, 180) deg, refined steps
            try:
                st = steady_state(robot, field)
            except SimulationError as err:
                failed.append(str(err))
                continue
        values = {f.name: getattr(st, f.name) for f in fields(st)}
        bad = {k: v for k, v in values.items() if isinstance(v, float) and not math.isfinite(v)}
        assert not bad, (robot, field, bad)
        assert st.mean_speed_error_m_s <= max(1e-9, 1e-3 * abs(st.mean_speed_m_s))
        ok += 1
    # every failure says what to change (a setting to raise, or a parameter to reduce)
    assert all("raise solver." in msg or "reduce " in msg for msg in failed), failed
    # the solver handles nearly all plausible designs. Seen for this seed (MODEL_REVISION m6): 197
    # of 200 (m5: 194); 1 finds no steady state within solver.max_periods (a response that does
    # not repeat with the period), and its error says so; 2 do not meet the speed tolerance within
    # solver.max_segments (estimate 2x the tolerance at 208 links and 512 steps; meshes of 156-624
    # links needed), and say which to raise.
    assert ok >= 0.95 * N_DESIGNS, (ok, failed)
