"""Settings of the emulated arm: model mismatch, parameters and parameter files."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from uosc_ros.config import COMAN_JOINTS, read_ros_parameters
from uosc_ros.config.spec import FieldSpec, field_spec, spec
from uosc_ros.errors import ConfigError
from uosc_ros.resources import config_path, urdf_path


@dataclass(frozen=True)
class ModelMismatch:
    """Differences between the emulated arm and the controller's nominal model (all off).

    :param mass_scale_spread: s; each link's mass and inertia are scaled by one factor
        drawn from U(1 − s, 1 + s), 0 ≤ s < 1.
    :param joint_damping: viscous joint friction [N·m·s/rad], one value or one per joint.
    :param joint_friction: Coulomb joint friction [N·m], one value or one per joint
        (emulated by a velocity motor with target 0 and that maximum force).
    :param encoder_noise: standard deviation of the measured joint positions [rad].
    :param velocity_noise: standard deviation of the measured velocities [rad/s]; negative
        means derived from a finite difference of two noisy readings, √2·encoder_noise/dt.
    :param seed: seed of the mass draw and of the noise (same seed, same numbers).
    """

    mass_scale_spread: float = spec(
        0.0, "spread s of each link's mass scale U(1 − s, 1 + s)", low=0.0, high=1.0,
        open_high=True,
    )  # fmt: skip
    joint_damping: float | tuple[float, ...] = spec(
        0.0, 'viscous joint friction (one value or one per joint)', 'N·m·s/rad', low=0.0
    )
    joint_friction: float | tuple[float, ...] = spec(
        0.0, 'Coulomb joint friction (one value or one per joint)', 'N·m', low=0.0
    )
    encoder_noise: float = spec(
        0.0, 'standard deviation of the measured joint positions', 'rad', low=0.0
    )
    velocity_noise: float = spec(
        -1.0, 'standard deviation of the measured velocities; < 0: √2·encoder_noise/dt', 'rad/s'
    )
    seed: int = spec(0, 'seed of the mass draw and of the noise')

    def validate(self) -> ModelMismatch:
        """Raise ``ConfigError`` on an invalid value; return self."""
        if not 0.0 <= self.mass_scale_spread < 1.0:
            raise ConfigError('mass_scale_spread must be in [0, 1)')
        if self.encoder_noise < 0.0:
            raise ConfigError('encoder_noise must be non-negative')
        for name in ('joint_damping', 'joint_friction'):
            if np.any(np.asarray(getattr(self, name), dtype=float) < 0.0):
                raise ConfigError(f'{name} must be non-negative')
        return self


def check_fraction(fraction: float) -> float:
    """Return ``fraction`` or raise ``ConfigError`` unless it is finite and in [0, 1]."""
    if not 0.0 <= fraction <= 1.0:  # False for NaN too
        raise ConfigError(f'failed torque fraction must be in [0, 1], got {fraction}')
    return float(fraction)


@dataclass(frozen=True)
class EmulatorConfig:
    """Settings of the emulated arm.

    :param urdf: URDF path; empty means the packaged COMAN+ right arm.
    :param joints: the actuated joints, in the order of every array.
    :param ee_link: link whose frame origin is the end effector.
    :param dt: physics step [s].
    :param gravity: magnitude of gravity along −z of the world frame [m/s²].
    :param initial_q: start configuration [rad]; empty means zeros.
    :param watchdog_steps: consecutive steps without a fresh command after which the
        brakes engage; 0 disables the watchdog.
    :param mismatch: model mismatch (off by default).
    :param failed_torque_fraction: torque a failed joint still applies, as a fraction of its
        saturated command, in [0, 1]; 0.0 (default) is free-swinging. ``fail_joint`` may
        override it per failure.
    """

    urdf: str = spec('', 'URDF file; empty: the packaged COMAN+ right arm')
    joints: tuple[str, ...] = spec(COMAN_JOINTS, 'the actuated joints, in the order of arrays')
    ee_link: str = spec('RBall', 'link whose frame origin is the end effector')
    dt: float = spec(1e-3, 'physics step', 's', low=0.0, open_low=True)
    gravity: float = spec(9.81, 'magnitude of gravity along −z of the world frame', 'm/s²')
    initial_q: tuple[float, ...] = spec((), 'start configuration; zeros: the zero posture', 'rad')
    watchdog_steps: int = spec(
        20, 'steps without a fresh command before the brakes engage; 0: no watchdog', low=0
    )
    mismatch: ModelMismatch = field(default_factory=ModelMismatch)
    failed_torque_fraction: float = spec(
        0.0, 'torque a failed joint still applies, x its saturated command; 0: free swing',
        low=0.0, high=1.0,
    )  # fmt: skip

    def resolved_urdf(self) -> Path:
        """The URDF path, the packaged one when ``urdf`` is empty."""
        return Path(self.urdf) if self.urdf else urdf_path()

    def validate(self) -> EmulatorConfig:
        """Raise ``ConfigError`` on an invalid value; return self."""
        if self.dt <= 0.0:
            raise ConfigError('dt must be positive')
        if self.watchdog_steps < 0:
            raise ConfigError('watchdog_steps must be non-negative')
        if self.initial_q and len(self.initial_q) != len(self.joints):
            raise ConfigError(f'initial_q must be empty or have {len(self.joints)} entries')
        check_fraction(self.failed_torque_fraction)
        self.mismatch.validate()
        for name in ('joint_damping', 'joint_friction'):
            value = getattr(self.mismatch, name)
            if np.ndim(value) != 0 and len(value) != len(self.joints):
                raise ConfigError(f'{name} must be one value or {len(self.joints)} values')
        return self


NODE_NAME = 'arm_emulator'


def emulator_parameter_defaults(joints: Sequence[str] = COMAN_JOINTS) -> dict[str, Any]:
    """Flat parameters (ROS parameter names) of a default ``EmulatorConfig``.

    Lists are never empty (ROS cannot type an empty list): ``initial_q`` defaults to zeros.
    """
    cfg, mm = EmulatorConfig(joints=tuple(joints)), ModelMismatch()
    return {
        'urdf': cfg.urdf,
        'joints': list(cfg.joints),
        'ee_link': cfg.ee_link,
        'dt': cfg.dt,
        'gravity': cfg.gravity,
        'initial_q': [0.0] * len(cfg.joints),
        'watchdog_steps': cfg.watchdog_steps,
        'failed_torque_fraction': cfg.failed_torque_fraction,
        'mass_scale_spread': mm.mass_scale_spread,
        'joint_damping': float(mm.joint_damping),  # type: ignore[arg-type]
        'joint_friction': float(mm.joint_friction),  # type: ignore[arg-type]
        'encoder_noise': mm.encoder_noise,
        'velocity_noise': mm.velocity_noise,
        'mismatch_seed': mm.seed,
    }


# The flat parameter names of ModelMismatch's fields (the others are their own names).
MISMATCH_PARAMETERS = {'seed': 'mismatch_seed'}


def emulator_parameter_specs() -> dict[str, FieldSpec]:
    """Parameter name → :class:`~uosc_ros.config.spec.FieldSpec` of every parameter of
    :func:`emulator_parameter_defaults`, from the dataclass fields' metadata."""
    specs: dict[str, FieldSpec] = {}
    for cls, names in ((EmulatorConfig, {}), (ModelMismatch, MISMATCH_PARAMETERS)):
        for f in fields(cls):
            found = field_spec(f)
            if found is not None:
                specs[names.get(f.name, f.name)] = found
    return specs


