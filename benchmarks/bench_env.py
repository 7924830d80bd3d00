"""Primitives per CPU second of one ``LemSoccer-v0`` environment, against a plain pymunk loop.

A primitive is one 33 ms step of the field: physics, outcome, mapping and the
repeat-until-the-state-changes bookkeeping (paper 4.2); one env step is one action of
one or more primitives (``info["primitive_steps"]``). Prints, one line each, a name and
a number:

``env_primitives_per_s X``
    through ``gym.make("LemSoccer-v0")`` (geometric mapper, random actions, reset at
    the end of every attempt: wrappers, info dicts and resets included);
``env_moving_primitives_per_s X``
    the same with random actions among the 8 that move the robot (no SS: a stop-stop
    action before a resting ball repeats to its 50-primitive cap, nearly half of all
    primitives in random play, and an unmoved field is not projected again);
``plain_loop_primitives_per_s X``
    the floor: a pymunk Space with the field's kinematic robot box and ball, each step
    the robot's velocity and turn rate set, ``space.step(0.033)``, the robot's and the
    ball's poses read, in plain Python;
``ratio X``
    what one primitive through gym.make costs in plain-loop primitives (target: <= 2);
``vision_env_primitives_per_s X``
    ``gym.make("LemSoccer-v0", mapper="vision")``: every primitive renders and measures
    one camera image;
``batched_env_primitives_per_s X``
    ``engine="batched"``: the batched machinery of the training fields on one field (the
    same results).

The CPU clock of this process counts (``time.process_time``), best of three rounds.

    python benchmarks/bench_env.py
    python benchmarks/bench_env.py --seconds 6
"""
from __future__ import annotations

import argparse
import math
import time

import gymnasium as gym
import numpy as np
import pymunk

import core  # noqa: F401  (registers LemSoccer-v0)
from core.params import FieldParams
from core.sim.robot import RobotModel
from core.sim.world import wheel_velocities
from core.spaces.actions import LEFT_COMMAND, RIGHT_COMMAND


def _best(fn, seconds: float, rounds: int = 3) -> float:
    """The best rate fn gives over a few rounds: fn(seconds) -> (count, cpu seconds)."""
    fn(min(0.2, seconds / rounds))  # warm up
    return max(n / dt for n, dt in (fn(seconds / rounds) for _ in range(rounds)))


def env_rate(seconds: float, moving_only: bool = False, **kwargs) -> float:
    env = gym.make("LemSoccer-v0", **kwargs)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(8 if moving_only else 9, size=1 << 16)
    if moving_only:
        actions[actions >= 4] += 1  # skip 4, SS
    actions = actions.tolist()

    def run(budget):
        prims, i = 0, 0
        t0 = time.process_time()
        while time.process_time() - t0 < budget:
            for _ in range(50):
                _, _, term, trunc, info = env.step(actions[i & 0xFFFF])
                i += 1
                prims += info["primitive_steps"]
                if term or trunc:
                    env.reset()
        return prims, time.process_time() - t0

    return _best(run, seconds)


def plain_loop_rate(seconds: float) -> float:
    """The field's bodies in a bare Space, driven with random primitives (module docstring)."""
    p = FieldParams()
    space = pymunk.Space()
    space.collision_slop = p.collision_slop
    space.iterations = 10
    ball = pymunk.Body(1.0, pymunk.moment_for_circle(1.0, 0, p.ball_radius))
    ball_shape = pymunk.Circle(ball, p.ball_radius)
    ball_shape.elasticity = p.ball_elasticity
    robot = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    hl, hw = p.robot_length / 2.0, p.robot_width / 2.0
    robot_shape = pymunk.Poly(robot, [(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)])
    robot_shape.elasticity = 1.0
    space.add(ball, ball_shape, robot, robot_shape)
    speed, turn = (a.tolist() for a in wheel_velocities(LEFT_COMMAND, RIGHT_COMMAND, p, RobotModel()))
    actions = np.random.default_rng(0).integers(9, size=1 << 16).tolist()
    dt = p.time_step

    def run(budget):
        steps, i = 0, 0
        t0 = time.process_time()
        while time.process_time() - t0 < budget:
            robot.position, robot.angle, ball.position = (0.0, 0.0), 0.0, (0.5, 0.2)
            theta = 0.0
            for _ in range(200):
                a = actions[i & 0xFFFF]
                i += 1
                v = speed[a]
                robot.velocity = (v * math.cos(theta), v * math.sin(theta))
                robot.angular_velocity = turn[a]
                space.step(dt)
                _robot_xy = robot.position
                theta = robot.angle
                _ball_xy = ball.position
            steps += 200
        return steps, time.process_time() - t0

    return _best(run, seconds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=3.0, help="CPU seconds per figure (default 3)")
    args = ap.parse_args()
    env = env_rate(args.seconds)
    print(f"env_primitives_per_s {env:.0f}", flush=True)
    print(f"env_moving_primitives_per_s {env_rate(args.seconds, moving_only=True):.0f}", flush=True)
    plain = plain_loop_rate(args.seconds)
    print(f"plain_loop_primitives_per_s {plain:.0f}", flush=True)
    print(f"ratio {plain / env:.2f}", flush=True)
    print(f"vision_env_primitives_per_s {env_rate(args.seconds, mapper='vision'):.0f}", flush=True)
    print(f"batched_env_primitives_per_s {env_rate(args.seconds, engine='batched'):.0f}", flush=True)


if __name__ == "__main__":
    main()
