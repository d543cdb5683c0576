"""Batches on every core: ``simulation.solve_batch`` gives, in order, the numbers of one-by-one solves."""

from __future__ import annotations

import dataclasses

from paddlebot.params import Field, Robot, SolverSettings, set_dotted, validate
from paddlebot.simulation import SimulationError, solve_batch, steady_state
from paddlebot.solver.batch import chunks


def test_a_batch_on_two_workers_equals_one_by_one_solves_bit_for_bit():
    """Two robots at two frequencies (one point with its own settings, one that cannot be solved)
    on two worker processes: every SteadyState field equal to the in-process solve's (exact: the same
    compiled code), the failure returned in its place as the same SimulationError."""
    fixed = SolverSettings(accuracy="fixed", segments=12, steps_per_stroke=16)
    long = set_dotted(Robot(), {"cilium.length_m": 150e-6})
    points = [(r, validate(Field, {"frequency_Hz": f})) for r in (Robot(), long) for f in (0.5, 3.0)]
    points[1] = (*points[1], fixed)
    points.append((Robot(), Field(amplitude_T=1.0), SolverSettings(accuracy="fixed", steps_per_stroke=8)))
    wants = [steady_state(*p) for p in points[:-1]]  # first: forked workers inherit the compiled kernels
    out = solve_batch(points, workers=2)
    assert len(out) == len(points)
    for want, got in zip(wants, out[:-1]):
        assert repr(dataclasses.asdict(got)) == repr(dataclasses.asdict(want))  # (repr: NaN equals NaN)
    assert out[1].segments == 12 and out[1].steps_per_stroke == 16
    assert isinstance(out[-1], SimulationError) and "reduce field.amplitude_T" in str(out[-1])
    assert solve_batch([], workers=2) == []


def test_chunks_keep_the_order_and_every_item():
    items = list(range(37))
    cut = chunks(items, workers=2)
    assert [x for c in cut for x in c] == items and len(cut) == 37  # one item a chunk
    big = list(range(2000))
    cut = chunks(big, workers=2)
    assert [x for c in cut for x in c] == big and {len(c) for c in cut} == {3, 2}


def test_a_speed_map_on_the_process_pool_equals_the_serial_one(tmp_path):
    """speed_map without a dask client runs on the solver's process pool: the same speeds and error
    estimates as the in-process run (exactly), and the pool's map is cached like any other."""
    from paddlebot.studies.speedmap import speed_map

    fixed = SolverSettings(accuracy="fixed", segments=12, steps_per_stroke=16)
    freqs = [0.4, 1.0, 2.5, 6.0]
    serial = speed_map(Robot(), freqs, settings=fixed, client="serial", cache_dir=tmp_path / "s")
    pooled = speed_map(Robot(), freqs, settings=fixed, workers=2, cache_dir=tmp_path / "p")
    assert serial.values.tolist() == pooled.values.tolist()
    assert pooled.attrs["cache_key"] == serial.attrs["cache_key"]
