"""A simulated run as an MCAP recording: the topics the nodes publish, stamped with the
simulated time (``uosc-experiments ... --mcap``).

One file per run, beside its CSV. Tick k of the run (t_k = k·dt, stamps in ns of t_k) is
written as the live system would have sent it: ``/joint_states`` (q_k, q̇_k, and as effort
the torque applied during the step before, as the emulator reports it), the command
``/effort_controller/commands`` (Γ_k), ``/fault_mask`` at the start and at the failure, the
eq. 25 terms ``/uosc_controller/disturbance/{x_a,x_u1,x_u2,jdot_qdot,x_dd_predicted}``, the
hand ``/uosc_controller/ee_position`` and ``ee_pose`` (orientation from the model's forward
kinematics) and its reference ``ee_reference``, ``/uosc_controller/qp/cost`` (``qp`` mode:
eq. 28 at the solution), ``/robot_description`` once, and ``/uosc_controller/markers`` at
``marker_period``. Not written: ``/diagnostics`` (a node's health, nothing of a simulation).
The messages are the recording package's samples
(:mod:`uosc_ros.recording.samples`); the markers the same bytes the node publishes.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pinocchio as pin

from uosc_ros.config import Mode
from uosc_ros.experiments.runner import RunLog
from uosc_ros.model import RobotModel, quaternion_xyzw
from uosc_ros.recording import samples
from uosc_ros.recording.mcap_writer import McapRecording, RecordingConfig, Sample
from uosc_ros.visualization.marker_cdr import TYPE_NAME as MARKER_ARRAY
from uosc_ros.visualization.marker_cdr import marker_array_cdr
from uosc_ros.visualization.markers import TERM_NAMES, ArmMarkers, MarkerInput

NS = 1_000_000_000
CONTROLLER = '/uosc_controller'
MARKER_PERIOD = 1.0 / 30.0  # [s] as the node's default node.marker_period
TERMS = {  # topic name -> RunLog series
    'x_a': 'x_a',
    'x_u1': 'x_u1',
    'x_u2': 'x_u2',
    'jdot_qdot': 'jdot_qdot',
    'x_dd_predicted': 'x_dd_pred',
}


def _masks(log: RunLog) -> np.ndarray:
    """The fault mask of every tick (1.0 = un-actuated) from the log's failure."""
    k = len(log.joints)
    mask = np.zeros((len(log.t), k))
    if log.fail_joint is not None and log.t_fail is not None:
        mask[log.t >= log.t_fail - 0.5 * log.dt, log.joints.index(log.fail_joint)] = 1.0
    return mask


def run_samples(
    log: RunLog, model: RobotModel, marker_period: float = MARKER_PERIOD
) -> Iterator[Sample]:
    """The samples of ``log``, in time order."""
    urdf = log.config.resolved_urdf()
    yield Sample('/robot_description', 'std_msgs/msg/String', 0, {'data': urdf.read_text()})
    masks = _masks(log)
    markers = ArmMarkers(model)
    data = model.model.createData()
    names = list(log.joints)
    next_marker = 0.0
    previous_tau = np.zeros(len(names))
    for i, t in enumerate(log.t):
        ns = int(round(t * NS))
        if i == 0 or not np.array_equal(masks[i], masks[i - 1]):
            yield samples.float64_array('/fault_mask', ns, masks[i])
        yield samples.joint_state('/joint_states', ns, names, log.q[i], log.v[i], previous_tau)
        yield samples.float64_array('/effort_controller/commands', ns, log.tau[i])
        previous_tau = log.tau[i]
        for topic, series in TERMS.items():
            yield samples.vector3_stamped(
                f'{CONTROLLER}/disturbance/{topic}', ns, getattr(log, series)[i]
            )
        yield samples.point_stamped(f'{CONTROLLER}/ee_position', ns, log.x[i])
        yield samples.point_stamped(f'{CONTROLLER}/ee_reference', ns, log.x_des[i])
        rotation = _hand_rotation(model, data, log.q[i])
        yield samples.pose_stamped(
            f'{CONTROLLER}/ee_pose', ns, log.x[i], quaternion_xyzw(rotation)
        )
        if log.mode is Mode.QP:
            yield samples.float64(f'{CONTROLLER}/qp/cost', ns, float(log.qp_cost[i]))
        if t >= next_marker - 0.5 * log.dt:
            next_marker += marker_period
            terms = {name: getattr(log, TERMS[name])[i] for name in TERM_NAMES}
            scene = markers.scene(MarkerInput(log.q[i], masks[i] > 0.5, log.x_des[i], terms))
            yield Sample(f'{CONTROLLER}/markers', MARKER_ARRAY, ns, marker_array_cdr(scene, ns))


def _hand_rotation(model: RobotModel, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """The hand frame's orientation at q (forward kinematics in ``data``, not the model's)."""
    pin.framesForwardKinematics(model.model, data, q)
    return np.array(data.oMf[model.ee_frame_id].rotation)


def write_run_mcap(log: RunLog, path: Path, marker_period: float = MARKER_PERIOD) -> Path:
    """Write the recording of one run to ``path`` (zstd chunks, one file); return it."""
    cfg = log.config
    model = RobotModel(cfg.resolved_urdf(), cfg.ee_frame, list(cfg.joints))
    with McapRecording(RecordingConfig(path)) as recording:
        for sample in run_samples(log, model, marker_period):
            recording.write(sample)
    return path
