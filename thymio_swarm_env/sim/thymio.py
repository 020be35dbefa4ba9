"""The pyenki-compatible face: `World` with `add_object`, `Thymio2` robots (a face on one row of
the world's arrays), `RectangularObject` and `CircularObject`, and the `controlStep` loop.

It sits above `sim/world.py`, whose `World` it extends; that module imports nothing from here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import world as core
from .arena import DEFAULT_OBSTACLE_HEIGHT_CM, Circle, Obstacle, Rectangle
from .communication import ProxCommEvent
from .robot import MAX_PAYLOAD, N_SENSORS
from .validation import check_finite

__all__ = ["CircularObject", "RectangularObject", "Thymio2", "World"]


class Thymio2:
    """A Thymio II robot with the attributes of pyenki's `Thymio2` (positions in cm).

    Before `World.add_object(robot)` the attributes are stored on the robot; afterwards they are
    views of the world's arrays. Subclasses may override `controlStep(dt)`, which the world calls
    at the start of every step, as pyenki does.

    Attributes:
        position: (x, y) of the middle of the wheel axis, cm.
        angle: heading, rad, counter-clockwise from the x-axis.
        motor_left_target, motor_right_target: wheel speed targets, cm/s (clamped to ±16.6).
        motor_left_speed, motor_right_speed: the wheel speeds of the last step, with noise (read-only).
        prox_values: the 7 proximity readings, 0 or 1000 ... 4505 (read-only).
        prox_comm_enable: whether the robot broadcasts `prox_comm_tx` (0 ... 2047).
        prox_comm_events: the messages received in the last step (read-only).
    """

    def __init__(self, position: tuple[float, float] = (0.0, 0.0), angle: float = 0.0) -> None:
        self._world: World | None = None
        self._index = -1
        self._detached: dict[str, Any] = {
            "motor_left_target": 0.0,
            "motor_right_target": 0.0,
            "prox_comm_enable": False,
            "prox_comm_tx": 0,
            "led_top": (0.0, 0.0, 0.0),
        }
        # Through the setters, which check them.
        self.position = position
        self.angle = angle

    @classmethod
    def _attached(cls, world: World, index: int) -> Thymio2:
        robot = cls.__new__(cls)
        robot._world, robot._index, robot._detached = world, index, {}
        return robot

    def _attach(self, world: World, index: int) -> None:
        init = self._detached
        self._world, self._index, self._detached = world, index, {}
        self.motor_left_target = init["motor_left_target"]
        self.motor_right_target = init["motor_right_target"]
        self.prox_comm_enable = init["prox_comm_enable"]
        self.prox_comm_tx = init["prox_comm_tx"]
        self.set_led_top(*init["led_top"])

    def controlStep(self, dt: float) -> None:
        """Called by the world at the start of each step; override it to write a controller."""

    @property
    def index(self) -> int:
        """Row of this robot in its world's arrays (-1 before it is added)."""
        return self._index

    # ---------------------------------------------------------------- pose
    @property
    def position(self) -> tuple[float, float]:
        if self._world is None:
            return self._detached["position"]
        x, y = self._world.positions[self._index]
        return (float(x), float(y))

    @position.setter
    def position(self, value: tuple[float, float]) -> None:
        value = np.asarray(value, dtype=float)
        if value.shape != (2,):
            raise ValueError(f"position must be (x, y), got shape {value.shape}")
        check_finite("position", value[None])
        if self._world is None:
            self._detached["position"] = (float(value[0]), float(value[1]))
        else:
            self._world.set_poses(self._index, value)

    @property
    def angle(self) -> float:
        if self._world is None:
            return self._detached["angle"]
        return float(self._world.angles[self._index])

    @angle.setter
    def angle(self, value: float) -> None:
        value = float(value)
        check_finite("angle", np.array([value]))
        if self._world is None:
            self._detached["angle"] = value
        else:
            self._world.set_poses(self._index, self._world.positions[self._index], value)

    # ---------------------------------------------------------------- motors
    def _set_motor(self, side: int, key: str, value: float) -> None:
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{key} must be a finite speed in cm/s, got {value!r}") from None
        if not np.isfinite(value):
            raise ValueError(f"{key} must be a finite speed in cm/s, got {value}")
        if self._world is None:
            self._detached[key] = value
        else:
            self._world.motor_targets[self._index, side] = value

    @property
    def motor_left_target(self) -> float:
        if self._world is None:
            return self._detached["motor_left_target"]
        return float(self._world.motor_targets[self._index, 0])

    @motor_left_target.setter
    def motor_left_target(self, value: float) -> None:
        self._set_motor(0, "motor_left_target", value)

    @property
    def motor_right_target(self) -> float:
        if self._world is None:
            return self._detached["motor_right_target"]
        return float(self._world.motor_targets[self._index, 1])

    @motor_right_target.setter
    def motor_right_target(self, value: float) -> None:
        self._set_motor(1, "motor_right_target", value)

    @property
    def motor_left_speed(self) -> float:
        return float(self._world.wheel_speeds[self._index, 0]) if self._world is not None else 0.0

    @property
    def motor_right_speed(self) -> float:
        return float(self._world.wheel_speeds[self._index, 1]) if self._world is not None else 0.0

    # ---------------------------------------------------------------- sensors
    @property
    def prox_values(self) -> list[float]:
        if self._world is None:
            return [0.0] * N_SENSORS
        return self._world.prox_values[self._index].tolist()

    @property
    def prox_comm_events(self) -> list[ProxCommEvent]:
        if self._world is None:
            return []
        return self._world.events_of(self._index)

    # ---------------------------------------------------------------- communication
    @property
    def prox_comm_enable(self) -> bool:
        if self._world is None:
            return self._detached["prox_comm_enable"]
        return bool(self._world.comm_enabled[self._index])

    @prox_comm_enable.setter
    def prox_comm_enable(self, value: bool) -> None:
        if self._world is None:
            self._detached["prox_comm_enable"] = bool(value)
        else:
            self._world.comm_enabled[self._index] = bool(value)

    @property
    def prox_comm_tx(self) -> int:
        if self._world is None:
            return self._detached["prox_comm_tx"]
        return int(self._world.comm_tx[self._index])

    @prox_comm_tx.setter
    def prox_comm_tx(self, value: int) -> None:
        integral = isinstance(value, (int, np.integer)) or (
            isinstance(value, (float, np.floating)) and float(value).is_integer()
        )
        if isinstance(value, (bool, np.bool_)) or not integral or not 0 <= value <= MAX_PAYLOAD:
            raise ValueError(f"prox_comm_tx must be an integer in 0 ... {MAX_PAYLOAD}, got {value!r}")
        if self._world is None:
            self._detached["prox_comm_tx"] = int(value)
        else:
            self._world.comm_tx[self._index] = int(value)

    # ---------------------------------------------------------------- LEDs
    def set_led_top(self, red: float = 0.0, green: float = 0.0, blue: float = 0.0) -> None:
        """Set the top RGB LED, each channel in [0, 1]."""
        rgb = np.array([red, green, blue], dtype=float)
        if not np.all(np.isfinite(rgb)) or np.any((rgb < 0) | (rgb > 1)):
            raise ValueError(f"set_led_top: each channel must be in [0, 1], got {rgb.tolist()}")
        if self._world is None:
            self._detached["led_top"] = tuple(rgb.tolist())
        else:
            self._world.led_top[self._index] = rgb

    @property
    def led_top(self) -> tuple[float, float, float]:
        if self._world is None:
            return self._detached["led_top"]
        r, g, b = self._world.led_top[self._index]
        return (float(r), float(g), float(b))