def emulator_config_from_mapping(params: Mapping[str, Any]) -> EmulatorConfig:
    """Build an ``EmulatorConfig`` from flat parameters; unknown keys are an error.

    ``joint_damping`` and ``joint_friction`` may be one value or one per joint.
    """
    known = emulator_parameter_defaults()
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise ConfigError(f'unknown emulator parameters {unknown}; known: {sorted(known)}')
    p = {**known, **params}

    def scalar_or_tuple(value: Any) -> float | tuple[float, ...]:
        return float(value) if np.ndim(value) == 0 else tuple(float(x) for x in value)

    try:
        mismatch = ModelMismatch(
            mass_scale_spread=float(p['mass_scale_spread']),
            joint_damping=scalar_or_tuple(p['joint_damping']),
            joint_friction=scalar_or_tuple(p['joint_friction']),
            encoder_noise=float(p['encoder_noise']),
            velocity_noise=float(p['velocity_noise']),
            seed=int(p['mismatch_seed']),
        )
        joints = tuple(str(j) for j in p['joints'])
        initial_q = tuple(float(x) for x in p['initial_q'])
        config = EmulatorConfig(
            urdf=str(p['urdf']),
            joints=joints,
            ee_link=str(p['ee_link']),
            dt=float(p['dt']),
            gravity=float(p['gravity']),
            initial_q=initial_q if 'initial_q' in params else (),
            watchdog_steps=int(p['watchdog_steps']),
            failed_torque_fraction=float(p['failed_torque_fraction']),
            mismatch=mismatch,
        )
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'invalid emulator parameter: {exc}') from exc
    return config.validate()


def load_emulator_config(path: str | Path | None = None, **overrides: Any) -> EmulatorConfig:
    """Load ``config/emulator.yaml`` (or ``path``), keep the backend's keys, apply overrides.

    Node-only keys of the file (``clock_mode``, publishing periods) are ignored here.
    """
    params = read_ros_parameters(path or config_path('emulator.yaml'), NODE_NAME)
    known = emulator_parameter_defaults()
    params = {k: v for k, v in params.items() if k in known}
    params.update(overrides)
    return emulator_config_from_mapping(params)
