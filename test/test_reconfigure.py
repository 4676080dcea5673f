"""Run-time changes of the controller's configuration, without ROS.

The reference for every accepted change is an independent core *built* with the new
configuration: after ``reconfigure`` the changed core must give that core's torques on the
same ticks. Refused changes must leave the core exactly as it was (its next torques equal
those of an untouched twin).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from uosc_ros.config import (
    COMAN_JOINTS,
    ControllerConfig,
    SupervisorConfig,
    load_controller_config,
)
from uosc_ros.config.changes import changed_names, check_runtime_changes, with_changes
from uosc_ros.config.spec import runtime_names
from uosc_ros.core.controller import ControllerCore
from uosc_ros.errors import ConfigError
from uosc_ros.supervision.supervisor import ControllerSupervisor
from uosc_ros.types import TaskTarget

Q0 = np.array([0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0])  # [rad]
V0 = np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2, 0.0])  # [rad/s]
DT = 1e-3  # [s]
QP_TOL = 1e-6  # [N·m] two runs of the same QP solver from different warm starts
MODES_AND_CHANGES = [
    ('osc', {'osc.kp': 100.0, 'osc.kv': 15.0, 'osc.kvj': 5.0, 'osc.kpj': 3.0}),
    ('qp', {'task_qp.h_a': [10.0, 1.0, 50.0], 'task_qp.h_u': [2.0, 20.0, 5.0]}),
    ('qp', {'task_qp.x_dd_lower': [-2.0, -2.0, -2.0], 'task_qp.x_dd_upper': [2.0, 2.0, 2.0]}),
    ('dynamics_qp', {'dynamics_qp.task_weight': [300.0, 10.0, 1.0], 'osc.kp': 900.0}),
    ('dynamics_qp', {'torque_upper': [5.0] * 7, 'torque_lower': [-4.0] * 7}),
    ('qp', {'torque_upper': [5.0] * 7, 'torque_lower': [-4.0] * 7}),
]


def ticks(
    core: ControllerCore, n: int, mask: np.ndarray | None = None, start: int = 0
) -> list[np.ndarray]:
    """Ticks start..start+n-1 from slightly different states towards a target 5 cm away
    (the same sequence for every core); their torques."""
    if mask is not None:
        core.set_fault_mask(mask)
    target = TaskTarget(core.model.ee_position(Q0) + np.array([0.05, -0.03, 0.02]))
    out = []
    for i in range(start, start + n):
        q = Q0 + 0.01 * np.sin(i + np.arange(7))
        out.append(core.step(q, V0, target, stamp=i * DT).tau.copy())
    return out


def config_for(mode: str) -> ControllerConfig:
    return load_controller_config(mode=mode, fault_plan={'enabled': False})


@pytest.mark.parametrize(('mode', 'changes'), MODES_AND_CHANGES)
def test_a_reconfigured_core_equals_a_core_built_with_the_new_values(
    mode: str, changes: dict[str, object]
) -> None:
    """After reconfigure (with and without a failed joint), every torque equals that of a
    core constructed with the changed configuration (exactly for eq. 16; to QP_TOL for the
    QPs, compared once both have settled: from a cold start, as from a warm start after
    the change, proxsuite may need a few ticks on the tight torque limits), and differs
    from the unchanged one's: the change took (task weights matter once a joint failed)."""
    old = config_for(mode)
    new = with_changes(old, changes)
    effect = 0.0  # [N·m] largest difference from the unchanged core (healthy or failed)
    for mask in (None, np.eye(7)[0]):
        core = ControllerCore(old)
        before = ticks(core, 5, mask)
        assert sorted(core.reconfigure(new)) == sorted(changes)
        assert core.config == new
        changed = ticks(core, 10, start=5)[5:]
        built = ControllerCore(new)
        reference = ticks(built, 15, mask)[10:]
        untouched = ticks(ControllerCore(old), 15, mask)[10:]
        tol = 0.0 if mode == 'osc' else QP_TOL
        for a, b in zip(changed, reference, strict=True):
            np.testing.assert_allclose(a, b, rtol=0.0, atol=tol)
        effect = max(
            effect, *(np.max(np.abs(a - b)) for a, b in zip(changed, untouched, strict=True))
        )
        np.testing.assert_allclose(before, ticks(ControllerCore(old), 5, mask), atol=QP_TOL)
    assert effect > 1e-3


def test_new_torque_limits_bound_every_law() -> None:
    """Tighter limits at run time hold in every mode at once (the core's guard, the QPs'
    rows and the supervisor's final clip share them): no torque leaves [−4, 5] N·m."""
    core = ControllerCore(config_for('osc'))
    ticks(core, 2)
    core.reconfigure(with_changes(core.config, {'torque_upper': [5.0] * 7,
                                                 'torque_lower': [-4.0] * 7}))  # fmt: skip
    for mode in ('gravity', 'osc', 'qp', 'dynamics_qp'):
        core.set_mode(mode)
        for tau in ticks(core, 3, np.eye(7)[2]):
            assert np.all(tau <= 5.0 + 1e-12) and np.all(tau >= -4.0 - 1e-12), mode


