"""The small dense algebra of a control step, compiled by numba (private).

Every equation of the control step that is not a Pinocchio algorithm is written here once:
the impedance law (13)-(17), the estimator (22)-(23), the task-space terms (8) from ``M`` and
``J``, the object's dynamics (11) and grasp kinematics (5)-(7), SO(3) logarithm and exponential,
and the joint-torque map (9). The public classes (:class:`~coopctrl.control.ImpedanceLaw`,
:class:`~coopctrl.estimation.PrescribedPerformanceEstimator`, :class:`~coopctrl.robot.
MobileManipulator`, :class:`~coopctrl.object.RigidObject`, the controllers) validate their
parameters and call these functions.

The laws are generic: numba compiles one specialization for Python floats (the 1-D study) and
one for numpy arrays (6-D). The helpers ``_apply``, ``_matmul``, ``_matmul_bt``,
``_minus_identity``, ``_max_abs`` and ``_zero_where_saturated`` resolve at compile time to the
scalar or the matrix operation. Matrix products are written as loops: the matrices are at most
6 x nv, where a loop beats a BLAS call, and numba's ``@`` would need scipy.

Compiled code is cached on disk (``cache=True``, in ``__pycache__``): the first use on a machine
compiles (about 11 s for what a 6-D step uses), later processes load it (numba initialises itself
in about 0.3 s at the first compiled call of a process). numba keys its cache on the file a function
is defined in, so every compiled function of coopctrl lives in this one file and an edit here
invalidates them all together; none depends on compiled code elsewhere.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba import types
from numba.extending import overload

_jit = nb.njit(cache=True)

# -- generic helpers: the scalar (1-D) or the matrix (6-D) operation -----------------------------


def _apply(A, x):
    """``A @ x``, or ``A * x`` for a scalar ``A`` (compiled code only)."""
    raise NotImplementedError("compiled code only")


def _matmul(A, B):
    """``A @ B``, or ``A * B`` for scalars (compiled code only)."""
    raise NotImplementedError("compiled code only")


def _matmul_bt(A, B):
    """``A @ B.T``, or ``A * B`` for scalars (compiled code only)."""
    raise NotImplementedError("compiled code only")


def _minus_identity(A):
    """``A - I`` in place (returns ``A``), or ``A - 1`` for a scalar (compiled code only)."""
    raise NotImplementedError("compiled code only")


def _max_abs(x):
    """Largest absolute entry (compiled code only)."""
    raise NotImplementedError("compiled code only")


def _zero_where_saturated(x, xi, xi_max):
    """``x`` with zeros where ``|xi| >= xi_max`` (compiled code only)."""
    raise NotImplementedError("compiled code only")


def _is_scalar(t) -> bool:
    return isinstance(t, (types.Float, types.Integer))


@overload(_apply)
def _apply_impl(A, x):
    if _is_scalar(A):
        return lambda A, x: A * x

    def impl(A, x):
        n, m = A.shape
        out = np.empty(n)
        for i in range(n):
            s = 0.0
            for j in range(m):
                s += A[i, j] * x[j]
            out[i] = s
        return out

    return impl


@overload(_matmul)
def _matmul_impl(A, B):
    if _is_scalar(A):
        return lambda A, B: A * B

    def impl(A, B):
        n, k = A.shape
        m = B.shape[1]
        out = np.zeros((n, m))
        for i in range(n):
            for r in range(k):
                a = A[i, r]
                if a != 0.0:
                    for j in range(m):
                        out[i, j] += a * B[r, j]
        return out

    return impl


@overload(_matmul_bt)
def _matmul_bt_impl(A, B):
    if _is_scalar(A):
        return lambda A, B: A * B

    def impl(A, B):
        n, k = A.shape
        m = B.shape[0]
        out = np.empty((n, m))
        for i in range(n):
            for j in range(m):
                s = 0.0
                for r in range(k):
                    s += A[i, r] * B[j, r]
                out[i, j] = s
        return out

    return impl


@overload(_minus_identity)
def _minus_identity_impl(A):
    if _is_scalar(A):
        return lambda A: A - 1.0

    def impl(A):
        for i in range(A.shape[0]):
            A[i, i] -= 1.0
        return A

    return impl


@overload(_max_abs)
def _max_abs_impl(x):
    if _is_scalar(x):
        return lambda x: abs(x)
    return lambda x: np.max(np.abs(x))


@overload(_zero_where_saturated)
def _zero_where_saturated_impl(x, xi, xi_max):
    if _is_scalar(x):
        return lambda x, xi, xi_max: 0.0 if abs(xi) >= xi_max else x

    def impl(x, xi, xi_max):
        out = x.copy()
        for j in range(out.size):
            if abs(xi[j]) >= xi_max:
                out[j] = 0.0
        return out

    return impl


# -- the impedance law (13)-(17) and the estimator (22)-(23): any dimension ----------------------


@_jit
def commanded_acceleration(error, xd_o, xd_d, xdd_d, D, K):
    """(17): ``xdd_cmd = xdd_d - D (xd_o - xd_d) - K error``."""
    return xdd_d - D * (xd_o - xd_d) - K * error


@_jit
def object_acceleration(xdd_cmd, wrench_obj, wrench_int_obj, inv_M_o, bias_o, c):
    """(14) with (15): ``V = (1 + c) xdd_cmd + M_o^-1 (f - f_int + c b_o)``."""
    return (1.0 + c) * xdd_cmd + _apply(inv_M_o, wrench_obj - wrench_int_obj + c * bias_o)


@_jit
def task_wrench(V, wrench, Lambda, J_oi, drift_ee, bias_ee):
    """(13): ``U = -F + Lambda (J_oi V + dJ_oi xd_o) + mu + p``."""
    return -wrench + _apply(Lambda, _apply(J_oi, V) + drift_ee) + bias_ee


@_jit
def task_wrench_offset(
    error, xd_o, xd_d, xdd_d, D, K, c, wrench_int_obj, inv_M_o, bias_o, Lambda, J_oi, drift_ee,
    bias_ee,
):  # fmt: skip
    """``U0 = U(F = 0)``: (17), then (14)-(15) and (13) with a zero reading."""
    xdd_cmd = commanded_acceleration(error, xd_o, xd_d, xdd_d, D, K)
    zero = 0.0 * wrench_int_obj
    V0 = object_acceleration(xdd_cmd, zero, wrench_int_obj, inv_M_o, bias_o, c)
    return task_wrench(V0, zero, Lambda, J_oi, drift_ee, bias_ee)


@_jit
def wrench_feedthrough(Lambda, J_oi, inv_M_o):
    """``dU/dF = Lambda J_oi M_o^-1 J_oi^T - I``."""
    return _minus_identity(_matmul_bt(_matmul(_matmul(Lambda, J_oi), inv_M_o), J_oi))


@_jit
def exponential_performance(span, rho_inf, s, t):
    """The paper's performance function and its rate, ``(rho(t), d rho/dt)``:
    ``rho = span exp(-s t) + rho_inf``, ``d rho/dt = -s span exp(-s t)`` (``span = rho_0 -
    rho_inf``; floats or arrays, ``t`` a time or an array of times)."""
    decay = span * np.exp(-s * t)
    return decay + rho_inf, -s * decay


@_jit
def prescribed_performance_rates(error, xd_o, rho, rho_rate, k, inv_one_minus_w, xi_max):
    """(22)-(23) per axis with the barrier saturation; returns ``(xd, xdd, max |xi|)``.

    ``xi = e/rho`` with ``e = error/(1 - w)``; (22) ``xd = 2k artanh(xi) = k ln((1+xi)/(1-xi))``;
    (23) ``xdd = 2k (ed - xi rhod)/(rho (1 - xi^2))`` with ``ed = (xd_o - xd)/(1 - w)``; on an
    axis with ``|xi| >= xi_max`` the law uses ``xi`` clipped and its acceleration is zero.
    """
    xi_raw = error * inv_one_minus_w / rho
    xi = np.minimum(np.maximum(xi_raw, -xi_max), xi_max)
    two_k = 2.0 * k
    xd = two_k * np.arctanh(xi)
    ed = (xd_o - xd) * inv_one_minus_w
    xdd = two_k * (ed - xi * rho_rate) / (rho * (1.0 - xi * xi))
    peak = _max_abs(xi_raw)
    if peak >= xi_max:
        xdd = _zero_where_saturated(xdd, xi_raw, xi_max)
    return xd, xdd, peak


# -- SO(3) ----------------------------------------------------------------------------------------


@_jit
def log3_of_product_bt(A, B, out, offset):
    """``out[offset:offset+3] = log3(A B^T)`` for rotations ``A, B`` (3, 3): the rotation vector
    ``theta a`` with ``theta`` in [0, pi], as ``pin.log3``."""
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R[i, j] = A[i, 0] * B[j, 0] + A[i, 1] * B[j, 1] + A[i, 2] * B[j, 2]
    vx = R[2, 1] - R[1, 2]  # vee(R - R^T) = 2 sin(theta) a
    vy = R[0, 2] - R[2, 0]
    vz = R[1, 0] - R[0, 1]
    cos_t = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    sin_t = 0.5 * math.sqrt(vx * vx + vy * vy + vz * vz)
    theta = math.atan2(sin_t, cos_t)
    if cos_t > -0.9:  # away from pi: theta/(2 sin theta) vee(R - R^T), series near zero
        t2 = theta * theta
        scale = 0.5 + t2 / 12.0 + 7.0 * t2 * t2 / 720.0 if theta < 1e-3 else theta / (2.0 * sin_t)
        out[offset], out[offset + 1], out[offset + 2] = scale * vx, scale * vy, scale * vz
        return
    # near pi: (R + R^T)/2 = cos(theta) I + (1 - cos(theta)) a a^T; the largest diagonal entry
    # gives the best-conditioned axis component, vee(R - R^T) the sign
    one_c = 1.0 - cos_t
    d0, d1, d2 = R[0, 0] - cos_t, R[1, 1] - cos_t, R[2, 2] - cos_t
    if d0 >= d1 and d0 >= d2:
        a0 = math.sqrt(max(d0, 0.0) / one_c)
        a0 = a0 if vx >= 0.0 else -a0
        a1 = (R[0, 1] + R[1, 0]) / (2.0 * one_c * a0)
        a2 = (R[0, 2] + R[2, 0]) / (2.0 * one_c * a0)
    elif d1 >= d2:
        a1 = math.sqrt(max(d1, 0.0) / one_c)
        a1 = a1 if vy >= 0.0 else -a1
        a0 = (R[0, 1] + R[1, 0]) / (2.0 * one_c * a1)
        a2 = (R[1, 2] + R[2, 1]) / (2.0 * one_c * a1)
    else:
        a2 = math.sqrt(max(d2, 0.0) / one_c)
        a2 = a2 if vz >= 0.0 else -a2
        a0 = (R[0, 2] + R[2, 0]) / (2.0 * one_c * a2)
        a1 = (R[1, 2] + R[2, 1]) / (2.0 * one_c * a2)
    norm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    s = theta / norm
    out[offset], out[offset + 1], out[offset + 2] = s * a0, s * a1, s * a2


@_jit
def exp3_times(w, R, out):
    """``out = exp3(w) R`` (Rodrigues) for a rotation vector ``w`` (3,) and a rotation ``R``."""
    theta2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    if theta2 < 1e-8:  # series: sin(t)/t = 1 - t^2/6, (1 - cos t)/t^2 = 1/2 - t^2/24
        a, b = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        theta = math.sqrt(theta2)
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta2
    E = np.empty((3, 3))
    x, y, z = w[0], w[1], w[2]
    E[0, 0] = 1.0 - b * (y * y + z * z)
    E[1, 1] = 1.0 - b * (x * x + z * z)
    E[2, 2] = 1.0 - b * (x * x + y * y)
    E[0, 1], E[1, 0] = b * x * y - a * z, b * x * y + a * z
    E[0, 2], E[2, 0] = b * x * z + a * y, b * x * z - a * y
    E[1, 2], E[2, 1] = b * y * z - a * x, b * y * z + a * x
    for i in range(3):
        for j in range(3):
            out[i, j] = E[i, 0] * R[0, j] + E[i, 1] * R[1, j] + E[i, 2] * R[2, j]


@_jit
def geodesic_point(p_a, R_a, d, s, ds, dds, p, R, xd, xdd):
    """A point of the geodesic ``p = p_a + s d_p``, ``R = exp3(s d_w) R_a`` (``d = [d_p; d_w]``,
    world axes) at path parameter ``s`` with rates ``ds, dds``: ``xd = ds d``, ``xdd = dds d``;
    written into ``p, R, xd, xdd``."""
    w = np.empty(3)
    for i in range(3):
        p[i] = p_a[i] + s * d[i]
        w[i] = s * d[3 + i]
    exp3_times(w, R_a, R)
    for i in range(6):
        xd[i] = ds * d[i]
        xdd[i] = dds * d[i]


@_jit
def pose_error(p_o, R_o, p_d, R_d, out):
    """``out = [p_o - p_d; log3(R_o R_d^T)]`` (6,): the pose error in world axes."""
    for i in range(3):
        out[i] = p_o[i] - p_d[i]
    log3_of_product_bt(R_o, R_d, out, 3)


# -- the object (11) and the grasp (5)-(7) -------------------------------------------------------


@_jit
def grasp_jacobian(l, out):
    """``out = J_oi = [[I, -[l]x], [0, I]]`` (6), (6, 6)."""
    out[:] = 0.0
    for i in range(6):
        out[i, i] = 1.0
    out[0, 4], out[0, 5] = l[2], -l[1]
    out[1, 3], out[1, 5] = -l[2], l[0]
    out[2, 3], out[2, 4] = l[1], -l[0]


@_jit
def grasp_drift(l, w, out):
    """``out = dJ_oi xd_o = [w x (w x l); 0]`` (7), (6,)."""
    cx = w[1] * l[2] - w[2] * l[1]
    cy = w[2] * l[0] - w[0] * l[2]
    cz = w[0] * l[1] - w[1] * l[0]
    out[0] = w[1] * cz - w[2] * cy
    out[1] = w[2] * cx - w[0] * cz
    out[2] = w[0] * cy - w[1] * cx
    out[3] = out[4] = out[5] = 0.0


@_jit
def rotate_inertia(R, I_body, out):
    """``out[3:, 3:] = R I_body R^T`` (a block of a (6, 6) array)."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for a in range(3):
                ra = R[i, a]
                for b in range(3):
                    s += ra * I_body[a, b] * R[j, b]
            out[3 + i, 3 + j] = s


