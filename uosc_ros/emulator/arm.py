"""The emulated arm on pybullet: torque in, encoders out, faults on demand (see
:mod:`uosc_ros.emulator`)."""

from __future__ import annotations

from types import TracebackType
from typing import Any

import numpy as np
import pybullet as pb
from numpy.typing import ArrayLike, NDArray

from uosc_ros.emulator.config import EmulatorConfig, check_fraction
from uosc_ros.emulator.measurement import (
    BoolArray,
    FloatArray,
    Measurement,
    joint_vector,
    per_joint,
)
from uosc_ros.emulator.snapshot import render_client
from uosc_ros.errors import ConfigError

FRESH_WINDOW = 100  # [steps] window of ``fresh_share``
LIMIT_CONTACT_TOLERANCE = 1e-3  # [rad] distance to a stop that counts as contact


class UnknownJointError(ConfigError, KeyError):
    """A joint name that the emulated arm does not have."""


class ArmEmulator:
    """One emulated arm in its own pybullet DIRECT client (several may coexist).

    Typical loop: ``set_command(tau)`` then ``step()`` every ``dt``. A step without a fresh
    command reuses the previous one; after ``watchdog_steps`` such steps in a row the
    brakes hold every actuated joint (velocity motors, target 0, force = effort limit)
    until a fresh command arrives.
    """

    def __init__(self, config: EmulatorConfig | None = None) -> None:
        self.config = cfg = (config or EmulatorConfig()).validate()
        self._client = pb.connect(pb.DIRECT)
        self._body = -1
        try:
            self._load(cfg)
        except Exception:
            self.close()
            raise

    def _load(self, cfg: EmulatorConfig) -> None:
        cid = self._client
        path = cfg.resolved_urdf()
        if not path.is_file():
            raise ConfigError(f'URDF {path} does not exist')
        self._body = body = pb.loadURDF(
            str(path), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid
        )
        pb.setGravity(0.0, 0.0, -cfg.gravity, physicsClientId=cid)
        pb.setTimeStep(cfg.dt, physicsClientId=cid)
        n_links = pb.getNumJoints(body, physicsClientId=cid)
        infos = [pb.getJointInfo(body, j, physicsClientId=cid) for j in range(n_links)]
        by_name = {info[1].decode(): info for info in infos}
        link_index = {info[12].decode(): info[0] for info in infos}
        missing = [j for j in cfg.joints if j not in by_name]
        if missing:
            raise ConfigError(f'joints {missing} are not in {path}')
        if cfg.ee_link not in link_index:
            raise ConfigError(f'link {cfg.ee_link!r} is not in {path}')
        self.joint_names: tuple[str, ...] = tuple(cfg.joints)
        self.nv = k = len(self.joint_names)
        self._joint_ids = [int(by_name[j][0]) for j in self.joint_names]
        self._index = {name: i for i, name in enumerate(self.joint_names)}
        self._ee = int(link_index[cfg.ee_link])
        self.lower = np.array([by_name[j][8] for j in self.joint_names], dtype=float)
        self.upper = np.array([by_name[j][9] for j in self.joint_names], dtype=float)
        self.effort_limits = np.array([by_name[j][10] for j in self.joint_names], dtype=float)
        # Pybullet enforces the URDF limits of revolute joints itself (a unilateral
        # joint-limit constraint per joint, created at load); test_emulator checks it.
        mm = cfg.mismatch
        self._damping = per_joint(mm.joint_damping, k, 'joint_damping')
        self._friction = per_joint(mm.joint_friction, k, 'joint_friction')
        mass_rng = np.random.default_rng([mm.seed, 0])
        self._noise_rng = np.random.default_rng([mm.seed, 1])
        self.mass_scales = (
            mass_rng.uniform(1.0 - mm.mass_scale_spread, 1.0 + mm.mass_scale_spread, n_links)
            if mm.mass_scale_spread > 0.0
            else np.ones(n_links)
        )
        # No damping anywhere except the mismatch's joint damping on the controlled joints.
        for link in range(-1, n_links):
            pb.changeDynamics(
                body,
                link,
                linearDamping=0.0,
                angularDamping=0.0,
                jointDamping=0.0,
                physicsClientId=cid,
            )
        for link in range(n_links):
            if self.mass_scales[link] != 1.0:
                mass, _, inertia = pb.getDynamicsInfo(body, link, physicsClientId=cid)[:3]
                scale = float(self.mass_scales[link])
                pb.changeDynamics(
                    body,
                    link,
                    mass=mass * scale,
                    localInertiaDiagonal=[scale * i for i in inertia],
                    physicsClientId=cid,
                )
        for i, joint in enumerate(self._joint_ids):
            pb.changeDynamics(
                body, joint, jointDamping=float(self._damping[i]), physicsClientId=cid
            )
        self._position_noise = mm.encoder_noise
        self._velocity_noise = (
            mm.velocity_noise
            if mm.velocity_noise >= 0.0
            else np.sqrt(2.0) * mm.encoder_noise / cfg.dt
        )
        # Preallocated per-step buffers.
        self._command = np.zeros(k)
        self._applied = np.zeros(k)
        self._saturated = np.zeros(k, dtype=bool)
        self._failed = np.zeros(k, dtype=bool)
        self._torque_gain = np.ones(k)  # 1 on healthy joints, the fraction on failed ones
        self._motor_force = np.zeros(k)
        self._abs_command = np.zeros(k)
        self._neg_effort = -self.effort_limits
        self._any_failed = False  # mirrors self._failed.any()
        # A silent drive (``silent_drives``) does not know it failed: it reports the torque
        # it was told to give (saturated), not the torque that acted.
        self.silent_drives = False
        self._reported = np.zeros(k)
        self._told = np.zeros(k)  # the saturated command of the last step
        self._last_braked = False
        self._hand_mass: float | None = None  # before set_payload added to it [kg]
        self._has_force = False  # mirrors self._force.any()
        self._q = np.zeros(k)
        self._v = np.zeros(k)
        self._force = np.zeros(3)
        self._fresh_history = np.zeros(FRESH_WINDOW, dtype=bool)
        self._fresh_pending = False
        self._last_fresh = False
        self._stale_steps = 0
        self._brakes = False
        self._step = 0
        self._motors_dirty = True
        q0 = np.array(cfg.initial_q, dtype=float) if cfg.initial_q else np.zeros(k)
        self.reset(q0)

    # ------------------------------------------------------------------ state
    def reset(self, q: ArrayLike, v: ArrayLike | None = None) -> Measurement:
        """Put the arm at q [rad], v [rad/s] (default 0), time 0, no command, brakes off.

        Faults are kept (they belong to the hardware); the external force is cleared.
        """
        q_arr = joint_vector(q, self.nv, 'q')
        v_arr = np.zeros(self.nv) if v is None else joint_vector(v, self.nv, 'v')
        for joint, qi, vi in zip(self._joint_ids, q_arr, v_arr, strict=True):
            pb.resetJointState(
                self._body, joint, float(qi), float(vi), physicsClientId=self._client
            )
        self._command[:] = 0.0
        self._applied[:] = 0.0
        self._saturated[:] = False
        self._force[:] = 0.0
        self._has_force = False
        self._fresh_history[:] = False
        self._fresh_pending = self._last_fresh = False
        self._stale_steps = 0
        self._brakes = self._last_braked = False
        self._step = 0
        self._motors_dirty = True
        self._read_joints()
        return self.measure()

    def set_command(self, tau: ArrayLike) -> None:
        """Store the torque command [N·m] for the next step and mark it fresh.

        :raises MalformedInputError: wrong length or a non-finite entry; the previous
            command is kept and is not marked fresh.
        """
        np.copyto(self._command, joint_vector(tau, self.nv, 'tau'))
        self._fresh_pending = True

    def step(self) -> Measurement:
        """Advance one physics step of ``dt`` and return the measurement after it."""
        braked = self.advance()
        measurement = self.measure()
        measurement.brakes = braked
        return measurement

    def advance(self) -> bool:
        """Advance one physics step of ``dt`` without building a measurement.

        ``step()`` is ``advance()`` followed by ``measure()``; a caller that reads the state
        through ``true_q_v()`` or ``measure()`` anyway saves the copies. With encoder noise,
        note that ``step()`` draws noise for its measurement and ``advance()`` does not.

        :returns: whether the watchdog brakes held the arm during this step.
        """
        fresh = self._fresh_pending
        self._fresh_pending = False
        if fresh:
            self._stale_steps = 0
            if self._brakes:
                self._brakes = False
                self._motors_dirty = True
        else:
            self._stale_steps += 1
        self._fresh_history[self._step % FRESH_WINDOW] = fresh
        self._last_fresh = fresh
        if self._motors_dirty:
            self._apply_motor_forces()
        # Motor torque: saturated at the effort limits, scaled by the fraction (0: free
        # swing) on failed joints, none when braked.
        # (max then min is np.clip for the finite commands set_command lets through.)
        applied, saturated = self._applied, self._saturated
        np.maximum(self._command, self._neg_effort, out=applied)
        np.minimum(applied, self.effort_limits, out=applied)
        np.abs(self._command, out=self._abs_command)
        np.greater(self._abs_command, self.effort_limits, out=saturated)
        if self._any_failed:
            np.multiply(applied, self._torque_gain, out=applied)
            applied += 0.0  # 0 × a negative command is −0.0: report +0.0
            saturated[self._failed] = False
        if self._brakes:
            applied[:] = 0.0
            saturated[:] = False
        cid, body = self._client, self._body
        pb.setJointMotorControlArray(
            body,
            self._joint_ids,
            pb.TORQUE_CONTROL,
            forces=applied.tolist(),
            physicsClientId=cid,
        )
        if self._has_force:
            position = pb.getLinkState(
                body, self._ee, computeForwardKinematics=True, physicsClientId=cid
            )[4]
            pb.applyExternalForce(
                body, self._ee, self._force.tolist(), position, pb.WORLD_FRAME, physicsClientId=cid
            )
        braked = self._last_braked = self._brakes
        pb.stepSimulation(physicsClientId=cid)
        self._step += 1
        self._read_joints(report_brake_torque=braked)
        if (
            not self._brakes
            and self.config.watchdog_steps > 0
            and self._stale_steps >= self.config.watchdog_steps
        ):
            self._brakes = True
            self._motors_dirty = True
        return braked

    @property
    def has_sensor_noise(self) -> bool:
        """Whether ``measure()`` adds encoder or velocity noise (draws random numbers)."""
        return self._position_noise > 0.0 or self._velocity_noise > 0.0

    def _read_joints(self, report_brake_torque: bool = False) -> None:
        states = pb.getJointStates(self._body, self._joint_ids, physicsClientId=self._client)
        self._q[:] = [state[0] for state in states]
        self._v[:] = [state[1] for state in states]
        if report_brake_torque:
            for i, state in enumerate(states):
                if not self._failed[i]:
                    self._applied[i] = state[3]  # the brake's (velocity motor's) torque

    def _apply_motor_forces(self) -> None:
        """Velocity motors (target 0): Coulomb friction, or the brakes at the effort limit."""
        np.copyto(self._motor_force, self._friction)
        if self._brakes:
            actuated = ~self._failed
            self._motor_force[actuated] = self.effort_limits[actuated]
        pb.setJointMotorControlArray(
            self._body,
            self._joint_ids,
            pb.VELOCITY_CONTROL,
            targetVelocities=[0.0] * self.nv,
            forces=self._motor_force.tolist(),
            physicsClientId=self._client,
        )
        self._motors_dirty = False

    def measure(self) -> Measurement:
        """The current measurement; encoder noise is added if the mismatch asks for it."""
        q, v = self._q.copy(), self._v.copy()
        if self._position_noise > 0.0:
            q += self._noise_rng.normal(0.0, self._position_noise, self.nv)
        if self._velocity_noise > 0.0:
            v += self._noise_rng.normal(0.0, self._velocity_noise, self.nv)
        return Measurement(
            q=q,
            v=v,
            effort=self.reported_effort,
            time=self.time,
            step=self._step,
            fresh=self._last_fresh,
            brakes=self._brakes,
            saturated=self._saturated.copy(),
        )

    @property
    def reported_effort(self) -> FloatArray:
        """What the drives report of the last step (a copy): the applied torque, except that
        with ``silent_drives`` a failed joint reports its saturated command, as a drive
        that failed without knowing it would (a broken transmission behind a current loop)."""
        out = self._reported
        np.copyto(out, self._applied)
        if self.silent_drives and self._any_failed and not self._last_braked:
            told = self._told
            np.maximum(self._command, self._neg_effort, out=told)
            np.minimum(told, self.effort_limits, out=told)
            out[self._failed] = told[self._failed]
        return out.copy()

    def true_q_v(self) -> tuple[FloatArray, FloatArray]:
        """Joint positions [rad] and velocities [rad/s] without noise (copies)."""
        return self._q.copy(), self._v.copy()

    @property
    def time(self) -> float:
        """Simulated time since reset [s] (step count × dt, so it does not drift)."""
        return self._step * self.config.dt

    @property
    def step_count(self) -> int:
        """Physics steps since reset."""
        return self._step

    # ----------------------------------------------------------------- faults
    def fail_joint(
        self, name: str, failed: bool = True, torque_fraction: float | None = None
    ) -> bool:
        """Make joint ``name`` fail from the next step, or restore it.

        A failed joint applies ``torque_fraction`` × its saturated command (default: the
        config's ``failed_torque_fraction``; 0.0 is free-swinging). The fraction of a joint
        that is already failed is not changed.

        :returns: whether the state changed (repeated calls are no-ops).
        :raises UnknownJointError: the arm has no joint ``name``.
        :raises ConfigError: ``torque_fraction`` outside [0, 1].
        """
        if name not in self._index:
            raise UnknownJointError(f'unknown joint {name!r}; joints are {self.joint_names}')
        fraction = check_fraction(
            self.config.failed_torque_fraction if torque_fraction is None else torque_fraction
        )
        i = self._index[name]
        if bool(self._failed[i]) == failed:
            return False
        self._failed[i] = failed
        self._torque_gain[i] = fraction if failed else 1.0
        self._any_failed = bool(self._failed.any())
        self._motors_dirty = True
        return True

    def restore_all(self) -> list[str]:
        """Restore every failed joint; return the names that changed."""
        names = [n for n, f in zip(self.joint_names, self._failed, strict=True) if f]
        for name in names:
            self.fail_joint(name, False)
        return names

    @property
    def fault_mask(self) -> FloatArray:
        """1.0 for an un-actuated (failed) joint, 0.0 otherwise (``Actuation`` convention)."""
        return self._failed.astype(np.float64)

    @property
    def failed_joints(self) -> list[str]:
        """Names of the failed joints, in joint order."""
        return [n for n, f in zip(self.joint_names, self._failed, strict=True) if f]

    # ------------------------------------------------------------- monitoring
    @property
    def brakes_engaged(self) -> bool:
        """Whether the watchdog brakes will hold the arm at the next step."""
        return self._brakes

    @property
    def stale_steps(self) -> int:
        """Consecutive steps run without a fresh command."""
        return self._stale_steps

    @property
    def fresh_share(self) -> float:
        """Fraction of the last (up to) 100 steps that applied a fresh command."""
        n = min(self._step, FRESH_WINDOW)
        return float(self._fresh_history.sum()) / n if n else 0.0

    @property
    def applied_torque(self) -> FloatArray:
        """Motor torque applied at the last step [N·m] (copy)."""
        return self._applied.copy()

    @property
    def saturated(self) -> BoolArray:
        """Joints whose command exceeded the effort limit at the last step (copy)."""
        return self._saturated.copy()

    def joint_limit_contacts(self, tolerance: float = LIMIT_CONTACT_TOLERANCE) -> BoolArray:
        """Per joint: within ``tolerance`` [rad] of (or beyond) a position limit."""
        return self.limit_contacts(self._q, tolerance)

    def limit_contacts(
        self, q: ArrayLike, tolerance: float = LIMIT_CONTACT_TOLERANCE
    ) -> BoolArray:
        """``joint_limit_contacts`` for given joint positions q (k,) or (N, k) [rad]."""
        q = np.asarray(q, dtype=float)
        return (q <= self.lower + tolerance) | (q >= self.upper - tolerance)

    def link_masses(self) -> FloatArray:
        """Masses of all links of the emulated body [kg], in pybullet link order."""
        n = pb.getNumJoints(self._body, physicsClientId=self._client)
        return np.array(
            [pb.getDynamicsInfo(self._body, j, physicsClientId=self._client)[0] for j in range(n)]
        )

    # --------------------------------------------------------- end effector
    def set_payload(self, mass: float) -> None:
        """Carry an unmodelled load: ``mass`` [kg] added to the hand link (at its centre of
        mass; its inertia unchanged), from the next step. 0 removes it."""
        if not (np.isfinite(mass) and mass >= 0.0):
            raise ConfigError(f'payload mass must be finite and >= 0 kg, got {mass}')
        cid, body, link = self._client, self._body, self._ee
        if self._hand_mass is None:  # the hand's own (with the mismatch's scale)
            self._hand_mass = pb.getDynamicsInfo(body, link, physicsClientId=cid)[0]
        pb.changeDynamics(body, link, mass=self._hand_mass + float(mass), physicsClientId=cid)

    def set_external_force(self, force_xyz: ArrayLike) -> None:
        """Apply ``force_xyz`` [N] (world frame) at the end-effector origin every step.

        A zero vector removes it.
        """
        np.copyto(self._force, joint_vector(force_xyz, 3, 'force'))
        self._has_force = bool(self._force.any())

    @property
    def external_force(self) -> FloatArray:
        """The external force applied every step [N] (copy)."""
        return self._force.copy()

    def ee_position(self) -> FloatArray:
        """Origin of the end-effector link frame in the world frame [m]."""
        return self.ee_pose()[0]

    def ee_pose(self) -> tuple[FloatArray, FloatArray]:
        """Origin [m] and orientation (3, 3) of the end-effector link frame, world frame."""
        link = pb.getLinkState(self._body, self._ee, computeForwardKinematics=True,
                               physicsClientId=self._client)  # fmt: skip
        return np.array(link[4]), np.array(pb.getMatrixFromQuaternion(link[5])).reshape(3, 3)

    def ee_velocity(self) -> FloatArray:
        """Linear velocity of the end-effector frame origin in the world frame [m/s].

        Pybullet reports the velocity of the link's centre of mass; the frame origin moves
        at v_com + ω × (p_origin − p_com).
        """
        state = pb.getLinkState(self._body, self._ee, computeLinkVelocity=True,
                                computeForwardKinematics=True,
                                physicsClientId=self._client)  # fmt: skip
        p_com, p_origin = np.array(state[0]), np.array(state[4])
        v_com, omega = np.array(state[6]), np.array(state[7])
        return v_com + np.cross(omega, p_origin - p_com)

    # -------------------------------------------------------------- snapshots
    def render(self, width: int = 320, height: int = 240, **view: Any) -> NDArray[np.uint8]:
        """An RGB snapshot (height × width × 3, uint8); ``view``: the camera of
        :func:`~uosc_ros.emulator.snapshot.render_client`."""
        return render_client(self._client, width, height, **view)

    # -------------------------------------------------------------- lifetime
    def close(self) -> None:
        """Disconnect the pybullet client (idempotent)."""
        if self._client >= 0:
            try:
                pb.disconnect(physicsClientId=self._client)
            except pb.error:
                pass
            self._client = -1

    def __enter__(self) -> ArmEmulator:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
