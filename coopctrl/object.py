"""The manipulated object: a rigid body, its dynamics (11) and the grasp kinematics (5)-(7).

Object coordinates (docs/design.md Sec. 2): the position ``p_o`` of the centre of mass and the
orientation ``R_o``; velocity ``xd_o = [v_o; w_o]`` in world axes. With ``m`` the mass and
``I_b`` the inertia about the centre of mass in body axes::

    M_o = blkdiag(m I, R_o I_b R_o^T),   C_o xd_o = [0; w_o x (I_w w_o)],   G_o = [-m g; 0]  (11)

with ``g`` the gravity vector, and for a grasp at ``l_i = p_i - p_o`` (world axes)::

    J_oi = [[I, -[l_i]x], [0, I]]  (6),    dJ_oi xd_o = [w_o x (w_o x l_i); 0]  (7).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from . import _kernels as kern
from ._validation import positive
from .errors import ConfigurationError, DimensionError, NonFiniteInputError, SingularGraspError

__all__ = [
    "RigidObject", "GRAVITY", "grasp_jacobian", "grasp_drift", "check_grasp_transform",
    "perturbed_object",
]  # fmt: skip

#: Gravity vector in the world [m/s^2] (z up).
GRAVITY = np.array([0.0, 0.0, -9.81])


def grasp_jacobian(l_world: np.ndarray) -> np.ndarray:
    """``J_oi = [[I, -[l]x], [0, I]]`` (6): object twist to end-effector twist.

    Args:
        l_world: grasp offset ``l_i = p_i - p_o`` (3,) in world axes [m].
    """
    J = np.empty((6, 6))
    kern.grasp_jacobian(np.asarray(l_world, dtype=float), J)
    return J


def grasp_drift(l_world: np.ndarray, w_o: np.ndarray) -> np.ndarray:
    """``dJ_oi xd_o = [w_o x (w_o x l_i); 0]`` (7) [m/s^2].

    Args:
        l_world: grasp offset (3,) in world axes [m].
        w_o: object angular velocity (3,) in world axes [rad/s].
    """
    out = np.empty(6)
    kern.grasp_drift(np.asarray(l_world, dtype=float), np.asarray(w_o, dtype=float), out)
    return out


def check_grasp_transform(name: str, transform: pin.SE3) -> pin.SE3:
    """Validate a grasp transform: finite, with a proper rotation (orthonormal, det +1)."""
    if not isinstance(transform, pin.SE3):
        raise ConfigurationError(f"{name} must be a pin.SE3, got {type(transform).__name__}")
    R, p = transform.rotation, transform.translation
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(p))):
        raise NonFiniteInputError(f"{name} must be finite")
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-8) or np.linalg.det(R) < 0.5:
        raise SingularGraspError(f"{name}: rotation is not a proper rotation (R^T R = I, det +1)")
    return pin.SE3(transform)


class RigidObject:
    """A rigid object held by the team.

    Args:
        mass: mass ``m`` > 0 [kg].
        inertia: inertia about the centre of mass in body axes, (3, 3) symmetric positive
            definite or (3,) principal moments [kg m^2].
        com: centre of mass in the object's geometric frame (3,) [m]; the object's pose in
            coopctrl is that of its centre-of-mass frame, so this only places drawings.
        box_size: optional (x, y, z) size of a box to draw [m].

    Raises:
        ConfigurationError: non-positive mass, or an inertia that is not positive definite.
    """

    def __init__(self, mass: float, inertia, com=(0.0, 0.0, 0.0), box_size=None) -> None:
        self.mass = positive("mass", mass)
        I = np.asarray(inertia, dtype=float)
        if I.shape == (3,):
            I = np.diag(I)
        if I.shape != (3, 3):
            raise DimensionError(f"inertia must be (3, 3) or (3,), got shape {I.shape}")
        if not np.all(np.isfinite(I)):
            raise NonFiniteInputError("inertia must be finite")
        if not np.allclose(I, I.T) or np.linalg.eigvalsh(I).min() <= 0.0:
            raise ConfigurationError("inertia must be symmetric positive definite")
        self.inertia_body = I
        self.inertia_body_inv = np.linalg.inv(I)
        self.com = np.asarray(com, dtype=float).reshape(3)
        if box_size is not None:
            sides = np.asarray(box_size, dtype=float)
            if sides.shape != (3,) or not np.all(np.isfinite(sides)) or np.any(sides <= 0.0):
                raise ConfigurationError(f"box_size: three finite sides > 0 [m], got {box_size!r}")
        self.box_size = None if box_size is None else tuple(float(s) for s in box_size)
        self._weight = -self.mass * GRAVITY  # G_o linear part: -m g

    @classmethod
    def box(cls, mass: float, size) -> RigidObject:
        """A uniform box of the given mass [kg] and size (x, y, z) [m], each side > 0."""
        sides = np.asarray(size, dtype=float)
        if sides.shape != (3,) or not np.all(np.isfinite(sides)) or np.any(sides <= 0.0):
            raise ConfigurationError(f"size: three finite sides > 0 [m], got {size!r}")
        a, b, c = (float(s) for s in sides)
        moments = mass / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
        return cls(mass, moments, box_size=(a, b, c))

    def inertia_world(self, R: np.ndarray) -> np.ndarray:
        """``M_o = blkdiag(m I, R I_b R^T)`` (11), (6, 6)."""
        M = np.zeros((6, 6))
        M[:3, :3] = self.mass * np.eye(3)
        M[3:, 3:] = R @ self.inertia_body @ R.T
        return M

    def inverse_inertia_world(self, R: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``M_o^-1 = blkdiag(I/m, R I_b^-1 R^T)``, (6, 6); written into ``out`` if given."""
        out = np.empty((6, 6)) if out is None else out
        kern.object_inverse_inertia(R, 1.0 / self.mass, self.inertia_body_inv, out)
        return out

    def bias(self, R: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``b_o = C_o xd_o + G_o = [-m g; w x (I_w w)]`` (11) [N, N m]."""
        out = np.empty(6)
        kern.object_bias(R, w, self.inertia_body, self._weight, out)
        return out

    def weight(self) -> np.ndarray:
        """``-m g`` (3,) [N]: the force that holds the object against gravity."""
        return self._weight.copy()

    def __repr__(self) -> str:
        return f"RigidObject(mass={self.mass!r}, box_size={self.box_size!r})"


def perturbed_object(
    obj: RigidObject, deviation: float, rng: np.random.Generator | None, sign: float | None = None
) -> RigidObject:
    """A copy of ``obj``, its mass and inertia scaled by random factors in ``1 +- deviation``
    (``rng``, seeded by the caller), or both by ``1 + sign * deviation`` (a vertex of the set).

    Raises:
        ConfigurationError: ``deviation`` outside [0, 1), or not exactly one of ``rng`` and
            ``sign``.
    """
    if not (isinstance(deviation, (int, float)) and 0.0 <= deviation < 1.0):
        raise ConfigurationError(f"deviation must be in [0, 1), got {deviation!r}")
    if (rng is None) == (sign is None):
        raise ConfigurationError("perturbed_object: give either rng or sign")
    if sign is None:
        fm, fi = 1.0 + rng.uniform(-deviation, deviation, 2)
    else:
        fm = fi = 1.0 + float(sign) * deviation
    return RigidObject(fm * obj.mass, fi * obj.inertia_body, obj.com, obj.box_size)
