"""The load filter (analyze/load_filter.py): a zero-phase Butterworth low-pass at the structure's
Froude frequency, what the filtered peaks of tsim analyze are read from."""

import math

import numpy as np
import pytest

from tsim.analyze import load_filter
from tsim.analyze.froude import factor


def test_the_cutoff_is_the_structures_froude_frequency() -> None:
    assert load_filter.cutoff_hz(0.1) == pytest.approx(math.sqrt(9.81 / 0.1))
    # a 1:50 model's cut-off is sqrt(50) times its prototype's, as every frequency of the flow
    assert load_filter.cutoff_hz(0.1) / load_filter.cutoff_hz(5.0) == pytest.approx(factor("time", 50))


def test_it_passes_the_load_and_takes_the_noise() -> None:
    fs, fc = 2000.0, 10.0
    t = np.arange(0, 4.0, 1 / fs)
    slow = np.sin(2 * np.pi * 1.0 * t)  # a tenth of the cut-off
    fast = np.sin(2 * np.pi * 200.0 * t)  # 20 times it
    _, y = load_filter.lowpass(t, np.stack([slow, fast], axis=1), fc)
    mid = slice(len(t) // 4, 3 * len(t) // 4)  # away from the ends' padding
    # 4th order, run twice: |H|^2 = 1 / (1 + (f/fc)^8): 1 - 1e-8 at f = fc/10, 4e-11 at 20 fc
    assert np.max(np.abs(y[mid, 0] - slow[mid])) < 1e-3
    assert np.max(np.abs(y[mid, 1])) < 1e-3


def test_a_pulse_keeps_its_time_and_loses_its_spikes() -> None:
    # a load's pulse 0.2 s wide with noise on it: the filtered peak is the pulse's, at its time
    rng = np.random.default_rng(3)
    fs = 1000.0
    t = np.arange(0, 2.0, 1 / fs)
    pulse = 200.0 * np.exp(-(((t - 1.0) / 0.1) ** 2))
    noisy = pulse + rng.normal(0.0, 50.0, t.shape)
    tu, y = load_filter.lowpass(t, noisy, load_filter.cutoff_hz(0.1))
    peak, when = load_filter.peak(tu, y)
    assert noisy.max() > 300.0  # the raw record's peak is a swing of the noise
    # the noise left below 9.9 Hz is ~7 N rms (50 N x sqrt(9.9 / 500)), correlated over ~0.1 s:
    # the peak within 10% and, the pulse's curvature against that noise's slope, 20 ms
    assert peak == pytest.approx(200.0, rel=0.10)
    assert when == pytest.approx(1.0, abs=0.02)  # zero phase: no lag (a causal filter's is ~30 ms)


def test_irregular_samples_are_resampled_and_a_short_record_is_left_as_it_is() -> None:
    # a sample every 1 ms, every 7th after 0.5 ms (a frame's last step cut short), 4.6 s
    t = np.cumsum(np.full(5000, 1e-3) * np.where(np.arange(5000) % 7 == 0, 0.5, 1.0))
    y = np.sin(2 * np.pi * t)
    tu, yf = load_filter.lowpass(t, y, 10.0)
    assert tu.shape == t.shape and np.allclose(np.diff(tu), np.diff(tu)[0])
    mid = slice(500, -500)  # the ends' padding (odd extension) bends the first and last 0.1 s
    assert np.max(np.abs(yf[mid] - np.sin(2 * np.pi * tu[mid]))) < 1e-3
    short_t = np.linspace(0, 0.01, 5)
    tu, yf = load_filter.lowpass(short_t, np.ones(5), 10.0)
    assert np.array_equal(yf, np.ones(5))


def test_a_water_hammer_is_spread_over_the_kernel_and_keeps_its_impulse() -> None:
    # A weakly compressible fluid's impact: a spike of rho c0 u for 2h / c0, on top of the
    # water's own load (a slow pulse of the resolved flow). With c0 and twice c0 the spike's
    # height doubles and its impulse (rho u 2h) does not: the filtered record (cut-off
    # v_max / 2h) is nearly the same for both, and it keeps the whole record's impulse.
    h, v, rho, u = 0.025, 2.4, 1000.0, 3.4
    fc = load_filter.pressure_cutoff_hz(h, v)
    assert fc == pytest.approx(v / (2 * h))
    fs = 200_000.0
    t = np.arange(0.0, 0.4, 1 / fs)
    water = 6000.0 * np.exp(-(((t - 0.2) / 0.03) ** 2))  # ~30 ms wide: well below the cut-off
    peaks = []
    for c0 in (10 * v, 20 * v):
        spike = np.where((t >= 0.19) & (t < 0.19 + 2 * h / c0), rho * c0 * u, 0.0)
        tu, y = load_filter.lowpass(t, water + spike, fc)
        # the filter's gain is 1 at f = 0: the impulse is kept to the ends' padding's round-off
        assert np.trapezoid(y, tu) == pytest.approx(np.trapezoid(water + spike, t), rel=1e-3)
        peaks.append(load_filter.peak(tu, y)[0])
        assert (water + spike).max() > 3.5 * peaks[-1]  # the raw peak is the spike's
    # the spike's impulse rho u 2h = 170 Pa s, spread by the filter (its response to a unit
    # impulse peaks at 2.05 fc: over ~10 ms), adds 16.7 kPa to the water's 5.4 kPa there whatever
    # c0 is (measured: 22.14 and 22.21 kPa); 2%: the spike's width, 2 and 1 ms, is not quite
    # nothing against those 10 ms
    assert peaks[1] == pytest.approx(peaks[0], rel=0.02)
