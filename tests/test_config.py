"""Every settings class validates its fields where it is written, in one line naming them."""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import math
import pkgutil

import crowdmap
import pytest
from crowdmap.errors import InputError
from crowdmap.experiments.localization import LocalizationConfig
from crowdmap.experiments.mapping import MappingConfig
from crowdmap.experiments.navigation import LostRobot, NavigationConfig
from crowdmap.experiments.replay import ReplayConfig
from crowdmap.experiments.sweep import ReproduceConfig
from crowdmap.localization.localizer import FilterConfig, Fusion
from crowdmap.planning.costmap import CostParams
from crowdmap.sim.episode import EpisodeConfig, SensorConfig
from crowdmap.sim.navground_adapter import EngineConfig, RobotControl
from crowdmap.sim.sensors import OdometryNoise

# (class, field, a bad value, what the message says)
BAD = [
    (MappingConfig, "mapping_duration", -600.0, "greater than 0"),
    (MappingConfig, "testing_windows", -1, "greater than or equal to 0"),
    (MappingConfig, "route", ((0.0, math.nan),), "finite"),
    (LocalizationConfig, "duration", 0.0, "greater than 0"),
    (LocalizationConfig, "flow_score", "best", "'mixture', 'calibrated' or 'paper'"),
    (LocalizationConfig, "flow_floor", 2.0, "less than or equal to 1"),
    (ReplayConfig, "min_duration", -20.0, "greater than 0"),
    (ReplayConfig, "perception_range", math.inf, "finite"),
    (NavigationConfig, "timeout_per_metre", -4.0, "greater than 0"),
    (NavigationConfig, "inflation_margin", -0.1, "greater than or equal to 0"),
    (NavigationConfig, "flow_only", "yes", "valid boolean"),
    (LostRobot, "slow_speed", 1.5, "less than or equal to 1"),
    (LostRobot, "update_period", math.nan, "finite"),
    (ReproduceConfig, "localization_seeds", -3, "greater than or equal to 0"),
    (ReproduceConfig, "navigation_runs", 2.5, "valid integer"),
    (FilterConfig, "n_particles", 0, "greater than or equal to 1"),
    (FilterConfig, "init_std", (0.1, 0.1), "2: field required"),
    (FilterConfig, "resample_threshold", 1.5, "less than or equal to 1"),
    (Fusion, "min_ess", -0.5, "greater than or equal to 0"),
    (CostParams, "c_min", 0.0, "greater than 0"),
    (CostParams, "live_prior", math.inf, "finite"),
    (SensorConfig, "detection_probability", 1.2, "less than or equal to 1"),
    (SensorConfig, "position_noise", -0.05, "greater than or equal to 0"),
    (EngineConfig, "dt", 0.0, "greater than 0"),
    (EngineConfig, "lidar_beams", 0, "greater than or equal to 1"),
    (RobotControl, "max_acceleration", -1.0, "greater than 0"),
    (RobotControl, "effective_center", 1, "valid boolean"),
    (OdometryNoise, "k_left", "much", "valid number"),
    (OdometryNoise, "scale_std", 0.5, "less than or equal to 0.1"),
    (FilterConfig, "n_particles", True, "expected a number, not a true/false flag"),
    (NavigationConfig, "lookahead", False, "expected a number, not a true/false flag"),
]


try:  # the gym extra: its settings class is covered only where it is installed
    from crowdmap.gym import RewardWeights

    BAD.append((RewardWeights, "goal", math.inf, "finite"))
except ImportError:
    pass
#: Modules of optional extras that are not installed here (left out of the discovery).
OPTIONAL = {"crowdmap.gym"} if "RewardWeights" not in globals() else set()


@pytest.mark.parametrize(("cls", "name", "value", "says"), BAD)
def test_a_bad_field_is_refused_naming_class_and_field(cls, name, value, says) -> None:
    with pytest.raises(InputError, match=rf"^{cls.__name__}\.{name}[.:].*{says}") as caught:
        cls(**{name: value})
    assert "\n" not in str(caught.value)  # one line
    # and through dataclasses.replace, the way the experiments derive settings
    with pytest.raises(InputError, match=rf"^{cls.__name__}\.{name}"):
        dataclasses.replace(cls(), **{name: value})


def _settings_classes() -> set[type]:
    """Every class of the package declared with `crowdmap._config.settings`."""
    found = set()
    for info in pkgutil.walk_packages(crowdmap.__path__, "crowdmap."):
        if info.name in OPTIONAL:
            continue
        module = importlib.import_module(info.name)
        for _, cls in inspect.getmembers(module, inspect.isclass):
            ours = cls.__module__ == module.__name__
            if ours and dataclasses.is_dataclass(cls) and hasattr(cls, "__pydantic_validator__"):
                found.add(cls)
    return found


def test_every_settings_class_is_covered_and_keeps_its_defaults() -> None:
    classes = {cls for cls, *_ in BAD} | {EpisodeConfig}  # EpisodeConfig holds only configs
    assert _settings_classes() == classes  # a new settings class needs a row in BAD
    for cls in classes:
        default = cls()
        assert dataclasses.replace(default) == default  # the defaults are valid
        with pytest.raises(InputError, match=rf"{cls.__name__}\.no_such_field: unexpected"):
            cls(no_such_field=1)
        with pytest.raises(dataclasses.FrozenInstanceError):
            default.x = 1  # type: ignore[attr-defined]
    # infinite limits stay allowed where they turn something off
    assert math.isinf(NavigationConfig(stuck_time=math.inf).stuck_time)
    assert math.isinf(RobotControl(max_angular_speed=math.inf).max_angular_speed)
    assert math.isinf(CostParams(unobserved_penalty=math.inf).unobserved_penalty)


def test_cross_field_checks_keep_their_own_messages() -> None:
    with pytest.raises(InputError, match=r"^lost\.max_wait: a stop to relocalize"):
        NavigationConfig(stuck_time=5.0)
    with pytest.raises(InputError, match=r"^lost\.slow_std, lost\.stop_std"):
        LostRobot(slow_std=2.0, stop_std=1.0)
    with pytest.raises(InputError, match=r"^scene: expected one of"):
        ReproduceConfig(scenes=("atlantis",))
    # the sweep's localization runs on the mapping experiment's map
    with pytest.raises(InputError, match=r"^localization\.mapping_duration: expected mapping"):
        ReproduceConfig(mapping=MappingConfig(mapping_duration=60.0))
    with pytest.raises(InputError, match=r"^localization\.episode: expected mapping"):
        fast = EpisodeConfig(engine=EngineConfig(dt=0.2))
        ReproduceConfig(localization=LocalizationConfig(episode=fast))
    with pytest.raises(InputError, match=r"^mapping\.route: expected None"):
        ReproduceConfig(mapping=MappingConfig(route=((0.0, 0.0), (1.0, 1.0))))
