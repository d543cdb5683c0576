"""The stepper's vectorised sin/cos (physics.trig) against numpy's, over and beyond the angles it sees."""

import math

import numpy as np
import pytest

from paddlebot.physics.trig import SINCOS_MAX_ABS, sincos_into


@pytest.mark.parametrize("limit", [math.pi / 4, 2.5 * math.pi, 100.0, SINCOS_MAX_ABS])
def test_sincos_within_two_ulp(limit):
    x = np.random.default_rng(3).uniform(-limit, limit, 200_000)
    # the quadrant boundaries and special points, where the reduction or the branch choice could slip
    k = np.arange(-12, 13)
    x[: 3 * k.size] = np.concatenate([k * math.pi / 4, np.nextafter(k * math.pi / 4, np.inf),
                                      np.nextafter(k * math.pi / 4, -np.inf)])
    x = x[np.abs(x) <= limit]
    c, s = np.empty_like(x), np.empty_like(x)
    sincos_into(x, c, s)
    for got, ref in ((c, np.cos(x)), (s, np.sin(x))):
        # 2 ulp of the value, or 2 ulp of 1 near a zero (the reduction's absolute error)
        scale = np.maximum(np.abs(ref), 0.5)
        assert np.max(np.abs(got - ref) / np.spacing(scale)) <= 2.0
    assert np.max(np.abs(c * c + s * s - 1.0)) < 5e-16


def test_sincos_exact_points():
    x = np.array([0.0, -0.0, math.pi / 2, math.pi, -math.pi / 2, 1e-300])
    c, s = np.empty_like(x), np.empty_like(x)
    sincos_into(x, c, s)
    np.testing.assert_allclose(c, np.cos(x), rtol=0, atol=2e-16)
    np.testing.assert_allclose(s, np.sin(x), rtol=0, atol=2e-16)
    assert s[5] == 1e-300 and c[0] == 1.0
