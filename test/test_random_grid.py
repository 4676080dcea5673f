"""Tests of the random recovery grid (``uosc-experiments recovery --random N --seed S``).

Independent references: the arms' limits and torque limits as Pinocchio reads them from
their URDFs, and Pinocchio's generalized gravity at every drawn posture.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from uosc_ros.errors import ConfigError
from uosc_ros.experiments.random_grid import GRAVITY_SHARE, MARGIN, random_cases
from uosc_ros.experiments.recovery import load_recovery_spec
from uosc_ros.experiments.robots import robot_description

GRID = {'after': 2.0, 'fail_time': 0.3}


def test_the_same_seed_draws_the_same_cases_and_another_seed_others() -> None:
    """The draw depends on the seed alone: twice the same seed gives the same cases, number
    for number; another seed other postures."""
    first, again = random_cases(GRID, 6, 11), random_cases(GRID, 6, 11)
    assert first == again
    other = random_cases(GRID, 6, 12)
    assert all(a['start_q'] != b['start_q'] for a, b in zip(first, other, strict=True))


def test_postures_are_inside_the_limits_and_held_within_the_torque_limits() -> None:
    """Every case alternates COMAN+ and the Panda, rests ≥ MARGIN inside every joint's limits,
    needs ≤ GRAVITY_SHARE of every torque limit against gravity (Pinocchio's g(q) on the
    URDF's model), fails one of the arm's joints at the grid's fail_time, runs ``after``."""
    cases = random_cases(GRID, 10, 3)
    assert [c['robot'] for c in cases] == ['coman', 'panda'] * 5
    assert len({c['name'] for c in cases}) == 10
    for case in cases:
        description = robot_description(case['robot'])
        model = pin.buildModelFromUrdf(str(description.urdf()))
        data = model.createData()
        ids = [model.getJointId(name) for name in description.joints]
        assert ids == list(range(1, 8))  # the controlled joints are the model's, in order
        q = np.array(case['start_q'])
        assert np.all(q >= model.lowerPositionLimit + MARGIN - 1e-12)
        assert np.all(q <= model.upperPositionLimit - MARGIN + 1e-12)
        g = pin.computeGeneralizedGravity(model, data, q)
        assert np.all(np.abs(g) <= GRAVITY_SHARE * model.effortLimit + 1e-9)
        assert case['failure'] == {'joint': case['failure']['joint'], 'time': 0.3}
        assert case['failure']['joint'] in description.joints and case['after'] == 2.0


def test_the_spec_keeps_the_files_rows_and_takes_only_the_random_cases() -> None:
    """``load_recovery_spec(random=(N, S))``: recovery.yaml's rows, and its N random cases
    instead of its postures and listed cases (triangles, two joints)."""
    fixed = load_recovery_spec()
    spec = load_recovery_spec(random=(4, 5))
    assert [r.label for r in spec.rows] == [r.label for r in fixed.rows]
    assert [c.name for c in spec.cases] == [c['name'] for c in random_cases(fixed_grid(), 4, 5)]
    assert {c.scenario.robot for c in spec.cases} == {'coman', 'panda'}


def fixed_grid() -> dict[str, float]:
    return {'after': 3.0, 'fail_time': 0.3}  # recovery.yaml's


def test_no_cases_is_an_error() -> None:
    with pytest.raises(ConfigError, match='positive number'):
        random_cases(GRID, 0, 1)