@_jit
def object_inverse_inertia(R, inv_mass, inertia_body_inv, out):
    """``out = M_o^-1 = blkdiag(I/m, R I_b^-1 R^T)`` (11), (6, 6)."""
    out[:] = 0.0
    out[0, 0] = out[1, 1] = out[2, 2] = inv_mass
    rotate_inertia(R, inertia_body_inv, out)


@_jit
def object_bias(R, w, inertia_body, weight, out):
    """``out = b_o = C_o xd_o + G_o = [-m g; w x (R I_b R^T w)]`` (11), (6,)."""
    Iw = np.empty(3)
    for i in range(3):  # R I_b R^T w
        s = 0.0
        for a in range(3):
            t = 0.0
            for b in range(3):
                t += inertia_body[a, b] * (R[0, b] * w[0] + R[1, b] * w[1] + R[2, b] * w[2])
            s += R[i, a] * t
        Iw[i] = s
    out[0], out[1], out[2] = weight[0], weight[1], weight[2]
    out[3] = w[1] * Iw[2] - w[2] * Iw[1]
    out[4] = w[2] * Iw[0] - w[0] * Iw[2]
    out[5] = w[0] * Iw[1] - w[1] * Iw[0]


@_jit
def object_state(R_i, p_i, twist_i, R_oi_T, l_body, R_o, p_o, xd_o, l):
    """(5)-(6) from one grasp: ``R_o = R_i R_oi^T``, ``l = R_o l_b``, ``p_o = p_i - l``,
    ``xd_o = [v_i - w x l; w]``; written into ``R_o, p_o, xd_o, l``."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += R_i[i, k] * R_oi_T[k, j]
            R_o[i, j] = s
    for i in range(3):
        l[i] = R_o[i, 0] * l_body[0] + R_o[i, 1] * l_body[1] + R_o[i, 2] * l_body[2]
        p_o[i] = p_i[i] - l[i]
    wx, wy, wz = twist_i[3], twist_i[4], twist_i[5]
    xd_o[0] = twist_i[0] - (wy * l[2] - wz * l[1])
    xd_o[1] = twist_i[1] - (wz * l[0] - wx * l[2])
    xd_o[2] = twist_i[2] - (wx * l[1] - wy * l[0])
    xd_o[3], xd_o[4], xd_o[5] = wx, wy, wz


# -- task-space terms (8) and the torque map (9) ---------------------------------------------------


@_jit
def _cholesky(A, L):
    """Lower Cholesky factor of ``A`` into ``L``; ``False`` if ``A`` is not positive definite."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:  # also catches NaN
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@_jit
def _forward_substitute(L, B):
    """``B = L^-1 B`` in place, ``L`` lower triangular."""
    n, m = B.shape
    for c in range(m):
        for i in range(n):
            s = B[i, c]
            for k in range(i):
                s -= L[i, k] * B[k, c]
            B[i, c] = s / L[i, i]


