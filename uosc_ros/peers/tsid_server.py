"""TSID peer server: the same 3-D end-effector task solved by TSID, over stdin/stdout.

Run by the interpreter of ``.venv-tsid`` (made by ``scripts/setup_tsid_env.sh``; TSID 1.7.1
needs Pinocchio 3.4 while the package runs on Pinocchio 4), never imported by the package:
it depends on the standard library, NumPy, ``tsid.tsid_pywrap`` and ``pinocchio`` only.

The formulation is TSID's ``InverseDynamicsFormulationAccForce`` on the fixed-base arm
(``RobotWrapper`` without a free flyer, so τ = A q̈ + b + g and S = I):

- level 1 (cost), weight ``ee_weight``: ``TaskSE3Equality`` on the end-effector frame with
  only its three linear rows (mask 1 1 1 0 0 0; ``--task pose``: all six, the orientation
  rows with ``--kp-orientation``, ``--kv-orientation``, or the rows of ``--mask``, six 0/1
  comma-separated, as ``task.rows`` selects them), errors in the world-aligned frame,
  gains k_p, k_v of eq. 11. It asks J q̈ + J̇q̇ = ẍ* = k_p (x_d − x) + k_v (ẋ_d − ẋ) + ẍ_d: TSID
  compensates J̇q̇, where eq. 16 leaves it in the response (see ``uosc_ros.osc``);
- level 1 (cost), weight ``posture_weight``: ``TaskJointPosture`` with K_p = k_pj, K_d = k_vj,
  the weighted counterpart of the null-space damping of the package;
- level 0 (constraint): ``TaskActuationBounds`` at the URDF effort limits, with the bounds
  of a failed joint set to [0, 0] — how TSID expresses an un-actuated joint;
- level 0 (constraint, ``--bounds posvelacc``): ``TaskJointPosVelAccBounds`` (position,
  velocity, viability and acceleration bounds) on the actuated joints only: a passive
  joint's acceleration is set by the dynamics and cannot be bounded, so its bounds are
  widened to TSID's own "no bound", ±1e10 (not ``setMask``: see :meth:`TsidArm.set_failed`).

Solver: ``SolverHQuadProgFast`` (eiquadprog).

Protocol (binary, little-endian float64). After start-up the server writes one value, the
number of joints k (or exits non-zero with the reason on stderr). Then per request

    request = [q(k), v(k), x_des(3), xd_des(3), xdd_des(3), fault_mask(k), t]
              + with --task pose: [R_d(9, column-major), ω_d(3), ω̇_d(3)]
    reply   = [tau(k), compute_time_s, status]

``compute_time_s`` is measured inside with ``perf_counter`` around ``computeProblemData``,
``solve`` and ``getActuatorForces`` (the C++ work plus the binding calls). ``status``: 0 ok,
4 the joint bounds made the QP infeasible and a second formulation without them answered
(its time is added), 1 both QPs failed, 2 malformed request, 3 exception; on 1–3 tau is
gravity compensation (zero on failed joints, clipped), never NaN. A changed mask
reconfigures the bounds. The server exits on EOF of stdin. Anything the C++ side prints
goes to stderr.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any, BinaryIO

import numpy as np
import pinocchio as pin
import tsid.tsid_pywrap as tsid

STATUS_OK = 0.0
STATUS_QP_FAILED = 1.0
STATUS_MALFORMED = 2.0
STATUS_EXCEPTION = 3.0
STATUS_RELAXED = 4.0
LINEAR_MASK = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
NO_BOUND = 1e10  # TSID's own value for an unset joint bound


def parse_args(argv: list[str]) -> argparse.Namespace:
    """Command line of the server (all gains as in ``config/controller.yaml``)."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--urdf', required=True)
    p.add_argument('--ee-frame', default='RBall')
    p.add_argument('--joints', required=True, help='comma-separated, in URDF order')
    p.add_argument('--kp', type=float, default=400.0)  # [1/s²] eq. 11
    p.add_argument('--kv', type=float, default=40.0)  # [1/s] eq. 11
    p.add_argument('--kvj', type=float, default=40.0)  # [1/s] posture damping
    p.add_argument('--kpj', type=float, default=0.0)  # [1/s²] posture stiffness
    p.add_argument('--posture', default='', help='comma-separated; empty: first q')
    p.add_argument('--ee-weight', type=float, default=1.0)
    p.add_argument('--posture-weight', type=float, default=1e-5)
    p.add_argument('--dt', type=float, default=1e-3)  # [s] for the joint bounds
    p.add_argument('--bounds', choices=('none', 'posvelacc'), default='posvelacc')
    p.add_argument('--max-acceleration', type=float, default=1e3)  # [rad/s²]
    p.add_argument('--task', choices=('position', 'pose'), default='position')
    p.add_argument('--kp-orientation', type=float, default=400.0)  # [1/s²] pose
    p.add_argument('--kv-orientation', type=float, default=40.0)  # [1/s] pose
    p.add_argument('--mask', default='', help='pose: six 0/1, comma-separated; empty: all')
    return p.parse_args(argv)


