"""Test doubles: cheap, deterministic stand-ins for the simulator (tests and benchmarks)."""

from __future__ import annotations

import json
import math
import os
import time
import uuid
from dataclasses import dataclass
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import xarray as xr

from paddlebot.params import Field, Robot, SolverSettings, get_dotted
from paddlebot.speedmap_format import make_speed_map
from paddlebot.studies.spec import Scalar

__all__ = ["SyntheticPoint", "SyntheticFailure", "synthetic_speed_maps"]


class SyntheticFailure(RuntimeError):
    """Raised by :class:`SyntheticPoint` for the values in its ``fail_when``."""


@dataclass
class SyntheticPoint:
    """A cheap, deterministic stand-in for the simulator, for tests and benchmarks.

    Picklable (module-level class), so dask worker processes can run it. It sleeps ``sleep_s``,
    optionally writes one marker file per call into ``marker_dir`` (to count evaluations), raises
    :class:`SyntheticFailure` when a parameter equals one of ``fail_when[dotted]`` and returns a
    smooth function of disk radius, time constant, magnetized length and frequency, in the
    ``SteadyState.as_dict()`` format.
    """

    sleep_s: float = 0.0
    marker_dir: str | None = None
    fail_when: dict[str, list[Scalar]] = dc_field(default_factory=dict)

    def __call__(self, robot: Robot, field: Field, settings: SolverSettings) -> dict[str, Any]:
        models = {"robot": robot, "field": field, "solver": settings}
        f = field.frequency_Hz
        r = robot.disk.radius_m
        tau = robot.disk.time_constant_s
        lm = robot.cilium.magnetized_length_m
        if self.marker_dir:
            rec = {"robot": robot.name, "frequency_Hz": f, "radius_m": r, "time_constant_s": tau, "pid": os.getpid()}
            tmp = Path(self.marker_dir) / f".{uuid.uuid4().hex}.tmp"
            tmp.write_text(json.dumps(rec))
            os.replace(tmp, tmp.with_name(tmp.name[1:-4] + ".json"))
        if self.sleep_s > 0:
            time.sleep(self.sleep_s)
        for dotted, bad in self.fail_when.items():
            top, _, rest = dotted.partition(".")
            v = get_dotted(models[top], rest)
            if any(v == b or (isinstance(v, float) and isinstance(b, (int, float)) and math.isclose(v, b)) for b in bad):
                raise SyntheticFailure(f"synthetic failure at {dotted}={v!r}")
        swing = 150.0 * (lm / 2.5e-6) ** 0.3 / (1.0 + f * tau * 5.0)
        speed = 1e-6 * (r / 15e-6) * math.sin(2 * math.pi * min(f * tau, 0.9)) * math.exp(-f / 5.0)
        speed += 1e-9 * settings.segments / 50.0
        return {
            "mean_speed_m_s": speed,
            "tip_swing_deg": swing,
            "tip_angle_min_deg": 90.0 - swing / 2,
            "tip_angle_max_deg": 90.0 + swing / 2,
            "disk_angle_min_deg": robot.disk.stop_min_deg + 10.0 * f * tau,
            "disk_angle_max_deg": robot.disk.stop_max_deg - 10.0 * f * tau,
            "residual": 1e-9,
            "speed_change": 1e-7,
            "periods": 3 + int(10 * f * tau),
            "method": "synthetic",
        }


def synthetic_speed_maps(n_robots: int = 3, frequencies_Hz: Sequence[float] | None = None,
                         seed: int = 0, speed_scale_m_s: float = 5e-6) -> list[xr.DataArray]:
    """Smooth, crossing speed maps shaped like the paper's Fig 8 (for tests and benchmarks).

    ``U_i(f) = V_i [ (f/p_i) exp(1 - f/p_i) - c_i (f/f_max)^2 ]``: a rise to a peak near ``p_i``
    and a reversal (negative speed) at high frequency, with ``p_i`` log-spaced in 1.5-8 Hz and
    ``V_i``, ``c_i`` drawn from ``seed``. Deterministic. Units: Hz in, m/s out.
    """
    f = np.geomspace(0.3, 25.0, 200) if frequencies_Hz is None else np.asarray(frequencies_Hz, float)
    rng = np.random.default_rng(seed)
    p = np.geomspace(1.5, 8.0, n_robots) if n_robots > 1 else np.array([4.0])
    V = speed_scale_m_s * rng.uniform(0.6, 1.4, n_robots)
    c = rng.uniform(0.15, 0.6, n_robots)
    fmax = f.max()
    return [
        make_speed_map(f"robot{i + 1}", f, V[i] * ((f / p[i]) * np.exp(1 - f / p[i]) - c[i] * (f / fmax) ** 2))
        for i in range(n_robots)
    ]
