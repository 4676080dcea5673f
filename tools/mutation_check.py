"""Break the package's guarded paths on purpose, one at a time, and check a test fails.

Every mutation below replaces one exact piece of the package's code (it must occur exactly
once: otherwise it is STALE, the code moved, and the check fails) by a small, realistic
break, and names the tests that must catch it. For each one the check

1. runs its tests on the unmutated code (the baseline): they must pass, none skipped — a
   test that fails or is skipped anyway proves nothing about the mutation;
2. applies the mutation, runs the same tests, and restores the file byte for byte whatever
   happens (an exception, Ctrl-C, SIGTERM);
3. calls the mutation *caught* only when pytest exits 1 with at least one failed test (its
   JUnit report, not the exit code alone). Exit 0 is MISSED: a test that cannot see its path
   break. Anything else — a collection or import error, an error only in a fixture, exit
   2–5, a time-out — is an ERROR, shown with pytest's output: it says nothing either way.

Exit status 0 only when every chosen mutation is caught. Prints a Markdown table
(docs/testing.md has the coverage list).

    python tools/mutation_check.py                  # all of them (about an hour)
    python tools/mutation_check.py --subset ci      # the fast subset CI runs (about 2 min)
    python tools/mutation_check.py --only detector  # those whose id or name contains it
    python tools/mutation_check.py --list           # id, file and tests of each
    python tools/mutation_check.py --markdown       # the same as docs/testing.md's table

Run it on a checkout without uncommitted changes to the mutated files: they are restored,
but only a SIGKILL between a mutation and its restore would leave one broken file
(``git checkout -- <file>``). The pytest runs write no bytecode and keep the mutants'
compiled kernels in a numba cache of their own, so nothing of a mutant outlives it.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutation:
    """One deliberate break: ``old`` → ``new`` in ``path``, to be caught by ``tests``."""

    id: str  # short, unique: --only and the table
    name: str  # what breaks
    path: str  # relative to the repository
    old: str
    new: str
    tests: tuple[str, ...]  # pytest node ids
    ci: bool = False  # in the fast subset (no ROS node, no closed loop of seconds)


SUP = 'uosc_ros/supervision/supervisor.py'
DQP = 'uosc_ros/dynamics_qp/solver.py'
ROLL = 'uosc_ros/reactions/rollout.py'
WORKER = 'uosc_ros/reactions/worker.py'
WHATIF = 'uosc_ros/reactions/what_if.py'
ARM = 'uosc_ros/emulator/arm.py'
JS = 'uosc_ros/supervision/joint_state.py'
ISO = 'uosc_ros/detection/isolation.py'
DET = 'uosc_ros/detection/detector.py'
LOAD = 'uosc_ros/detection/hand_load.py'
DK = 'uosc_ros/detection/kernels.py'
RPL = 'uosc_ros/reactions/recovery_planner.py'
TRACK = 'uosc_ros/core/plan_tracking.py'
TQP = 'uosc_ros/task_qp/problem.py'
TQS = 'uosc_ros/task_qp/solver.py'
EN = 'uosc_ros/nodes/emulator_node.py'
CN = 'uosc_ros/nodes/controller_node.py'
REC = 'uosc_ros/nodes/recorder_node.py'
NCDR = 'uosc_ros/nodes/cdr.py'
RCDR = 'uosc_ros/recording/cdr.py'
RAMP = 'uosc_ros/supervision/ramp.py'
T_SUP = 'test/test_supervisor.py::'
T_DQP = 'test/test_dynamics_qp.py::'
T_PLAN = 'test/test_fault_plan.py::'
T_WORKER = 'test/test_reaction_worker.py::'
T_WHATIF = 'test/test_what_if.py::'
T_EMU = 'test/test_emulator.py::'
T_ISO = 'test/test_fault_isolation.py::'
T_LOAD = 'test/test_hand_load.py::'
RUN_CANDIDATE = (  # FaultIsolator.persist: when a run becomes a candidate
    '            if self._run_length < cfg.persistence or self._run_excess < '
    'cfg.confirmation_excess:'
)
T_RP = 'test/test_reactions_plan.py::'
T_QP = 'test/test_qp.py::'
T_FUZZ = 'test/test_emulator_fuzz.py::'
T_EN = 'test/test_emulator_node.py::'
T_CN = 'test/test_controller_node.py::'
T_REC = 'test/test_recorder_node.py::'
T_CDR = 'test/test_cdr.py::'
T_RR = 'test/test_recovery_reaction.py::'
MUTATIONS = (
    Mutation(
        'sup-nonfinite-latch',
        'supervisor: no latch on a non-finite torque',
        SUP,
        '            self._latch(Latch(LatchCause.NON_FINITE_TORQUE))',
        '            pass',
        (T_SUP + 'test_non_finite_torque_latches_until_reset',),
    ),
    Mutation(
        'sup-ramp-prediction',
        "supervisor: ramped command keeps the law's prediction",
        SUP,
        '        if self._ramp.changed:  # tau != output.tau',
        '        if False:  # tau != output.tau',
        (T_SUP + 'test_ramped_command_has_the_prediction_of_the_ramped_torque',),
    ),
    Mutation(
        'sup-tick-missed-guard',
        'supervisor: tick_missed lets exceptions out',
        SUP,
        '        except Exception as exc:\n'
        '            self._latch(Latch.exception(exc))\n'
        '            return self._safe_fallback(self._input.last_stamp)',
        '        except ZeroDivisionError as exc:\n'
        '            self._latch(Latch.exception(exc))\n'
        '            return self._safe_fallback(self._input.last_stamp)',
        (T_SUP + 'test_exception_while_stale_latches_the_safe_command',),
    ),
    Mutation(
        'sup-fallback-safe-guard',
        'supervisor: safe fallback without its safe-torque guard',
        SUP,
        '        except Exception:\n            target = np.zeros(self.k)',
        '        except ZeroDivisionError:\n            target = np.zeros(self.k)',
        (T_SUP + 'test_safe_fallback_survives_its_own_failures',),
    ),
    Mutation(
        'sup-fallback-ramp-guard',
        'supervisor: safe fallback without its ramp guard',
        SUP,
        '        except Exception:\n            tau = np.zeros(self.k)',
        '        except ZeroDivisionError:\n            tau = np.zeros(self.k)',
        (T_SUP + 'test_safe_fallback_survives_its_own_failures',),
    ),
    Mutation(
        'dqp-unconverged',
        'dynamics QP: an unconverged solve is used',
        DQP,
        '        if not result.found:\n            return None',
        '        if False:\n            return None',
        (T_DQP + 'test_solver_failure_falls_back_to_the_safe_torque',),
    ),
    Mutation(
        'dqp-shape',
        'dynamics QP: no shape check',
        DQP,
        '        if x_dd_ref.shape != (N_TASK,) or q_dd_null.shape != (self.k,):',
        '        if False:',
        (T_DQP + 'test_malformed_references_fall_back_without_raising',),
    ),
    Mutation(
        'dqp-unconvertible',
        'dynamics QP: no guard on unconvertible references',
        DQP,
        '        except (TypeError, ValueError):  # not numbers at all',
        '        except ZeroDivisionError:  # not numbers at all',
        (T_DQP + 'test_malformed_references_fall_back_without_raising',),
    ),
    Mutation(
        'dqp-build-error',
        'dynamics QP: build errors escape',
        DQP,
        '        except Exception as exc:  # anything else malformed',
        '        except ZeroDivisionError as exc:  # anything else malformed',
        (T_DQP + 'test_build_error_falls_back_to_the_safe_torque',),
    ),
    Mutation(
        'dqp-nonfinite-safe',
        'dynamics QP: a non-finite safe torque is returned',
        DQP,
        '        if not np.all(np.isfinite(tau)):\n            tau = np.zeros(k)',
        '        if False:\n            tau = np.zeros(k)',
        (T_DQP + 'test_non_finite_safe_torque_becomes_zero_torque',),
    ),
    Mutation(
        'dqp-shortcut-backoff',
        'dynamics QP: no back-off of the shortcut',
        DQP,
        '            self._skip_shortcut = SHORTCUT_RETRY - 1',
        '            self._skip_shortcut = 0',
        (T_DQP + 'test_shortcut_backs_off_after_a_failure_and_reset_clears_it',),
    ),
    Mutation(
        'dqp-pose-model',
        'dynamics QP: a pose-task model accepted',
        DQP,
        '        if model.task_dim != N_TASK:',
        '        if False:',
        (T_DQP + 'test_constructor_errors',),
    ),
    Mutation(
        'roll-impact-coupling',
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
        'roll-stops-sequential',
        'rollout: stops act one after the other',
        ROLL,
        '        entering = side * after\n        entering[held] = 0.0\n'
        '        if entering.max() <= IMPACT_TOL:',
        '        entering = side * after\n        entering[held] = 0.0\n        if True:',
        (T_PLAN + 'test_stop_impacts_are_pinocchios_impulse_dynamics',),
    ),
    Mutation(
        'roll-targets-late',
        'rollout: targets sampled a tick late',
        ROLL,
        '        t = t0 + i * dt',
        '        t = t0 + (i + 1) * dt',
        (T_PLAN + 'test_rollout_error_is_the_rms_of_the_sampled_hand_error',),
    ),
    Mutation(
        'roll-no-stop',
        'rollout: no stop on arrival',
        ROLL,
        '            np.clip(q, lower, upper, out=q)\n            stop_impacts(',
        '            np.clip(q, lower, upper, out=q)\n            (lambda *a: None)(',
        (T_PLAN + 'test_rollout_of_a_free_falling_arm_is_an_independent_integration',),
    ),
    Mutation(
        'policy-planner-error',
        'policy: a planner error escapes',
        'uosc_ros/reactions/policy.py',
        '        except (ValueError, RuntimeError):\n            return None, None',
        '        except ZeroDivisionError:\n            return None, None',
        (T_PLAN + 'test_a_failed_plan_leaves_the_qp_alone',),
    ),
    Mutation(
        'planner-rk-swap',
        'planner: rk2 and rk3 swapped',
        'uosc_ros/reactions/planner.py',
        "RK_TYPES = {'rk2': 'two', 'rk3': 'three', 'rk4': 'four'}",
        "RK_TYPES = {'rk2': 'three', 'rk3': 'two', 'rk4': 'four'}",
        (T_PLAN + 'test_plan_is_a_rollout_of_its_torques',),
    ),
    Mutation(
        'planner-first-target',
        'planner: every knot gets the first target',
        'uosc_ros/reactions/planner.py',
        '            residual.reference = target',
        '            residual.reference = targets[0]',
        (T_PLAN + 'test_plan_with_per_knot_targets_follows_them',),
    ),
    Mutation(
        'worker-failing-reaction',
        'worker: a failing reaction kills the worker',
        'uosc_ros/reactions/worker_child.py',
        '            except Exception:  # a failed reaction is the QP alone',
        '            except ZeroDivisionError:  # a failed reaction is the QP alone',
        (T_WORKER + 'test_a_failing_reaction_is_answered_with_the_qp_alone',),
    ),
    Mutation(
        'worker-late-plan',
        'worker: a late plan is taken',
        WORKER,
        '        if np.max(np.abs(ref[0] - query.q)) <= self.late_tol:',
        '        if True:',
        (T_WORKER + 'test_a_plan_arriving_late_is_asked_for_again',),
    ),
    Mutation(
        'worker-moving-arm',
        'worker: a moving arm is precomputed',
        WORKER,
        '        if self.moving:  # what-if plans along the motion',
        '        if False:  # what-if plans along the motion',
        (T_WORKER + 'test_a_moving_arm_is_not_precomputed',),
    ),
    Mutation(
        'whatif-never-taken',
        'what-if: a failure while moving never takes a what-if plan',
        WHATIF,
        '    if r is None or r.recovery_plan is None or not moving_before:',
        '    if True:',
        (T_WHATIF + 'test_a_what_if_plan_is_taken_only_while_fresh_near_and_made_while_moving',),
        ci=True,
    ),
    Mutation(
        'whatif-any-age',
        'what-if: a what-if plan of any age is taken',
        WHATIF,
        '    if moving(r.v) and not 0.0 <= query.stamp - r.stamp <= WHATIF_AGE:',
        '    if False:',
        (T_WHATIF + 'test_a_what_if_plan_is_taken_only_while_fresh_near_and_made_while_moving',),
        ci=True,
    ),
    Mutation(
        'whatif-no-skip',
        'what-if: joints whose reaction at rest is the QP alone get what-if plans too',
        WHATIF,
        '            if unactuated.tobytes() not in skip:',
        '            if True:',
        (T_WHATIF + 'test_the_rotation_asks_one_joint_at_a_time_in_turn',),
        ci=True,
    ),
    Mutation(
        'recovery-held-target',
        "recovery: the worker's re-plans keep the target of the session's start",
        'uosc_ros/reactions/recovery_policy.py',
        '        if key in self._held:  # no preview',
        '        if False:  # no preview',
        (T_WHATIF + 'test_a_replan_without_a_preview_aims_at_the_target_it_is_given',),
        ci=True,
    ),
    Mutation(
        'whatif-inline-off',
        'inline recovery: a failure mid-triangle ignores the what-if plans',
        'uosc_ros/reactions/sources.py',
        '                taken = take_what_if(r, query, self.moving)',
        '                taken = None',
        (T_WHATIF + 'test_a_failure_mid_triangle_is_recovered_through_its_what_if_plan',),
    ),
    Mutation(
        'worker-keep-older',
        'worker: a rest job answering late replaces the newer what-if plan',
        WORKER,
        '        if kept is None or kept.stamp <= r.stamp:',
        '        if True:',
        (T_WHATIF + 'test_the_worker_keeps_what_if_plans_along_a_motion_and_a_failure_takes_one',),
    ),
    Mutation(
        'worker-old-timeline',
        'worker: a clock that goes back keeps the old timeline (the rotation stalls)',
        WORKER,
        '        if query.stamp < self._seen:',
        '        if False:',
        (T_WHATIF + 'test_the_worker_keeps_what_if_plans_along_a_motion_and_a_failure_takes_one',),
    ),
    Mutation(
        'restore-no-ramp',
        'supervisor: a restore steps to the law in one tick',
        SUP,
        '        if np.any(before & ~self.core.actuation.unactuated):\n'
        '            self._ramp.start()',
        '        if False:\n            self._ramp.start()',
        (T_RR + 'test_a_restore_after_a_recovery_blends_back_to_the_nominal_law',),
        ci=True,
    ),
    Mutation(
        'ramp-unbounded',
        'supervisor: the rate ramp runs until it catches up, however long',
        RAMP,
        '            if self._ramp_ticks > RAMP_TICKS:',
        '            if False:',
        (T_SUP + 'test_a_ramp_that_cannot_catch_up_hands_over_to_a_blend_that_ends',),
        ci=True,
    ),
    Mutation(
        'det-overspeed-hold',
        'detector: rows are evidence again as soon as an over-speed spell ends',
        ISO,
        '        if arrived.any() or (self._fast and not fast):',
        '        if arrived.any():',
        (T_ISO + 'test_the_end_of_an_over_speed_spell_holds_every_row_for_impact_hold',),
        ci=True,
    ),
    Mutation(
        'detect-unbounded-push',
        'detector: the push test takes the unconstrained force fit and checks its norm',
        DK,
        '    bounded_force(gram, rhs, max_force, force)\n',
        '    solve3(gram, rhs, force)\n'
        '    if np.sqrt(np.sum(force * force)) > max_force:\n'
        '        force[:] = 1e9\n',
        (T_ISO + 'test_a_push_the_rows_barely_see_is_fitted_within_the_force_bound',),
        ci=True,
    ),
    Mutation(
        'worker-rest-dwell',
        "worker: a motion's turning point is precomputed as a rest",
        WORKER,
        '        if query.stamp - self._rest_since < REST_DWELL:',
        '        if False:',
        (T_WORKER + 'test_a_moving_arm_is_not_precomputed',),
    ),
    Mutation(
        'worker-close',
        'worker: close never terminates',
        WORKER,
        '            self._process.terminate()',
        '            pass',
        (T_WORKER + 'test_close_terminates_a_worker_that_does_not_stop',),
    ),
    Mutation(
        'emu-watchdog-off',
        'emulator: watchdog_steps = 0 brakes at once',
        ARM,
        '            and self.config.watchdog_steps > 0\n',
        '',
        (T_EMU + 'test_watchdog_off_reuses_the_last_command_forever',),
    ),
    Mutation(
        'emu-brakes-failed',
        'emulator: the brakes hold a failed joint too',
        ARM,
        '            actuated = ~self._failed\n',
        '            actuated = np.ones_like(self._failed)\n',
        (T_EMU + 'test_failed_joint_swings_free_under_the_brakes',),
    ),
    Mutation(
        'emu-velocity-noise',
        'emulator: no velocity noise',
        ARM,
        '        if self._velocity_noise > 0.0:\n            v +=',
        '        if False:\n            v +=',
        (T_EMU + 'test_velocity_noise_has_its_std',),
    ),
    Mutation(
        'emu-noise-sqrt2',
        'emulator: velocity noise derived without √2',
        ARM,
        '            else np.sqrt(2.0) * mm.encoder_noise / cfg.dt',
        '            else mm.encoder_noise / cfg.dt',
        (T_EMU + 'test_velocity_noise_has_its_std',),
    ),
    Mutation(
        'emu-negative-watchdog',
        'emulator: negative watchdog_steps accepted',
        'uosc_ros/emulator/config.py',
        '        if self.watchdog_steps < 0:',
        '        if False:',
        (T_EMU + 'test_bad_emulator_settings_are_config_errors',),
    ),
    Mutation(
        'tsid-env',
        'comparison: the TSID environment does not build',
        'scripts/setup_tsid_env.sh',
        'set -euo pipefail\n',
        'set -euo pipefail\necho "broken on purpose" >&2; exit 1\n',
        ('test/test_tsid_peer.py::test_the_tsid_environment_sets_up_or_says_why',),
    ),
    # -- the torque guard: exactly 0 on failed joints, finite, within limits -------------------
    Mutation(
        'guard-failed-zero',
        'core guard: a failed joint gets its clipped torque, not 0',
        'uosc_ros/core/guard.py',
        '        out[i] = 0.0 if unactuated[i] else value',
        '        out[i] = value',
        ('test/test_kernels.py::test_guard_kernel_clips_zeroes_and_flags',),
        ci=True,
    ),
    Mutation(
        'guard-non-finite',
        'core guard: a non-finite torque is passed on as finite',
        'uosc_ros/core/guard.py',
        '        if not np.isfinite(tau[i]):\n            return False, False',
        '        if not np.isfinite(tau[i]):\n            pass',
        ('test/test_kernels.py::test_guard_kernel_clips_zeroes_and_flags',),
    ),
    Mutation(
        'guard-saturation-raw',
        'core guard: saturation judged on the clipped torque, not the raw one',
        'uosc_ros/core/guard.py',
        'raw[i] > upper[i] + SATURATION_TOL or raw[i] < lower[i] - SATURATION_TOL',
        'tau[i] > upper[i] + SATURATION_TOL or tau[i] < lower[i] - SATURATION_TOL',
        ('test/test_kernels.py::test_guard_flags_saturation_from_the_raw_torque',),
    ),
    Mutation(
        'ramp-failed-zero',
        'supervisor ramp: a failed joint ramps down instead of dropping to 0',
        'uosc_ros/supervision/ramp.py',
        '        if unactuated[i]:\n            out[i] = 0.0',
        '        if False:\n            out[i] = 0.0',
        (T_SUP + 'test_a_joint_failing_during_a_ramp_gets_exactly_zero',),
    ),
    # -- joint-state and mask validation -------------------------------------------------------
    Mutation(
        'js-duplicate-names',
        'joint state: a repeated joint name accepted',
        JS,
        '            if len(set(names)) != len(names):',
        '            if False:',
        (T_SUP + 'test_bad_joint_state_is_rejected_with_its_reason',),
        ci=True,
    ),
    Mutation(
        'js-velocity-finite',
        'joint state: a non-finite velocity accepted',
        JS,
        '        if not all_finite(self.q, self.v):',
        '        if not all_finite(self.q, self.q):',
        (T_SUP + 'test_bad_joint_state_is_rejected_with_its_reason',),
    ),
    Mutation(
        'js-missing-joints',
        'joint state: a message missing a controlled joint accepted',
        JS,
        '            if len(idx) != self.k:',
        '            if len(idx) < 1:',
        (T_SUP + 'test_bad_joint_state_is_rejected_with_its_reason',),
    ),
    Mutation(
        'js-equal-stamp',
        'joint state: a re-published state (equal stamp) rejected as going backwards',
        JS,
        '        if stamp < self.last_stamp:',
        '        if stamp <= self.last_stamp:',
        (T_SUP + 'test_stamps_must_not_go_backwards',),
    ),
    Mutation(
        'js-rebase-repeat',
        'joint state: a repeated old stamp taken for a restarted driver',
        JS,
        'if candidate is not None and stamp > candidate:',
        'if candidate is not None and stamp >= candidate:',
        (T_SUP + 'test_restarted_source_with_an_earlier_clock_is_accepted_once_stale',),
    ),
    Mutation(
        'js-fast-path-names',
        'joint state: any list of names taken for the last accepted order',
        JS,
        '        same = type(names) is list and names == self._names_seen',
        '        same = type(names) is list and self._names_seen is not None',
        (T_SUP + 'test_names_are_mapped_not_ordered',),
    ),
    Mutation(
        'mask-values',
        'fault mask: values between 0 and 1 accepted',
        'uosc_ros/types.py',
        '        if not np.all((arr == 0.0) | (arr == 1.0)):',
        '        if not np.all((arr >= 0.0) & (arr <= 1.0)):',
        (
            'test/test_osc.py::test_bad_fault_masks_raise',
            T_SUP + 'test_fault_mask_validation_and_next_tick_effect',
        ),  # fmt: skip
        ci=True,
    ),
    Mutation(
        'mask-length',
        'fault mask: any length accepted',
        'uosc_ros/types.py',
        "        if arr.shape != (k,):\n            raise MalformedInputError(f'fault mask",
        "        if arr.ndim != 1:\n            raise MalformedInputError(f'fault mask",
        ('test/test_osc.py::test_bad_fault_masks_raise',),
    ),
    # -- the emulator: command and wrench checks, failed joints --------------------------------
    Mutation(
        'emu-command-check',
        'emulator: a command stored without its length and finiteness check',
        ARM,
        "np.copyto(self._command, joint_vector(tau, self.nv, 'tau'))",
        'np.copyto(self._command, np.asarray(tau, dtype=np.float64))',
        (T_EMU + 'test_invalid_command_rejected_and_previous_kept',),
    ),
    Mutation(
        'emu-failed-torque',
        'emulator: a failed joint applies its whole command',
        ARM,
        'np.multiply(applied, self._torque_gain, out=applied)',
        'np.multiply(applied, 1.0, out=applied)',
        (T_EMU + 'test_failed_joint_gets_exactly_zero',),
        ci=True,
    ),
    Mutation(
        'emu-failed-fraction',
        'emulator: a partial failure applies nothing (the fraction ignored)',
        ARM,
        'self._torque_gain[i] = fraction if failed else 1.0',
        'self._torque_gain[i] = 0.0 if failed else 1.0',
        (T_EMU + 'test_partial_failure_applies_the_fraction',),
    ),
    Mutation(
        'emu-node-command-errors',
        'emulator node: a malformed command escapes the callback',
        EN,
        '            except MalformedInputError as exc:\n                self._rejected += 1',
        '            except KeyError as exc:\n                self._rejected += 1',
        (T_FUZZ + 'test_fuzz_emulator_handlers',),
    ),
    Mutation(
        'emu-node-wrench-frame',
        'emulator node: a wrench in another frame applied',
        EN,
        "        if msg.header.frame_id not in ('', 'world'):",
        '        if False:',
        (T_EN + 'test_a_wrench_in_another_frame_is_rejected',),
    ),
    Mutation(
        'emu-node-wrench-limit',
        'emulator node: a wrench beyond MAX_EXTERNAL_FORCE applied (finiteness checked only)',
        EN,
        'abs(f) <= MAX_EXTERNAL_FORCE for f in',
        "abs(f) < float('inf') for f in",
        (T_FUZZ + 'test_fuzz_emulator_handlers',),
    ),
    Mutation(
        'emu-node-mask-announced',
        'emulator node: the fault mask published although failures are not announced',
        EN,
        '        if not self.announce_faults:\n            mask[:] = 0.0',
        '        if False:\n            mask[:] = 0.0',
        (T_FUZZ + 'test_unannounced_failures_publish_an_all_zero_mask',),
    ),
    # -- the detector's isolation rules --------------------------------------------------------
    Mutation(
        'det-announced-evidence',
        'detector: an announced failure stays evidence',
        ISO,
        'np.logical_or(self.latched, self.announced, out=self._excluded)',
        'np.logical_or(self.latched, self.latched, out=self._excluded)',
        (T_ISO + 'test_announced_and_latched_joints_are_not_evidence',),
        ci=True,
    ),
    Mutation(
        'det-announced-latch',
        'detector: an announced failure is latched too',
        ISO,
        '        if joint < 0 or self.latched[joint] or self.announced[joint]:',
        '        if joint < 0 or self.latched[joint]:',
        (T_ISO + 'test_announced_and_latched_joints_are_not_evidence',),
    ),
    Mutation(
        'det-limit-margin',
        'detector: no limit margin at the lower stop (a joint near it is evidence)',
        ISO,
        'dtype=float) + config.limit_margin',
        'dtype=float) + 0.0 * config.limit_margin',
        (T_ISO + 'test_stops_and_over_speed_block_evidence',),
    ),
    Mutation(
        'det-speed-gate',
        'detector: no speed gate',
        DK,
        '            fast = True',
        '            fast = False',
        (T_ISO + 'test_stops_and_over_speed_block_evidence',),
    ),
    Mutation(
        'det-blocked-release',
        'detector: a joint off its stop is evidence again at once',
        DK,
        '(blocked[i] and outside) or',
        'False or',
        (T_ISO + 'test_stops_and_over_speed_block_evidence',),
    ),
    Mutation(
        'det-persistence',
        'detector: a failure latches on its first tick (no persistence)',
        ISO,
        RUN_CANDIDATE,
        '            if self._run_excess < cfg.confirmation_excess:',
        (T_ISO + 'test_a_failure_latches_after_persistence_ticks_of_the_same_joint',),
        ci=True,
    ),
    Mutation(
        'det-confirm-excess',
        "detector: a run latches without the residual's excess over its threshold",
        ISO,
        RUN_CANDIDATE,
        '            if self._run_length < cfg.persistence:',
        (T_ISO + 'test_a_residual_barely_over_its_threshold_needs_the_confirmation_excess',),
        ci=True,
    ),
    Mutation(
        'det-load-kept',
        'detector: the learnt hand load is left in the decision signal',
        DET,
        '        self.hand_load.remove(self.smoothed, state.J, self.z)',
        '        np.copyto(self.z, self.smoothed)',
        (T_LOAD + 'test_a_load_learnt_in_one_posture_is_taken_out_in_another',),
        ci=True,
    ),
    Mutation(
        'det-load-unseen',
        'detector: the hand load learnt from rows that do not see every direction',
        LOAD,
        'MIN_EIGENVALUE = 2e-3',
        'MIN_EIGENVALUE = 0.0',
        (T_LOAD + 'test_no_load_is_learnt_from_rows_that_do_not_see_every_direction',),
        ci=True,
    ),
    Mutation(
        'det-persistence-run',
        'detector: a run is not restarted when another joint is named',
        ISO,
        '            self._run_joint, self._run_length, self._run_excess = joint, 1, 0.0',
        '            self._run_joint, self._run_length = joint, self._run_length + 1',
        (T_ISO + 'test_a_failure_latches_after_persistence_ticks_of_the_same_joint',),
    ),
    Mutation(
        'det-lost-torque-sign',
        'detector: a torque helping the command taken for a lost one',
        DK,
        '    return missing * command < 0.0 and',
        '    return missing * command != 0.0 and',
        (T_ISO + 'test_a_residual_helping_the_command_is_no_lost_torque',),
    ),
    Mutation(
        'det-isolation-margin',
        'detector: a failure preferred to a push that explains the residual as well',
        DK,
        '        if not push or lead[over] > isolation_lead:',
        '        if True:',
        (T_ISO + 'test_a_push_that_looks_like_a_failure_stays_a_push',),
    ),
    Mutation(
        'det-combined-four-rows',
        "detector: 'force and failure' fits its force on four rows (min_evidence_rows - 1)",
        DK,
        '    if n > min_rows:',
        '    if n >= min_rows:',
        (T_ISO + 'test_force_and_failure_needs_a_force_fitted_on_min_evidence_rows',),
        ci=True,
    ),
    Mutation(
        'det-per-tick-lead',
        'detector: a failure preferred to a push on one tick of a better fit (no sequential lead)',
        DK,
        '            lead[over] = max(lead[over] + misfit - misfit_i - isolation_margin, 0.0)',
        '            lead[over] = max(misfit - misfit_i - isolation_margin, 0.0) * 1e9',
        (T_ISO + 'test_a_failure_a_push_also_explains_must_lead_it_over_consecutive_ticks',),
        ci=True,
    ),
    # -- the recovery planner and plan tracking ------------------------------------------------
    Mutation(
        'rp-torque-box',
        "recovery planner: the failed joints' torque box left open",
        RPL,
        '        return np.where(una, 0.0, -effort), np.where(una, 0.0, effort)',
        '        return -effort, effort',
        (T_RP + 'test_plan_is_a_rollout_ending_at_the_equilibrium',),
    ),
    Mutation(
        'rp-hold-torque',
        'recovery planner: the hold torque not zeroed on the failed joints',
        RPL,
        '        u_e = np.where(una, 0.0, self.model.gravity_torque(q_e))',
        '        u_e = self.model.gravity_torque(q_e)',
        (T_RP + 'test_the_hold_law_after_the_plan_holds_the_equilibrium',),
    ),
    Mutation(
        'rp-stale-gains',
        "recovery planner: an unconverged plan keeps the solver's stale gains",
        RPL,
        'gains = np.array(solver.K) if converged else self._gains(solver)',
        'gains = np.array(solver.K)',
        (T_RP + 'test_a_plan_cut_by_its_iteration_cap_has_the_gains_of_its_own_trajectory',),
    ),
    Mutation(
        'track-failed-zero',
        "plan tracking: the feedback law's torque not zeroed on the failed joints",
        TRACK,
        '        if unactuated[i] > 0.5:\n            out[i] = 0.0',
        '        if unactuated[i] > 1.5:\n            out[i] = 0.0',
        (T_RP + 'test_compiled_feedback_torque_is_zero_on_failed_joints_whatever_the_plan',),
        ci=True,
    ),
    Mutation(
        'track-knot-tol',
        'plan tracking: a knot computed in floating point taken for the end of the one before',
        TRACK,
        'np.floor(s + KNOT_TOL)',
        'np.floor(s)',
        (T_RP + 'test_compiled_feedback_torque_is_the_plans_feedback_clipped',),
    ),
    Mutation(
        'track-end',
        'plan tracking: the last knot extrapolated instead of the hold law after the end',
        TRACK,
        '    if t >= t0 + dt * knots:',
        '    if t > t0 + dt * knots + dt:',
        (T_RP + 'test_compiled_feedback_torque_is_the_plans_feedback_clipped',),
    ),
    Mutation(
        'track-task-bias',
        'plan tracking: the task reference without J̇q̇',
        TRACK,
        '        self._x_dd[:] = state.J @ q_dd + state.jdot_qdot',
        '        self._x_dd[:] = state.J @ q_dd',
        (T_RP + 'test_tracker_reproduces_the_feedback_law_inside_the_limits',),
    ),
    # -- the task QP ---------------------------------------------------------------------------
    Mutation(
        'tqp-shortcut-rows',
        'task QP: the shortcut taken with a torque row violated',
        TQP,
        '        if not (lo[i] <= s <= up[i]):\n            return c, False',
        '        if False:\n            return c, False',
        (T_QP + 'test_the_shortcut_is_refused_when_only_a_torque_row_is_violated',),
        ci=True,
    ),
    Mutation(
        'tqp-shortcut-box',
        'task QP: the shortcut taken outside the box of eq. 31',
        TQP,
        '        if not (box_lb[j] <= x_free[j] <= box_ub[j]):',
        '        if False:',
        (T_QP + 'test_limits_respected_and_unactuated_torque_zero',),
    ),
    Mutation(
        'tqp-rows-tau0',
        'task QP: torque rows without τ₀ (eq. 30 on T ẍ′ alone)',
        TQP,
        '        lo[i] = lower_eff[i] - tau0[i]\n        up[i] = upper_eff[i] - tau0[i]',
        '        lo[i] = lower_eff[i]\n        up[i] = upper_eff[i]',
        (T_QP + 'test_limits_respected_and_unactuated_torque_zero',),
    ),
    Mutation(
        'tqp-non-finite',
        'task QP: a non-finite input sent to the solver',
        TQS,
        "            reason = '' if math.isfinite(total) else 'non_finite_input'",
        "            reason = ''",
        (T_QP + 'test_nan_inputs_give_fallback',),
    ),
    # -- the controller node's callbacks -------------------------------------------------------
    Mutation(
        'node-mask-threshold',
        'controller node: a fault mask thresholded before the supervisor validates it',
        CN,
        '        if not self.supervisor.on_fault_mask(msg.data):',
        '        if not self.supervisor.on_fault_mask(np.asarray(msg.data) > 0.5):',
        (T_FUZZ + 'test_fuzz_controller_node_callbacks',),
    ),
    Mutation(
        'node-target-frame',
        "controller node: ~/target's frame ignored",
        CN,
        "        self._set_target(msg.header.frame_id, (p.x, p.y, p.z), '~/target')",
        "        self._set_target('', (p.x, p.y, p.z), '~/target')",
        (T_CN + 'test_cartesian_interfaces_and_frames',),
    ),
    Mutation(
        'node-target-axes',
        "controller node: ~/target's axes mixed up",
        CN,
        "        self._set_target(msg.header.frame_id, (p.x, p.y, p.z), '~/target')",
        "        self._set_target(msg.header.frame_id, (p.x, p.z, p.y), '~/target')",
        (T_CN + 'test_mode_parameter_services_and_target',),
    ),
    # -- the recorder --------------------------------------------------------------------------
    Mutation(
        'rec-max-rate',
        'recorder: max_rate keeps every message',
        REC,
        '                        self._last_kept[topic] = received',
        '                        pass',
        (T_REC + 'test_max_rate_keeps_one_message_per_interval',),
    ),
    Mutation(
        'rec-flush',
        'recorder: the flush timer does not flush the file',
        REC,
        '        self._drain()\n        self.recording.flush()',
        '        self._drain()',
        (T_REC + 'test_a_killed_recorder_leaves_its_flushed_messages_readable',),
    ),
    Mutation(
        'rec-split',
        'recording: max_file_bytes never splits the file',
        'uosc_ros/recording/mcap_writer.py',
        '        if limit and opened.stream.tell() >= limit:',
        '        if False:',
        ('test/test_recording.py::test_size_splits_are_each_complete_files',),
        ci=True,
    ),
    Mutation(
        'rec-publish-time',
        "recording: a message's publish time replaced by its log time",
        'uosc_ros/recording/mcap_writer.py',
        'sample.log_time_ns if sample.publish_time_ns is None else sample.publish_time_ns',
        'sample.log_time_ns',
        ('test/test_recording.py::test_messages_round_trip_through_rclpy_deserialize',),
    ),
    # -- the CDR codecs ------------------------------------------------------------------------
    Mutation(
        'cdr-truncated',
        'CDR reader: reads past the end of a cut buffer',
        RCDR,
        '        if pos + size > len(self.buf):',
        '        if pos + size > len(self.buf) + 8:',
        (T_CDR + 'test_truncated_buffers_are_rejected',),
        ci=True,
    ),
    Mutation(
        'cdr-big-endian',
        'CDR reader: a big-endian message read as little endian',
        RCDR,
        "            self.order = '>'",
        "            self.order = '<'",
        (T_CDR + 'test_joint_state_decoder_reads_any_message',),
    ),
    Mutation(
        'cdr-fast-path-counts',
        "CDR reader: the fast path trusts the effort array's count",
        NCDR,
        '            if n_vel == n and n_eff == n:',
        '            if n_vel == n:',
        (T_CDR + 'test_joint_state_fast_path_equals_general_path',),
    ),
    Mutation(
        'cdr-string-nul',
        'CDR reader: a string keeps its terminating NUL',
        RCDR,
        "        return (raw if end < 0 else raw[:end]).decode('utf-8', 'replace')",
        "        return raw.decode('utf-8', 'replace')",
        (T_CDR + 'test_joint_state_decoder_reads_any_message',),
    ),
    Mutation(
        'cdr-array-layout',
        'CDR reader: the Float64MultiArray fast path trusts the element count',
        NCDR,
        '            and buf.startswith(self._fixed, HEADER_SIZE)',
        '            and buf.startswith(self._fixed[:8], HEADER_SIZE)',
        (T_CDR + 'test_float64_array_codec_is_rclpy_serialization',),
    ),
    Mutation(
        'cdr-writer-align',
        'CDR writer: alignment counted from the start of the buffer, not the header',
        'uosc_ros/recording/cdr.py',
        '        pad = -(len(self._buf) - HEADER_SIZE) % size',
        '        pad = -len(self._buf) % size',
        ('test/test_cdr_writer.py::test_joint_state',),
        ci=True,
    ),
    Mutation(
        'cdr-writer-string',
        "CDR writer: a string's length without its NUL",
        'uosc_ros/recording/cdr.py',
        '        self.uint32(len(data) + 1)',
        '        self.uint32(len(data))',
        ('test/test_cdr_writer.py::test_joint_state',),
    ),
)


# ----------------------------------------------------------------------------- the engine


@dataclass(frozen=True)
class Report:
    """One pytest run: its exit code, the counts of its JUnit report, its output."""

    returncode: int | None  # None: killed at the time limit
    passed: int
    failed: int  # tests whose call (the test itself) failed
    errors: int  # set-up/tear-down errors, collection errors
    skipped: int
    failures: tuple[str, ...]  # the failed tests' names
    output: str  # stdout + stderr
    seconds: float
    cases: tuple[tuple[str, str], ...] = ()  # (dotted test id, outcome) of every test case

    @property
    def summary(self) -> str:
        """pytest's last line (e.g. '1 failed, 3 passed in 4.2s')."""
        lines = [ln.strip() for ln in self.output.splitlines() if ln.strip()]
        return lines[-1] if lines else ''