class TsidArm:
    """TSID formulation of the arm; :meth:`step` is one tick."""

    def __init__(self, args: argparse.Namespace) -> None:
        # Without joint bounds for the fall-back when they make the QP infeasible.
        self.relaxed = (
            TsidArm(argparse.Namespace(**{**vars(args), 'bounds': 'none'}))
            if (args.bounds != 'none')
            else None
        )
        self.robot = tsid.RobotWrapper(args.urdf, [], False)
        model = self.robot.model()
        names = list(model.names)[1:]
        joints = [j for j in args.joints.split(',') if j]
        if names != joints:
            raise ValueError(f'the URDF joints {names} differ from the requested {joints}')
        self.k = k = model.nv
        self.model = model
        self.pin_data = model.createData()
        self.effort = np.array(model.effortLimit, dtype=float)
        self.form = tsid.InverseDynamicsFormulationAccForce('uosc_tsid', self.robot, False)
        q0 = pin.neutral(model)
        self.form.computeProblemData(0.0, q0, np.zeros(k))

        self.ee = tsid.TaskSE3Equality('ee', self.robot, args.ee_frame)
        self.pose = args.task == 'pose'
        self.ee.setKp(args.kp * np.ones(6))
        self.ee.setKd(args.kv * np.ones(6))
        self.ee.setMask(LINEAR_MASK)
        if self.pose:  # (the position task's set-up kept as it was: see set_failed)
            self.ee.setKp(np.r_[[args.kp] * 3, [args.kp_orientation] * 3])
            self.ee.setKd(np.r_[[args.kv] * 3, [args.kv_orientation] * 3])
            mask = [float(m) for m in args.mask.split(',') if m]
            self.ee.setMask(np.array(mask) if mask else np.ones(6))
        self.ee.useLocalFrame(False)
        self.form.addMotionTask(self.ee, args.ee_weight, 1, 0.0)
        self.ee_ref = tsid.TrajectorySample(12, 6)
        self.ee_pose = np.zeros(12)
        self.ee_pose[3:] = np.eye(3).reshape(-1)  # rotation (column-major); masked in position
        self.ee_vel = np.zeros(6)
        self.ee_acc = np.zeros(6)

        self.posture = tsid.TaskJointPosture('posture', self.robot)
        self.posture.setKp(args.kpj * np.ones(k))
        self.posture.setKd(args.kvj * np.ones(k))
        self.form.addMotionTask(self.posture, args.posture_weight, 1, 0.0)
        self.posture_ref: Any = None
        if args.posture:
            self.set_posture(np.array([float(s) for s in args.posture.split(',')]))

        self.actuation = tsid.TaskActuationBounds('torque_bounds', self.robot)
        self.actuation.setBounds(-self.effort, self.effort)
        self.form.addActuationTask(self.actuation, 1.0, 0, 0.0)

        self.bounds: Any = None
        if args.bounds == 'posvelacc':
            self.bounds = tsid.TaskJointPosVelAccBounds('joint_bounds', self.robot, args.dt, False)
            self.bounds.setVerbose(False)
            self.joint_bounds = (
                np.array(model.lowerPositionLimit, dtype=float),
                np.array(model.upperPositionLimit, dtype=float),
                np.array(model.velocityLimit, dtype=float),
                args.max_acceleration * np.ones(k),
            )
            self._set_joint_bounds(np.zeros(k, dtype=bool))
            self.form.addMotionTask(self.bounds, 1.0, 0, 0.0)

        self.solver = tsid.SolverHQuadProgFast('eiquadprog')
        self.solver.resize(self.form.nVar, self.form.nEq, self.form.nIn)
        self.failed = np.zeros(k, dtype=bool)

    def set_posture(self, q_posture: np.ndarray) -> None:
        """Posture reference of the joint task (velocity and acceleration zero)."""
        ref = tsid.TrajectorySample(self.k)
        ref.value(np.asarray(q_posture, dtype=float))
        ref.derivative(np.zeros(self.k))
        ref.second_derivative(np.zeros(self.k))
        self.posture.setReference(ref)
        self.posture_ref = ref
        if self.relaxed is not None:
            self.relaxed.set_posture(q_posture)

    def set_failed(self, failed: np.ndarray) -> None:
        """New fault mask: τ bounds [0, 0] and no joint bounds on the failed joints.

        The joint bounds of a failed joint are widened to ±1e10 rather than masked out.
        ``TaskJointPosVelAccBounds.setMask`` in TSID 1.7.1 shrinks the constraint's matrix to
        the active joints while ``compute`` still writes bounds for all of them and the
        formulation keeps a block of ``dim()`` = all rows: the rows get the bounds of the
        wrong joints, and one row is read past its end, so the same request was answered
        with torques 1.6–7.6 N·m apart from one process to the next (CI of 2026-12-25).
        """
        self.failed = failed.copy()
        if self.relaxed is not None:
            self.relaxed.set_failed(failed)
        lower, upper = -self.effort.copy(), self.effort.copy()
        lower[failed] = 0.0
        upper[failed] = 0.0
        self.actuation.setBounds(lower, upper)
        if self.bounds is not None:
            self._set_joint_bounds(failed)
        self.solver.resize(self.form.nVar, self.form.nEq, self.form.nIn)

    def _set_joint_bounds(self, failed: np.ndarray) -> None:
        """The URDF's position and velocity bounds and the acceleration bound on every
        joint, widened to ±``NO_BOUND`` on the ``failed`` ones (see :meth:`set_failed`)."""
        q_min, q_max, dq_max, ddq_max = (b.copy() for b in self.joint_bounds)
        q_min[failed], q_max[failed] = -NO_BOUND, NO_BOUND
        dq_max[failed] = ddq_max[failed] = NO_BOUND
        self.bounds.setPositionBounds(q_min, q_max)
        self.bounds.setVelocityBounds(dq_max)
        self.bounds.setAccelerationBounds(ddq_max)

    def fallback(self, q: np.ndarray) -> np.ndarray:
        """Gravity compensation, zero on failed joints, within the effort limits."""
        q_safe = q if np.all(np.isfinite(q)) else pin.neutral(self.model)
        tau = np.array(pin.computeGeneralizedGravity(self.model, self.pin_data, q_safe))
        tau[self.failed] = 0.0
        return np.clip(tau, -self.effort, self.effort)

    def step(self, request: np.ndarray) -> np.ndarray:
        """Solve one request (layout in the module docstring); return the reply."""
        k = self.k
        reply = np.zeros(k + 2)
        q, v = request[:k], request[k : 2 * k]
        x_des = request[2 * k : 2 * k + 3]
        xd_des = request[2 * k + 3 : 2 * k + 6]
        xdd_des = request[2 * k + 6 : 2 * k + 9]
        mask = request[2 * k + 9 : 3 * k + 9]
        t = float(request[3 * k + 9])
        if not np.all(np.isfinite(request)) or not np.all((mask == 0.0) | (mask == 1.0)):
            reply[:k] = self.fallback(q)
            reply[k + 1] = STATUS_MALFORMED
            return reply
        failed = mask == 1.0
        if not np.array_equal(failed, self.failed):
            self.set_failed(failed)
        if self.posture_ref is None:
            self.set_posture(q)
        if self.pose:
            self.set_orientation(request[3 * k + 10 : 3 * k + 25])
        return self.solve(q, v, x_des, xd_des, xdd_des, t, reply)

    def set_orientation(self, angular: np.ndarray) -> None:
        """The pose task's R_d (9, column-major, TSID's SE3 vector layout), ω_d, ω̇_d."""
        self.ee_pose[3:] = angular[:9]
        self.ee_vel[3:] = angular[9:12]
        self.ee_acc[3:] = angular[12:15]
        if self.relaxed is not None:
            self.relaxed.set_orientation(angular)

    def solve(
        self,
        q: np.ndarray,
        v: np.ndarray,
        x_des: np.ndarray,
        xd_des: np.ndarray,
        xdd_des: np.ndarray,
        t: float,
        reply: np.ndarray,
    ) -> np.ndarray:
        """Set the task reference, solve, and fill ``reply`` (mask already applied)."""
        k = self.k
        self.ee_pose[:3] = x_des
        self.ee_vel[:3] = xd_des
        self.ee_acc[:3] = xdd_des
        self.ee_ref.value(self.ee_pose)
        self.ee_ref.derivative(self.ee_vel)
        self.ee_ref.second_derivative(self.ee_acc)
        self.ee.setReference(self.ee_ref)
        t0 = time.perf_counter()
        hqp = self.form.computeProblemData(t, q, v)
        sol = self.solver.solve(hqp)
        tau = self.form.getActuatorForces(sol)
        reply[k] = time.perf_counter() - t0
        if sol.status != 0 and self.relaxed is not None:
            spent = reply[k]
            self.relaxed.solve(q, v, x_des, xd_des, xdd_des, t, reply)
            reply[k] += spent
            if reply[k + 1] == STATUS_OK:
                reply[k + 1] = STATUS_RELAXED
            return reply
        if sol.status != 0 or not np.all(np.isfinite(tau)):
            reply[:k] = self.fallback(q)
            reply[k + 1] = STATUS_QP_FAILED
            return reply
        reply[:k] = tau
        # raw TSID torque: the [0, 0] bounds of failed joints are not overwritten
        return reply


