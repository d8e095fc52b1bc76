"""The array layers of a `FlowMap`, in the order of its constructor (shared by the tests)."""

MAP_LAYERS = (
    "mode_angle",
    "mode_speed",
    "mode_weight",
    "mode_count",
    "cell_count",
    "mode_kappa",
    "mode_speed_std",
    "coverage",
)
