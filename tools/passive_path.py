"""Where can a free-swinging joint go while the hand stays put? (analysis of fail-ShY)

For a start posture and a failed joint, follow the passive joint over its range in both
directions and, at each angle, solve the inverse kinematics of the actuated joints for the
same hand position, starting from the previous solution (continuation) and keeping every
actuated joint ``--margin`` inside its limits. Prints, per direction, the worst hand error
along the way (0 = a path exists that holds the hand exactly) and a few configurations; and
the gravity torque on the passive joint at each, whose sign tells whether gravity drives the
joint along the path or back. Then it looks for static equilibria (hand at the start point,
zero gravity torque on the passive joint) and reports their stability (∂g_i/∂q_i > 0 is
stable with the other joints held).

    python tools/passive_path.py --joint RShYaw
    python tools/passive_path.py --joint RShSag --q0 0.56 -0.2 0 -1 0 0 0

Kinematics and gravity are Pinocchio's on the packaged URDF; the IK is scipy's bounded
least squares. This is a static (kinematic) analysis: it says which reconfigurations exist,
not whether a controller can follow them at the speed gravity imposes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

if __package__ in (None, ''):  # run as a script from a source checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uosc_ros.config import COMAN_JOINTS
from uosc_ros.resources import urdf_path

Q0 = (0.56, -0.2, 0.0, -1.0, 0.0, 0.0, 0.0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--joint', default='RShYaw', choices=COMAN_JOINTS)
    parser.add_argument('--q0', type=float, nargs=7, default=Q0)
    parser.add_argument('--margin', type=float, default=0.02, help='[rad] from each limit')
    parser.add_argument('--steps', type=int, default=100)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args()

    model = pin.buildModelFromUrdf(str(urdf_path()))
    data = model.createData()
    frame = model.getFrameId('RBall')
    f = COMAN_JOINTS.index(args.joint)
    q0 = np.array(args.q0)

    def hand(q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(model, data, q)
        return np.array(data.oMf[frame].translation)

    def gravity(q: np.ndarray) -> np.ndarray:
        return np.array(pin.computeGeneralizedGravity(model, data, q))

    x0 = hand(q0)
    lo = np.delete(model.lowerPositionLimit + args.margin, f)
    hi = np.delete(model.upperPositionLimit - args.margin, f)
    print(f'{args.joint} fails at {q0[f]:+.3f} rad; hand held at {np.round(x0, 3).tolist()} m')
    print(f'gravity torque on it at the start: {gravity(q0)[f]:+.2f} N·m (g_i of eq. 1)')
    for direction in (+1, -1):
        end = model.upperPositionLimit[f] if direction > 0 else model.lowerPositionLimit[f]
        qa = np.clip(np.delete(q0, f), lo, hi)
        worst = 0.0
        print(f'\ntowards {end:+.2f} rad:')
        print('  angle [rad] | hand error [mm] | g_i [N·m] | actuated joints [rad]')
        for n, angle in enumerate(np.linspace(q0[f], end, args.steps + 1)):

            def residual(x: np.ndarray, a: float = angle, prev: np.ndarray = qa) -> np.ndarray:
                return np.r_[(hand(np.insert(x, f, a)) - x0) * 100.0, 1e-2 * (x - prev)]

            qa = least_squares(residual, np.clip(qa, lo, hi), bounds=(lo, hi)).x
            q = np.insert(qa, f, angle)
            error = float(np.linalg.norm(hand(q) - x0))
            worst = max(worst, error)
            if n % (args.steps // 5) == 0:
                print(
                    f'  {angle:+.2f} | {1e3 * error:.3f} | {gravity(q)[f]:+.2f} | '
                    f'{np.round(qa, 2).tolist()}'
                )
        print(f'  worst hand error along the path: {1e3 * worst:.3f} mm')

    rng = np.random.default_rng(args.seed)
    lo_all = model.lowerPositionLimit + args.margin
    hi_all = model.upperPositionLimit - args.margin
    found: list[tuple[float, float, np.ndarray]] = []
    for _ in range(60):
        start = np.clip(q0 + rng.normal(0.0, 0.7, 7), lo_all, hi_all)

        def equilibrium(q: np.ndarray) -> np.ndarray:
            return np.r_[(hand(q) - x0) * 100.0, gravity(q)[f], 1e-3 * (q - q0)]

        q = least_squares(equilibrium, start, bounds=(lo_all, hi_all)).x
        if np.linalg.norm(hand(q) - x0) < 1e-6 and abs(gravity(q)[f]) < 1e-6:
            dq = np.zeros(7)
            dq[f] = 1e-6
            stiffness = (gravity(q + dq)[f] - gravity(q)[f]) / 1e-6
            if all(np.linalg.norm(q - p) > 0.05 for _, _, p in found):
                found.append((float(np.linalg.norm(q - q0)), float(stiffness), q))
    print(f'\nstatic equilibria with the hand at the start point: {len(found)} distinct')
    for dist, stiffness, q in sorted(found, key=lambda e: e[0])[:6]:
        kind = 'stable' if stiffness > 0.0 else 'unstable'
        print(
            f'  {dist:.2f} rad away, ∂g/∂q {stiffness:+.2f} N·m/rad ({kind}): '
            f'{np.round(q, 2).tolist()}'
        )
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
