"""The input-dependent part of the IMU error model, one compiled pass (no rclpy).

``ImuErrorModel._apply`` does it with about fifteen numpy passes over a
(rows, 6) block; ``apply_rows`` does the same operations, in the same order,
on each element once, reading the true (w, f) rows and writing the measured
ones in place.  Axis i of 6 (gyro x, y, z, accel x, y, z), triad base
t = 0 (gyro) or 3 (accel), block row k::

    u = x_i + ((x_t E0_i + x_t+1 E1_i) + x_t+2 E2_i)     misalignment
    u = (1 + s_i) u                                     scale factor
    u = u + n_i u^2                                     nonlinearity
    u = u + b[k, i] + white[k, i]                        biases, white noise
    u = clip(u, -R_i, R_i)                               saturation (counted)
    u = lsb_i clip(rint(u / lsb_i), qlo_i, qhi_i)        quantisation

Each step is one IEEE operation on the same operands as the numpy path, and
NaN passes through the clips as it does through np.minimum / np.maximum, so
the results are the same bits (tested against ``_apply``).
"""

from __future__ import annotations

import numpy as np

from balancin_common.jit import jit


@jit
def apply_rows(
    w, f, pos, m, bias, white, off, flags, E0, E1, E2, gain, nl, rng, lsb, qlo, qhi, wo, fo,
    bias_g, bias_a, sat_counts,
):  # fmt: skip
    """Rows pos .. pos+m-1 of w, f (N, 3) with block rows off .. off+m-1 of bias
    and white (B, 6) -> wo, fo (and bias_g, bias_a if flags[6]); sat_counts (6,)
    accumulates the clipped samples.  flags: misalignment, scale factor,
    nonlinearity, white, saturation, quantisation per axis is lsb > 0, want bias."""
    mis, use_sf, use_nl, use_white, use_sat, use_q, want_bias = (
        flags[0], flags[1], flags[2], flags[3], flags[4], flags[5], flags[6],
    )  # fmt: skip
    x = np.empty(6)
    for r in range(m):
        row = pos + r
        k = off + r
        for j in range(3):
            x[j] = w[row, j]
            x[3 + j] = f[row, j]
        for i in range(6):
            t = 0 if i < 3 else 3
            u = x[i]
            if mis:
                u = x[i] + ((x[t] * E0[i] + x[t + 1] * E1[i]) + x[t + 2] * E2[i])
            if use_sf:
                u = u * gain[i]
            if use_nl:
                u = u + nl[i] * (u * u)
            u = u + bias[k, i]
            if use_white:
                u = u + white[k, i]
            if use_sat:
                if abs(u) > rng[i]:
                    sat_counts[i] += 1
                if u > rng[i]:
                    u = rng[i]
                if u < -rng[i]:
                    u = -rng[i]
            if use_q and lsb[i] > 0.0:
                code = np.rint(u / lsb[i])
                if code > qhi[i]:
                    code = qhi[i]
                if code < qlo[i]:
                    code = qlo[i]
                u = code * lsb[i]
            if i < 3:
                wo[row, i] = u
            else:
                fo[row, i - 3] = u
        if want_bias:
            for j in range(3):
                bias_g[row, j] = bias[k, j]
                bias_a[row, j] = bias[k, 3 + j]
