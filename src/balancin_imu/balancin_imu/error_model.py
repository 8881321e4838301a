"""MEMS IMU error model: perfect (w, f) -> realistic gyro/accel readings (no ROS).

Per axis i of each triad, sample k (dt); docs/imu-error-model.md has the details:

    u   = M x                      misalignment, M = I + E (small angles)
    u   = (1 + s) u                scale factor
    u   = u + k u^2 / R            nonlinearity (R = range; k = fraction of FS)
    y   = u + b_s + b_gm[k] + b_rw[k] + sigma_d n[k]     biases, then white
    y   = clip(y, -R, R)           saturation (counted)
    y   = LSB * clip(rint(y/LSB), -2^(bits-1), 2^(bits-1)-1),  LSB = 2R/2^bits

Each term draws from its own SFC64 stream spawned from ``SeedSequence(seed)``, so
switching a term off never changes another's draws.  sigma_d = N / sqrt(dt); b_s
drawn once by ``static_bias_mode`` (``random_sign``: +-B; ``gaussian``: N(0, B^2);
``navego``: B (1 + U(-0.1, 0.1))); Gauss-Markov b[k+1] = a b[k] + sigma sqrt(1 - a^2)
w[k], a = exp(-dt/tau), b[0] ~ N(0, sigma^2), and per axis with tau = inf the random
walk b[k+1] = b[k] + sigma sqrt(dt) w[k], b[0] = 0; rate random walk b_rw[k+1] =
b_rw[k] + K sqrt(dt) w[k], b_rw[0] = 0; E: zero diagonal, row i drawn N(0, m_i^2) once.

Batch (:meth:`ImuErrorModel.generate`) and streaming (:meth:`ImuErrorModel.step`) are
bit-identical for a seed: the random terms come in fixed blocks of ``block_size``
samples aligned to absolute sample indices, and both run the input-dependent part
through one kernel, ``apply_rows`` (numba-compiled when importable).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from balancin_common.jit import jit

from .catalog import SensorProfile, load_profile, validate

STATIC_BIAS_MODES = ('random_sign', 'gaussian', 'navego')

# Order of the spawned streams (do not reorder: it would change every seed).
_STREAMS = ('static_bias', 'misalignment', 'gm_initial', 'gm_drive', 'rrw_drive', 'white')


@dataclass(frozen=True)
class ErrorOptions:
    """Which error terms are applied (all on by default) and the static-bias mode."""

    white: bool = True
    static_bias: bool = True
    bias_instability: bool = True
    rate_random_walk: bool = True
    scale_factor: bool = True
    nonlinearity: bool = True
    misalignment: bool = True
    saturation: bool = True
    quantisation: bool = True
    static_bias_mode: str = 'random_sign'

    def __post_init__(self):
        if self.static_bias_mode not in STATIC_BIAS_MODES:
            raise ValueError(
                f'static_bias_mode {self.static_bias_mode!r} unknown; '
                f'valid: {", ".join(STATIC_BIAS_MODES)}'
            )

    @classmethod
    def coerce(cls, options) -> 'ErrorOptions':
        """Accept None, an ErrorOptions, or a dict of its fields."""
        if options is None:
            return cls()
        if isinstance(options, cls):
            return options
        if isinstance(options, Mapping):
            valid = [f.name for f in dataclasses.fields(cls)]
            bad = [k for k in options if k not in valid]
            if bad:
                raise ValueError(f'unknown option(s) {bad}; valid options: {", ".join(valid)}')
            return cls(**options)
        raise TypeError(f'options must be None, dict or ErrorOptions, not {type(options).__name__}')


def _six(profile: SensorProfile, name: str) -> np.ndarray:
    """Field ``name`` as a (6,) array: gyro x,y,z then accel x,y,z."""
    return np.concatenate([profile.gyro.axis(name), profile.accel.axis(name)])


def _pair(six: np.ndarray) -> tuple:
    """Copies of the gyro and accel halves of a (6,) array."""
    return six[:3].copy(), six[3:].copy()


def _static_bias(p: SensorProfile, opt: ErrorOptions, r) -> np.ndarray:
    """The (6,) turn-on bias b_s drawn from ``r`` in ``opt.static_bias_mode`` (module
    docstring); zeros when the term is off (drawn all the same)."""
    mag = _six(p, 'static_bias')
    if opt.static_bias_mode == 'random_sign':
        bs = mag * (2.0 * r.integers(0, 2, size=6) - 1.0)
    elif opt.static_bias_mode == 'gaussian':
        bs = mag * r.standard_normal(6)
    else:  # navego
        bs = mag * (1.0 + 0.1 * (2.0 * r.random(6) - 1.0))
    return bs if opt.static_bias else np.zeros(6)


def _axis_table(p: SensorProfile, opt: ErrorOptions, E: np.ndarray):
    """apply_rows' per-axis constants (9, 6): E0, E1, E2 (the columns of E in the axis'
    own triad: gyro 0..2, accel 3..5), gain 1 + s, k / R, R, lsb, lowest and highest
    code; and whether scale factor, nonlinearity, saturation and quantisation apply."""
    ax = np.zeros((9, 6))
    ax[0:3] = np.concatenate([E[0], E[1]]).T
    sf, nl, rng6 = _six(p, 'scale_factor'), _six(p, 'nonlinearity'), _six(p, 'range')
    ax[3] = 1.0 + sf
    with np.errstate(divide='ignore', invalid='ignore'):
        ax[4] = np.where(nl != 0.0, nl / rng6, 0.0)
    ax[5] = rng6
    bits = _six(p, 'bits').astype(int)
    q = np.flatnonzero(bits > 0) if opt.quantisation else np.array([], dtype=int)
    ax[6, q] = 2.0 * rng6[q] / np.exp2(bits[q].astype(float))
    ax[7, q] = -np.exp2(bits[q] - 1.0)
    ax[8, q] = np.exp2(bits[q] - 1.0) - 1.0
    flags = (
        bool(opt.scale_factor and np.any(sf != 0.0)),
        bool(opt.nonlinearity and np.any(nl != 0.0)),
        bool(opt.saturation and np.any(np.isfinite(rng6))),
        q.size > 0,
    )
    return ax, flags


@jit
def _gauss_markov(x, a, y0):
    """x[n] <- y[n] = a y[n-1] + x[n] in place, y[-1] = y0; returns y[-1] of the block."""
    y = y0
    for n in range(x.size):
        y = x[n] + a * y
        x[n] = y
    return y


@jit
def apply_rows(w, f, pos, m, bias, white, off, flags, axis, wo, fo, bias_g, bias_a, sat_counts):
    """The input-dependent part (module docstring) of rows pos .. pos+m-1 of the true
    w, f (N, 3), with rows off .. off+m-1 of the block's bias and white (B, 6), into
    wo, fo (and the bias into bias_g, bias_a if flags[6]); sat_counts (6,) counts the
    clipped samples (NaN passes through, uncounted).  flags: misalignment, scale
    factor, nonlinearity, white, saturation, quantisation (axes with lsb > 0), want
    bias; ``axis`` rows: E0, E1, E2 (columns of E in the axis' triad, base t), gain
    1 + s, k / R, R, lsb, lowest and highest code."""
    mis, use_sf, use_nl, use_white, use_sat, use_q, want_bias = flags
    E0, E1, E2, gain, nl, rng, lsb, qlo, qhi = axis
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


class ImuErrorModel:
    """Corrupt true angular rate [rad/s] and specific force [m/s^2] (imu_link) with the
    errors of ``profile`` (a SensorProfile or its name) at sample period ``dt`` [s]; the
    same ``seed`` gives the same output.  ``options``: None, dict or ErrorOptions;
    ``block_size`` samples per pre-drawn random block is part of the stream definition."""

    def __init__(self, profile, dt: float, seed: int = 0, options=None, *, block_size: int = 16384):
        if isinstance(profile, str):
            profile = load_profile(profile)
        self.profile = p = validate(profile)
        dt = float(dt)
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f'dt must be > 0 and finite (got {dt!r})')
        if int(block_size) < 1:
            raise ValueError('block_size must be >= 1')
        self.dt, self.seed = dt, seed
        self.options = opt = ErrorOptions.coerce(options)
        self.block_size = B = int(block_size)
        children = np.random.SeedSequence(seed).spawn(len(_STREAMS))
        # SFC64: a sound simulation generator whose normals are faster than PCG64's
        rng = {n: np.random.Generator(np.random.SFC64(s)) for n, s in zip(_STREAMS, children)}
        self._static = _static_bias(p, opt, rng['static_bias'])
        m = _six(p, 'misalignment')  # E drawn once, zero diagonal
        e = rng['misalignment'].standard_normal((2, 3, 3)) * np.stack([m[:3], m[3:]])[:, :, None]
        e[:, [0, 1, 2], [0, 1, 2]] = 0.0
        use_mis = bool(opt.misalignment and np.any(e != 0.0))
        self._E = e if use_mis else np.zeros((2, 3, 3))
        self._axis, flags = _axis_table(p, opt, self._E)
        self._sat_counts = np.zeros(6, dtype=np.int64)
        self._bias_processes(p, opt, rng['gm_initial'].standard_normal(6))
        self._sigma_d = _six(p, 'noise_density') / math.sqrt(dt) if opt.white else np.zeros(6)
        self._use_white = bool(np.any(self._sigma_d > 0))
        # apply_rows' flags, without and with the bias output
        flags = [use_mis, flags[0], flags[1], self._use_white, flags[2], flags[3]]
        self._flags = (np.array(flags + [False]), np.array(flags + [True]))
        self._rng_gm, self._rng_rw, self._rng_white = (rng[k] for k in _STREAMS[3:])
        self._nblocks = 0  # blocks generated so far
        self._blk_bias = None  # (B, 6) total bias of the current block
        self._blk_white = None  # (B, 6) scaled white noise of the current block
        self._off = B  # read offset in the current block (B = exhausted)
        self._n = 0  # samples produced
        self._last_bias = None
        self._drive = np.empty((6, B))  # scratch for the GM / RRW driving noise
        self._no_white = np.zeros((1, 6))
        # compile the kernels now (or load them from cache) on scratch: not at a node's first sample
        _gauss_markov(np.zeros(1), 0.0, 0.0)
        one = np.zeros((1, 3))
        apply_rows(one, one, 0, 1, self._no_white, self._no_white, 0, self._flags[1],
                   self._axis, *(np.zeros((1, 3)) for _ in range(4)), np.zeros(6, np.int64))  # fmt: skip

    def _bias_processes(self, p: SensorProfile, opt: ErrorOptions, z0: np.ndarray) -> None:
        """Constants of the Gauss-Markov (exact AR(1); random walk where tau = inf) and
        rate-random-walk bias terms; ``z0`` the standard normals of b_gm[0]."""
        dt, none = self.dt, np.array([], dtype=int)
        sig, tau = _six(p, 'bias_instability'), _six(p, 'corr_time')
        self._gm_axes = np.flatnonzero(sig > 0) if opt.bias_instability else none
        finite = np.isfinite(tau)
        with np.errstate(divide='ignore', invalid='ignore'):
            self._gm_a = np.where(finite, np.exp(-dt / tau), 1.0)
            self._gm_c = np.where(
                finite, sig * np.sqrt(-np.expm1(-2.0 * dt / tau)), sig * math.sqrt(dt)
            )
        self._gm_b0 = np.where(finite, sig * z0, 0.0)
        self._gm_last = np.zeros(6)
        k = _six(p, 'random_walk')
        self._rw_axes = np.flatnonzero(k > 0) if opt.rate_random_walk else none
        self._rw_c = k * math.sqrt(dt)
        self._rw_last = np.zeros(6)

    # random error stream (input independent), in fixed absolute blocks
    def _next_block(self) -> None:
        B = self.block_size
        first = self._nblocks == 0
        bias = np.empty((6, B))
        bias[:] = self._static[:, None]
        if self._gm_axes.size:
            w = self._rng_gm.standard_normal(out=self._drive)
            for j in self._gm_axes:
                a = float(self._gm_a[j])
                x = self._gm_c[j] * w[j]
                if first:
                    x[0] = self._gm_b0[j]
                y0 = 0.0 if first else float(self._gm_last[j])
                self._gm_last[j] = _gauss_markov(x, a, y0)
                bias[j] += x
        if self._rw_axes.size:
            w = self._rng_rw.standard_normal(out=self._drive)
            for j in self._rw_axes:
                inc = self._rw_c[j] * w[j]
                inc[0] = 0.0 if first else inc[0] + self._rw_last[j]
                r = np.cumsum(inc)
                self._rw_last[j] = r[-1]
                bias[j] += r
        self._blk_bias = np.ascontiguousarray(bias.T)
        if self._use_white:
            w = self._rng_white.standard_normal((6, B))
            self._blk_white = np.ascontiguousarray((w * self._sigma_d[:, None]).T)
        else:
            self._blk_white = None
        self._nblocks += 1
        self._off = 0

    # input-dependent part: apply_rows over block segments
    def _run(self, w: np.ndarray, f: np.ndarray, want_bias: bool):
        """(N, 3) inputs a block at a time through apply_rows; results go straight
        to the (N, 3) outputs (fresh memory is what costs here)."""
        n = w.shape[0]
        wo, fo = np.empty_like(w), np.empty_like(f)
        bg, ba = (np.empty_like(w), np.empty_like(f)) if want_bias else (wo, fo)
        flags, pos = self._flags[want_bias], 0
        while pos < n:
            if self._off >= self.block_size:
                self._next_block()
            m = min(self.block_size - self._off, n - pos)
            white = self._no_white if self._blk_white is None else self._blk_white
            apply_rows(
                w, f, pos, m, self._blk_bias, white, self._off, flags, self._axis, wo, fo,
                bg, ba, self._sat_counts,
            )  # fmt: skip
            self._last_bias = self._blk_bias[self._off + m - 1]
            self._off += m
            pos += m
        self._n += n
        return wo, fo, ((bg, ba) if want_bias else None)

    @staticmethod
    def _check(w_true, f_true):
        w, f = np.asarray(w_true, dtype=float), np.asarray(f_true, dtype=float)
        if w.ndim != 2 or w.shape[1] != 3 or f.shape != w.shape:
            raise ValueError(f'w_true and f_true must both be (N, 3); got {w.shape} and {f.shape}')
        return w, f

    # public API
    def generate(self, w_true, f_true):
        """Batch: ``(w_meas[N,3], f_meas[N,3])`` for true ``w_true[N,3]`` [rad/s]
        and ``f_true[N,3]`` [m/s^2].  Continues the stream: consecutive calls
        (and :meth:`step` calls) give the same samples as one long call."""
        wo, fo, _ = self._run(*self._check(w_true, f_true), False)
        return wo, fo

    def generate_with_bias(self, w_true, f_true):
        """Like :meth:`generate` but also returns the true additive biases
        (static + instability + rate random walk) applied to every sample:
        ``(w_meas, f_meas, gyro_bias[N,3], accel_bias[N,3])``."""
        wo, fo, (bg, ba) = self._run(*self._check(w_true, f_true), True)
        return wo, fo, bg, ba

    def step(self, w_true, f_true):
        """Streaming: one sample; ``w_true[3]``, ``f_true[3]`` -> ``(w, f)``."""
        w, f = (np.array(v, dtype=float).reshape(1, 3) for v in (w_true, f_true))
        wo, fo, _ = self._run(w, f, False)
        return wo[0], fo[0]

    def _current_bias(self) -> np.ndarray:
        if self._last_bias is None:  # nothing produced yet: bias of sample 0
            if self._off >= self.block_size:
                self._next_block()
            return self._blk_bias[0].copy()
        return np.array(self._last_bias)

    def gyro_bias(self) -> np.ndarray:
        """True total additive gyro bias [rad/s] (static + GM + RRW) of the most
        recent sample (of sample 0 before any sample was produced)."""
        return self._current_bias()[:3]

    def accel_bias(self) -> np.ndarray:
        """True total additive accel bias [m/s^2], as :meth:`gyro_bias`."""
        return self._current_bias()[3:]

    def static_bias(self):
        """The drawn turn-on biases ``(gyro[3], accel[3])``."""
        return _pair(self._static)

    def misalignment_matrices(self):
        """``(M_gyro, M_accel)``, each ``I + E`` (3x3) as applied."""
        return np.eye(3) + self._E[0], np.eye(3) + self._E[1]

    def white_sigma(self):
        """Per-sample white-noise std N/sqrt(dt) ``(gyro[3], accel[3])`` (0 when white
        noise is off; quantisation noise not included)."""
        return _pair(self._sigma_d)

    def lsb(self):
        """Quantisation step ``(gyro[3], accel[3])``; 0 where quantisation is off."""
        return _pair(self._axis[6])

    def saturation_counts(self):
        """Cumulative numbers of saturated samples per axis ``(gyro[3], accel[3])``."""
        return _pair(self._sat_counts)

    @property
    def samples(self) -> int:
        """Number of samples produced so far."""
        return self._n
