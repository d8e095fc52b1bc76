"""The paper's experiments, built on the simulator and the core modules."""

#: The mapping run's default length, s: twice a localization run's 300 s, so that the
#: map covers the part of the patrol a localization run drives through even when the
#: crowd slowed the mapping robot down (see the README's mapping experiment).
MAPPING_DURATION = 600.0
#: The planners whose loops through the tasks the navigation map's mapping run drives by
#: default: the A* (social) loop, then the shortest (see `navigation.navigation_route`).
MAPPING_PLANNERS = ("astar-social", "astar-shortest")
#: Whether the robot navigates on its navigation map with every cell without modes given
#: its busiest neighbour's modes, by default (chosen on tuning maps; see the README,
#: "What still limits the fountain: the robot's own map").
BORROW_NEIGHBOURS = True
