"""Numba kernels of the keypoint inverse kinematics (§3.7): bounded Levenberg–Marquardt, one pose per iteration.

Arrays in, arrays out; the method and its conventions are documented in :mod:`mvpose.temporal.inverse_kinematics`.
The keypoints and their analytic Jacobians come from the forward-kinematics kernels of :mod:`mvpose.body`
(``forward_kinematics_one``, ``point_jacobian_into``), the same code :func:`mvpose.body.kinematics.keypoint_jacobians`
runs, called here per pose inside the optimisation loop.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from mvpose.body._kinematics_kernels import forward_kinematics_one, point_jacobian_into

N_Q = 16  # 13 angles + root
N_ANGLES = 13
N_KP = 8
N_RES = 3 * N_KP
#: Floor added to Marquardt's diagonal scaling, so that a joint angle with a (near-)zero Jacobian column is damped.
DAMPING_FLOOR = 1e-6
INITIAL_DAMPING = 1e-3
MAX_DAMPING = 1e12


@njit(cache=True, nogil=True)
def residuals_and_jacobian(
    q, target, sqrt_w, centres, joint_offsets, limb_lengths, dof_part_mask, keypoint_part, work, res, jac
):
    """Weighted keypoint residuals res (24,) = √w_k (B_k(q) − t_k) and their Jacobian jac (24, 16) at q (16,).

    work : scratch tuple (transforms (P,4,4), keypoints (8,3), axes (13,3), pivots (13,3), jtmp (3,16)).
    Returns the weighted sum of squared residuals.
    """
    transforms, kp, axes, pivots, jtmp = work
    forward_kinematics_one(
        q[:N_ANGLES], q[N_ANGLES:], centres, joint_offsets, limb_lengths, transforms, kp, axes, pivots
    )
    cost = 0.0
    for k in range(N_KP):
        point_jacobian_into(kp[k], keypoint_part[k], axes, pivots, dof_part_mask, jtmp)
        for i in range(3):
            row = 3 * k + i
            r = sqrt_w[k] * (kp[k, i] - target[k, i])
            res[row] = r
            cost += r * r
            for j in range(N_Q):
                jac[row, j] = sqrt_w[k] * jtmp[i, j]
    return cost


@njit(cache=True, nogil=True)
def _scratch(n_parts):
    """Scratch arrays of :func:`residuals_and_jacobian` for a body of n_parts parts."""
    return (
        np.empty((n_parts, 4, 4)),
        np.empty((N_KP, 3)),
        np.empty((N_ANGLES, 3)),
        np.empty((N_ANGLES, 3)),
        np.empty((3, N_Q)),
    )


@njit(cache=True, nogil=True)
def _cholesky_solve(a, b, x):
    """Solve a x = b (into x) for symmetric positive definite a (n, n) by Cholesky; False if a is not SPD."""
    n = a.shape[0]
    low = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = a[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                low[i, i] = np.sqrt(s)
            else:
                low[i, j] = s / low[j, j]
    y = np.empty(n)
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= low[i, k] * y[k]
        y[i] = s / low[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= low[k, i] * x[k]
        x[i] = s / low[i, i]
    return True


@njit(cache=True, nogil=True)
def _prior_cost(q, q_init, prior2):
    c = 0.0
    for j in range(N_ANGLES):
        d = q[j] - q_init[j]
        c += prior2 * d * d
    return c


@njit(cache=True, nogil=True)
def solve_one(
    q_start,
    target,
    sqrt_w,
    lo,
    hi,
    prior_weight,
    max_iterations,
    tol_cost,
    tol_step,
    centres,
    joint_offsets,
    limb_lengths,
    dof_part_mask,
    keypoint_part,
    q_out,
):
    """Bounded Levenberg–Marquardt for one pose; writes q_out (16,), returns (final cost, iterations).

    Minimises Σ_k w_k |B_k(q) − t_k|² + prior_weight² |π − π_0|² over lo <= q <= hi, from q_start (already inside
    the bounds, also π_0).  tol_cost: stop when the keypoint cost is below it; tol_step: stop when an accepted step
    changes the (weighted) keypoint residuals by less than it (sum of squares).
    """
    n_parts = centres.shape[0]
    work = _scratch(n_parts)
    res = np.empty(N_RES)
    jac = np.empty((N_RES, N_Q))
    res_new = np.empty(N_RES)
    jac_new = np.empty((N_RES, N_Q))
    q = q_start.copy()
    q_new = np.empty(N_Q)
    step = np.zeros(N_Q)
    grad = np.empty(N_Q)
    hess = np.empty((N_Q, N_Q))
    system = np.empty((N_Q, N_Q))
    rhs = np.empty(N_Q)
    free = np.empty(N_Q, dtype=np.bool_)
    prior2 = prior_weight * prior_weight

    fit = residuals_and_jacobian(
        q, target, sqrt_w, centres, joint_offsets, limb_lengths, dof_part_mask, keypoint_part, work, res, jac
    )
    cost = fit  # the prior term is zero at the start
    iterations = 0
    lam = INITIAL_DAMPING
    nu = 2.0
    while fit > tol_cost and iterations < max_iterations:
        iterations += 1
        # Gauss-Newton normal equations J^T J, J^T r, plus the prior on the angles.
        for a in range(N_Q):
            g = 0.0
            for r in range(N_RES):
                g += jac[r, a] * res[r]
            grad[a] = g
            for b in range(a, N_Q):
                h = 0.0
                for r in range(N_RES):
                    h += jac[r, a] * jac[r, b]
                hess[a, b] = h
                hess[b, a] = h
        for a in range(N_ANGLES):
            grad[a] += prior2 * (q[a] - q_start[a])
            hess[a, a] += prior2
        # Active set: a variable at a bound whose descent direction points outward is held fixed.
        for a in range(N_Q):
            free[a] = not ((q[a] <= lo[a] and grad[a] > 0.0) or (q[a] >= hi[a] and grad[a] < 0.0))
        solved = False
        while not solved:
            for a in range(N_Q):
                for b in range(N_Q):
                    system[a, b] = hess[a, b] if (free[a] and free[b]) else 0.0
                if free[a]:
                    system[a, a] += lam * (hess[a, a] + DAMPING_FLOOR)
                    rhs[a] = -grad[a]
                else:
                    system[a, a] = 1.0
                    rhs[a] = 0.0
            solved = _cholesky_solve(system, rhs, step)
            if not solved:
                lam *= nu
                nu *= 2.0
                if lam > MAX_DAMPING:
                    break
        if not solved:
            break
        # Project the step onto the bounds.
        for a in range(N_Q):
            v = q[a] + step[a]
            if v < lo[a]:
                v = lo[a]
            elif v > hi[a]:
                v = hi[a]
            q_new[a] = v
            step[a] = v - q[a]
        # Reduction predicted by the local quadratic model for the projected step.
        predicted = 0.0
        for a in range(N_Q):
            hs = 0.0
            for b in range(N_Q):
                hs += hess[a, b] * step[b]
            predicted -= step[a] * (2.0 * grad[a] + hs)
        fit_new = residuals_and_jacobian(
            q_new,
            target,
            sqrt_w,
            centres,
            joint_offsets,
            limb_lengths,
            dof_part_mask,
            keypoint_part,
            work,
            res_new,
            jac_new,
        )
        cost_new = fit_new + _prior_cost(q_new, q_start, prior2)
        if cost_new < cost:
            change = 0.0
            for r in range(N_RES):
                d = res_new[r] - res[r]
                change += d * d
            rho = (cost - cost_new) / predicted if predicted > 0.0 else 0.0
            lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            q[:] = q_new
            res[:] = res_new
            jac[:, :] = jac_new
            cost = cost_new
            fit = fit_new
            if change < tol_step:
                break
        else:
            lam *= nu
            nu *= 2.0
            if lam > MAX_DAMPING:
                break
    q_out[:] = q
    return fit, iterations


@njit(cache=True, nogil=True, parallel=True)
def solve_batch(
    q_start,
    targets,
    sqrt_w,
    lo,
    hi,
    prior_weight,
    max_iterations,
    tol_cost,
    tol_step,
    centres,
    joint_offsets,
    limb_lengths,
    dof_part_mask,
    keypoint_part,
    q_out,
    fit_out,
    iterations_out,
):
    """:func:`solve_one` for N poses in parallel; each iteration writes only row n of the outputs."""
    for n in prange(q_start.shape[0]):
        fit, it = solve_one(
            q_start[n],
            targets[n],
            sqrt_w[n],
            lo,
            hi,
            prior_weight,
            max_iterations,
            tol_cost[n],
            tol_step[n],
            centres,
            joint_offsets,
            limb_lengths,
            dof_part_mask,
            keypoint_part,
            q_out[n],
        )
        fit_out[n] = fit
        iterations_out[n] = it


@njit(cache=True, nogil=True)
def solve_serial(
    q_start,
    targets,
    sqrt_w,
    lo,
    hi,
    prior_weight,
    max_iterations,
    tol_cost,
    tol_step,
    centres,
    joint_offsets,
    limb_lengths,
    dof_part_mask,
    keypoint_part,
    q_out,
    fit_out,
    iterations_out,
):
    """As :func:`solve_batch` on one thread (no thread-pool start-up for small N)."""
    for n in range(q_start.shape[0]):
        fit, it = solve_one(
            q_start[n],
            targets[n],
            sqrt_w[n],
            lo,
            hi,
            prior_weight,
            max_iterations,
            tol_cost[n],
            tol_step[n],
            centres,
            joint_offsets,
            limb_lengths,
            dof_part_mask,
            keypoint_part,
            q_out[n],
        )
        fit_out[n] = fit
        iterations_out[n] = it


@njit(cache=True, nogil=True)
def residuals_and_jacobian_batch(
    q, targets, sqrt_w, centres, joint_offsets, limb_lengths, dof_part_mask, keypoint_part
):
    """(N, 24) weighted residuals and (N, 24, 16) Jacobians at q (N, 16) (exposed for tests)."""
    n = q.shape[0]
    n_parts = centres.shape[0]
    work = _scratch(n_parts)
    res = np.empty((n, N_RES))
    jac = np.empty((n, N_RES, N_Q))
    for i in range(n):
        residuals_and_jacobian(
            q[i],
            targets[i],
            sqrt_w[i],
            centres,
            joint_offsets,
            limb_lengths,
            dof_part_mask,
            keypoint_part,
            work,
            res[i],
            jac[i],
        )
    return res, jac
