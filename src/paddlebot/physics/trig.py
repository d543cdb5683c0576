"""sin and cos of a whole array in one vectorisable loop (compiled): the stepper's trigonometry.

Every implicit step evaluates cos and sin of all link angles at six states (ROS34PW2: y_n, three
stage states, two Gauss points of the displacement); through libm's scalar ``sin`` and ``cos``
(~20 ns a pair) that was a quarter of a step. :func:`sincos_into` takes ~3 ns a pair: the loop has
no branch that blocks SIMD, so LLVM vectorises it.

Method: reduce x = k pi/2 + r with k = rint(2x/pi), |r| <= pi/4, by a two-part (Cody-Waite) pi/2
whose high part has 33 significant bits, so k * high is exact for |k| < 2^20; then the Taylor
series of sin r (to r^19) and cos r (to r^20) in Horner form (truncation < 1e-19 at |r| = pi/4),
and the quadrant k mod 4 picks sign and function. Measured against numpy: within 2 ulp, and
1.2e-16 absolute, for |x| <= 1e5 (tests/test_trig.py). The link angles stay within 2 pi + pi/2 of
0 (stepper.MAX_TURN_RAD rejects any other state), far inside that range; a non-finite x gives a
non-finite or meaningless result that the stepper's finiteness check rejects.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["sincos_into", "SINCOS_MAX_ABS"]

#: |x| up to which :func:`sincos_into` is accurate to 2 ulp (tested).
SINCOS_MAX_ABS = 1e5


def _pio2_split() -> tuple[float, float]:
    """pi/2 = hi + lo with hi holding the top 33 bits of the double nearest pi/2 (so k * hi is exact
    for |k| < 2^20) and lo the rest, including the double's own rounding error (pi/2 - fl(pi/2) =
    (pi - fl(pi)) / 2, and sin(fl(pi)) = pi - fl(pi) to within 1e-48)."""
    half_pi = math.pi / 2.0
    mant, exp = math.frexp(half_pi)
    hi = math.ldexp(math.floor(mant * 2.0**33) / 2.0**33, exp)
    lo = (half_pi - hi) + math.sin(math.pi) / 2.0
    return hi, lo


PIO2_HI, PIO2_LO = _pio2_split()
TWO_OVER_PI = 2.0 / math.pi
# Taylor coefficients (-1)^k / (2k+1)! and (-1)^k / (2k)!, as module globals (frozen into the code)
S1, S2, S3, S4, S5, S6, S7, S8, S9 = (((-1) ** k) / math.factorial(2 * k + 1) for k in range(1, 10))
C1, C2, C3, C4, C5, C6, C7, C8, C9, C10 = (((-1) ** k) / math.factorial(2 * k) for k in range(1, 11))


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy", boundscheck=False)
def sincos_into(x, c, s):
    """c[i] = cos(x[i]), s[i] = sin(x[i]) (x in rad; c, s the length of x, may alias neither)."""
    for i in range(x.shape[0]):
        xi = x[i]
        k = np.rint(xi * TWO_OVER_PI)
        r = (xi - k * PIO2_HI) - k * PIO2_LO
        z = r * r
        sr = r + r * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * (S6 + z * (S7 + z * (S8 + z * S9))))))))
        cr = 1.0 + z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * (C6 + z * (C7 + z * (C8 + z * (C9 + z * C10)))))))))
        q = np.int64(k) & 3
        odd = (q & 1) == 1
        sv = cr if odd else sr
        cv = sr if odd else cr
        s[i] = -sv if q >= 2 else sv
        c[i] = -cv if (q == 1 or q == 2) else cv
