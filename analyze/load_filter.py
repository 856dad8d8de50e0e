"""The force history as a load cell's filtered record: a zero-phase Butterworth low-pass at a
cut-off chosen from the structure's size, so that a peak is the load's and not one swing of the
particles' noise.

Experimenters filter a load cell's signal before they read its peak; the force history of a
particle method carries the particles' noise (each particle's contacts come and go) and the
weakly compressible fluid's acoustic ringing, at frequencies far above those of the load. The
cut-off is the structure's own Froude frequency, f_c = sqrt(g / B) (B its smallest horizontal
size: the frequency of a flow of celerity sqrt(g B) passing it), so that it scales with a model
as the flow does (a 1:50 model's cut-off is sqrt(50) times its prototype's); a 0.1 m building
gets 9.9 Hz. The filter is scipy's 4th-order Butterworth run forwards and backwards (sosfiltfilt:
no phase lag, so the peak's time stays where it is), on the history resampled to its mean rate.

A pressure gauge's record gets the same filter at the cut-off of the kernel's resolution,
f_c = v_max / (2 h) (h the kernel's support radius, v_max the scene's speed scale, both in the
recording's `derived`): the resolved flow cannot change the pressure at a point faster than it
crosses a kernel's diameter 2 h, while a weakly compressible fluid's sound crosses it c0 / v_max
= 10 times faster. An impact in such a fluid is a water hammer, a spike of about rho c0 u for
about 2 h / c0, whose height is the artificial sound speed's and whose impulse (height times
duration, rho u 2 h) is the water's; the filter spreads the spike over the time the resolved
flow takes, keeping its impulse. Measured on Lobovsky et al.'s dam break (H = 300 mm, spacing
12.5 mm: benchmarks/lobovsky.py): the wall's load at the lowest sensor peaks at 22.2 rho g H raw
and 2.57 filtered (measured: 2.84), its pulse's impulse 6% under the experiment's either way
(the filter keeps it). With c0 doubled the raw peak is 36.6, the filtered one 2.33 (-9%), the
impulse 2% more.
"""

import math

import numpy as np

G = 9.81
ORDER = 4


def cutoff_hz(size: float) -> float:
    """f_c = sqrt(g / B) in Hz for a structure of smallest horizontal size B (m)."""
    return math.sqrt(G / size)


def pressure_cutoff_hz(h: float, v_max: float) -> float:
    """f_c = v_max / (2 h) in Hz: a pressure gauge's cut-off, for support radius h (m) and the
    scene's speed scale v_max (m/s)."""
    return v_max / (2.0 * h)


def describe(cutoff: dict[str, float]) -> dict:
    """summary.json's account of the filter, for the cut-offs used (surface name -> Hz)."""
    return {
        "kind": "butterworth low-pass, zero phase (scipy.signal.sosfiltfilt)",
        "order": ORDER,
        "cutoff": "sqrt(g / B) Hz, B the surface's smallest horizontal size (its mesh's bounds)",
        "cutoff_hz": {k: round(v, 6) for k, v in cutoff.items()},
    }


def lowpass(t: np.ndarray, y: np.ndarray, fc: float) -> tuple[np.ndarray, np.ndarray]:
    """(t_uniform, y filtered) for samples y (K,) or (K, C) at times t (K,), increasing: y is
    resampled onto a uniform grid at the mean rate and filtered along axis 0. Too few samples, or
    a cut-off at or above 0.9 times the Nyquist frequency: the resampled series as it is."""
    from scipy.signal import butter, sosfiltfilt

    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    k = t.shape[0]
    if k < 2 or not t[-1] > t[0]:
        return t, y
    tu = np.linspace(t[0], t[-1], k)
    yu = np.stack([np.interp(tu, t, col) for col in y.reshape(k, -1).T], axis=1).reshape(y.shape)
    fs = (k - 1) / (t[-1] - t[0])
    # sosfiltfilt pads the ends by 3 (2 sections + 1) times the filter's length: fewer samples
    # than that cannot be filtered
    if fc >= 0.45 * fs or k <= 3 * (2 * ORDER + 1):
        return tu, yu
    sos = butter(ORDER, fc, btype="low", fs=fs, output="sos")
    return tu, sosfiltfilt(sos, yu, axis=0)


def peak(t: np.ndarray, magnitude: np.ndarray) -> tuple[float, float]:
    """(the largest value, its time) of a series; (0, nan) when it is empty."""
    if magnitude.shape[0] == 0:
        return 0.0, math.nan
    k = int(np.argmax(magnitude))
    return float(magnitude[k]), float(t[k])
