"""The Thymio II robot model, as Enki has it (docs/robot-model.md).

All lengths are in cm, angles in rad, speeds in cm/s. The robot frame has +x forward and +y left;
the origin is the middle of the wheel axis, which is also the centre of rotation.
"""

from __future__ import annotations

import numpy as np

#: Hull polygon in the robot frame, counter-clockwise (cm). The front is 11 points on a circle of
#: radius 8 and the back is flat at x = -3.
HULL_CM = np.array(
    [
        (5.809475, -5.5),
        (6.573492, -4.559519),
        (7.186705, -3.514437),
        (7.635049, -2.388731),
        (7.908236, -1.208224),
        (8.0, 0.0),
        (7.908236, 1.208224),
        (7.635049, 2.388731),
        (7.186705, 3.514437),
        (6.573492, 4.559519),
        (5.809475, 5.5),
        (-3.0, 5.5),
        (-3.0, -5.5),
    ]
)
#: Radius of the circle around the rotation centre that holds the whole hull (cm).
HULL_BOUNDING_RADIUS_CM = float(np.hypot(HULL_CM[:, 0], HULL_CM[:, 1]).max())
#: Centre spacing at which two robots in a row with the same heading touch (cm).
ROBOT_LENGTH_CM = 11.0

WHEEL_DISTANCE_CM = 9.4
MAX_WHEEL_SPEED_CM_S = 16.6
#: Each wheel's speed is multiplied by 1 + U(-MOTOR_NOISE, +MOTOR_NOISE) every step.
MOTOR_NOISE_FRACTION = 0.027

N_SENSORS = 7
#: Position of each proximity sensor on the body (cm) and the direction of its axis (rad), in the
#: order 0 front left-left, 1 front left, 2 front centre, 3 front right, 4 front right-right,
#: 5 back left, 6 back right.
SENSOR_POS_CM = np.array(
    [(6.2, 4.85), (7.5, 2.55), (7.95, 0.0), (7.5, -2.55), (6.2, -4.85), (-2.95, 2.95), (-2.95, -2.95)]
)
SENSOR_AXIS_RAD = np.array([0.69813, 0.34906, 0.0, -0.34906, -0.69813, np.pi, np.pi])
BACK_SENSORS = (5, 6)
#: Height of the sensors above the ground (cm): an obstacle lower than this is invisible to them.
SENSOR_HEIGHT_CM = 3.4

# Proximity sensors (docs/robot-model.md#proximity-sensors).
#: Ray directions relative to each sensor's axis (rad): -30, -15, 0, +15, +30 degrees.
RAY_OFFSETS_RAD = np.deg2rad(np.array([-30.0, -15.0, 0.0, 15.0, 30.0]))
N_RAYS = len(RAY_OFFSETS_RAD)
CENTRAL_RAY = 2
RAY_LENGTH_CM = 48.0
#: A pair of neighbouring rays contributes to the incidence factor only if both hit within this.
INCIDENCE_RANGE_CM = 28.0
PROX_MAX = 4505.0
PROX_C_CM = 0.03
PROX_M = 72.9991
PROX_CUTOFF = 1000.0
SENSOR_NOISE_SD = 2.87

# Infrared communication (docs/robot-model.md#communication).
#: Each sensor emits in 4 slices between its neighbouring rays; a slice reaches this far beyond
#: the farther of the first hits of its two edge rays.
SLICE_MARGIN_CM = 0.5
COMM_RANGE_CM = 48.0
RECEIVER_HALF_ANGLE_RAD = 0.644
COMM_D_OFFSET_CM = 0.2
COMM_MAX = 4600.0
COMM_GAIN = 916.96
COMM_CUTOFF = 1400.0
#: Payloads have 11 bits on the real robot.
MAX_PAYLOAD = 2047
#: Exponents of Enki's intended angular weights cos(a_emitter)^18 * cos(a_receiver)^9.
COMM_EMITTER_EXPONENT = 18
COMM_RECEIVER_EXPONENT = 9


def hull_edges() -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals (13, 2) and offsets (13,) of the hull's edges: inside is n.p <= c."""
    a = HULL_CM
    b = np.roll(HULL_CM, -1, axis=0)
    edge = b - a
    normals = np.stack([edge[:, 1], -edge[:, 0]], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return normals, np.einsum("ij,ij->i", normals, a)
