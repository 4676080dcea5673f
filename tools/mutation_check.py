"""Break each guarded fallback path on purpose, run the test that guards it, restore.

Every mutation below replaces one exact piece of the package's code (it must occur exactly
once) by a broken version, runs the named tests, and restores the file byte for byte
whatever happens. A mutation is *caught* when the tests fail; a mutation they pass is a
test that cannot see its path break. Prints a Markdown table (docs/testing.md).

    python tools/mutation_check.py                  # all of them (minutes: slow tests)
    python tools/mutation_check.py --only worker    # those whose name contains 'worker'
    python tools/mutation_check.py --list

Run it from a clean checkout: the files are restored, but a crash of this script between a
mutation and its restore would leave one broken file (``git checkout -- <file>``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutation:
    """One deliberate break: ``old`` → ``new`` in ``path``, guarded by ``tests``."""

    name: str
    path: str  # relative to the repository
    old: str
    new: str
    tests: tuple[str, ...]  # pytest node ids


SUP = 'uosc_ros/supervision/supervisor.py'
DQP = 'uosc_ros/dynamics_qp/solver.py'
ROLL = 'uosc_ros/reactions/rollout.py'
WORKER = 'uosc_ros/reactions/worker.py'
ARM = 'uosc_ros/emulator/arm.py'
T_SUP = 'test/test_supervisor.py::'
T_DQP = 'test/test_dynamics_qp.py::'
T_PLAN = 'test/test_fault_plan.py::'
T_WORKER = 'test/test_reaction_worker.py::'
T_EMU = 'test/test_emulator.py::'

MUTATIONS = (
    Mutation(
        'supervisor: no latch on a non-finite torque',
        SUP,
        '            self._latch(Latch(LatchCause.NON_FINITE_TORQUE))',
        '            pass',
        (T_SUP + 'test_non_finite_torque_latches_until_reset',),
    ),
    Mutation(
        "supervisor: ramped command keeps the law's prediction",
        SUP,
        '        if self._changed:  # tau != output.tau',
        '        if False:  # tau != output.tau',
        (T_SUP + 'test_ramped_command_has_the_prediction_of_the_ramped_torque',),
    ),
    Mutation(
        'supervisor: tick_missed lets exceptions out',
        SUP,
        '        except Exception as exc:\n            self._latch',
        '        except ZeroDivisionError as exc:\n            self._latch',
        (T_SUP + 'test_exception_while_stale_latches_the_safe_command',),
    ),
    Mutation(
        'supervisor: safe fallback without its safe-torque guard',
        SUP,
        '        except Exception:\n            target = np.zeros(self.k)',
        '        except ZeroDivisionError:\n            target = np.zeros(self.k)',
        (T_SUP + 'test_safe_fallback_survives_its_own_failures',),
    ),
    Mutation(
        'supervisor: safe fallback without its ramp guard',
        SUP,
        '        except Exception:\n            tau = np.zeros(self.k)',
        '        except ZeroDivisionError:\n            tau = np.zeros(self.k)',
        (T_SUP + 'test_safe_fallback_survives_its_own_failures',),
    ),
    Mutation(
        'dynamics QP: an unconverged solve is used',
        DQP,
        '        if not result.found:\n            return None',
        '        if False:\n            return None',
        (T_DQP + 'test_solver_failure_falls_back_to_the_safe_torque',),
    ),
    Mutation(
        'dynamics QP: no shape check',
        DQP,
        '        if x_dd_ref.shape != (N_TASK,) or q_dd_null.shape != (self.k,):',
        '        if False:',
        (T_DQP + 'test_malformed_references_fall_back_without_raising',),
    ),
    Mutation(
        'dynamics QP: no guard on unconvertible references',
        DQP,
        '        except (TypeError, ValueError):  # not numbers at all',
        '        except ZeroDivisionError:  # not numbers at all',
        (T_DQP + 'test_malformed_references_fall_back_without_raising',),
    ),
    Mutation(
        'dynamics QP: build errors escape',
        DQP,
        '        except Exception as exc:  # anything else malformed',
        '        except ZeroDivisionError as exc:  # anything else malformed',
        (T_DQP + 'test_build_error_falls_back_to_the_safe_torque',),
    ),
    Mutation(
        'dynamics QP: a non-finite safe torque is returned',
        DQP,
        '        if not np.all(np.isfinite(tau)):\n            tau = np.zeros(k)',
        '        if False:\n            tau = np.zeros(k)',
        (T_DQP + 'test_non_finite_safe_torque_becomes_zero_torque',),
    ),
    Mutation(
        'dynamics QP: no back-off of the shortcut',
        DQP,
        '            self._skip_shortcut = SHORTCUT_RETRY - 1',
        '            self._skip_shortcut = 0',
        (T_DQP + 'test_shortcut_backs_off_after_a_failure_and_reset_clears_it',),
    ),
    Mutation(
        'dynamics QP: a pose-task model accepted',
        DQP,
        '        if model.task_dim != N_TASK:',
        '        if False:',
        (T_DQP + 'test_constructor_errors',),
    ),
    Mutation(
        'rollout: impact zeroes the joint alone (no inertia coupling)',
        ROLL,
        '    v[:] = after\n    v[held] = 0.0',
        '    v[held] = 0.0',
        (
            T_PLAN + 'test_stop_impact_on_two_joints_keeps_the_free_joints_momentum',
            T_PLAN + 'test_stop_impacts_are_pinocchios_impulse_dynamics',
        ),
    ),
    Mutation(
        'rollout: stops act one after the other',
        ROLL,
        '        entering = side * after\n        entering[held] = 0.0\n'
        '        if entering.max() <= IMPACT_TOL:',
        '        entering = side * after\n        entering[held] = 0.0\n        if True:',
        (T_PLAN + 'test_stop_impacts_are_pinocchios_impulse_dynamics',),
    ),
    Mutation(
        'rollout: targets sampled a tick late',
        ROLL,
        '        t = t0 + i * dt',
        '        t = t0 + (i + 1) * dt',
        (T_PLAN + 'test_rollout_error_is_the_rms_of_the_sampled_hand_error',),
    ),
    Mutation(
        'rollout: no stop on arrival',
        ROLL,
        '            np.clip(q, lower, upper, out=q)\n            stop_impacts(',
        '            np.clip(q, lower, upper, out=q)\n            (lambda *a: None)(',
        (T_PLAN + 'test_rollout_of_a_free_falling_arm_is_an_independent_integration',),
    ),
    Mutation(
        'policy: a planner error escapes',
        'uosc_ros/reactions/policy.py',
        '        except (ValueError, RuntimeError):\n            return None, None',
        '        except ZeroDivisionError:\n            return None, None',
        (T_PLAN + 'test_a_failed_plan_leaves_the_qp_alone',),
    ),
    Mutation(
        'planner: rk2 and rk3 swapped',
        'uosc_ros/reactions/planner.py',
        "RK_TYPES = {'rk2': 'two', 'rk3': 'three', 'rk4': 'four'}",
        "RK_TYPES = {'rk2': 'three', 'rk3': 'two', 'rk4': 'four'}",
        (T_PLAN + 'test_plan_is_a_rollout_of_its_torques',),
    ),
    Mutation(
        'planner: every knot gets the first target',
        'uosc_ros/reactions/planner.py',
        '            residual.reference = target',
        '            residual.reference = targets[0]',
        (T_PLAN + 'test_plan_with_per_knot_targets_follows_them',),
    ),
    Mutation(
        'worker: a failing reaction kills the worker',
        WORKER,
        '            except Exception:  # a failed reaction is the QP alone',
        '            except ZeroDivisionError:  # a failed reaction is the QP alone',
        (T_WORKER + 'test_a_failing_reaction_is_answered_with_the_qp_alone',),
    ),
    Mutation(
        'worker: a late plan is taken',
        WORKER,
        '        if np.max(np.abs(ref[0] - query.q)) <= self.late_tol:',
        '        if True:',
        (T_WORKER + 'test_a_plan_arriving_late_is_asked_for_again',),
    ),
    Mutation(
        'worker: a moving arm is precomputed',
        WORKER,
        '        if np.max(np.abs(query.v)) > self.v_tol:',
        '        if False:',
        (T_WORKER + 'test_a_moving_arm_is_not_precomputed',),
    ),
    Mutation(
        'worker: close never terminates',
        WORKER,
        '            self._process.terminate()',
        '            pass',
        (T_WORKER + 'test_close_terminates_a_worker_that_does_not_stop',),
    ),
    Mutation(
        'emulator: watchdog_steps = 0 brakes at once',
        ARM,
        '            and self.config.watchdog_steps > 0\n',
        '',
        (T_EMU + 'test_watchdog_off_reuses_the_last_command_forever',),
    ),
    Mutation(
        'emulator: the brakes hold a failed joint too',
        ARM,
        '            actuated = ~self._failed\n',
        '            actuated = np.ones_like(self._failed)\n',
        (T_EMU + 'test_failed_joint_swings_free_under_the_brakes',),
    ),
    Mutation(
        'emulator: no velocity noise',
        ARM,
        '        if self._velocity_noise > 0.0:\n            v +=',
        '        if False:\n            v +=',
        (T_EMU + 'test_velocity_noise_has_its_std',),
    ),
    Mutation(
        'emulator: velocity noise derived without √2',
        ARM,
        '            else np.sqrt(2.0) * mm.encoder_noise / cfg.dt',
        '            else mm.encoder_noise / cfg.dt',
        (T_EMU + 'test_velocity_noise_has_its_std',),
    ),
    Mutation(
        'emulator: negative watchdog_steps accepted',
        'uosc_ros/emulator/config.py',
        '        if self.watchdog_steps < 0:',
        '        if False:',
        (T_EMU + 'test_bad_emulator_settings_are_config_errors',),
    ),
    Mutation(
        'comparison: the TSID environment does not build',
        'scripts/setup_tsid_env.sh',
        'set -euo pipefail\n',
        'set -euo pipefail\necho "broken on purpose" >&2; exit 1\n',
        ('test/test_compare.py::test_failed_joint_torque_is_exactly_zero',),
    ),
)


def run(mutation: Mutation, python: str) -> tuple[str, float, str]:
    """Apply, test, restore; return (outcome, seconds, last line of pytest)."""
    path = ROOT / mutation.path
    original = path.read_bytes()
    text = original.decode()
    if text.count(mutation.old) != 1:
        return 'stale (the code to break is not there once)', 0.0, ''
    start = time.monotonic()
    try:
        path.write_text(text.replace(mutation.old, mutation.new))
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        result = subprocess.run(
            [python, '-m', 'pytest', '-q', '-x', '-p', 'no:cacheprovider', *mutation.tests],
            cwd=ROOT, env=env, capture_output=True, text=True,
        )  # fmt: skip
    finally:
        path.write_bytes(original)
    lines = [ln for ln in result.stdout.splitlines() if ln.strip()]
    summary = lines[-1] if lines else result.stderr.strip()[-200:]
    outcome = {0: 'NOT caught', 1: 'caught'}.get(result.returncode, f'error {result.returncode}')
    return outcome, time.monotonic() - start, summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--only', default='', help='run the mutations whose name contains this')
    parser.add_argument('--list', action='store_true', help='list the mutations and exit')
    args = parser.parse_args(argv)
    chosen = [m for m in MUTATIONS if args.only in m.name]
    if args.list:
        for m in chosen:
            print(f'{m.name}: {m.path} -> {", ".join(m.tests)}')
        return 0
    print('| mutation | file | test | outcome | s |')
    print('| --- | --- | --- | --- | --- |')
    missed = 0
    for m in chosen:
        outcome, seconds, summary = run(m, sys.executable)
        missed += outcome != 'caught'
        tests = ', '.join(t.split('::')[-1] for t in m.tests)
        print(f'| {m.name} | {m.path} | {tests} | {outcome} ({summary}) | {seconds:.0f} |',
              flush=True)  # fmt: skip
    return 1 if missed else 0


if __name__ == '__main__':
    sys.exit(main())