class _PhysicalObject:
    """What pyenki's objects share: a pose, a height, a mass (< 0: static) and a colour, which
    no sensor reads. Only static objects are simulated; the pose is fixed once added."""

    def __init__(self, height: float, mass: float, color: object) -> None:
        self._world: World | None = None
        self.height = float(height)
        try:
            self.mass = float(mass)
        except (TypeError, ValueError):
            raise ValueError(f"mass must be a number (< 0 for a static object), got {mass!r}") from None
        if not self.mass < 0:
            raise ValueError(
                f"mass must be < 0 (a static object, as pyenki's mass -1): movable objects are not simulated yet, "
                f"got {mass!r}"
            )
        self.color = color
        self._position = (0.0, 0.0)
        self._angle = 0.0

    @property
    def position(self) -> tuple[float, float]:
        return self._position

    @position.setter
    def position(self, value: tuple[float, float]) -> None:
        self._check_loose("position")
        v = np.asarray(value, dtype=float)
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            raise ValueError(f"position must be finite (x, y), got {value!r}")
        self._position = (float(v[0]), float(v[1]))

    @property
    def angle(self) -> float:
        return self._angle

    @angle.setter
    def angle(self, value: float) -> None:
        self._check_loose("angle")
        value = float(value)
        if not np.isfinite(value):
            raise ValueError(f"angle must be finite, got {value}")
        self._angle = value

    def _check_loose(self, name: str) -> None:
        if self._world is not None:
            raise ValueError(f"{name}: a static object does not move once it is in a world")

    def obstacle(self) -> Obstacle:
        """The obstacle of the world's arena that this object is."""
        raise NotImplementedError


