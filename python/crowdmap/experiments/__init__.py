"""The paper's experiments, built on the simulator and the core modules."""
