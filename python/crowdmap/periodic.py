"""Flow maps that change with the time of day: one `CrowdMapper` per time bin.

Places change by the hour: a shopping centre's flows at 10:00 are not those at 18:00, but
they are much like yesterday's at 10:00. STeF-map (Molina et al. 2018) models each cell's
flow as a periodic function of time; its simplest form, and the one kept here, is a
histogram over the period's phase: the period (a day, by default) is cut into `bins`
equal bins, every observation is fed to the mapper of its bin (time modulo the period),
and the map for a time is the map of that time's bin. A bin's mapper is an ordinary
`CrowdMapper` with the options given, so forgetting (``half_life``) and every other
option apply within a bin: with a weekly period (604,800 s, bins of an hour), a half-life
of a few weeks lets last month's Monday mornings fade.

The map file records which bin it is (``meta["periodic"]``: the period, the number of bins,
the bin, and its start and end within the period, s; the end may pass the period when
`phase` is not 0).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._validation import as_array, positive
from crowdmap.errors import InputError
from crowdmap.flowmap import FlowMap
from crowdmap.mapper import CrowdMapper


class PeriodicMapper:
    """One `CrowdMapper` per bin of a periodic time (see the module docstring).

    Parameters
    ----------
    period
        The period, s (86,400: a day).
    bins
        Number of equal bins per period, >= 1 (24: hours of the day).
    phase
        The time at which bin 0 starts, s (modulo the period): 0 puts bin 0 at midnight
        for times in seconds since a midnight.
    **options
        `CrowdMapper` options, the same for every bin's mapper (give an ``extent`` so that
        every bin's map has the same grid).
    """

    def __init__(
        self, period: float = 86400.0, bins: int = 24, phase: float = 0.0, **options: Any
    ) -> None:
        self.period = positive(period, "period")
        if isinstance(bins, bool) or not isinstance(bins, int | np.integer) or bins < 1:
            raise InputError(f"bins: expected an integer >= 1, got {bins!r}")
        self.bins = int(bins)
        if not np.isfinite(phase):
            raise InputError(f"phase: expected a finite time, s, got {phase!r}")
        self.phase = float(phase)
        CrowdMapper(**options)  # check the options once, before any data
        self.options = dict(options)
        self.mappers: dict[int, CrowdMapper] = {}

    @property
    def bin_length(self) -> float:
        """Length of one bin, s."""
        return self.period / self.bins

    def bin_of(self, time: ArrayLike) -> NDArray[np.int64]:
        """The bin of each time, shape of `time`, in 0..bins - 1.

        Parameters
        ----------
        time
            Times, s, finite.
        """
        t = np.asarray(as_array(time, "time"), dtype=np.float64)
        if not np.all(np.isfinite(t)):
            raise InputError("time: expected finite times, s")
        phase = np.mod(t - self.phase, self.period)
        return np.minimum((phase // self.bin_length).astype(np.int64), self.bins - 1)

    def mapper_at(self, time: float) -> CrowdMapper:
        """The mapper of `time`'s bin (made on first use), for instance to tell it what was
        watched (`CrowdMapper.watch`)."""
        b = int(self.bin_of(np.array([time]))[0])
        if b not in self.mappers:
            self.mappers[b] = CrowdMapper(**self.options)
        return self.mappers[b]

    def partial_fit(
        self, observations: ArrayLike, time: ArrayLike, source: str | None = None
    ) -> PeriodicMapper:
        """Feed each observation to the mapper of its time's bin.

        Parameters
        ----------
        observations
            Shape (N, 4): [x, y, l, theta], world frame, m and rad.
        time
            Each observation's time, s, shape (N,) or one time for all.
        source
            Optional name of where they came from (each bin's map records it).

        Returns
        -------
        PeriodicMapper
            self.
        """
        obs = as_array(observations, "observations", ncols=4)
        when = np.broadcast_to(as_array(time, "time"), (obs.shape[0],)).astype(np.float64)
        which = self.bin_of(when)
        for b in np.unique(which).tolist():
            take = which == b
            start = float(when[take][0])
            self.mapper_at(start).partial_fit(obs[take], source=source, time=when[take])
        return self

    def flow_map(self, time: float) -> FlowMap:
        """The map of `time`'s bin; its ``meta["periodic"]`` holds the period, the number
        of bins, the bin and where the bin starts and ends within the period, s.

        Raises
        ------
        InputError
            If that bin has received no observation.
        """
        b = int(self.bin_of(np.array([time]))[0])
        mapper = self.mappers.get(b)
        if mapper is None or mapper.n_observations_ == 0:
            raise InputError(
                f"time: bin {b} of the period ({self._span(b)}) has no observations to map"
            )
        fm = mapper.flow_map()
        start = (self.phase + b * self.bin_length) % self.period
        periodic = {
            "period": self.period,
            "bins": self.bins,
            "bin": b,
            "start": start,
            "end": start + self.bin_length,
        }
        return replace(fm, meta={**fm.meta, "periodic": periodic})

    def _span(self, b: int) -> str:
        start = (self.phase + b * self.bin_length) % self.period
        return f"{start:g} s to {start + self.bin_length:g} s of {self.period:g} s"


__all__ = ["PeriodicMapper"]