JUnit = tuple[int, int, int, int, tuple[str, ...], tuple[tuple[str, str], ...]]


def _junit(path: Path) -> JUnit:
    """(passed, failed, errors, skipped, failed names, (dotted id, outcome) per case) from
    a JUnit XML file; the dotted id is pytest's classname and the test's name without its
    parameters (``test.test_cdr.test_joint_state``)."""
    if not path.exists() or path.stat().st_size == 0:
        return 0, 0, 0, 0, (), ()
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError:
        return 0, 0, 0, 0, (), ()
    counts = {'passed': 0, 'failed': 0, 'error': 0, 'skipped': 0}
    names, cases = [], []
    for case in root.iter('testcase'):
        tags = {child.tag for child in case}
        outcome = (
            'error' if 'error' in tags
            else 'failed' if 'failure' in tags
            else 'skipped' if 'skipped' in tags
            else 'passed'
        )  # fmt: skip
        counts[outcome] += 1
        name = case.get('name', '?')
        if outcome == 'failed':
            names.append(name)
        cases.append((f'{case.get("classname", "")}.{name.split("[")[0]}', outcome))
    # An error outside every test case (collection) is a testsuite-level count.
    for suite in root.iter('testsuite'):
        counts['error'] = max(counts['error'], int(suite.get('errors', '0')))
    return (counts['passed'], counts['failed'], counts['error'], counts['skipped'],
            tuple(names), tuple(cases))  # fmt: skip


