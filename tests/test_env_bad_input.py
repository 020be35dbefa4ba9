"""Bad arguments, actions and reset options give a ValueError that names the parameter and what is allowed."""

from __future__ import annotations

import numpy as np
import pytest

from thymio_swarm_env import ColourEnv, DistributeEnv


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_robots": 2}, "n_robots must be an integer >= 3, got 2"),
        ({"n_robots": (2, 5)}, "n_robots must be >= 3, with low <= high"),
        ({"n_robots": (6, 5)}, "n_robots"),
        ({"n_robots": 5.5}, "n_robots must be an int"),
        ({"n_robots": "5"}, "n_robots"),
        ({"avg_gap": -1}, "avg_gap must be a finite number >= 0"),
        ({"avg_gap": float("nan")}, "avg_gap must be a finite number >= 0"),
        ({"avg_gap": float("inf")}, "avg_gap"),
        ({"avg_gap": (5.5, 10)}, r"avg_gap must be a finite number >= 0 \(cm\) or a \(low, high\) pair of ints, got \(5.5, 10\)"),
        ({"avg_gap": (-2, 10)}, "avg_gap must be >= 0"),
        ({"avg_gap": "8"}, "avg_gap"),
        ({"max_cycles": 0}, "max_cycles must be an int >= 1"),
        ({"end_message": 2048}, "end_message must be an int in 0 ... 2047"),
        ({"render_mode": "ansi"}, "render_mode"),
        ({"reward": "sparse"}, "reward must be 'progress' or 'distance'"),
    ],
)
def test_bad_constructor_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        DistributeEnv(**kwargs)


def _distribute_actions(env: DistributeEnv, **override) -> dict:
    actions = {a: {"speed": np.zeros(1, np.float32), "message": 0} for a in env.agents}
    actions["thymio_2"] = {"speed": np.zeros(1, np.float32), "message": 0, **override}
    return actions


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ({"speed": np.array([16.7], np.float32)}, r"\['speed'\] \(speed\) must be a finite number in -16.6 ... 16.6 cm/s"),
        ({"speed": np.array([np.nan], np.float32)}, r"\['speed'\] \(speed\) must be a finite number"),
        ({"speed": np.zeros(2)}, r"\['speed'\] must be a number or an array of shape \(1,\)"),
        ({"speed": "fast"}, r"\['speed'\] must be"),
        ({"message": 2048}, r"\['message'\] \(message\) must be an int in 0 ... 2047"),
        ({"message": -1}, r"must be an int in 0 ... 2047"),
        ({"message": 3.5}, r"\['message'\] must be an int"),
        ({"colour": 1}, "must be a dict with keys \\['speed', 'message'\\]"),
        ({"speed": "5"}, r"\['speed'\] must be a number or an array of shape \(1,\), got '5'"),
        ({"speed": np.zeros((1, 1))}, r"\['speed'\] must be a number or an array of shape \(1,\)"),
        ({"speed": True}, r"\['speed'\] must be a number"),
        ({"message": True}, r"\['message'\] must be an int, got True"),
        ({"message": "3"}, r"\['message'\] must be an int, got '3'"),
    ],
)
def test_out_of_space_actions(override: dict, match: str) -> None:
    env = DistributeEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(_distribute_actions(env, **override))


def test_bad_colour_and_flat_actions() -> None:
    env = ColourEnv()
    env.reset(seed=0)
    actions = {a: {"colour": 2, "message": 0} for a in env.agents}
    with pytest.raises(ValueError, match=r"\['colour'\] \(colour\) must be an int in 0 ... 1"):
        env.step(actions)
    flat = DistributeEnv(flat_action=True)
    flat.reset(seed=0)
    with pytest.raises(ValueError, match=r"must have shape \(2,\)"):
        flat.step({a: np.zeros(3) for a in flat.agents})
    with pytest.raises(ValueError, match=r"\[1\] \(message\) must be an int in 0 ... 2047"):
        flat.step({a: np.array([0.0, 2048.0]) for a in flat.agents})
    with pytest.raises(ValueError, match=r"\[0\] \(speed\) must be a finite number"):
        flat.step({a: np.array([np.inf, 0.0]) for a in flat.agents})
    with pytest.raises(ValueError, match=r"must be an array of 2 numbers"):
        flat.step({a: np.array(["1", "2"]) for a in flat.agents})
    with pytest.raises(ValueError, match=r"must be an array of 2 numbers"):
        flat.step({a: np.array([True, False]) for a in flat.agents})


def test_clip_actions_clips_speeds_and_messages_to_their_bounds() -> None:
    env = DistributeEnv(clip_actions=True, motor_noise=False)
    env.reset(seed=0, options={"gaps": [8.0] * 4})
    x = env.state_dict()["positions"][2, 0]
    env.step(_distribute_actions(env, speed=np.array([17.5], np.float32), message=2047))
    assert env.state_dict()["positions"][2, 0] - x == pytest.approx(1.66, abs=1e-4)
    flat = DistributeEnv(flat_action=True, clip_actions=True)
    flat.reset(seed=0)
    flat.step({a: np.array([-20.0, 3000.0]) for a in flat.agents})
    assert flat.state_dict()["messages"][1:-1].tolist() == [2047] * 3
    with pytest.raises(ValueError, match=r"\[0\] \(speed\) must be a finite number"):
        flat.step({a: np.array([np.nan, 0.0]) for a in flat.agents})


