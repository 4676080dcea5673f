"""DAQP is optional at run time: without it the dynamics QP runs on proxsuite, and says so.

DAQP has no rosdep key, so a ROS install may lack it. The missing package is real, not
mocked: the child interpreter puts ``None`` in ``sys.modules['daqp']``, which makes every
``import daqp`` raise ImportError exactly as when it is not installed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from uosc_ros.config import load_controller_config
from uosc_ros.dynamics_qp.solver import PROXSUITE_OPTIONS, RHO_RANGE, DynamicsQp
from uosc_ros.model import RobotModel
from uosc_ros.osc.spec import null_space_acceleration
from uosc_ros.osc.terms import UnderactuatedOsc
from uosc_ros.types import Actuation

ROOT = Path(__file__).resolve().parent.parent
Q = [0.5, -0.25, 0.1, -0.9, 0.2, 0.1, -0.1]  # [rad]
V = [0.3, -0.2, 0.1, 0.4, -0.1, 0.2, 0.0]  # [rad/s]
X_DD_REF = [1.5, -2.0, 3.0]  # [m/s²]

SOLVE = """
import json, sys
if sys.argv[1] == 'without':
    sys.modules['daqp'] = None  # `import daqp` now raises ImportError
import numpy as np
from uosc_ros.config import load_controller_config
from uosc_ros.dynamics_qp.solver import DynamicsQp
from uosc_ros.model import RobotModel
from uosc_ros.osc.spec import null_space_acceleration
from uosc_ros.osc.terms import UnderactuatedOsc
from uosc_ros.qp.factory import make_backend
from uosc_ros.types import Actuation

q, v, x_dd_ref = (np.array(json.loads(a)) for a in sys.argv[2:5])
config = load_controller_config(mode='dynamics_qp')
model = RobotModel(config.resolved_urdf(), config.ee_frame, list(config.joints))
effort = model.limits.effort
dqp = DynamicsQp(config.dynamics_qp, model, -effort, effort)
state = model.new_state()
model.update(state, q, v)
mask = np.zeros(model.nv)
mask[0] = 1.0
actuation = Actuation.from_mask(mask, model.nv)
terms = UnderactuatedOsc(config.osc.rcond).terms(state, actuation)
null = null_space_acceleration(0.0, 40.0, state.q, state.v, state.q)
sol = dqp.solve(state, terms, x_dd_ref, null)
task_backend = type(make_backend('daqp', 3, 0, 7)).__name__
inner = dqp.slot(actuation).backend
inner = getattr(inner, 'inner', inner)  # the proxsuite backend inside the soft-row expansion
qp = getattr(inner, 'qp', None)  # proxsuite's own settings object, as the backend set it
settings = {} if qp is None else {'max_iter': qp.settings.max_iter,
                                  'default_rho': qp.settings.default_rho}
print(json.dumps({'solver': dqp.solver_name, 'found': bool(sol.found),
                  'tau': sol.tau.tolist(), 'task_backend': task_backend,
                  'backend': type(inner).__name__, 'settings': settings}))
"""


def run(which: str) -> tuple[dict[str, object], str]:
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT), env.get('PYTHONPATH', '')])
    result = subprocess.run(
        [sys.executable, '-c', SOLVE, which, json.dumps(Q), json.dumps(V), json.dumps(X_DD_REF)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.splitlines()[-1]), result.stderr


def daqp_torque() -> np.ndarray:
    """The same tick solved here, with DAQP installed (the reference)."""
    config = load_controller_config(mode='dynamics_qp')
    assert config.dynamics_qp.solver == 'daqp'
    model = RobotModel(config.resolved_urdf(), config.ee_frame, list(config.joints))
    effort = model.limits.effort
    dqp = DynamicsQp(config.dynamics_qp, model, -effort, effort)
    assert dqp.solver_name == 'daqp'
    state = model.new_state()
    model.update(state, np.array(Q), np.array(V))
    mask = np.zeros(model.nv)
    mask[0] = 1.0
    terms = UnderactuatedOsc(config.osc.rcond).terms(state, Actuation.from_mask(mask, model.nv))
    null = null_space_acceleration(0.0, 40.0, state.q, state.v, state.q)
    sol = dqp.solve(state, terms, np.array(X_DD_REF), null)
    assert sol.found
    return sol.tau


def test_without_daqp_the_dynamics_qp_runs_on_proxsuite_and_warns_once() -> None:
    """With ``import daqp`` failing, the default config (dynamics_qp_solver daqp) builds a
    proxsuite dynamics QP whose torque equals DAQP's solution of the same tick (to 1e-6 N·m;
    the torques are 0.5–40 N·m); the task QP's make_backend('daqp') gives proxsuite too;
    one warning line names the missing solver and the one taken. The fallback backend
    carries the dynamics QP's tuned proxsuite settings (max_iter, rho from the weights),
    read back from proxsuite's settings object."""
    out, stderr = run('without')
    assert out['solver'] == 'proxsuite'
    assert out['task_backend'] == 'ProxsuiteBackend'
    assert out['backend'] == 'ProxsuiteBackend'
    cfg = load_controller_config(mode='dynamics_qp').dynamics_qp
    rho = float(np.clip(0.1 * (cfg.posture_weight + cfg.regularisation), *RHO_RANGE))
    assert out['settings'] == {'max_iter': PROXSUITE_OPTIONS['max_iter'], 'default_rho': rho}
    assert out['found']
    tau = np.array(out['tau'])
    assert np.all(np.isfinite(tau)) and tau[0] == 0.0
    reference = daqp_torque()
    np.testing.assert_allclose(tau, reference, rtol=0, atol=1e-6)
    warnings = [line for line in stderr.splitlines() if "'daqp' is not installed" in line]
    assert len(warnings) == 1, stderr
    assert "using 'proxsuite'" in warnings[0]


def test_with_daqp_nothing_changes() -> None:
    """Control: the same child with DAQP importable keeps DAQP and logs no fallback."""
    out, stderr = run('with')
    assert out['solver'] == 'daqp'
    assert out['task_backend'] == 'DaqpBackend'
    assert out['backend'] == 'DaqpBackend'
    assert 'not installed' not in stderr
