"""Friction by nonlinear least squares: one CasADi fit over every log of a manifest.

The model is the Eq. 4.13 rig with LuGre friction (Eqs. 4.4-4.6, sigma_0 constant or
sigma_0(z) of Eq. 4.33) exactly as :mod:`servoforge.models.rig` builds it; the discretization
is :mod:`servoforge.identify.nls.steps` (2-stage Radau IIA sub-steps, L-stable, exact
derivatives by CasADi). Every log with ``role = "fit"`` enters one weighted least-squares
problem, each on its own rig configuration.

Residuals, and why they cannot drift
------------------------------------
- Logs on a rig with a fixed load (``K_C > 0``: sine_torque, step_torque,
  position_square_accel, closed_loop_run) give a **position residual** (output error): the rig
  is simulated from the log's first sample at rest (theta measured, omega = 0, the bristles
  carrying T_ref(0) - K_C theta(0) - offset: :func:`.steps.rest_state_function`) with the
  logged torque as input, and the simulated position is compared with the logged one. The gear
  spring K_C holds the motor near T/K_C, so the simulation cannot wander off even under a
  position loop; with ``[fit] horizon = H`` the simulation is restarted every H seconds from
  the measured position and its central-difference velocity while the bristle state is carried
  on (multiple shooting anchored on the measured position, for logs that do not start at rest
  or are too long to trust one simulation).
- Logs on a free rig (``K_C = 0``: the constant-speed runs on the link without its load,
  closed-loop runs of a free axis) give a **torque residual** along the measured motion: the
  velocity and acceleration are central differences of the logged position, the bristle
  state is integrated along that velocity by the same Radau step, and the residual is
  J_m a + K_C theta + T_fr(z, v) - T_logged. Nothing integrates position, so nothing can drift;
  an output-error simulation of a free link is not usable: below v_s the Stribeck slope makes
  the open-loop axis unstable (about 600 1/s for axis B) and the logged loop is not part of
  the model. The bristle state is first integrated for ``preroll`` seconds (0.25 s) along
  the log's first velocity, so that it starts near its steady state (from z = 0 a 5 rpm run
  of axis B needs ~20 ms, 10x the torque noise at its start), and the first ``burn_in``
  seconds are dropped while z forgets what is left of its start.
- A sine_torque log is driven by the least-squares sine (and offset) at its frequency
  through the logged torque (``[fit] sine_input = "fitted"``), not by the logged samples,
  whose noise would be an input error integrated by the sliding rig; the RMS of what the sine
  leaves of the logged torque is reported per log.

- Closed-loop logs (closed_loop_run, position_square_accel) on a rig whose manifest declares
  its loop (``[rig.NAME.loop]``, a PD loop on the logged ``position_ref``) give a **position
  residual through the loop** (prediction error): the rig is simulated whole from rest under
  T = K_P (theta_ref - theta) + K_D (dtheta_ref/dt - omega); the loop holds the simulation on
  the reference, so it cannot drift, and no differentiated position enters a regressor (the
  torque residual's acceleration noise biases J low: errors in variables). A declared P/PI
  cascade (``type = "p-pi"``) is simulated as the drive ran it, sample by sample, its force
  held over each sample (:func:`.steps.cascade_log_function`).

Weights: the residual of log i is divided by s_i, its own noise level. Rule: s_i is the RMS of
the log's residual (floored at the larger of the quantum / sqrt(12) of the residual's signal
and 1e-4 of that signal's RMS over the log, so that a log fitted to round-off cannot outweigh
the others). s_i is set at the start point, reset after a first (loose) solve and the problem
solved again; then s_i is reset at each solution and the problem re-solved until no weight
changes by more than 25 % (at most 4 times: iteratively reweighted least squares).
Stopping after the first reset kept a sliding sine, tens of counts off at
the procedure's start, at a weight ~1000x below its fitted residual's (4,096-count set: k1
-19 %, sigma_1 -32 %; iterated: +0.2 %, -0.6 %). The same weights are used by both sigma_0
laws, so their costs compare. Last, from the converged residuals, the weight of each
output-error (position) residual also counts its correlation, s_i -> s_i sqrt(tau_i) with
tau_i its integrated autocorrelation time in samples, and the problem is solved once more.
A sliding sine's output error is a filtered random walk of what drives the rig unlogged
(process noise): correlated over ~100-190 samples, its 1,500 samples carry ~10 independent
ones, and counted as white they outweighed the constant-speed runs on T_C, T_S, sigma_2,
v_s (coverage study: NLS mean |error| of T_S 0.12-0.15 % against the procedure's 0.025 %).
Applied from the first pass instead, this weighting locked a log still systematically
misfitted (long-correlated) at a weight too small to correct it (T_S = 2 T_C set: k1 +23 %,
sigma_1 -89 %). An AR(p) whitening (GLS) was tried and rejected: errors of 3-7 SE (slip
onsets are heavy-tailed timing errors, not Gaussian AR noise).

Solver: projected Levenberg-Marquardt (damped Gauss-Newton, :func:`gauss_newton`) on the exact
CasADi Jacobian of the weighted residual with respect to scaled variables (each parameter
divided by its start magnitude, so the solver sees O(1) variables); converged when the
Gauss-Newton predicted cost decrease is below 1e-3
(a step of ~0.05 standard errors). T_S >= T_C is the bound
T_S - T_C >= 0 on an internal variable; k3 > 0, positivity and user bounds are boxes.

Uncertainty: the residuals of quantized, filtered logs are correlated (an input-noise
residual in position is a filtered random walk), so the covariance is the **sandwich
(cluster-robust) estimator** in its jackknife form (:func:`cluster_jackknife`, CR3) over
blocks within each log, each block ``BLOCK_TAUS`` (10)
integrated autocorrelation times of its log's residual long and at least ``block`` seconds
(default 0.1 s; a sliding sine's output error is correlated over 0.1-0.2 s, so its blocks
are ~1-2 s, the whole log; whole logs as clusters were measured and not kept:
:func:`~.statistics.residual_clusters`): Cov = (B - 1)/B sum_b (d_b - mean d)(d_b - mean d)^T with
d_b = (H - H_b)^-1 g_b, H = J^T J, H_b = J_b^T J_b, g_b = J_b^T r_b. 95 % intervals are
estimate +- 1.96 SE. A parameter at an active bound is named and gets no interval.
**Log level**: blocks of one log that share an error (a disturbance slower than a block)
are counted as independent, so what leaving out the whole log shows beyond leaving out its
blocks is added (:func:`~.statistics.log_level_covariance`; measured: the offset /
asymmetry split of asym10-offset20 rests on the one sine that breaks away in one direction
only, whose blocks each move the offset by 0.02-0.29 SE and the whole log by 3.6). The
direction selection's Wald test keeps the covariance without it
(:func:`~.direction.resolved`).
**Input error**: the fitted sine driving a sine_torque log is itself an estimate (its
coefficients' covariance from the torque it leaves); that error, one draw per log that the
parameters absorb and the residual sandwich cannot see, is propagated to first order and
added (:func:`~.statistics.input_error_covariance`). Measured need (issue 16): on
asym10-offset20 the fitted-sine fit was up to 13.6 noise-only SE off (T_S, offset); driven
by the true sine instead, within 5.7 SE, and within 2.4 SE with 4x finer Radau sub-steps
(the rest: the 0.25 ms discretization, an error ~10x below the input's). With the
propagated error every virtual set's fit is within 1.4 SE (``benchmarks/asym_sets.txt``).
A parameter is **undetermined** when its relative SE exceeds
0.5 or when it loads (|v| > 0.5) on a right singular vector of the column-normalized Jacobian
with singular value below 1e-4 of the largest, and k3 (a deflection scale) when it is below
5 counts of the finest encoder of the position logs (``K3_COUNTS``): sigma_0(z) would then
change within a few counts, and the fit would read it from the rounding pattern.

Model selection (constant sigma_0 against sigma_0(z)): **BIC on an effective sample size**.
With correlated residuals the Gaussian log-likelihood of N samples counts each correlation
time once: n_eff = sum_i N_i / tau_i, tau_i the integrated autocorrelation time of log i's
weighted residual (initial positive sequence). BIC = n_eff ln(SSR/N) + k ln(n_eff);
sigma_0(z) is kept when it lowers BIC by more than ``bic_threshold`` (10: "very strong" on the
Kass-Raftery scale). BIC needs no chi-square limit, so k2 = 0 on its bound (where k3 is not
identified and a likelihood-ratio test would lose its chi-square law) does not invalidate it.

Direction model (symmetric or per direction, with or without a constant offset): selected
like the sigma_0 law by BIC, on the effective sample size of the logs that see both
directions (:mod:`.direction`), unless ``[fit] per_direction`` / ``offset`` force it; a
richer candidate is kept only if its extra quantities (offsets, X_neg - X) are resolved
beyond that covariance (a Wald statistic above the same BIC penalty, k ln n_eff), since
BIC's likelihood ratio treats the fitted sine as exact.

Package layout: the friction models behind one interface (:mod:`.models`: :mod:`.lugre`,
:mod:`.classical`), over one engine (:mod:`.engine` with :mod:`.problems`, :mod:`.variables`,
:mod:`.solver`, :mod:`.statistics`, :mod:`.supports`, :mod:`.selection`); the discretization
(:mod:`.steps`), linear-axis labels (:mod:`.units`) and the method end to end with its report
(:mod:`.report`). The names below are the public interface.
"""

from __future__ import annotations

from .classical import ClassicalModel, prepare_classical
from .engine import Builder, NLSResult, fit_law, fit_nls
from .lugre import LuGreModel, prepare_logs
from .models import MODELS, FrictionModel, get_model, model_for_section
from .problems import POSITION_KINDS, TORQUE_KINDS, LogProblem, log_residual, require_inertia
from .solver import GNSolution, gauss_newton
from .statistics import NLSFit, cluster_jackknife
from .supports import SUPPORT_KINDS, check_manifest_supports, check_supports, check_validation_rigs
from .variables import stribeck_fields

__all__ = [
    "Builder",
    "ClassicalModel",
    "FrictionModel",
    "GNSolution",
    "LogProblem",
    "LuGreModel",
    "MODELS",
    "NLSFit",
    "NLSResult",
    "POSITION_KINDS",
    "SUPPORT_KINDS",
    "TORQUE_KINDS",
    "check_manifest_supports",
    "check_supports",
    "check_validation_rigs",
    "cluster_jackknife",
    "fit_law",
    "fit_nls",
    "gauss_newton",
    "get_model",
    "log_residual",
    "model_for_section",
    "prepare_classical",
    "prepare_logs",
    "require_inertia",
    "stribeck_fields",
]
