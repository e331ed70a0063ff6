"""The autocorrelation of the window statistics (uqdrill.physics.window_stats) uses NumPy's FFT; it gives
SciPy's values bit for bit (both are pocketfft), on SciPy's fast lengths."""

from __future__ import annotations

import numpy as np
from scipy import fft

from uqdrill.physics import window_stats


def test_fast_length_is_scipys_next_fast_len():
    for n in list(range(1, 3000)) + [39999, 40002, 80001, 200003]:
        assert window_stats.fast_length(n) == fft.next_fast_len(n), n


def test_the_autocorrelation_is_that_of_scipys_fft_bit_for_bit():
    rng = np.random.default_rng(7)
    for n in list(range(2, 300)) + [1001, 4096, 5003, 20001, 40001]:
        x = np.cumsum(rng.standard_normal(n))  # correlated, as the series of a run
        y = x - x.mean()
        m = fft.next_fast_len(2 * n)
        f = fft.rfft(y, n=m)
        acov = fft.irfft(f * np.conj(f), n=m)[:n]
        expected = acov / acov[0]
        assert window_stats.autocorrelation(x).tobytes() == expected.tobytes(), n
