"""The offline runner's MCAP recording (``uosc-experiments ... --mcap``) holds the run.

A real run (regulation, the ShP failure at 0.3 s, 0.5 s simulated) is written and read back
with the ``mcap`` reader; messages are decoded with rclpy's deserializer (not the writer's
encoder). Values are compared with the run's own log, the hand orientation and the marker
spheres with Pinocchio's forward kinematics of the full URDF computed here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from visualization_msgs.msg import MarkerArray

from uosc_ros.experiments.__main__ import main as experiments_main
from uosc_ros.experiments.mcap_export import write_run_mcap
from uosc_ros.experiments.runner import RunLog, run
from uosc_ros.experiments.scenarios import load_scenario
from uosc_ros.recording.mcap_read import read_messages
from uosc_ros.resources import urdf_path

DURATION = 0.5  # [s]
NS = 10**9


@pytest.fixture(scope='module')
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunLog, dict[str, list]]:
    scenario = load_scenario('regulation').with_overrides(duration=DURATION)
    log = run(scenario, scenario.runs[0], progress=False, snapshots=False)
    path = write_run_mcap(log, tmp_path_factory.mktemp('mcap') / 'osc.mcap')
    contents = read_messages(path, decode=False)
    assert contents.complete
    by_topic: dict[str, list] = {}
    for m in contents.messages:
        by_topic.setdefault(m.topic, []).append(m)
    with path.open('rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(contents.messages)
    return log, by_topic


def _forward_kinematics(q_arm: np.ndarray) -> tuple[list[np.ndarray], pin.SE3]:
    full = pin.buildModelFromUrdf(str(urdf_path()))
    data = full.createData()
    q = pin.neutral(full)
    names = ['RShSag', 'RShLat', 'RShYaw', 'RElbj', 'RForearmPlate', 'RWrj1', 'RWrj2']
    for name, value in zip(names, q_arm, strict=True):
        q[full.idx_qs[full.getJointId(name)]] = value
    pin.framesForwardKinematics(full, data, q)
    origins = [np.array(data.oMi[full.getJointId(n)].translation) for n in names]
    return origins, data.oMf[full.getFrameId('RBall')]


def test_every_tick_is_recorded_with_its_simulated_stamp(recorded) -> None:
    """One joint state, command and eq. 25 term per tick, stamped t_k = k·dt (log time and
    header), with the log's q, q̇, Γ (the joint state's effort: the torque of the step
    before) and ẍ_u2; /robot_description once, the URDF."""
    log, by_topic = recorded
    n = len(log.t)
    assert n == round(DURATION / log.dt)
    for topic in ('/joint_states', '/effort_controller/commands',
                  '/uosc_controller/disturbance/x_u2', '/uosc_controller/ee_pose'):  # fmt: skip
        assert len(by_topic[topic]) == n, topic
        assert [m.log_time_ns for m in by_topic[topic]] == [round(t * NS) for t in log.t]
    for i in (0, 1, n // 2, n - 1):
        js = deserialize_message(by_topic['/joint_states'][i].data, JointState)
        assert js.position.tolist() == log.q[i].tolist()
        assert js.velocity.tolist() == log.v[i].tolist()
        expected_effort = np.zeros(7) if i == 0 else log.tau[i - 1]
        assert js.effort.tolist() == expected_effort.tolist()
        assert js.header.stamp.sec * NS + js.header.stamp.nanosec == round(log.t[i] * NS)
        cmd = deserialize_message(by_topic['/effort_controller/commands'][i].data,
                                  Float64MultiArray)  # fmt: skip
        assert cmd.data.tolist() == log.tau[i].tolist()
        x_u2 = deserialize_message(by_topic['/uosc_controller/disturbance/x_u2'][i].data,
                                   Vector3Stamped)  # fmt: skip
        assert [x_u2.vector.x, x_u2.vector.y, x_u2.vector.z] == log.x_u2[i].tolist()
        ref = deserialize_message(by_topic['/uosc_controller/ee_reference'][i].data,
                                  PointStamped)  # fmt: skip
        assert [ref.point.x, ref.point.y, ref.point.z] == log.x_des[i].tolist()
    (description,) = by_topic['/robot_description']
    assert deserialize_message(description.data, String).data == urdf_path().read_text()
    assert '/diagnostics' not in by_topic and '/uosc_controller/qp/cost' not in by_topic


def test_the_fault_mask_changes_at_the_failure(recorded) -> None:
    """/fault_mask: all zero at t = 0, ShP (RShSag) failed from the failure tick on."""
    log, by_topic = recorded
    masks = [(m.log_time_ns, deserialize_message(m.data, Float64MultiArray).data.tolist())
             for m in by_topic['/fault_mask']]  # fmt: skip
    assert masks == [(0, [0.0] * 7), (round(0.3 * NS), [1.0] + [0.0] * 6)]


def test_hand_pose_and_markers_are_the_forward_kinematics(recorded) -> None:
    """ee_pose: the hand's position (the log's) and orientation (forward kinematics); the
    markers at 30 Hz of simulated time: joint spheres at the joint origins of that tick,
    ShP red from the failure on."""
    log, by_topic = recorded
    i = len(log.t) // 2
    pose = deserialize_message(by_topic['/uosc_controller/ee_pose'][i].data, PoseStamped)
    _, hand = _forward_kinematics(log.q[i])
    p, o = pose.pose.position, pose.pose.orientation
    np.testing.assert_allclose([p.x, p.y, p.z], hand.translation, atol=1e-9)
    np.testing.assert_allclose(Rotation.from_quat([o.x, o.y, o.z, o.w]).as_matrix(),
                               hand.rotation, atol=1e-9)  # fmt: skip
    markers = by_topic['/uosc_controller/markers']
    assert len(markers) == int(np.ceil(DURATION * 30.0 - 1e-9))
    for m in (markers[0], markers[-1]):
        k = round(m.log_time_ns / NS / log.dt)
        array = deserialize_message(m.data, MarkerArray)
        joints = next(x for x in array.markers if x.ns == 'joints')
        origins, _ = _forward_kinematics(log.q[k])
        got = np.array([[pt.x, pt.y, pt.z] for pt in joints.points])
        np.testing.assert_allclose(got, origins, atol=1e-12)
        failed = joints.colors[0].r > 0.8 and joints.colors[0].g < 0.1
        assert failed == (log.t[k] >= 0.3 - 1e-9)


def test_the_command_line_writes_one_file_per_run(tmp_path: Path) -> None:
    """``uosc-experiments regulation --mcap`` leaves <out>/regulation/osc.mcap, complete."""
    code = experiments_main(['regulation', '--duration', '0.05', '--mcap', '--no-progress',
                             '--no-snapshots', '--no-csv', '--out', str(tmp_path)])  # fmt: skip
    assert code == 0
    contents = read_messages(tmp_path / 'regulation' / 'osc.mcap', decode=False)
    assert contents.complete and len(contents.on('/joint_states')) == 50
