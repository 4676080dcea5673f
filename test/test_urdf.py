"""The committed COMAN+ URDF: true to its YAML source, read alike by Pinocchio and pybullet.

Tolerances: the generator prints numbers with 10 significant digits, so URDF and YAML agree to
1e-9 relative. Pinocchio (CRBA, RNEA) and pybullet (Featherstone in Bullet) are independent
implementations; on this arm they agree to about 1e-12, checked at 1e-9.
"""

from __future__ import annotations

import importlib.util
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
URDF = ROOT / 'urdf' / 'coman_plus_right_arm.urdf'
SPEC = ROOT / 'tools' / 'coman_plus_right_arm.yaml'
ARM_JOINTS = ['RShSag', 'RShLat', 'RShYaw', 'RElbj', 'RForearmPlate', 'RWrj1', 'RWrj2']
REL = 1e-9  # URDF numbers are written with 10 significant digits
N_CONFIGS = 50


def floats(text: str | None) -> np.ndarray:
    assert text is not None
    return np.array([float(t) for t in text.split()])


@pytest.fixture(scope='module')
def spec() -> dict:
    return yaml.safe_load(SPEC.read_text())


@pytest.fixture(scope='module')
def urdf_root() -> ET.Element:
    return ET.parse(URDF).getroot()


@pytest.fixture(scope='module')
def gen_urdf() -> ModuleType:
    module_spec = importlib.util.spec_from_file_location(
        'gen_urdf', ROOT / 'tools' / 'gen_urdf.py'
    )
    assert module_spec is not None and module_spec.loader is not None
    module = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(module)
    return module


@pytest.fixture(scope='module')
def bullet() -> Iterator[tuple[int, int, list[int]]]:
    """A pybullet DIRECT world with the arm on a fixed base; yields (client, body, joint ids)."""
    client = pb.connect(pb.DIRECT)
    pb.setGravity(0.0, 0.0, -9.81, physicsClientId=client)
    body = pb.loadURDF(
        str(URDF), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client
    )
    movable = [
        i
        for i in range(pb.getNumJoints(body, physicsClientId=client))
        if pb.getJointInfo(body, i, physicsClientId=client)[2] != pb.JOINT_FIXED
    ]
    yield client, body, movable
    pb.disconnect(client)


@pytest.fixture(scope='module')
def pin_model() -> tuple[pin.Model, pin.Data]:
    model = pin.buildModelFromUrdf(str(URDF))
    return model, model.createData()


def random_configs(model: pin.Model, count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(model.lowerPositionLimit, model.upperPositionLimit) for _ in range(count)]


def test_joints_match_yaml(spec: dict, urdf_root: ET.Element) -> None:
    """Every YAML joint is in the URDF with the same type, parent, child, origin, axis, limits."""
    joints = {j.get('name'): j for j in urdf_root.findall('joint')}
    for js in spec['joints']:
        el = joints[js['name']]
        kind = js.get('type', 'revolute')
        assert el.get('type') == kind
        assert el.find('parent').get('link') == js['parent']  # type: ignore[union-attr]
        assert el.find('child').get('link') == js['child']  # type: ignore[union-attr]
        origin = el.find('origin')
        assert origin is not None
        np.testing.assert_allclose(floats(origin.get('xyz')), js['xyz'], rtol=REL, atol=1e-12)
        np.testing.assert_allclose(floats(origin.get('rpy')), js['rpy'], rtol=REL, atol=1e-12)
        if kind != 'revolute':
            continue
        np.testing.assert_allclose(floats(el.find('axis').get('xyz')), js['axis'])  # type: ignore[union-attr]
        limit = el.find('limit')
        assert limit is not None
        for key in ('lower', 'upper', 'effort', 'velocity'):
            assert float(limit.get(key)) == pytest.approx(float(js[key]), rel=REL), key  # type: ignore[arg-type]
        dynamics = el.find('dynamics')
        assert dynamics is not None
        assert float(dynamics.get('damping')) == pytest.approx(js['damping'], rel=REL)  # type: ignore[arg-type]
    # The URDF's own additions: the world mount and nothing else.
    assert set(joints) == {j['name'] for j in spec['joints']} | {'torso_mount'}