@_jit
def _back_substitute_t(L, B):
    """``B = L^-T B`` in place, ``L`` lower triangular."""
    n, m = B.shape
    for c in range(m):
        for i in range(n - 1, -1, -1):
            s = B[i, c]
            for k in range(i + 1, n):
                s -= L[k, i] * B[k, c]
            B[i, c] = s / L[i, i]


@_jit
def _spd_inverse(A, L, out):
    """``out = A^-1`` from the Cholesky factor ``L`` of ``A``."""
    n = A.shape[0]
    out[:] = 0.0
    for i in range(n):
        out[i, i] = 1.0
    _forward_substitute(L, out)
    _back_substitute_t(L, out)


@_jit
def _norm1(A):
    """Induced 1-norm (largest absolute column sum)."""
    best = 0.0
    for j in range(A.shape[1]):
        s = 0.0
        for i in range(A.shape[0]):
            s += abs(A[i, j])
        best = max(best, s)
    return best


@_jit
def _all_finite(x):
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return False
    return True


@_jit
def task_space_terms(
    q, v, M, J, nle, g, dJv, rcond_min, damping, work, Lambda, JbarT, mu, p, twist
):
    """(8) from ``M, J, h, g, dJv``: ``Lambda, Jbar^T, mu, p`` and the twist ``J v`` in place.

    ``M = L L^T`` (Cholesky), ``Y = L^-1 J^T``, ``A = J M^-1 J^T = Y^T Y``, ``Lambda = A^-1``
    by Cholesky; ``Jbar^T = Lambda J M^-1 = Lambda (L^-T Y)^T``. When ``A`` is not positive
    definite or its reciprocal 1-norm condition number ``1/(|A|_1 |A^-1|_1)`` is below
    ``rcond_min``, ``A + damping tr(A)/6 I`` is inverted instead.

    Args:
        work: scratch of shape (2 nv + 12, max(nv, 6)) (:func:`task_space_work`).

    Returns:
        0 for a regular state, 1 when ``Lambda`` was damped, -1 when ``M`` is not positive
        definite, -2 when ``q`` or ``v`` holds NaN or inf (the outputs are then not set).
    """
    if not (_all_finite(q) and _all_finite(v)):
        return -2
    nv = M.shape[0]
    for i in range(6):
        s = 0.0
        for k in range(nv):
            s += J[i, k] * v[k]
        twist[i] = s
    L_M = work[:nv, :nv]
    if not _cholesky(M, L_M):
        return -1
    MinvJT = work[nv : 2 * nv, :6]  # Y, then L^-T Y = M^-1 J^T
    for i in range(nv):
        for c in range(6):
            MinvJT[i, c] = J[c, i]
    _forward_substitute(L_M, MinvJT)
    A = work[2 * nv : 2 * nv + 6, :6]
    for i in range(6):
        for j in range(i + 1):
            s = 0.0
            for k in range(nv):
                s += MinvJT[k, i] * MinvJT[k, j]
            A[i, j] = A[j, i] = s
    _back_substitute_t(L_M, MinvJT)
    L_A = work[2 * nv + 6 : 2 * nv + 12, :6]
    status = 0
    if _cholesky(A, L_A):
        _spd_inverse(A, L_A, Lambda)
        if 1.0 / (_norm1(A) * _norm1(Lambda)) < rcond_min:
            status = 1
    else:
        status = 1
    if status == 1:
        shift = damping * (A[0, 0] + A[1, 1] + A[2, 2] + A[3, 3] + A[4, 4] + A[5, 5]) / 6.0
        for i in range(6):
            A[i, i] += shift
        if not _cholesky(A, L_A):
            return -1
        _spd_inverse(A, L_A, Lambda)
    for i in range(6):
        for k in range(nv):
            s = 0.0
            for j in range(6):
                s += Lambda[i, j] * MinvJT[k, j]
            JbarT[i, k] = s
    for i in range(6):
        sp = 0.0
        sh = 0.0
        for k in range(nv):
            sp += JbarT[i, k] * g[k]
            sh += JbarT[i, k] * nle[k]
        sd = 0.0
        for j in range(6):
            sd += Lambda[i, j] * dJv[j]
        p[i] = sp
        mu[i] = sh - sp - sd
    return status


