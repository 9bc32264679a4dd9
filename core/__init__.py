"""VLA Lens core library: models and hook points, analysis, steering, SAEs, simulation, experiments."""

__version__ = "0.1.0"
