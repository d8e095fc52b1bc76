"""Synthetic crowds generated in code, for demos and tests.

`two_lane_corridor` is the smallest crowd with a known flow map: a corridor along +x whose
southern lane walks east and whose northern lane walks west, with a shared middle strip
where both directions mix.
"""

from __future__ import annotations

import numpy as np

from crowdmap._validation import positive
from crowdmap.errors import InputError
from crowdmap.tracks import Tracks


def two_lane_corridor(
    n_pedestrians: int = 300,
    length: float = 20.0,
    lane_width: float = 2.0,
    overlap: float = 1.0,
    speed: float = 1.2,
    speed_std: float = 0.1,
    position_noise: float = 0.02,
    sample_dt: float = 0.4,
    duration: float = 300.0,
    seed: int = 0,
) -> Tracks:
    """Pedestrians walking the length of a two-lane corridor in opposite directions.

    The corridor spans x in [0, `length`] and y in [0, 2 * `lane_width` - `overlap`].
    Eastbound walkers keep a lateral position in y in [0, `lane_width`), westbound ones in
    y in [`lane_width` - `overlap`, 2 * `lane_width` - `overlap`); in the strip where the
    two ranges overlap both directions occur. Each walker enters at a uniformly random time
    in [0, `duration`), walks straight along the lane end to end at a constant speed, and
    is sampled every `sample_dt` seconds (like the 0.4 s ETH/UCY annotations) with
    Gaussian position noise.

    Parameters
    ----------
    n_pedestrians
        Walkers, half per direction (odd: one more eastbound).
    length, lane_width, overlap
        Metres; 0 <= `overlap` < `lane_width`.
    speed, speed_std
        Mean and standard deviation of walking speed, m/s.
    position_noise
        Standard deviation of the tracker's position noise per sample and axis, metres.
    sample_dt
        Time between samples, seconds.
    duration
        Window of entry times, seconds.
    seed
        Seed of every random draw.

    Returns
    -------
    Tracks
        Ids 0..n_pedestrians-1; source ``"synthetic two-lane corridor (seed=...)"``.
    """
    if int(n_pedestrians) < 1:
        raise InputError(f"n_pedestrians: expected >= 1, got {n_pedestrians!r}")
    length = positive(length, "length")
    lane_width = positive(lane_width, "lane_width")
    if not 0 <= overlap < lane_width:
        raise InputError(f"overlap: expected 0 <= overlap < lane_width, got {overlap!r}")
    positive(speed, "speed")
    positive(sample_dt, "sample_dt")
    positive(duration, "duration")
    rng = np.random.default_rng(seed)
    n = int(n_pedestrians)
    east = np.arange(n) < (n + 1) // 2
    y0 = np.where(
        east,
        rng.uniform(0.0, lane_width, n),
        rng.uniform(lane_width - overlap, 2 * lane_width - overlap, n),
    )
    v = np.clip(rng.normal(speed, speed_std, n), 0.3 * speed, None)
    if not (np.isfinite(position_noise) and position_noise >= 0):
        raise InputError(f"position_noise: expected >= 0 m, got {position_noise!r}")
    t_enter = rng.uniform(0.0, duration, n)
    ids, ts, xys = [], [], []
    for i in range(n):
        t = np.arange(0.0, length / v[i], sample_dt)
        x = v[i] * t if east[i] else length - v[i] * t
        noise = rng.normal(0.0, position_noise, (t.size, 2))
        x, y = x + noise[:, 0], y0[i] + noise[:, 1]
        ids.append(np.full(t.size, i))
        ts.append(t_enter[i] + t)
        xys.append(np.column_stack((x, y)))
    return Tracks(
        np.concatenate(ids),
        np.concatenate(ts),
        np.concatenate(xys),
        source=f"synthetic two-lane corridor (seed={seed})",
    )