def task_space_work(nv: int) -> np.ndarray:
    """Scratch for :func:`task_space_terms` at ``nv`` degrees of freedom."""
    return np.zeros((2 * nv + 12, max(nv, 6)))


@_jit
def null_space_torque(h, M, v, q_error, v_ref, kp, kd, out):
    """``out = h + M (kp q_error + kd (v_ref - v))``: a posture torque per unit inertia."""
    n = h.shape[0]
    for i in range(n):
        s = h[i]
        for j in range(n):
            s += M[i, j] * (kp * q_error[j] + kd * (v_ref[j] - v[j]))
        out[i] = s


@_jit
def planar_base_reference(p_o, R_o, xd_o, q, base_in_object, q_ref, v_ref):
    """A base that follows the object in the plane (:class:`~coopctrl.controllers.
    ObjectFollowingPosture`): ``q_ref[:3]`` = the base pose ``base_in_object`` (x, y, yaw in the
    object's planar frame: its CoM and heading) carried to the world, the yaw the equivalent
    nearest ``q[2]``; ``v_ref[:3] = (v_o + w_z x (p_ref - p_o), w_z)``, the rest of ``v_ref`` 0.
    """
    heading = math.atan2(R_o[1, 0], R_o[0, 0])
    c, s = math.cos(heading), math.sin(heading)
    rx, ry, ryaw = base_in_object[0], base_in_object[1], base_in_object[2]
    ref_x = p_o[0] + c * rx - s * ry
    ref_y = p_o[1] + s * rx + c * ry
    turn = heading + ryaw - q[2]
    turn -= 2.0 * math.pi * math.floor(turn / (2.0 * math.pi) + 0.5)  # into [-pi, pi)
    q_ref[0], q_ref[1], q_ref[2] = ref_x, ref_y, q[2] + turn
    w_z = xd_o[5]
    v_ref[:] = 0.0
    v_ref[0] = xd_o[0] - w_z * (ref_y - p_o[1])
    v_ref[1] = xd_o[1] + w_z * (ref_x - p_o[0])
    v_ref[2] = w_z