def dotted(test_id: str) -> str:
    """A pytest node id as JUnit names it (test/test_a.py::TestB::test_c[1] is
    test.test_a.TestB.test_c)."""
    path, *parts = test_id.split('::')
    return '.'.join([path.removesuffix('.py').replace('/', '.'), *parts]).split('[')[0]


def baseline_problem(tests: tuple[str, ...], report: Report) -> str:
    """'' when every test of ``tests`` ran in ``report`` and passed, else what went wrong."""
    for test in tests:
        want = dotted(test)
        outcomes = {o for case, o in report.cases if case == want or case.startswith(want + '.')}
        if not outcomes:
            return f'{test} did not run'
        if outcomes != {'passed'}:
            return f'{test}: {", ".join(sorted(outcomes))} on the unmutated code'
    return ''


def run_pytest(
    tests: tuple[str, ...], env: dict[str, str], timeout: float, first_failure: bool = True
) -> Report:
    """Run ``tests`` in a fresh pytest process (its own session: a time-out kills the nodes it
    started too) and read its JUnit report; ``first_failure``: stop there (``-x``)."""
    with tempfile.TemporaryDirectory(prefix='uosc_mutation_') as tmp:
        xml = Path(tmp) / 'report.xml'
        args = [sys.executable, '-m', 'pytest', '-q', *(['-x'] if first_failure else []),
                '-rfE', '-p', 'no:cacheprovider', f'--junitxml={xml}', *tests]  # fmt: skip
        start = time.monotonic()
        proc = subprocess.Popen(
            args, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, start_new_session=True,
        )  # fmt: skip
        try:
            output, _ = proc.communicate(timeout=timeout)
            returncode: int | None = proc.returncode
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            output, _ = proc.communicate()
            output += f'\n(killed after {timeout:.0f} s)'
            returncode = None
        except BaseException:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            raise
        seconds = time.monotonic() - start
        passed, failed, errors, skipped, names, cases = _junit(xml)
    return Report(returncode, passed, failed, errors, skipped, names, output, seconds, cases)


