"""Studies of a trained network beyond its grid cell (docs/evaluation.md): how it scales with N, and its
response to chosen sensing and to the position of a robot between two others."""

from __future__ import annotations

import numpy as np
import torch

from thymio_swarm_env.tasks.rows import ROW_STRIDE_Y_CM, RowSpec

from ..evaluation import closed_loop, make_controller, run_distance, wrong_colours
from ..features import SENSOR_SCALE, sensing
from ..models import DistributedNet, input_size
from .grid import VARIABLE_GAP, Experiment, Preset


def scaling(exp: Experiment, model: torch.nn.Module, preset: Preset, seed: int) -> dict:
    """Closed-loop figures of the model and the manual controller for N = 5 ... 50 (gap 5 - 24)
    after the preset's first number of `scaling_steps` (40, the grid's episode), and, with more
    than one, after each of them under "at_steps" (one run of the longest, read at each)."""
    steps = preset.scaling_steps
    out: dict = {"n": list(preset.scaling_ns)}
    at: dict[int, dict[str, list[float]]] = {s: {} for s in steps}
    for name in (exp.model, "manual"):
        ctrl = make_controller(
            name, exp.task, model=model if name == exp.model else None, sensing="all_sensors"
        )
        figures: dict[int, list[float]] = {s: [] for s in steps}
        for n in preset.scaling_ns:
            rows = RowSpec(n, VARIABLE_GAP)
            td = closed_loop(ctrl, exp.task, rows, preset.scaling_runs, seed, max_steps=steps[-1])
            if exp.task == "distribute":
                distance = run_distance(td)  # (runs, steps + 1): the state after step s is column s
                for s in steps:
                    figures[s].append(float(np.median(distance[:, s])))
            else:
                wrong = wrong_colours(td)  # (runs, steps): the colour shown at step s is column s - 1
                for s in steps:
                    figures[s].append(float((wrong[:, s - 1] / (n - 2)).mean()))
        out[name] = figures[steps[0]]
        for s in steps:
            at[s][name] = figures[s]
    out["metric"] = (
        "final median distance (cm)" if exp.task == "distribute" else "final fraction of wrong colours"
    )
    if len(steps) > 1:
        out["at_steps"] = {str(s): at[s] for s in steps}
    return out


# ---------------------------------------------------------------------- responses (docs/evaluation.md)
RESPONSE_X = np.linspace(0.0, 4500.0, 46)


def _speed_from_inputs(model: torch.nn.Module, x: torch.Tensor) -> np.ndarray:
    with torch.no_grad():
        if isinstance(model, DistributedNet):
            return model(x).numpy()
        out, _ = model.cell(x, torch.zeros(*x.shape[:-1], 2))
        return out.numpy()


def response_to_sensing(model: torch.nn.Module) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The speed for the inputs [0,0,x,0,0,0,0] (front) and [0,0,0,0,0,x,x] (back), x = 0 ... 4500.

    With all_sensors the pattern is applied to the proximity readings (communication inputs 0); a
    communicating network reads the messages 0.
    """
    size = input_size(model.input_name)
    front, back = torch.zeros(len(RESPONSE_X), size), torch.zeros(len(RESPONSE_X), size)
    x = torch.as_tensor(RESPONSE_X, dtype=torch.float32) / SENSOR_SCALE
    front[:, 2] = x
    back[:, 5] = back[:, 6] = x
    return RESPONSE_X, {
        "front [0,0,x,0,0,0,0]": _speed_from_inputs(model, front),
        "back [0,0,0,0,0,x,x]": _speed_from_inputs(model, back),
    }


def response_to_position(
    model: torch.nn.Module, *, seed: int = 0, samples: int = 100, points: int = 40
) -> tuple[np.ndarray, dict]:
    """The middle robot of three (ends at 0 and 69.8 cm, avg_gap 24) swept over the gap; mean and std
    of the output over `samples` pose perturbations U(-0.5, 0.5) on x, y and heading."""
    rng = np.random.default_rng(seed)
    xs = np.linspace(11.0, 69.8 - 11.0, points)
    from thymio_swarm_env.sim import World

    world = World(seed=seed)
    base = np.repeat(xs, samples)
    rows = len(base)
    y0 = np.arange(rows) * ROW_STRIDE_Y_CM
    poses = np.zeros((rows, 3, 3))
    poses[:, 0, 0], poses[:, 1, 0], poses[:, 2, 0] = 0.0, base, 69.8
    poses[:, :, 1] = y0[:, None]
    poses += rng.uniform(-0.5, 0.5, poses.shape)
    world.add_robots(
        poses[..., :2].reshape(-1, 2), poses[..., 2].reshape(-1), fixed=np.tile([True, False, True], rows)
    )
    world.comm_enabled[:] = True
    world.sense()
    middle = np.arange(rows) * 3 + 1
    td = {"prox_values": torch.as_tensor(world.prox_values[middle], dtype=torch.float32),
          "prox_comm": torch.as_tensor(world.prox_comm[middle], dtype=torch.float32)}  # fmt: skip
    speed = _speed_from_inputs(model, sensing(td, model.input_name)).reshape(points, samples)
    goal = 34.9
    expert = np.clip(10 * (goal - poses[:, 1, 0]), -16.6, 16.6).reshape(points, samples)
    return xs, {"model_mean": speed.mean(1), "model_std": speed.std(1), "omniscient_mean": expert.mean(1)}
