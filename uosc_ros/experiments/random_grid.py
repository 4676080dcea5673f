"""Random recovery grids (``uosc-experiments recovery --random N --seed S``).

A fixed grid invites tuning to its postures. This draws N single-joint failure cases: case i
runs on the arm ``robots[i % len(robots)]``, rests at a posture drawn uniformly inside the
joint limits with ``margin`` from each, accepted only where gravity needs at most
``gravity_share`` of every joint's torque limit (a posture the arm can hold with all joints),
and one joint drawn uniformly fails at the grid's ``fail_time``. The draw depends on the seed
alone (NumPy's PCG64), so ``--random 40 --seed 1`` names the same cases on every machine.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from uosc_ros.errors import ConfigError
from uosc_ros.experiments.robots import robot_description

MARGIN = 0.15  # [rad] from each joint limit
GRAVITY_SHARE = 0.8  # |g_i(q)| ≤ this × τ_max,i at an accepted posture
MAX_DRAWS = 10_000  # postures tried per case before giving up


def random_postures(
    robot: str, count: int, rng: np.random.Generator, margin: float = MARGIN
) -> list[np.ndarray]:
    """``count`` postures of ``robot`` drawn inside its limits (module docstring)."""
    model = robot_description(robot).model()
    lower, upper = model.limits.lower + margin, model.limits.upper - margin
    if np.any(lower >= upper):
        raise ConfigError(f'random grid: a joint of {robot} has a range under 2 × {margin} rad')
    tau_max = GRAVITY_SHARE * model.limits.effort
    out: list[np.ndarray] = []
    for _ in range(count * MAX_DRAWS):
        q = np.round(rng.uniform(lower, upper), 4)  # as the case file writes it
        if np.all(np.abs(model.gravity_torque(q)) <= tau_max):
            out.append(q)
            if len(out) == count:
                return out
    raise ConfigError(f'random grid: no posture of {robot} within the torque limits found')


def random_cases(
    data: Mapping[str, Any], count: int, seed: int, robots: Sequence[str] = ('coman', 'panda')
) -> list[dict[str, Any]]:
    """``count`` regulation cases (as :func:`uosc_ros.experiments.recovery.expand` writes
    them) at random postures with one random joint failing; named ``r<seed>-<i>-<joint>``."""
    if count < 1:
        raise ConfigError(f'random grid: --random takes a positive number of cases, not {count}')
    rng = np.random.default_rng(seed)
    after, fail_time = float(data.get('after', 3.0)), float(data.get('fail_time', 0.3))
    per_robot = {r: sum(1 for i in range(count) if robots[i % len(robots)] == r) for r in robots}
    postures = {r: iter(random_postures(r, n, rng)) for r, n in per_robot.items() if n}
    cases = []
    for i in range(count):
        robot = robots[i % len(robots)]
        q = next(postures[robot])
        joints = robot_description(robot).joints
        joint = joints[int(rng.integers(len(joints)))]
        cases.append({
            'name': f'r{seed}-{i:03d}-{joint}', 'group': 'failure',
            'start_q': [float(x) for x in q],
            'failure': {'joint': joint, 'time': fail_time}, 'after': after, 'robot': robot,
            'note': f'random posture {i} of seed {seed} ({robot})',
        })  # fmt: skip
    return cases
