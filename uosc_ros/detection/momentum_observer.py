"""Generalized-momentum residual (De Luca & Mattone, ICRA 2003), exact for the emulator's step.

Continuous form: with p = A(q) q̇ and ṗ = τ + τ_d + C(q, q̇)ᵀq̇ − g(q), the residual

    r(t) = K (p(t) − p(0) − ∫₀ᵗ (τ + Cᵀq̇ − g + r) ds)        obeys    ṙ = K (τ_d − r),

a first-order low-pass of every torque τ_d that was not commanded (an external wrench Jᵀ F,
the missing torque (α − 1) τ_i of a failed actuator, friction, model error), from q, q̇ and
the commanded τ only: no acceleration, no differentiation.

Discrete form used here. The emulator (``uosc_ros.emulator``) steps, while no joint limit
acts, exactly as semi-implicit Euler on eq. 1 of the paper:

    v_{k+1} = v_k + dt A_k⁻¹ (τ_k + τ_d,k − h_k),    q_{k+1} = q_k + dt v_{k+1},

with A_k = A(q_k) and h_k = b(q_k, v_k) + g(q_k). Multiplying by A_k gives, for that
integrator and without approximation,

    d_k := A_k (v_{k+1} − v_k) / dt − τ_k + h_k = τ_d,k                       (1)

and the residual is the first-order filter of it,

    r_{k+1} = r_k + K dt (d_k − r_k),                                          (2)

which is the recursion of r_{k+1} = K [Σ_{j≤k} A_j (v_{j+1} − v_j) − dt Σ_{j≤k} (τ_j − h_j
+ r_j)], the continuous form with dp − Ȧq̇ dt in place of dp: since Ȧ = C + Cᵀ, moving Ȧq̇
to the integrand turns τ + Cᵀq̇ − g into τ − Cq̇ − g = τ − h, and the momentum increment at
the step's own inertia, A_j (v_{j+1} − v_j), is what the integrator makes exact. (The
continuous form discretised with p_{k+1} − p_k and Cᵀq̇ carries an O(dt) error, which
test_momentum_observer shows.) So r = (a / (z − 1 + a)) τ_d with
a = K dt ∈ (0, 1]: unity DC gain, time constant ≈ 1/K, and a = 1 gives r_{k+1} = τ_d,k,
the disturbance itself one step late. The summed form never divides a noisy velocity by dt:
with white velocity noise σ_v the residual's noise is ≈ K σ_v times the rows of A.

``MomentumObserver.update`` takes the ``RobotState`` the controller has just filled for the
new measurement (q_{k+1}, v_{k+1}, A_{k+1}, h_{k+1}) and the torque commanded at the previous
tick (τ_k); it keeps A_k, h_k, v_k from the previous call, so it does no dynamics of its own.
The filtered command c_{k+1} = c_k + K dt (τ_k − c_k) goes through the same filter as r, so
a missing fraction of a joint's command shows as r_i = (α − 1) c_i (used by the isolation).
"""

from __future__ import annotations

import numpy as np

from uosc_ros.errors import MalformedInputError
from uosc_ros.types import RobotState