def read_exactly(stream: BinaryIO, n: int) -> bytes | None:
    """``n`` bytes from ``stream``, or None at end of file."""
    chunks = []
    while n > 0:
        chunk = stream.read(n)
        if not chunk:
            return None
        chunks.append(chunk)
        n -= len(chunk)
    return b''.join(chunks)


def main(argv: list[str] | None = None) -> int:
    """Serve requests until EOF; the reply channel is the original stdout."""
    proto_out = os.fdopen(os.dup(1), 'wb', buffering=0)
    os.dup2(2, 1)  # C++ prints (TSID warnings) must not corrupt the protocol
    sys.stdout = sys.stderr
    stdin = sys.stdin.buffer
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        arm = TsidArm(args)
    except Exception as exc:  # reported to the client through stderr
        print(f'tsid_server: start-up failed: {exc!r}', file=sys.stderr, flush=True)
        return 2
    k = arm.k
    proto_out.write(np.array([float(k)], dtype='<f8').tobytes())
    n_request = 3 * k + 10 + (15 if arm.pose else 0)
    while True:
        raw = read_exactly(stdin, 8 * n_request)
        if raw is None:
            return 0
        request = np.frombuffer(raw, dtype='<f8')
        try:
            reply = arm.step(request)
        except Exception as exc:  # a tick must always be answered
            print(f'tsid_server: {exc!r}', file=sys.stderr, flush=True)
            reply = np.zeros(k + 2)
            reply[:k] = arm.fallback(request[:k].copy())
            reply[k + 1] = STATUS_EXCEPTION
        proto_out.write(reply.astype('<f8').tobytes())


if __name__ == '__main__':
    sys.exit(main())
