"""Compiled kernels (numba) of the steady hand load (``uosc_ros.detection.hand_load``, see
there for the math): its fit with the observability gate, its update and its removal from
the decision signal. The fit's normal equations are the isolation's (``kernels``).
"""

from __future__ import annotations

import numpy as np

from uosc_ros.detection.kernels import K, isolate_example, normal_equations, solve3
from uosc_ros.jit import kernel


def _fit_example() -> tuple[object, ...]:
    z, c, theta, jac, evidence = isolate_example()[:5]
    return z, theta, jac, evidence, 2e-3, np.zeros(3)


@kernel(example=_fit_example)
def hand_force(
    z: np.ndarray,
    theta: np.ndarray,
    jac: np.ndarray,
    evidence: np.ndarray,
    min_eigenvalue: float,
    out: np.ndarray,
) -> bool:
    """The weighted least-squares hand force F̂ = argmin Σ_i∈evidence ((z_i − (Jᵀ F)_i)/θ_i)²
    [N] into ``out``; False (``out`` untouched) unless every direction of F is observed:
    the smallest eigenvalue of the normal matrix J W² Jᵀ at least ``min_eigenvalue``
    [1/N²] (where the evidence rows hardly see a direction, its component of F̂ is the
    residual's noise over √λ_min)."""
    rows = np.flatnonzero(evidence)
    n = rows.size
    gram = np.zeros((3, 3))
    rhs = np.zeros(3)
    normal_equations(z, theta, jac, rows, (np.empty(n), np.empty((3, n)), gram, rhs))
    if np.linalg.eigvalsh(gram)[0] < min_eigenvalue:
        return False
    force = np.zeros(3)
    if not solve3(gram, rhs, force):
        return False
    out[:] = force
    return True


def _load_example() -> tuple[object, ...]:
    z, c, theta, jac, evidence = isolate_example()[:5]
    return z, theta, jac, evidence, (5, 2e-3, 1e-3, 20.0), np.zeros(3), np.zeros(3)


@kernel(example=_load_example)
def learn_load(
    z: np.ndarray,
    theta: np.ndarray,
    jac: np.ndarray,
    evidence: np.ndarray,
    settings: tuple[int, float, float, float],
    load: np.ndarray,
    fit: np.ndarray,
) -> bool:
    """One step of the steady hand load F̄ (``load``, updated) of ``detection.hand_load``
    from the decision signal z (F̄ already out): F̄ += rate · F̂, |F̂| and |F̄| capped at
    ``max_load``, when at least ``min_rows`` evidence rows see every direction
    (:func:`hand_force`); whether it moved. ``fit`` is scratch (3,).

    :param settings: (min_rows, min_eigenvalue [1/N²], rate = dt / T, max_load [N]).
    """
    min_rows, min_eigenvalue, rate, max_load = settings
    if np.count_nonzero(evidence) < min_rows:
        return False
    if not hand_force(z, theta, jac, evidence, min_eigenvalue, fit):
        return False
    size = np.sqrt(fit[0] * fit[0] + fit[1] * fit[1] + fit[2] * fit[2])
    scale = rate * (max_load / size if size > max_load else 1.0)
    for a in range(3):
        load[a] += scale * fit[a]
    size = np.sqrt(load[0] * load[0] + load[1] * load[1] + load[2] * load[2])
    if size > max_load:
        for a in range(3):
            load[a] *= max_load / size
    return True


@kernel(example=lambda: (np.zeros(K), np.zeros((3, K)), np.zeros(3), np.zeros(K)))
def remove_load(z_raw: np.ndarray, jac: np.ndarray, load: np.ndarray, out: np.ndarray) -> None:
    """out = z_raw − Jᵀ F̄ (``jac`` the 3 × k hand Jacobian, ``load`` F̄)."""
    for i in range(z_raw.shape[0]):
        out[i] = z_raw[i] - (jac[0, i] * load[0] + jac[1, i] * load[1] + jac[2, i] * load[2])