@_jit
def joint_torque(J, JbarT, U, tau_in, out):
    """(9) in Khatib's form: ``out = J^T (U - Jbar^T tau_in) + tau_in = J^T U + N^T tau_in``."""
    nv = J.shape[1]
    r = np.empty(6)
    for i in range(6):
        s = U[i]
        for k in range(nv):
            s -= JbarT[i, k] * tau_in[k]
        r[i] = s
    for k in range(nv):
        s = tau_in[k]
        for i in range(6):
            s += J[i, k] * r[i]
        out[k] = s


@_jit
def reading_torque(J, JbarT, U0, alpha, F, tau_in, out):
    """``U = U0 + alpha F`` (the law is affine in the reading), then (9) into ``out``."""
    U = np.empty(6)
    for i in range(6):
        s = U0[i]
        for j in range(6):
            s += alpha[i, j] * F[j]
        U[i] = s
    joint_torque(J, JbarT, U, tau_in, out)


# -- one cooperative step in 6-D (docs/design.md Sec. 3) ----------------------------------------


@_jit
def cooperative_wrench(
    p_o, R_o, xd_o, l, p_d, R_d, xd_d, xdd_d,  # object state and reference
    D, K, c, inv_mass, inertia_body, inertia_body_inv, weight, f_int_body, has_f_int,  # constants
    Lambda, mu, p,  # this robot's task-space terms (8)
    error, inv_M_o, U0, alpha,  # outputs
):  # fmt: skip
    """(13)-(17) in 6-D with a zero reading: the pose error, ``M_o^-1``, the task wrench ``U0``
    and the feedthrough ``alpha = dU/dF``, written into the output arrays.

    The internal-force setpoint ``J_oi^T F_int`` is constant in object axes (``f_int_body``);
    it is rotated to world axes here.
    """
    pose_error(p_o, R_o, p_d, R_d, error)
    J_oi = np.empty((6, 6))
    grasp_jacobian(l, J_oi)
    object_inverse_inertia(R_o, inv_mass, inertia_body_inv, inv_M_o)
    w = xd_o[3:]
    bias_o = np.empty(6)
    object_bias(R_o, w, inertia_body, weight, bias_o)
    f_int = np.zeros(6)
    if has_f_int:
        f_int[:3] = _apply(R_o, f_int_body[:3])
        f_int[3:] = _apply(R_o, f_int_body[3:])
    drift = np.empty(6)
    grasp_drift(l, w, drift)
    U0[:] = task_wrench_offset(
        error, xd_o, xd_d, xdd_d, D, K, c, f_int, inv_M_o, bias_o, Lambda, J_oi, drift, mu + p
    )
    alpha[:] = wrench_feedthrough(Lambda, J_oi, inv_M_o)


@_jit
def se3_euler_step(p, R, twist, dt, p_out, R_out):
    """One explicit Euler step on SE(3) with a world-axes twist ``[v; w]``:
    ``p_out = p + dt v``, ``R_out = exp3(dt w) R``."""
    for i in range(3):
        p_out[i] = p[i] + dt * twist[i]
    w = np.empty(3)
    for i in range(3):
        w[i] = dt * twist[3 + i]
    exp3_times(w, R, R_out)


# -- the closed-chain plant (coopctrl.sim) ---------------------------------------------------------


@_jit
def grasp_wrench(R_joint, R_in_joint, lam, out):
    """``out = [R f; R tau]`` with ``R = R_joint R_in_joint``: a constraint wrench ``lam``
    (6,), in the grasp frame's axes, carried to world axes."""
    for i in range(3):
        f = 0.0
        m = 0.0
        for j in range(3):
            r = R_joint[i, 0] * R_in_joint[0, j]
            r += R_joint[i, 1] * R_in_joint[1, j]
            r += R_joint[i, 2] * R_in_joint[2, j]
            f += r * lam[j]
            m += r * lam[3 + j]
        out[i] = f
        out[3 + i] = m


@_jit
def effort_limits(tau, limit, clip):
    """``max_j |tau_j|/limit_j`` over the first ``limit.size`` entries, and how many exceed
    one; with ``clip`` those are clipped to ``+-limit_j`` in place."""
    peak = 0.0
    over = 0
    for j in range(limit.shape[0]):
        ratio = abs(tau[j]) / limit[j]
        peak = max(peak, ratio)
        if ratio > 1.0:
            over += 1
            if clip:
                tau[j] = limit[j] if tau[j] > 0.0 else -limit[j]
    return peak, over


# -- a controller's guards (coopctrl.safety) -------------------------------------------------------

READING_OK = 0
READING_UNCHANGED = 1  # plausible, within the tolerance of the previous one, while moving
READING_NONFINITE = 2
READING_IMPLAUSIBLE = 3