def verdict(report: Report) -> str:
    """'passed', 'failed' (exit 1 with a failed test) or 'error' (anything else: a time-out,
    exit 2–5, an exit 1 with only set-up or collection errors)."""
    if report.returncode == 0 and report.failed == 0 and report.errors == 0:
        return 'passed'
    if report.returncode == 1 and report.failed > 0:
        return 'failed'
    return 'error'


def _drop_bytecode(path: Path) -> None:
    """Remove the cached bytecode of ``path``: its mtime is stored to the second, so a
    restore within the second of a mutation of the same size could reuse the mutant's."""
    for pyc in (path.parent / '__pycache__').glob(f'{path.stem}.*.pyc'):
        pyc.unlink(missing_ok=True)


@contextmanager
def mutated(mutation: Mutation) -> Iterator[None]:
    """The file of ``mutation`` with its one change, restored byte for byte on exit."""
    path = ROOT / mutation.path
    original = path.read_bytes()
    text = original.decode()
    try:
        path.write_text(text.replace(mutation.old, mutation.new, 1))
        _drop_bytecode(path)
        yield
    finally:
        path.write_bytes(original)
        _drop_bytecode(path)


def stale(mutation: Mutation) -> str:
    """Why the mutation cannot be applied ('' if it can): its code must occur exactly once,
    and a Python file must still compile once mutated (a syntax error proves nothing)."""
    path = ROOT / mutation.path
    if not path.exists():
        return f'{mutation.path} does not exist'
    text = path.read_text()
    count = text.count(mutation.old)
    if count != 1:
        return f'the code to break occurs {count} times in {mutation.path}, not once'
    if mutation.path.endswith('.py'):
        try:
            compile(text.replace(mutation.old, mutation.new, 1), mutation.path, 'exec')
        except SyntaxError as exc:
            return f'the mutant does not compile: {exc}'
    return ''


