"""Time-of-day maps: one mapper per bin of a periodic time."""

from __future__ import annotations

import numpy as np
import pytest
from crowdmap import FlowMap, InputError
from crowdmap.geometry import angle_difference
from crowdmap.periodic import PeriodicMapper

HOUR = 3600.0


def walkers(n: int, theta: float, seed: int) -> np.ndarray:
    """n movements of 1.2 m in 1 s starting in the 2 x 2 m square, heading `theta`."""
    rng = np.random.default_rng(seed)
    return np.column_stack(
        (rng.uniform(0, 1.99, (n, 2)), np.full(n, 1.2), theta + rng.normal(0, 0.05, n))
    )


def test_each_hour_gets_its_own_flows_and_the_day_wraps(tmp_path):
    mapper = PeriodicMapper(extent=(0, 0, 2, 2))
    east, north = walkers(40, 0.0, 1), walkers(40, np.pi / 2, 2)
    mapper.partial_fit(
        np.vstack((east, north)),
        time=np.concatenate((np.full(40, 9.5 * HOUR), np.full(40, 10.5 * HOUR))),
        source="day 1",
    )
    morning, later = mapper.flow_map(9.1 * HOUR), mapper.flow_map(10.9 * HOUR)
    assert np.all(angle_difference(morning.mode_angle[..., 0], 0.0) < 0.1)
    assert np.all(angle_difference(later.mode_angle[..., 0], np.pi / 2) < 0.1)
    assert morning.meta["periodic"] == {
        "period": 86400.0,
        "bins": 24,
        "bin": 9,
        "start": 9 * HOUR,
        "end": 10 * HOUR,
    }
    # the next day's 9:00 is the same bin; a second day's data joins it
    mapper.partial_fit(walkers(40, 0.0, 3), time=86400.0 + 9.2 * HOUR)
    assert mapper.flow_map(86400.0 + 9.9 * HOUR).cell_count.sum() == 80
    assert later.cell_count.sum() == 40
    # the file records the bin
    path = FlowMap.load(morning.save(tmp_path / "nine.npz"))
    assert path.meta["periodic"]["bin"] == 9
    with pytest.raises(InputError, match=r"^time: bin 3 of the period \(10800 s to 14400 s"):
        mapper.flow_map(3.5 * HOUR)


def test_phase_moves_the_bins():
    mapper = PeriodicMapper(period=HOUR, bins=4, phase=600.0)
    np.testing.assert_array_equal(
        mapper.bin_of([600.0, 1499.0, 1500.0, 599.0, 4200.0]), [0, 0, 1, 3, 0]
    )


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda: PeriodicMapper(bins=0), "bins"),
        (lambda: PeriodicMapper(period=-1.0), "period"),
        (lambda: PeriodicMapper(phase=np.nan), "phase"),
        (lambda: PeriodicMapper(resolution=-1.0), "resolution"),
        (lambda: PeriodicMapper().partial_fit(walkers(2, 0.0, 0), time=np.nan), "time"),
    ],
)
def test_bad_input(make, name: str):
    with pytest.raises(InputError, match=rf"^{name}"):
        make()