@_jit
def check_reading(
    F, previous, good, has_good, jump, J, g, limit, l, weight, factor, bound, tolerance, xd_o,
    moving_speed,
):  # fmt: skip
    """Classify a wrist reading ``F`` (6,): one of the ``READING_*`` codes.

    Implausible: some joint would need ``|(J^T F)_j| > factor (limit_j + |g_j| + |(J^T W)_j|)``
    to balance it, ``W = [weight; l x weight]`` the whole object's weight at the grasp, or some
    axis exceeds ``bound`` (6,), or some axis jumps by more than ``jump`` (6,) from both the
    last raw reading ``previous`` and the last good one (a lone sample: a step of the true
    wrench is held one sample, then passes as it no longer jumps from ``previous``).
    Unchanged: ``max |F - previous| <= tolerance`` while the object moves (``|v_o|`` or
    ``|w_o|`` above ``moving_speed``).
    """
    for i in range(6):
        if not math.isfinite(F[i]):
            return READING_NONFINITE
        if abs(F[i]) > bound[i]:
            return READING_IMPLAUSIBLE
    if has_good:
        for i in range(6):
            if abs(F[i] - previous[i]) > jump[i] and abs(F[i] - good[i]) > jump[i]:
                return READING_IMPLAUSIBLE
    W = np.empty(6)
    W[0], W[1], W[2] = weight[0], weight[1], weight[2]
    W[3] = l[1] * weight[2] - l[2] * weight[1]
    W[4] = l[2] * weight[0] - l[0] * weight[2]
    W[5] = l[0] * weight[1] - l[1] * weight[0]
    for k in range(J.shape[1]):
        tF = 0.0
        tW = 0.0
        for i in range(6):
            tF += J[i, k] * F[i]
            tW += J[i, k] * W[i]
        if abs(tF) > factor * (limit[k] + abs(g[k]) + abs(tW)):
            return READING_IMPLAUSIBLE
    change = 0.0
    for i in range(6):
        change = max(change, abs(F[i] - previous[i]))
    if change > tolerance:
        return READING_OK
    v2 = xd_o[0] * xd_o[0] + xd_o[1] * xd_o[1] + xd_o[2] * xd_o[2]
    w2 = xd_o[3] * xd_o[3] + xd_o[4] * xd_o[4] + xd_o[5] * xd_o[5]
    s2 = moving_speed * moving_speed
    return READING_UNCHANGED if (v2 > s2 or w2 > s2) else READING_OK


@_jit
def first_beyond(v, limit):
    """The first index ``j`` with ``|v_j| > limit_j``, or -1 (the velocity plausibility check
    of a controller's step)."""
    for j in range(v.shape[0]):
        if abs(v[j]) > limit[j]:
            return j
    return -1


@_jit
def copy_reading(F, good, previous):
    """``good = previous = F`` (6,): a good reading accepted."""
    for i in range(6):
        good[i] = previous[i] = F[i]


@_jit
def hold_torque(J, M, g, v, l, f_o, brake, out):
    """The safe-mode torque: ``out = g - J^T F_hold - brake M v`` with ``F_hold = [f; t - l x f]``
    for ``f_o = [f; t]`` (6,), the wrench the hand's share of the still object needs at the
    object's centre of mass: the robot holds its share and brakes its own motion."""
    F = np.empty(6)
    F[0], F[1], F[2] = f_o[0], f_o[1], f_o[2]
    F[3] = f_o[3] - (l[1] * f_o[2] - l[2] * f_o[1])
    F[4] = f_o[4] - (l[2] * f_o[0] - l[0] * f_o[2])
    F[5] = f_o[5] - (l[0] * f_o[1] - l[1] * f_o[0])
    nv = J.shape[1]
    for k in range(nv):
        s = g[k]
        for i in range(6):
            s -= J[i, k] * F[i]
        for j in range(nv):
            s -= brake * M[k, j] * v[j]
        out[k] = s


# -- a controller's step in few crossings (coopctrl.controllers) ------------------------------
# A controller keeps its constants in one float64 buffer and its step's arrays in another;
# these layouts name the slices (Python takes views of the same slices: ``buffer_views``), so a
# compiled call takes a handful of buffers instead of thirty arrays.


def _layout(*fields):
    """``{name: (offset, shape)}`` of consecutive fields, and the total size."""
    out, at = {}, 0
    for name, shape in fields:
        out[name] = (at, shape)
        at += int(np.prod(shape))
    return out, at


CONSTANTS_LAYOUT, CONSTANTS_SIZE = _layout(
    ("D", (6,)), ("K", (6,)), ("c", ()), ("inv_mass", ()), ("inertia", (3, 3)),
    ("inertia_inv", (3, 3)), ("weight", (3,)), ("f_int", (6,)), ("has_f_int", ()),
    ("R_oi_T", (3, 3)), ("l_body", (3,)), ("wrench_bound", (6,)), ("spike_factor", ()),
    ("stuck_tolerance", ()), ("moving_speed", ()), ("jump", (6,)),
)  # fmt: skip
STEP_LAYOUT, STEP_SIZE = _layout(
    ("R_o", (3, 3)), ("p_o", (3,)), ("xd_o", (6,)), ("l", (3,)), ("p_d", (3,)), ("R_d", (3, 3)),
    ("xd_d", (6,)), ("xdd_d", (6,)), ("error", (6,)), ("inv_M_o", (6, 6)), ("U0", (6,)),
    ("alpha", (6, 6)), ("reading", (6,)),
)  # fmt: skip
# a follower's estimate: the committed one, the step's proposal, and the parameters of a
# prescribed-performance estimator with an exponential performance function (per axis)
ESTIMATE_LAYOUT, ESTIMATE_SIZE = _layout(
    ("p_df", (3,)), ("R_df", (3, 3)), ("xd_df", (6,)), ("new_p_df", (3,)), ("new_R_df", (3, 3)),
    ("new_xd_df", (6,)), ("rho_span", (6,)), ("rho_inf", (6,)), ("rho_decay", ()), ("k", (6,)),
    ("inv_one_minus_w", ()), ("xi_max", ()),
)  # fmt: skip
# [p_df, R_df, xd_df] come first, the proposal next, as long
ESTIMATE_COMMITTED = ESTIMATE_LAYOUT["new_p_df"][0]
# the offsets as module constants, numpy integers: numba compiles a function once per literal
# Python int it is given, but once for every int64
_K = [np.int64(o) for o, _ in CONSTANTS_LAYOUT.values()]
(K_D, K_K, K_C, K_INV_MASS, K_INERTIA, K_INERTIA_INV, K_WEIGHT, K_F_INT, K_HAS_F_INT, K_R_OI_T,
 K_L_BODY, K_BOUND, K_SPIKE, K_TOLERANCE, K_SPEED, K_JUMP) = _K  # fmt: skip