class RectangularObject(_PhysicalObject):
    """pyenki's `RectangularObject(l1, l2, height, mass, color)`: a box centred on `position`, l1
    along its own x-axis, turned by `angle`. Static (mass < 0) only."""

    def __init__(
        self, l1: float, l2: float, height: float = DEFAULT_OBSTACLE_HEIGHT_CM, mass: float = -1.0, color: object = None
    ) -> None:
        super().__init__(height, mass, color)
        self.l1, self.l2 = l1, l2
        self.obstacle()  # checks the sizes now

    def obstacle(self) -> Rectangle:
        return Rectangle(*self._position, self.l1, self.l2, self._angle, self.height)


class CircularObject(_PhysicalObject):
    """pyenki's `CircularObject(radius, height, mass, color)`: a disc centred on `position`.
    Static (mass < 0) only."""

    def __init__(
        self, radius: float, height: float = DEFAULT_OBSTACLE_HEIGHT_CM, mass: float = -1.0, color: object = None
    ) -> None:
        super().__init__(height, mass, color)
        self.radius = radius
        self.obstacle()

    def obstacle(self) -> Circle:
        return Circle(*self._position, self.radius, self.height)


class World(core.World):
    """A `sim.world.World` with pyenki's face: `World()`, `World(radius)`, `World(width, height)`,
    `add_object` for `Thymio2` robots and static objects, `robots`, and the `controlStep` of
    every robot whose class overrides it, called at the start of each step as pyenki does."""

    def __init__(self, *size: float, **options: Any) -> None:
        self._robots: list[Thymio2 | None] = []
        self._controlled: list[Thymio2] = []
        self._objects: list[_PhysicalObject] = []
        super().__init__(*size, **options)

    @property
    def robots(self) -> list[Thymio2]:
        """The robots as pyenki-style `Thymio2` objects (created on demand for array-added robots)."""
        for i, robot in enumerate(self._robots):
            if robot is None:
                self._robots[i] = Thymio2._attached(self, i)
        return list(self._robots)  # type: ignore[arg-type]

    @property
    def objects(self) -> list[RectangularObject | CircularObject]:
        """The objects added with `add_object`, in order."""
        return list(self._objects)  # type: ignore[arg-type]

    def add_robots(self, *args: Any, **kwargs: Any) -> np.ndarray:
        indices = super().add_robots(*args, **kwargs)
        self._robots += [None] * len(indices)
        return indices

    def add_object(self, thing: Thymio2 | RectangularObject | CircularObject) -> None:
        """Add a `Thymio2` or a static `RectangularObject` or `CircularObject` (pyenki's name for
        it). A robot's attributes then live in this world."""
        if isinstance(thing, _PhysicalObject):
            if thing._world is not None:
                raise ValueError("object is already in a world")
            self.add_obstacle(thing.obstacle())
            thing._world = self
            self._objects.append(thing)
            return
        if not isinstance(thing, Thymio2):
            raise TypeError(
                f"add_object takes a Thymio2, RectangularObject or CircularObject, got {type(thing).__name__}"
            )
        if thing._world is not None:
            raise ValueError("robot is already in a world")
        init = thing._detached
        (index,) = self.add_robots([init["position"]], [init["angle"]])
        thing._attach(self, int(index))
        self._robots[index] = thing
        if type(thing).controlStep is not Thymio2.controlStep:
            self._controlled.append(thing)

    def step(self, dt: float) -> None:
        """Call the robots' `controlStep(dt)`, then advance the world by dt seconds."""
        dt = core.check_dt(dt)
        for robot in self._controlled:
            robot.controlStep(dt)
        self._advance(dt)

    def events_of(self, index: int) -> list[ProxCommEvent]:
        """The messages robot `index` received in the last step, as pyenki-style events."""
        rows = np.flatnonzero(self.comm_receiver == index)
        events = []
        for row in rows:
            intensities = self.comm_intensities[row]
            payload = int(self.comm_payload[row])
            events.append(
                ProxCommEvent(
                    rx=payload,
                    payloads=tuple(payload if i > 0 else 0 for i in intensities),
                    intensities=tuple(int(i) for i in intensities),
                )
            )
        return events
