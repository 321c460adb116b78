"""Plants: the ideal kinematic plant (PyBullet comes in ``wbqp.plants.bullet``)."""

from .kinematic import KinematicPlant, Measurement

__all__ = ["KinematicPlant", "Measurement"]
