"""The disturbance ``w(t)``: harmonics, a scheduled change of the first one, one signal per
channel (Section V uses one harmonic, ``w(t) = sin(w_p t)``).

The paper (and docs/conventions.md) use ``frequency = w_p``, the plant's peak-amplification
frequency (resonance), unit amplitude, zero phase, continuous in time from ``t = 0``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class HarmonicDisturbance:
    """``w(t) = amplitude sin(frequency t + phase)`` plus extra harmonics, on ``channels``.

    Parameters
    ----------
    amplitude, frequency, phase : float
        The first harmonic (``frequency`` in rad/s, ``phase`` in rad).
    extra : tuple of (amplitude, frequency, phase)
        Harmonics added to the first.
    change_time : float
        From this time on the first harmonic has ``change_amplitude`` and ``change_frequency``,
        with its phase continuous at ``change_time``.
    change_amplitude, change_frequency : float or None
        None: no change.
    channel_gains, channel_phases : tuple of float
        One entry per disturbance channel: channel ``j`` is ``channel_gains[j]`` times the
        signal with every harmonic's phase shifted by ``channel_phases[j]``. Default: one
        channel, gain 1, no shift.
    """

    amplitude: float = 1.0
    frequency: float = 1.0
    phase: float = 0.0
    extra: tuple = ()
    change_time: float = 0.0
    change_amplitude: float | None = None
    change_frequency: float | None = None
    channel_gains: tuple = (1.0,)
    channel_phases: tuple = field(default=(0.0,))

    @property
    def channels(self) -> int:
        return len(self.channel_gains)

    @property
    def changes(self) -> bool:
        return ((self.change_amplitude is not None and self.change_amplitude != self.amplitude)
                or (self.change_frequency is not None
                    and self.change_frequency != self.frequency))

    def _channel(self, t: np.ndarray, shift: float) -> np.ndarray:
        w = self.amplitude * np.sin(self.frequency * t + (self.phase + shift if shift
                                                          else self.phase))
        if self.changes:
            # phase-continuous: after change_time the argument grows at change_frequency
            after = t >= self.change_time
            a2 = self.amplitude if self.change_amplitude is None else self.change_amplitude
            f2 = self.frequency if self.change_frequency is None else self.change_frequency
            arg = (self.frequency * self.change_time + f2 * (t - self.change_time)
                   + self.phase + shift)
            w = np.where(after, a2 * np.sin(arg), w)
        for a, f, ph in self.extra:
            w = w + a * np.sin(f * t + ph + shift)
        return w

    def __call__(self, t) -> np.ndarray:
        """``w`` at time(s) ``t`` [s]: shape of ``t`` for one channel, else ``t.shape + (l_w,)``."""
        t = np.asarray(t, dtype=float)
        if self.channels == 1 and self.channel_gains[0] == 1.0 and self.channel_phases[0] == 0.0:
            return self._channel(t, 0.0)
        return np.stack([g * self._channel(t, ph)
                         for g, ph in zip(self.channel_gains, self.channel_phases)], axis=-1)

    def fine_samples(self, first_index: int, count: int, h: float) -> np.ndarray:
        """``w(i h)`` for ``i = first_index .. first_index + count - 1``.

        Times are formed as integer index times ``h`` (not by accumulating ``h``), so the ROS
        disturbance node and the in-process engine produce bit-identical samples.
        """
        return self(np.arange(first_index, first_index + count, dtype=float) * h)


def disturbance_from_params(params: dict, channels: int = 1) -> HarmonicDisturbance:
    """The disturbance of a validated scenario on ``channels`` channels (l_w)."""
    extra_phases = params["extra_phases"] or [0.0] * len(params["extra_amplitudes"])
    return HarmonicDisturbance(
        params["amplitude"], params["frequency"], params["phase"],
        extra=tuple(zip(params["extra_amplitudes"], params["extra_frequencies"], extra_phases)),
        change_time=params["change_time"], change_amplitude=params["change_amplitude"],
        change_frequency=params["change_frequency"],
        channel_gains=tuple(params["channel_gains"] or [1.0] * channels),
        channel_phases=tuple(params["channel_phases"] or [0.0] * channels))
