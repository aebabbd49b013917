"""The simulated world: static geometry, ray casting, differential-drive robots, a crowd, lidars and encoders.

`World` is one world with message-level sensors; `BatchWorld` steps B independent worlds at once.
"""

from sim_hil.world.batch import KINDS, BatchStepInfo, BatchWorld
from sim_hil.world.crowd import SocialForceParams
from sim_hil.world.geometry import Circle, Polygon, Polyline, Rectangle, Segment, StaticMap
from sim_hil.world.specs import EncoderSpec, LidarSpec, RobotSpec
from sim_hil.world.world import StepInfo, World

__all__ = [
    "KINDS",
    "BatchStepInfo",
    "BatchWorld",
    "Circle",
    "EncoderSpec",
    "LidarSpec",
    "Polygon",
    "Polyline",
    "Rectangle",
    "RobotSpec",
    "Segment",
    "SocialForceParams",
    "StaticMap",
    "StepInfo",
    "World",
]