def tail(text: str, lines: int = 40) -> str:
    return '\n'.join(text.rstrip().splitlines()[-lines:])


def test_env(numba_cache: Path) -> dict[str, str]:
    """This checkout first on the path; no bytecode written (see _drop_bytecode); the
    mutants' compiled kernels in their own numba cache, never in the user's."""
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get('PYTHONPATH', '')) if p)
    return dict(
        os.environ, PYTHONPATH=path, PYTHONDONTWRITEBYTECODE='1',
        NUMBA_CACHE_DIR=str(numba_cache),
    )  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or '').splitlines()[0])
    parser.add_argument('--only', default='', help='the mutations whose id or name contains this')
    parser.add_argument('--subset', choices=('ci',), help='ci: the fast subset CI runs')
    parser.add_argument('--list', action='store_true', help='list the mutations and exit')
    parser.add_argument(
        '--markdown', action='store_true', help='the coverage table (docs/testing.md) and exit'
    )
    parser.add_argument('--timeout', type=float, default=1200.0,
                        help='seconds one pytest run may take (default 1200)')  # fmt: skip
    args = parser.parse_args(argv)
    chosen = [
        m for m in MUTATIONS
        if (args.only in m.id or args.only in m.name) and (args.subset is None or m.ci)
    ]  # fmt: skip
    if args.markdown:
        print('| id | what breaks | file | caught by | CI |')
        print('| --- | --- | --- | --- | --- |')
        for m in chosen:
            tests = '<br>'.join(f'`{t.removeprefix("test/")}`' for t in m.tests)
            file = m.path.removeprefix('uosc_ros/')
            print(f'| {m.id} | {m.name} | {file} | {tests} | {"yes" if m.ci else ""} |')
        return 0
    if args.list:
        for m in chosen:
            tag = '  [ci]' if m.ci else ''
            print(f'{m.id}: {m.name}{tag}\n    {m.path}\n    -> {" ".join(m.tests)}')
        print(f'{len(chosen)} mutations')
        return 0
    if not chosen:
        print('no mutation chosen', file=sys.stderr)
        return 2

    # Guard the files against a kill between a mutation and its restore (SIGTERM, SIGHUP
    # unwind through the ``finally`` of ``mutated``; only SIGKILL would not).
    def interrupted(signum: int, _frame: object) -> None:
        raise KeyboardInterrupt(f'signal {signum}')

    signal.signal(signal.SIGTERM, interrupted)
    signal.signal(signal.SIGHUP, interrupted)

    start = time.monotonic()
    cache = Path(tempfile.gettempdir()) / f'uosc_ros_mutation_numba_{os.getuid()}'
    env = test_env(cache)
    problems: dict[str, str] = {}  # id -> STALE / BASELINE reason

    for m in chosen:
        why = stale(m)
        if why:
            problems[m.id] = 'STALE'
            print(f'STALE {m.id}: {why}', flush=True)

    # Baseline: every test of the chosen mutations in one run on the unmutated code (one
    # start-up of pytest); each mutation's own tests must have passed, none skipped.
    wanted = tuple(dict.fromkeys(t for m in chosen if m.id not in problems for t in m.tests))
    if wanted:
        report = run_pytest(wanted, env, args.timeout, first_failure=False)
        print(f'baseline of {len(wanted)} tests: {report.summary} ({report.seconds:.0f} s)',
              flush=True)  # fmt: skip
        shown = False
        for m in chosen:
            why = '' if m.id in problems else baseline_problem(m.tests, report)
            if why:
                problems[m.id] = 'BASELINE'
                print(f'BASELINE {m.id}: {why}', flush=True)
                if not shown:
                    print(f'exit {report.returncode}:\n{tail(report.output)}', flush=True)
                    shown = True

    rows = []
    counts = {'caught': 0, 'MISSED': 0, 'ERROR': 0, 'STALE': 0, 'BASELINE': 0}
    for m in chosen:
        if m.id in problems:
            outcome, detail, seconds = problems[m.id], '', 0.0
        else:
            with mutated(m):
                report = run_pytest(m.tests, env, args.timeout)
            seconds = report.seconds
            outcome = {'failed': 'caught', 'passed': 'MISSED', 'error': 'ERROR'}[verdict(report)]
            detail = report.summary
            if outcome == 'caught':
                detail = 'failed: ' + ', '.join(report.failures)
            print(f'{outcome} {m.id} ({detail}, {seconds:.0f} s)', flush=True)
            if outcome == 'ERROR':
                print(f'exit {report.returncode}:\n{tail(report.output)}', flush=True)
        counts[outcome] += 1
        rows.append((m, outcome, detail, seconds))

    print()
    print('| id | mutation | file | tests | outcome | s |')
    print('| --- | --- | --- | --- | --- | --- |')
    for m, outcome, _detail, seconds in rows:
        tests = ', '.join(t.split('/')[-1] for t in m.tests)
        file = m.path.removeprefix('uosc_ros/')
        print(f'| {m.id} | {m.name} | {file} | {tests} | {outcome} | {seconds:.0f} |')
    total = time.monotonic() - start
    print(
        f'\n{len(chosen)} mutations: {counts["caught"]} caught, {counts["MISSED"]} missed, '
        f'{counts["STALE"]} stale, {counts["BASELINE"]} failing unmutated, '
        f'{counts["ERROR"]} errors; {total:.0f} s'
    )
    return 0 if counts['caught'] == len(chosen) else 1


if __name__ == '__main__':
    sys.exit(main())