(S_R_O, S_P_O, S_XD_O, S_L, S_P_D, S_R_D, S_XD_D, S_XDD_D, S_ERROR, S_INV_M_O, S_U0, S_ALPHA,
 S_READING) = (np.int64(o) for o, _ in STEP_LAYOUT.values())  # fmt: skip
(E_P, E_R, E_XD, E_NEW_P, E_NEW_R, E_NEW_XD, E_SPAN, E_RHO_INF, E_DECAY, E_K, E_INV_1MW,
 E_XI_MAX) = (np.int64(o) for o, _ in ESTIMATE_LAYOUT.values())  # fmt: skip


def buffer_views(buffer: np.ndarray, layout: dict) -> dict:
    """Named views of ``buffer`` (shaped as the layout says; scalars are 1-element views)."""
    return {
        name: buffer[o : o + max(1, int(np.prod(shape)))].reshape(shape or (1,))
        for name, (o, shape) in layout.items()
    }


@_jit
def _v3(x, o):
    return x[o : o + 3]


@_jit
def _v6(x, o):
    return x[o : o + 6]


@_jit
def _m3(x, o):
    return x[o : o + 9].reshape((3, 3))


@_jit
def _m6(x, o):
    return x[o : o + 36].reshape((6, 6))


PATH_ROW = 20  # a minimum-jerk path row: [t_start, T, p_a (3), R_a (3 x 3), d (6)]


@_jit
def _min_jerk(tau):
    """``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` and its derivatives in ``tau``."""
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2)
    return s, ds, dds


@_jit
def min_jerk_point(path, t, p, R, xd, xdd):
    """The pose, twist and acceleration at ``t`` of a minimum-jerk path through waypoints
    (:class:`~coopctrl.trajectory.MinimumJerkSE3`), written into ``p, R, xd, xdd``.

    ``path`` (flat, rows of :data:`PATH_ROW`): one row per segment, then a row holding the last
    pose (its ``t_start`` the end time). Before the first row's start it holds the first pose,
    from the last row's on the last pose; in segment ``i``, ``s = s(tau)``,
    ``tau = (t - t_i)/T_i``, and the point is :func:`geodesic_point`'s.
    """
    rows = path.shape[0] // PATH_ROW
    i = 0
    while i + 1 < rows and path[(i + 1) * PATH_ROW] <= t:
        i += 1
    o = i * PATH_ROW
    if t <= path[0] or i == rows - 1:  # at rest at the first or the last pose
        for j in range(3):
            p[j] = path[o + 2 + j]
            for m in range(3):
                R[j, m] = path[o + 5 + 3 * j + m]
        xd[:] = 0.0
        xdd[:] = 0.0
        return
    T = path[o + 1]
    s, ds, dds = _min_jerk((t - path[o]) / T)
    geodesic_point(_v3(path, o + 2), _m3(path, o + 5), _v6(path, o + 14), s, ds / T,
                   dds / (T * T), p, R, xd, xdd)  # fmt: skip


@_jit
def prescribed_performance_reference(s, e, t, dt):
    """A follower's reference (21)-(23) with an exponential performance function: the
    committed estimate of ``e`` (layout :data:`ESTIMATE_LAYOUT`) advanced by explicit Euler on
    SE(3) over ``dt`` (:func:`se3_euler_step`), its pose error against the object state in
    ``s``, ``rho(t) = span exp(-decay t) + rho_inf`` and :func:`prescribed_performance_rates`;
    the proposal into ``e``, the reference into ``s``. Returns ``max |xi|`` (unclipped)."""
    p_new, R_new, xd_new = _v3(e, E_NEW_P), _m3(e, E_NEW_R), _v6(e, E_NEW_XD)
    se3_euler_step(_v3(e, E_P), _m3(e, E_R), _v6(e, E_XD), dt, p_new, R_new)
    error = np.empty(6)
    pose_error(_v3(s, S_P_O), _m3(s, S_R_O), p_new, R_new, error)
    rho, rho_rate = exponential_performance(_v6(e, E_SPAN), _v6(e, E_RHO_INF), e[E_DECAY], t)
    xd, xdd, peak = prescribed_performance_rates(
        error, _v6(s, S_XD_O), rho, rho_rate, _v6(e, E_K), e[E_INV_1MW], e[E_XI_MAX]
    )
    xd_new[:] = xd
    _v3(s, S_P_D)[:] = p_new
    _m3(s, S_R_D)[:] = R_new
    _v6(s, S_XD_D)[:] = xd
    _v6(s, S_XDD_D)[:] = xdd
    return peak


@_jit
def cooperative_prepare(s, k, path, e, t, dt, R_i, p_i, twist_i, Lambda, mu, p):
    """A controller's step up to the reading, in one call: the object state (5)-(6) from this
    robot's grasp, the reference and :func:`cooperative_wrench`, into the step buffer ``s``
    (layout :data:`STEP_LAYOUT`) from the constants ``k`` (:data:`CONSTANTS_LAYOUT`).

    The reference: the minimum-jerk ``path`` at ``t`` when it has rows
    (:func:`min_jerk_point`), else a follower's estimate ``e`` at its time ``t`` a step ``dt``
    after the last (:func:`prescribed_performance_reference`) when it has entries, else the one
    already in ``s``. Returns the estimator's ``max |xi|`` (0 without one).
    """
    R_o, p_o, xd_o, l = _m3(s, S_R_O), _v3(s, S_P_O), _v6(s, S_XD_O), _v3(s, S_L)
    object_state(R_i, p_i, twist_i, _m3(k, K_R_OI_T), _v3(k, K_L_BODY), R_o, p_o, xd_o, l)
    p_d, R_d, xd_d, xdd_d = _v3(s, S_P_D), _m3(s, S_R_D), _v6(s, S_XD_D), _v6(s, S_XDD_D)
    peak = 0.0
    if path.shape[0] > 0:
        min_jerk_point(path, t, p_d, R_d, xd_d, xdd_d)
    elif e.shape[0] > 0:
        peak = prescribed_performance_reference(s, e, t, dt)
    cooperative_wrench(
        p_o, R_o, xd_o, l, p_d, R_d, xd_d, xdd_d, _v6(k, K_D), _v6(k, K_K), k[K_C],
        k[K_INV_MASS], _m3(k, K_INERTIA), _m3(k, K_INERTIA_INV), _v3(k, K_WEIGHT),
        _v6(k, K_F_INT), k[K_HAS_F_INT] != 0.0, Lambda, mu, p,
        _v6(s, S_ERROR), _m6(s, S_INV_M_O), _v6(s, S_U0), _m6(s, S_ALPHA),
    )  # fmt: skip
    return peak


