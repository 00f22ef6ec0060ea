"""Detector of a sustained oscillation in sampled signals (the stick-slip ripple of the legs).

The smooth friction law (dynamics.hydraulics.cylinder, seed 001 Eq. 6-8 regularised) falls from
the break-away force F_s to the Coulomb force F_c between the tanh width v_t and the Stribeck
velocity v_s; on that falling branch the friction is a negative damper and a leg moving slowly
can enter a stick-slip limit cycle: a ripple of the leg error at a steady frequency (about
130 Hz on the IWR's approach moves, benchmarks/bench_simulation.py). It is not a failure by
itself (its amplitude is judged by the tolerances) but a machine engineer wants to know it.

``sustained_oscillation(t, signals, min_amplitude)``:
1. the slow part of each signal is removed by a centred moving average over ``trend_s``
   (a linear trend passes it unchanged, a ripple of period << trend_s is kept);
2. the ripple is cut into windows of ``window_s`` (half overlapping); a window oscillates when
   its amplitude sqrt(2) rms reaches ``min_amplitude`` and one tone holds at least
   ``tonality`` of its power (the power within +-15 % of the spectral peak's frequency);
3. oscillating windows of one signal in a row whose centres span at least ``min_duration_s``
   (less half a window hop at each end) are a sustained oscillation; the longest one is
   reported with its frequency (the spectral peak of the whole stretch, zero-padded,
   parabolic interpolation) and amplitude.

Frequencies are resolved up to the Nyquist frequency 1 / (2 dt) (250 Hz at the 2 ms control
period); a faster oscillation would appear aliased.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

STICK_SLIP_MIN_AMPLITUDE_M = 1.0e-6  # ASSUMPTION: a tenth of the tightest tolerance (0.01 mm machining)


@dataclass(frozen=True)
class Oscillation:
    """A sustained oscillation (``occurred``) of signal ``channel`` (column, 0-based) from
    ``start_s`` to ``end_s`` [s] at ``frequency_hz`` with amplitude ``amplitude`` (sqrt(2) rms of
    the ripple over the stretch, the signal's unit). Without one: occurred False, NaN figures."""

    occurred: bool
    channel: int | None = None
    frequency_hz: float = math.nan
    amplitude: float = math.nan
    start_s: float = math.nan
    end_s: float = math.nan

    def to_dict(self) -> dict:
        return {"occurred": self.occurred, "channel": self.channel, "frequency_hz": self.frequency_hz,
                "amplitude": self.amplitude, "start_s": self.start_s, "end_s": self.end_s}


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average of (K, m) columns over n samples (odd), the ends by reflection."""
    h = n // 2
    pad = np.concatenate([2 * x[:1] - x[h:0:-1], x, 2 * x[-1:] - x[-2:-h - 2:-1]], axis=0) if h else x
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), pad]), axis=0)
    return (c[n:] - c[:-n]) / n


def _peaks(Y: np.ndarray, dt: float, pad: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """For each row y of Y (m, n): (frequency [Hz] of the spectral peak of y (Hann window,
    zero-padded ``pad`` times, parabolic interpolation of the log power), share of the power
    within +-15 % of it), all rows at once."""
    Y = np.atleast_2d(Y)
    rows, n = Y.shape
    m = pad * n
    S = np.abs(np.fft.rfft((Y - Y.mean(axis=1, keepdims=True)) * np.hanning(n), m, axis=1)) ** 2
    f = np.fft.rfftfreq(m, dt)
    S[:, 0] = 0.0
    k = np.argmax(S, axis=1)
    inner = (k > 0) & (k < S.shape[1] - 1)
    kk = np.clip(k, 1, S.shape[1] - 2)
    r = np.arange(rows)
    a, b, c = (np.log(S[r, kk + d] + 1e-300) for d in (-1, 0, 1))
    den = a - 2 * b + c
    off = np.where(inner & (den < 0), 0.5 * (a - c) / np.where(den < 0, den, -1.0), 0.0)
    fk = (k + off) * (f[1] - f[0])
    band = (f[None, :] > 0.85 * fk[:, None]) & (f[None, :] < 1.15 * fk[:, None])
    total = S.sum(axis=1)
    share = np.where(total > 0, (S * band).sum(axis=1) / np.where(total > 0, total, 1.0), 0.0)
    return fk, share


def _peak(y: np.ndarray, dt: float, pad: int = 8) -> tuple[float, float]:
    """:func:`_peaks` of one signal y (n,): (frequency [Hz], share of the power around it)."""
    fk, share = _peaks(np.asarray(y, float)[None, :], dt, pad)
    return float(fk[0]), float(share[0])


def sustained_oscillation(t: np.ndarray, signals: np.ndarray, min_amplitude: float,
                          min_duration_s: float = 0.2, window_s: float = 0.1, trend_s: float = 0.05,
                          tonality: float = 0.5) -> Oscillation:
    """The longest sustained oscillation of any column of ``signals`` (K, m) sampled at the
    uniform times ``t`` (K,) [s] (module doc), or ``Oscillation(False)``."""
    t = np.asarray(t, float)
    x = np.asarray(signals, float).reshape(len(t), -1)
    if len(t) < 4:
        return Oscillation(False)
    dt = float(t[1] - t[0])
    nt = max(3, int(round(trend_s / dt)) | 1)
    w = max(8, int(round(window_s / dt)))
    if len(t) < max(nt, w) + 1:
        return Oscillation(False)
    hp = x - _moving_average(x, nt)
    hop = max(1, w // 2)
    starts = np.arange(0, len(t) - w + 1, hop)
    best = None
    for j in range(x.shape[1]):
        Y = np.lib.stride_tricks.sliding_window_view(hp[:, j], w)[starts]  # (windows, w), no copy
        loud = math.sqrt(2.0) * np.std(Y, axis=1) >= min_amplitude
        on = np.zeros(len(starts), bool)
        if loud.any():
            on[loud] = _peaks(Y[loud], dt)[1] >= tonality
        k = 0
        while k < len(on):
            if not on[k]:
                k += 1
                continue
            k1 = k
            while k1 + 1 < len(on) and on[k1 + 1]:
                k1 += 1
            # the stretch: from the first oscillating window's centre to the last one's, +- hop / 2
            a = int(starts[k]) + w // 2 - hop // 2
            b = min(len(t), int(starts[k1]) + w // 2 + hop - hop // 2)
            if (b - a) * dt >= min_duration_s and (best is None or b - a > best[2] - best[1]):
                best = (j, a, b)
            k = k1 + 1
    if best is None:
        return Oscillation(False)
    j, a, b = best
    y = hp[a:b, j]
    f, _ = _peak(y, dt)
    return Oscillation(True, channel=j, frequency_hz=f, amplitude=math.sqrt(2.0) * float(np.std(y)),
                       start_s=float(t[a]), end_s=float(t[b - 1]))