def test_links_match_yaml(spec: dict, urdf_root: ET.Element) -> None:
    """Every link has an <inertial>; massive YAML links carry the YAML mass, COM and inertia."""
    links = {link.get('name'): link for link in urdf_root.findall('link')}
    assert set(links) == set(spec['links']) | {'world', spec['base_link']}
    for name, link in links.items():
        inertial = link.find('inertial')
        assert inertial is not None, f'link {name} has no inertial element'
        mass = float(inertial.find('mass').get('value'))  # type: ignore[union-attr,arg-type]
        assert mass > 0.0, f'link {name}: pybullet needs a positive mass'
        if name not in spec['links'] or float(spec['links'][name]['mass']) == 0.0:
            continue
        ls = spec['links'][name]
        assert mass == pytest.approx(ls['mass'], rel=REL)
        origin = inertial.find('origin')
        assert origin is not None
        np.testing.assert_allclose(floats(origin.get('xyz')), ls['com'], rtol=REL, atol=1e-15)
        np.testing.assert_array_equal(floats(origin.get('rpy')), np.zeros(3))
        el = inertial.find('inertia')
        assert el is not None
        values = [float(el.get(k)) for k in ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz')]  # type: ignore[arg-type]
        np.testing.assert_allclose(values, ls['inertia'], rtol=REL, atol=1e-15)


def test_pinocchio_reads_yaml_inertia(spec: dict, pin_model: tuple[pin.Model, pin.Data]) -> None:
    """Pinocchio's bodies carry the YAML masses (the URDF is parsed as intended)."""
    model, _ = pin_model
    assert [model.names[i] for i in range(1, model.njoints)] == ARM_JOINTS
    total = sum(float(link['mass']) for link in spec['links'].values())
    arm_mass = sum(inertia.mass for inertia in model.inertias[1:])
    # The massless tool frame r_ball_tip gets 1e-6 kg in the URDF.
    assert arm_mass == pytest.approx(total + 1e-6, rel=1e-12)


def test_mass_matrix_matches_pybullet(
    pin_model: tuple[pin.Model, pin.Data], bullet: tuple[int, int, list[int]]
) -> None:
    """CRBA's A(q) equals pybullet's calculateMassMatrix to 1e-9 at random configurations."""
    model, data = pin_model
    client, body, movable = bullet
    assert len(movable) == model.nv
    for q in random_configs(model, N_CONFIGS, seed=1):
        a_pin = pin.crba(model, data, q)
        a_pin = np.triu(a_pin) + np.triu(a_pin, 1).T
        a_bullet = np.array(pb.calculateMassMatrix(body, q.tolist(), physicsClientId=client))
        np.testing.assert_allclose(a_pin, a_bullet, rtol=0.0, atol=1e-9 * np.abs(a_bullet).max())


def test_gravity_matches_pybullet(
    pin_model: tuple[pin.Model, pin.Data], bullet: tuple[int, int, list[int]]
) -> None:
    """g(q) = RNEA(q, 0, 0) equals pybullet's inverse dynamics at zero velocity, acceleration."""
    model, data = pin_model
    client, body, _ = bullet
    zero = [0.0] * model.nv
    largest = 0.0
    for q in random_configs(model, N_CONFIGS, seed=2):
        g_pin = pin.computeGeneralizedGravity(model, data, q)
        g_bullet = np.array(
            pb.calculateInverseDynamics(body, q.tolist(), zero, zero, physicsClientId=client)
        )
        np.testing.assert_allclose(
            g_pin, g_bullet, rtol=0.0, atol=1e-9 * max(1.0, np.abs(g_bullet).max())
        )
        largest = max(largest, float(np.abs(g_bullet).max()))
    assert largest > 1.0  # gravity really was on in the bullet world


def test_inverse_dynamics_matches_pybullet(
    pin_model: tuple[pin.Model, pin.Data], bullet: tuple[int, int, list[int]]
) -> None:
    """RNEA(q, v, a) equals pybullet's calculateInverseDynamics with velocity and acceleration."""
    model, data = pin_model
    client, body, _ = bullet
    rng = np.random.default_rng(3)
    for q in random_configs(model, N_CONFIGS, seed=3):
        v, a = rng.uniform(-2.0, 2.0, model.nv), rng.uniform(-5.0, 5.0, model.nv)
        tau_pin = pin.rnea(model, data, q, v, a)
        tau_bullet = np.array(
            pb.calculateInverseDynamics(
                body, q.tolist(), v.tolist(), a.tolist(), physicsClientId=client
            )
        )
        np.testing.assert_allclose(
            tau_pin, tau_bullet, rtol=0.0, atol=1e-9 * max(1.0, np.abs(tau_bullet).max())
        )


def test_generator_reproduces_committed_file(
    gen_urdf: ModuleType, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """gen_urdf.main(), aimed at a temp path, rewrites the committed URDF byte for byte."""
    target = tmp_path / 'urdf' / 'coman_plus_right_arm.urdf'
    monkeypatch.setattr(gen_urdf, 'TARGET', target)
    monkeypatch.setattr(gen_urdf, 'ROOT', tmp_path)  # main() prints TARGET relative to ROOT
    gen_urdf.main()
    assert target.read_bytes() == URDF.read_bytes()
    # build() alone gives the same text, so the committed file is a pure function of the YAML.
    assert gen_urdf.build(yaml.safe_load(SPEC.read_text())) == URDF.read_text()