TORQUE_NONFINITE = 8  # added to the reading's code when the torque would not be finite


@_jit
def sensed_torque(
    F, s, k, previous, good, has_good, J, g, limit, JbarT, tau_in, filter_state, filter_alpha,
    filtered, tau,
):  # fmt: skip
    """The torque stage of a controller's step in one call: classify the reading
    (:func:`check_reading`), low-pass it (``filtered = state + alpha (F - state)``; ``alpha = 0``
    passes it; a bad reading leaves the filter where it was, unfiltered the last good one is
    used), then (9) into ``tau``.

    Returns:
        The reading's ``READING_*`` code, plus :data:`TORQUE_NONFINITE` when ``tau`` is not
        finite; for a bad reading without a good one, the code alone (nothing is written).
    """
    l, xd_o = _v3(s, S_L), _v6(s, S_XD_O)
    code = check_reading(
        F, previous, good, has_good, _v6(k, K_JUMP), J, g, limit, l, _v3(k, K_WEIGHT),
        k[K_SPIKE], _v6(k, K_BOUND), k[K_TOLERANCE], xd_o, k[K_SPEED],
    )  # fmt: skip
    source = F
    hold = False
    if code >= READING_NONFINITE:
        if not has_good:
            return code
        source = good
        hold = filter_alpha > 0.0
    for i in range(6):
        if hold:
            filtered[i] = filter_state[i]
        elif filter_alpha > 0.0:
            filtered[i] = filter_state[i] + filter_alpha * (source[i] - filter_state[i])
        else:
            filtered[i] = source[i]
    reading_torque(J, JbarT, _v6(s, S_U0), _m6(s, S_ALPHA), filtered, tau_in, tau)
    if not _all_finite(tau):
        return code + TORQUE_NONFINITE
    return code


# -- configurations (Pinocchio's ``difference`` for the joints of mobile manipulators) -----------

JOINT_VECTOR = 0  # one coordinate per dof (revolute, prismatic, helical): q1 - q0
JOINT_CIRCLE = 1  # an unbounded revolute joint as (cos, sin): the angle from q0 to q1


@_jit
def configuration_difference(joints, q0, q1, out):
    """``out = q1 (-) q0`` (nv,), Pinocchio's ``difference(model, q0, q1)``, for a model whose
    joints are described by ``joints`` (n, 3): ``[index in q, index in v, JOINT_*]``."""
    for j in range(joints.shape[0]):
        iq, iv = joints[j, 0], joints[j, 1]
        if joints[j, 2] == JOINT_VECTOR:
            out[iv] = q1[iq] - q0[iq]
        else:
            c0, s0, c1, s1 = q0[iq], q0[iq + 1], q1[iq], q1[iq + 1]
            out[iv] = math.atan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)


@_jit
def object_following_posture(
    p_o, R_o, xd_o, q, v, h, M, base_in_object, joints, kp, kd, q_ref, v_ref, error, out
):  # fmt: skip
    """:class:`~coopctrl.controllers.ObjectFollowingPosture` in one call:
    :func:`planar_base_reference`, ``error = q_ref (-) q`` and :func:`null_space_torque`."""
    planar_base_reference(p_o, R_o, xd_o, q, base_in_object, q_ref, v_ref)
    configuration_difference(joints, q, q_ref, error)
    null_space_torque(h, M, v, error, v_ref, kp, kd, out)


# -- the MuJoCo plant (coopctrl.sim.mujoco_plant) --------------------------------------------------


@_jit
def weld_wrenches(efc_J, efc_force, obj_dof, R, offsets_body, out):
    """``F_i`` (N, 6) from N welds' constraint rows (the first 6N rows of ``efc``, in order).

    Weld i's generalized force on the object's free joint is ``g = J_e^T f_e`` restricted to
    its six dofs: ``[force (world); torque (body axes, about the CoM)]``, applied by the hand. The
    hand feels the opposite: ``f_i = -g_f``, ``t_i = -R g_t - l_i x f_i`` about the grasp point,
    ``l_i = R offset_i``.
    """
    n = out.shape[0]
    for i in range(n):
        g = np.zeros(6)
        for r in range(6 * i, 6 * i + 6):
            f = efc_force[r]
            for k in range(6):
                g[k] += efc_J[r, obj_dof + k] * f
        l = np.empty(3)
        for a in range(3):
            l[a] = (
                R[a, 0] * offsets_body[i, 0]
                + R[a, 1] * offsets_body[i, 1]
                + R[a, 2] * offsets_body[i, 2]
            )
        fx, fy, fz = -g[0], -g[1], -g[2]
        out[i, 0], out[i, 1], out[i, 2] = fx, fy, fz
        for a in range(3):
            out[i, 3 + a] = -(R[a, 0] * g[3] + R[a, 1] * g[4] + R[a, 2] * g[5])
        out[i, 3] -= l[1] * fz - l[2] * fy
        out[i, 4] -= l[2] * fx - l[0] * fz
        out[i, 5] -= l[0] * fy - l[1] * fx