def test_unknown_missing_and_finished_agents() -> None:
    env = DistributeEnv(n_robots=(5, 8))
    env.reset(options={"gaps": [8.0] * 4})
    actions = _distribute_actions(env)
    with pytest.raises(ValueError, match="unknown agent 'robot_1'"):
        env.step({**actions, "robot_1": actions["thymio_1"]})
    # thymio_5 exists in a row of 8 but not in this row of 5.
    with pytest.raises(ValueError, match="finished or not in this episode agent 'thymio_5'"):
        env.step({**actions, "thymio_5": actions["thymio_1"]})
    with pytest.raises(ValueError, match=r"actions are missing for agents \['thymio_3'\]"):
        env.step({a: v for a, v in actions.items() if a != "thymio_3"})
    with pytest.raises(ValueError, match="actions must be a dict"):
        env.step([actions["thymio_1"]])
    tolerant = DistributeEnv(n_robots=(5, 8), ignore_inactive_agent_actions=True)
    tolerant.reset(options={"gaps": [2.0, 14.0, 8.0, 8.0]})
    tolerant.step({**actions, "thymio_5": actions["thymio_1"]})
    with pytest.raises(ValueError, match="unknown agent"):
        tolerant.step({**actions, "thymio_9": actions["thymio_1"]})


def test_step_after_the_episode_ended() -> None:
    env = DistributeEnv(max_cycles=1)
    with pytest.raises(ValueError, match=r"^call reset\(\) before step\(\)$"):
        env.step({})
    env.reset(seed=0)
    actions = _distribute_actions(env)
    env.step(actions)
    with pytest.raises(ValueError, match=r"the episode is over .* call reset\(\)"):
        env.step(actions)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"positions": [0, 30, 20, 40, 60]}, r"options\['positions'\] must be increasing x .* robots \[1\] and \[2\]"),
        ({"positions": [0, 10, 25, 40, 60]}, r"at least 11.0 apart \(hulls not overlapping\)"),
        ({"positions": [0, 20, 40, 60]}, r"options\['positions'\] must be a flat sequence of 5 numbers"),
        ({"positions": [[0, 0], [20, 0], [40, 0], [60, 0], [80, 0]]}, "flat sequence of 5 numbers"),
        ({"positions": [0, 20, float("nan"), 60, 80]}, r"options\['positions'\] must be finite"),
        ({"positions": ["a", "b", "c", "d", "e"]}, r"options\['positions'\] must be a sequence of numbers"),
        ({"gaps": [1, 2, 3]}, r"options\['gaps'\] must be a flat sequence of 4 numbers"),
        ({"gaps": [1, -2, 3, 4]}, r"options\['gaps'\] must be free gaps >= 0 cm"),
        ({"gaps": [1, 2, 3, 4], "positions": [0, 20, 40, 60, 80]}, "either 'positions' or 'gaps', not both"),
        ([0, 20, 40, 60, 80], "options must be a dict"),
    ],
)
def test_malformed_reset_options(options, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        DistributeEnv().reset(options=options)


def test_unknown_reset_option_warns() -> None:
    with pytest.warns(UserWarning, match=r"reset options \['position'\] are ignored"):
        DistributeEnv().reset(options={"position": [0, 20, 40, 60, 80]})


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"sensor_noise": 1}, ValueError, "sensor_noise must be True or False, got 1"),
        ({"flat_action": "yes"}, ValueError, "flat_action must be True or False"),
        ({"terminate_when_solved": None, "clip_actions": 0}, ValueError, "clip_actions must be True or False, got 0"),
        ({"initial_message": "ones"}, ValueError, "initial_message must be 'zero' or 'random', got 'ones'"),
        ({"first_run": -1}, ValueError, r"first_run must be an int in 0 \.\.\. 4611686018427387904, got -1"),
        ({"max_cycle": 10}, TypeError, r"unexpected keyword arguments \['max_cycle'\].*task 'distribute' takes \['reward'\]"),
    ],
)
def test_the_one_config_checks_every_setting_for_both_views(kwargs: dict, error: type, match: str) -> None:
    from thymio_swarm_env import EnvConfig, make_vec_env

    with pytest.raises(error, match=match):
        DistributeEnv(**kwargs)
    with pytest.raises(error, match=match):
        make_vec_env("distribute", 2, **kwargs)
    if error is ValueError:
        with pytest.raises(ValueError, match=match):
            EnvConfig(**kwargs)


def test_a_config_is_frozen_and_shared_and_options_are_the_tasks_own() -> None:
    import dataclasses

    from thymio_swarm_env import EnvConfig, RowSpec, make_vec_env

    config = EnvConfig(rows=RowSpec(6, 13), max_cycles=7, end_message=1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.max_cycles = 8  # type: ignore[misc]
    pz, vec = ColourEnv(config), make_vec_env("colour", 3, config=config)
    assert pz.core.config == vec.core.config == dataclasses.replace(config, terminate_when_solved=False)
    assert DistributeEnv(config).core.config.terminate_when_solved is True
    with pytest.raises(ValueError, match=r"give the settings \['max_cycles'\] in config or as keywords, not both"):
        make_vec_env("colour", 3, config=config, max_cycles=9)
    with pytest.raises(TypeError, match=r"task 'colour' takes no options"):
        ColourEnv(reward="distance")
    assert DistributeEnv(reward="distance").task.reward == "distance"
