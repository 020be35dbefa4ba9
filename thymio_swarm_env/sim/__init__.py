"""A Thymio II simulator on pymunk that reproduces Enki's robot model.

from thymio_swarm_env.sim import World, Thymio2
world = World(seed=0, sensor_noise=False, motor_noise=False)
robot = Thymio2(position=(0, 0), angle=0)
world.add_object(robot)
robot.motor_left_target = robot.motor_right_target = 10.0
world.step(0.1)
"""

from .arena import Arena, Circle, ConvexPolygon, Rectangle
from .communication import ProxCommEvent
from .thymio import CircularObject, RectangularObject, Thymio2, World

__all__ = [
    "Arena",
    "Circle",
    "CircularObject",
    "ConvexPolygon",
    "ProxCommEvent",
    "Rectangle",
    "RectangularObject",
    "Thymio2",
    "World",
]