class MomentumObserver:
    """Per-joint residual r [N·m] of eq. (2) of the module docstring; preallocated.

    :param nv: number of joints k.
    :param gain: K [1/s], one gain for every joint (the isolation relies on the residual of
        every joint going through the same filter, so its pattern holds in transients).
    :param dt: control period = physics step [s]; 0 < K dt ≤ 1.
    """

    def __init__(self, nv: int, gain: float, dt: float) -> None:
        if nv <= 0:
            raise MalformedInputError(f'nv must be positive, got {nv}')
        if not (dt > 0.0 and 0.0 < gain * dt <= 1.0):
            raise MalformedInputError(f'need dt > 0 and 0 < K dt <= 1, got K={gain}, dt={dt}')
        self.nv = nv
        self.gain = float(gain)
        self.dt = float(dt)
        self._a = self.gain * self.dt
        self.residual = np.zeros(nv)  # r_k [N·m]
        self.disturbance = np.zeros(nv)  # d_{k−1} of eq. (1), unfiltered [N·m]
        self.command_filtered = np.zeros(nv)  # c_k, the command through the same filter
        self.inertial = np.zeros(nv)  # A_k (v_{k+1} − v_k) / dt of the last update [N·m]
        self.inertial_filtered = np.zeros(nv)  # the same through the same filter [N·m]
        self._A = np.zeros((nv, nv))  # A, h, v of the previous measurement
        self._h = np.zeros(nv)
        self._v = np.zeros(nv)
        self._dv = np.zeros(nv)
        self._tmp = np.zeros(nv)
        self._primed = False
        self.ticks = 0  # updates since reset that produced a residual

    @property
    def primed(self) -> bool:
        """Whether a previous measurement is stored (the next update gives a residual)."""
        return self._primed

    def reset(self) -> None:
        """Forget the history: r = c = 0, the next update only stores its state."""
        self.residual[:] = 0.0
        self.disturbance[:] = 0.0
        self.command_filtered[:] = 0.0
        self.inertial_filtered[:] = 0.0
        self._primed = False
        self.ticks = 0

    def skip(self, state: RobotState) -> None:
        """Take ``state`` as the base of the next increment without a residual from it: r
        and c hold over the interval before it (a sample whose torque is not known)."""
        np.copyto(self._A, state.A)
        np.copyto(self._h, state.h)
        np.copyto(self._v, state.v)
        self._primed = True

    def update(self, state: RobotState, tau_prev: np.ndarray, steps: int = 1) -> np.ndarray:
        """Advance by one tick and return the residual r_{k+1} (the observer's own array).

        :param state: the state of the new measurement, filled by ``RobotModel.update``.
        :param tau_prev: the torque commanded at the previous tick, τ_k [N·m] (k,); ignored
            on the first call after a reset, which only stores ``state``.
        :param steps: physics steps n ≥ 1 since the previous measurement (measurements
            dropped on the way): eq. (1) over n dt with τ held, d = A_k (v_{k+n} − v_k) /
            (n dt) − τ_k + h_k (exact for n = 1, O(n dt) otherwise), and eq. (2) for an
            input held n steps, r ← r + (1 − (1 − K dt)ⁿ)(d − r).
        :raises MalformedInputError: ``tau_prev`` of the wrong shape or not finite (the
            observer is left as it was).
        """
        if self._primed:
            tau = np.asarray(tau_prev, dtype=float)
            if tau.shape != (self.nv,) or not np.isfinite(tau).all():
                raise MalformedInputError(
                    f'tau_prev must be {self.nv} finite values, got {np.asarray(tau_prev)}'
                )
            d, tmp = self.disturbance, self._tmp
            a = self._a if steps == 1 else 1.0 - (1.0 - self._a) ** steps
            np.subtract(state.v, self._v, out=self._dv)
            inertial = self.inertial
            np.dot(self._A, self._dv, out=inertial)
            inertial /= self.dt * steps
            np.subtract(inertial, tau, out=d)
            d += self._h  # d_k = A_k (v_{k+1} − v_k)/dt − τ_k + h_k, eq. (1)
            np.subtract(d, self.residual, out=tmp)
            tmp *= a
            self.residual += tmp  # r_{k+1} = r_k + K dt (d_k − r_k), eq. (2)
            np.subtract(tau, self.command_filtered, out=tmp)
            tmp *= a
            self.command_filtered += tmp
            np.subtract(inertial, self.inertial_filtered, out=tmp)
            tmp *= a
            self.inertial_filtered += tmp
            self.ticks += 1
        np.copyto(self._A, state.A)
        np.copyto(self._h, state.h)
        np.copyto(self._v, state.v)
        self._primed = True
        return self.residual