@pytest.mark.parametrize(
    ('changes', 'message'),
    [
        ({'osc.rcond': 1e-3}, r'read-only at run time: osc\.rcond'),
        ({'osc.kp': 100.0, 'dynamics_qp.slack_weight': 2.0}, r'dynamics_qp\.slack_weight'),
        ({'task_qp.solver': 'osqp'}, r'task_qp\.solver'),
        ({'fault_plan.enabled': True}, r'fault_plan\.enabled'),
    ],
)
def test_a_read_only_change_is_refused_and_nothing_changes(
    changes: dict[str, object], message: str
) -> None:
    """A change that touches a read-only field is refused with the field's name, even when
    it comes with a valid run-time change: the core keeps its configuration and gives the
    same torques as an untouched twin (no partial update)."""
    old = config_for('qp')
    core, twin = ControllerCore(old), ControllerCore(old)
    ticks(core, 3)
    ticks(twin, 3)
    with pytest.raises(ConfigError, match=message):
        core.reconfigure(with_changes(old, changes))
    assert core.config is old
    for a, b in zip(ticks(core, 4, start=3), ticks(twin, 4, start=3), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    ('changes', 'message'),
    [
        ({'osc.kp': -1.0}, 'osc gains must be >= 0'),
        ({'task_qp.h_a': [1.0, 0.0, 1.0]}, 'h_a and h_u must be positive'),
        ({'task_qp.h_a': [1.0, 2.0]}, 'must have 3 entries'),
        ({'torque_upper': [5.0] * 6}, 'must be empty or have 7 entries'),
        ({'torque_lower': [1.0] * 7}, 'torque_lower must be <= 0'),
        ({'task_qp.x_dd_lower': [5.0] * 3, 'task_qp.x_dd_upper': [1.0] * 3}, 'must not exceed'),
        ({'mode': 'bogus'}, 'mode must be one of'),
        ({'osc.bogus': 1.0}, "unknown parameter 'osc.bogus'"),
    ],
)
def test_an_invalid_value_is_refused_before_the_core_sees_it(
    changes: dict[str, object], message: str
) -> None:
    """Building the changed configuration validates it (dataclasses.replace runs each
    part's checks): an invalid value never reaches the core."""
    with pytest.raises(ConfigError, match=message):
        with_changes(config_for('osc'), changes)


def test_the_dynamics_qp_itself_accepts_only_its_task_weight() -> None:
    """DynamicsQp.reconfigure refuses any other field than task_weight (its problems and
    backends were allocated with the rest), whatever the caller checked."""
    core = ControllerCore(config_for('dynamics_qp'))
    law = core.laws['dynamics_qp']
    cfg = dataclasses.replace(core.config.dynamics_qp, limit_horizon=0.1)
    with pytest.raises(ConfigError, match='only task_weight'):
        law.reconfigure(cfg, core.torque_lower, core.torque_upper)  # type: ignore[attr-defined]


def test_the_runtime_fields_are_exactly_gains_weights_limits_and_mode() -> None:
    """The spec marks as run-time exactly what the core's reconfigure applies: the gains
    of eq. 11 (orientation rows too) and the null space, the two QPs' task weights (and
    orientation weights), the torque limits, the box of
    eq. 31 and the mode (checked against this list, written out here)."""
    assert set(runtime_names(ControllerConfig)) == {
        'mode', 'torque_lower', 'torque_upper', 'osc.kp', 'osc.kv', 'osc.kvj', 'osc.kpj',
        'task_qp.h_a', 'task_qp.h_u', 'task_qp.x_dd_lower', 'task_qp.x_dd_upper',
        'dynamics_qp.task_weight', 'task.kp_orientation', 'task.kv_orientation',
        'task_qp.h_orientation', 'task_qp.angular_bound', 'dynamics_qp.orientation_weight',
    }  # fmt: skip
    old = ControllerConfig()
    every = with_changes(old, {'osc.kp': 1.0, 'mode': 'qp', 'task_qp.h_u': [1.0, 1.0, 1.0]})
    assert changed_names(old, every) == ['mode', 'osc.kp', 'task_qp.h_u']
    assert check_runtime_changes(old, every) == ['mode', 'osc.kp', 'task_qp.h_u']
    assert changed_names(old, old) == []


def test_the_supervisor_ramps_a_gain_change() -> None:
    """A gain change through the supervisor starts a ramp: the command moves by at most
    torque_rate_limit·tick_period per tick towards the new law, and reaches it."""
    core = ControllerCore(config_for('osc'))
    sup = ControllerSupervisor(core, SupervisorConfig(torque_rate_limit=1000.0))
    joints = list(COMAN_JOINTS)
    cmd = None
    for i in range(300):
        cmd = sup.on_joint_state(joints, Q0, V0, i * DT)
    assert cmd is not None and not cmd.ramping
    sup.reconfigure(with_changes(core.config, {'osc.kv': 80.0}))
    step = 1000.0 * 1e-3  # [N·m] per tick
    last, jumps, ramped = cmd.tau, [], 0
    for i in range(300, 1000):
        cmd = sup.on_joint_state(joints, Q0, V0, i * DT)
        assert cmd is not None
        jumps.append(np.max(np.abs(cmd.tau - last)))
        ramped += cmd.ramping
        last = cmd.tau
    assert max(jumps) <= step + 1e-9
    assert ramped > 1 and not cmd.ramping
    assert cmd.output is not None
    np.testing.assert_allclose(cmd.tau, cmd.output.tau, rtol=0.0, atol=1e-12)
