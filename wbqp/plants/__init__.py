"""Plants: the ideal kinematic plant and the PyBullet plant (PyBullet loads on first use)."""

from .bullet import PLANTS, BulletPlant, make_plant
from .kinematic import KinematicPlant, Measurement

__all__ = ["PLANTS", "BulletPlant", "KinematicPlant", "Measurement", "make_plant"]
