"""Cartesian impedance control of the 4-DOF arm, as a pure function of model/data/target.

Task: TCP position (3, world axes) and, when its stiffness is > 0, the hand pitch ψ (1).
With Jp the TCP position Jacobian, jψ the pitch row and e = x_d − x::

    F   = sat_Fmax(K e) − D ẋ                     (spring saturated at the force limit)
    Mψ  = kψ (ψ_d − ψ) − dψ ψ̇
    τ   = Jᵀ [F; Mψ] + N (Kq (q_0 − q) − Dq q̇) + b(q, q̇)
    N   = I − Jᵀ Λ J M⁻¹,   Λ = (J M⁻¹ Jᵀ)⁻¹     (dynamically consistent null space)

b = ``qfrc_bias`` (gravity and Coriolis), so at rest against an obstacle the TCP force is
exactly ``K e`` (capped at the limit). With no damping given, each axis gets the critical
value ``D_ii = 2 ζ sqrt(K_ii Λ_ii)`` at the current posture. A joint faster than its speed
limit is braked; torques are clipped to the actuator limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from teletwin.errors import SimError
from teletwin.scene import RobotSpec
from teletwin.sim._mj import MjData, MjModel, mujoco
from teletwin.sim.arm_model import ArmModel

__all__ = [
    "ImpedanceGains",
    "ImpedanceOutput",
    "ImpedanceTarget",
    "InertiaTerms",
    "impedance_torques",
    "inertia_terms",
]

FloatArray = npt.NDArray[np.float64]
_EPS = 1e-6
_BRAKE_TIME_S = 0.01


def _vec3(v: object, name: str) -> FloatArray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise SimError(f"ImpedanceGains.{name}: expected 3 finite numbers >= 0, got {v!r}")
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class ImpedanceGains:
    """Stiffness and damping per axis, and the limits of the impedance controller.

    Attributes:
        stiffness_n_per_m: (3,) translational stiffness along world x, y, z, N/m.
        damping_ns_per_m: (3,) translational damping, N·s/m; None → critical (ζ below).
        damping_ratio: ζ used when a damping is None.
        pitch_stiffness_nm_per_rad: hand pitch stiffness; 0 frees the pitch to the posture.
        pitch_damping_nms_per_rad: pitch damping; None → critical.
        posture_stiffness_nm_per_rad, posture_damping_nms_per_rad: null-space posture term.
        force_limit_n: largest spring force the controller commands, N.
    """

    stiffness_n_per_m: FloatArray = field(default_factory=lambda: _vec3(800.0, "stiffness"))
    damping_ns_per_m: FloatArray | None = None
    damping_ratio: float = 1.0
    pitch_stiffness_nm_per_rad: float = 40.0
    pitch_damping_nms_per_rad: float | None = None
    posture_stiffness_nm_per_rad: float = 4.0
    posture_damping_nms_per_rad: float = 1.0
    force_limit_n: float = 40.0

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "stiffness_n_per_m", _vec3(self.stiffness_n_per_m, "stiffness_n_per_m")
        )
        if self.damping_ns_per_m is not None:
            object.__setattr__(
                self, "damping_ns_per_m", _vec3(self.damping_ns_per_m, "damping_ns_per_m")
            )
        for name in (
            "damping_ratio",
            "pitch_stiffness_nm_per_rad",
            "posture_stiffness_nm_per_rad",
            "posture_damping_nms_per_rad",
            "force_limit_n",
        ):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise SimError(f"ImpedanceGains.{name} must be finite and >= 0, got {v!r}")
        pd = self.pitch_damping_nms_per_rad
        if pd is not None and not (np.isfinite(pd) and pd >= 0):
            raise SimError(f"ImpedanceGains.pitch_damping_nms_per_rad must be >= 0, got {pd!r}")


@dataclass(frozen=True)
class ImpedanceTarget:
    """Where the impedance's spring is anchored.

    Attributes:
        p_world: (3,) TCP target, metres.
        pitch_rad: hand pitch target (π/2 = pointing down).
        q_posture: (4,) null-space posture, rad.
    """

    p_world: FloatArray
    pitch_rad: float
    q_posture: FloatArray


@dataclass(frozen=True)
class ImpedanceOutput:
    """Torques (4,) N·m to apply, the commanded TCP force (3,) N and whether it saturated."""

    tau: FloatArray
    force_world_n: FloatArray
    saturated: bool


@dataclass(frozen=True)
class InertiaTerms:
    """The posture-dependent parts of the law, cheap to reuse for a few milliseconds.

    Attributes:
        damping: (m,) task damping (3 translational, then pitch when used).
        null_space: (4, 4) projector N.
        brake: (4,) joint-speed brake gains, N·m·s/rad.
        speed_limit: (4,) joint speed limits, rad/s (the spec's, as an array).
        torque_limit: (4,) actuator torque limits, N·m (the spec's, as an array).
    """

    damping: FloatArray
    null_space: FloatArray
    brake: FloatArray
    speed_limit: FloatArray
    torque_limit: FloatArray


def _jacobians(model: MjModel, data: MjData, arm: ArmModel) -> tuple[FloatArray, FloatArray]:
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, jacr, arm.tcp_site)
    pitch_axis = data.xmat[arm.turret_body].reshape(3, 3)[:, 1]
    return jacp[:, arm.dof], pitch_axis @ jacr[:, arm.dof]


def inertia_terms(
    model: MjModel, data: MjData, arm: ArmModel, spec: RobotSpec, gains: ImpedanceGains
) -> InertiaTerms:
    """Critical damping, null-space projector and brake gains at the current posture."""
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    M = full[np.ix_(arm.dof, arm.dof)]
    M_inv = np.linalg.inv(M)
    Jp, j_pitch = _jacobians(model, data, arm)
    K = gains.stiffness_n_per_m
    if gains.damping_ns_per_m is None:
        lam_p = np.linalg.inv(Jp @ M_inv @ Jp.T + _EPS * np.eye(3))
        damping = 2.0 * gains.damping_ratio * np.sqrt(K * np.maximum(np.diag(lam_p), 0.0))
    else:
        damping = np.array(gains.damping_ns_per_m)
    J = Jp
    if gains.pitch_stiffness_nm_per_rad > 0.0:
        J = np.vstack([Jp, j_pitch[None]])
        d_psi = gains.pitch_damping_nms_per_rad
        if d_psi is None:
            lam_psi = 1.0 / max(float(j_pitch @ M_inv @ j_pitch), _EPS)
            d_psi = 2.0 * gains.damping_ratio * np.sqrt(gains.pitch_stiffness_nm_per_rad * lam_psi)
        damping = np.append(damping, d_psi)
    lam = np.linalg.inv(J @ M_inv @ J.T + _EPS * np.eye(J.shape[0]))
    null_space = np.eye(4) - J.T @ lam @ J @ M_inv
    return InertiaTerms(
        damping=damping,
        null_space=null_space,
        brake=np.diag(M) / _BRAKE_TIME_S,
        speed_limit=np.asarray(spec.joint_speed_limit_rad_s, dtype=np.float64),
        torque_limit=np.asarray(spec.joint_torque_limit_nm, dtype=np.float64),
    )


def impedance_torques(
    model: MjModel,
    data: MjData,
    arm: ArmModel,
    spec: RobotSpec,
    target: ImpedanceTarget,
    gains: ImpedanceGains,
    inertia: InertiaTerms | None = None,
) -> ImpedanceOutput:
    """Joint torques of the Cartesian impedance law at the state in ``data``.

    ``data`` must hold a forward pass at the current state (``mj_forward`` or a step).
    ``inertia`` may come from an :func:`inertia_terms` call a few milliseconds old (the
    site refreshes it every 10 ms); None computes it now.
    """
    if inertia is None:
        inertia = inertia_terms(model, data, arm, spec, gains)
    q = data.qpos[arm.qpos]
    qd = data.qvel[arm.dof]
    Jp, j_pitch = _jacobians(model, data, arm)
    K = gains.stiffness_n_per_m
    spring = K * (target.p_world - data.site_xpos[arm.tcp_site])
    f_norm = math.sqrt(float(spring @ spring))
    saturated = f_norm > gains.force_limit_n
    if saturated:
        spring = spring * (gains.force_limit_n / f_norm)
    D = inertia.damping
    tau = Jp.T @ (spring - D[:3] * (Jp @ qd))
    if D.shape[0] == 4:
        d = target.pitch_rad - (float(q[1] + q[2] + q[3]) - math.pi / 2)  # hand_pitch_rad(q)
        psi_err = math.atan2(math.sin(d), math.cos(d))
        moment = gains.pitch_stiffness_nm_per_rad * psi_err - D[3] * float(j_pitch @ qd)
        tau = tau + j_pitch * moment
    posture = gains.posture_stiffness_nm_per_rad * (target.q_posture - q)
    tau = tau + inertia.null_space @ (posture - gains.posture_damping_nms_per_rad * qd)
    tau = tau + data.qfrc_bias[arm.dof]
    excess = np.sign(qd) * np.maximum(np.abs(qd) - inertia.speed_limit, 0.0)
    tau = tau - inertia.brake * excess
    tau_max = inertia.torque_limit
    return ImpedanceOutput(
        tau=np.minimum(np.maximum(tau, -tau_max), tau_max),
        force_world_n=spring,
        saturated=saturated,
    )
