"""Measurement noise: zero-order-held Gaussian samples from one seeded Generator.

``std`` gives the standard deviation directly; ``psd`` is Simulink's band-limited white
noise "noise power" (a PSD height), whose samples have variance ``psd / sample_time``
(docs/model.md).  Channels are drawn in state order from ``numpy.random.default_rng(seed)``,
so the same config and seed give identical noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.names import STATE_NAMES
from ..config.simulation import NoiseConfig


@dataclass(frozen=True)
class NoiseSchedule:
    """Held noise samples.

    Attributes
    ----------
    channels : (K,) int — state indices that carry noise
    sample_times : (K,) s
    std : (K,) — standard deviation of each channel's samples (state units)
    values : (S, K) — sample j of channel k holds on [j ts_k, (j + 1) ts_k)
    """

    channels: np.ndarray
    sample_times: np.ndarray
    std: np.ndarray
    values: np.ndarray

    def at(self, t: np.ndarray) -> np.ndarray:
        """Noise on all 16 states at times t (N,); returns (N, 16)."""
        t = np.asarray(t, float)
        out = np.zeros((t.size, len(STATE_NAMES)))
        for k, ch in enumerate(self.channels):
            j = np.minimum((t / self.sample_times[k] + 1e-9).astype(int), self.values.shape[0] - 1)
            out[:, ch] = self.values[j, k]
        return out


def noise_schedule(noise: NoiseConfig, *, duration: float, dt: float,
                   rng: np.random.Generator | None = None) -> NoiseSchedule:
    """Draw every channel's held samples for a run of ``duration`` s.

    ``rng`` is the run's Generator (default: a new one from ``noise.seed``); the noise takes
    its first draws, later users (gusts) continue from where it stopped.
    """
    rng = np.random.default_rng(noise.seed) if rng is None else rng
    names = [s for s in STATE_NAMES if s in noise.signals]
    ts = np.array([noise.signals[s].sample_time or dt for s in names], float)
    std = np.array([
        noise.signals[s].std if noise.signals[s].std is not None else math.sqrt(noise.signals[s].psd / ts[k])
        for k, s in enumerate(names)
    ], float)
    n_samples = max([int(math.floor(duration / t)) + 2 for t in ts], default=1)
    values = np.zeros((n_samples, len(names)))
    for k in range(len(names)):
        values[:, k] = rng.standard_normal(n_samples) * std[k]
    return NoiseSchedule(channels=np.array([STATE_NAMES.index(s) for s in names], dtype=np.int64),
                         sample_times=ts if ts.size else np.ones(0), std=std, values=values)
