"""Statistics of a real-time loop's ticks: jitter, late and slow ticks, deadline misses, and
whether the (virtual) machine took the CPU away meanwhile (VM steal). What the plant's
real-time statistics report (docs/graph.md, "Real time")."""
from __future__ import annotations

import numpy as np

from pcac_ros.graph.runtime.realtime import steal_ms
from pcac_ros.graph.runtime.series import Series
from pcac_ros.graph.runtime.stats import percentiles_ms

#: at most this many ticks are itemized per kind (the counts are always complete)
MAX_LATE_TICKS, MAX_SLOW_TICKS, MAX_MISS_TICKS = 100, 20, 100


class TickStatistics:
    """Tick k's actual and nominal time, its work and where a slow one spent it.

    Parameters
    ----------
    period : float
        The tick period T_s [s].
    ticks : int
        The ticks expected (room is made for them at once).
    """

    def __init__(self, period: float, ticks: int = 1024):
        self.period = period
        self.times = Series(np.float64, ticks)    # actual tick times (monotonic)
        self.nominal = Series(np.float64, ticks)
        self.work = Series(np.float64, ticks)     # time spent in each tick
        self.late_ticks = 0                      # processed more than one period late
        self.miss_ticks: list[int] = []          # ticks with a deadline miss
        self.steal_at_late: dict[int, float] = {}    # VM steal (ms) before late ticks
        self.slow_ticks: dict[int, dict] = {}        # phases of slow ticks (ms)
        self._steal_start = self._steal_last = None

    def start(self, t0: float) -> None:
        """Tick 0 at ``t0``."""
        self._steal_start = self._steal_last = steal_ms()
        self.times.append(t0)
        self.nominal.append(t0)

    def tick(self, k: int, now: float, nominal: float) -> None:
        """Tick ``k`` happens at ``now`` (due at ``nominal``)."""
        self.times.append(now)
        self.nominal.append(nominal)
        late = now - nominal
        if late > self.period:
            self.late_ticks += 1
        if late > 0.5 * self.period and len(self.steal_at_late) < MAX_LATE_TICKS:
            # was this machine's (virtual) CPU taken away meanwhile? (cheap enough here)
            steal = steal_ms()
            if steal is not None and self._steal_last is not None:
                self.steal_at_late[k] = round(steal - self._steal_last, 1)
            self._steal_last = steal

    def done(self, k: int, work: float, phases: dict[str, float]) -> None:
        """Tick ``k`` took ``work`` seconds; a slow one (> 0.2 T_s) is itemized by phase."""
        self.work.append(work)
        if work > 0.2 * self.period and len(self.slow_ticks) < MAX_SLOW_TICKS:
            self.slow_ticks[k] = {name: round(dt * 1e3, 3) for name, dt in phases.items()}

    def missed(self, k: int) -> None:
        """Tick ``k`` had a deadline miss."""
        if len(self.miss_ticks) < MAX_MISS_TICKS:
            self.miss_ticks.append(k)

    def stats(self) -> dict:
        """The real-time part of the plant's statistics."""
        out = {"deadline_miss_ticks": self.miss_ticks}
        jitter = np.abs(np.asarray(self.times) - np.asarray(self.nominal))
        out["jitter_ms"] = percentiles_ms(jitter)
        worst = np.argsort(jitter)[::-1][:5]
        out["worst_ticks_ms"] = {int(k): round(float(jitter[k]) * 1e3, 3) for k in worst}
        out["tick_work_ms"] = percentiles_ms(self.work)
        steal = steal_ms()
        if steal is not None and self._steal_start is not None:
            out["steal_ms"] = round(steal - self._steal_start, 1)
            out["steal_ms_before_late_ticks"] = {int(k): v for k, v in
                                                  self.steal_at_late.items()}
        out["slow_tick_phases_ms"] = {int(k): v for k, v in self.slow_ticks.items()}
        return out
