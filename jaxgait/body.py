"""The 7-segment, 6-DOF sagittal body of [KJ] §2.2 as an MJCF model built from parameters.

Segments: HAT (head-arms-trunk, the root body, its frame at the hip joint), and per leg a thigh,
a shank and a foot. Degrees of freedom (``qpos`` layout, 9 in all):

    0 root_x   slide along +x (forward)               m
    1 root_z   slide along +z (up); 0 = hip at its initial height above the ground, see INIT
    2 pitch    hinge about +y: trunk forward lean +   rad
    3 hip_r    hinge about -y: hip flexion +          rad   (thigh relative to the trunk)
    4 knee_r   hinge about +y: knee flexion +         rad
    5 ankle_r  hinge about -y: ankle dorsiflexion +   rad
    6-8        the same for the left leg

so that every joint angle has the project convention of :mod:`jaxgait.muscles` directly.
MuJoCo's constraint solver and contacts are disabled: joint limits and ground contact are our
own JAX forces (:mod:`jaxgait.contact`, :func:`joint_limit_torques`). Segment lengths, masses,
COM positions and inertias scale body mass M and height H with [W09] Table 4.1
(:class:`jaxgait.params.BodyParams`).
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .params import GRAVITY, BodyParams, JointLimitParams

QPOS_NAMES = ("root_x", "root_z", "pitch", "hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l")
NQ = 9
#: qpos indices of (hip, knee, ankle) for the right (0) and left (1) leg.
LEG_DOFS = ((3, 4, 5), (6, 7, 8))
#: Contact points, in order: right heel, right ball, left heel, left ball.
CONTACT_NAMES = ("heel_r", "ball_r", "heel_l", "ball_l")


@dataclass(frozen=True)
class Geometry:
    """Derived segment geometry (SI units), all plain floats (static under jit)."""

    l_hat: float
    l_thigh: float
    l_shank: float
    l_foot: float
    ankle_height: float
    m_hat: float
    m_thigh: float
    m_shank: float
    m_foot: float
    c_hat: float      # HAT COM above the hip
    c_thigh: float    # thigh COM below the hip
    c_shank: float    # shank COM below the knee
    i_hat: float
    i_thigh: float
    i_shank: float
    i_foot: float
    heel: tuple[float, float]   # (forward, up) of the heel point relative to the ankle
    ball: tuple[float, float]
    foot_com: tuple[float, float]

    @property
    def total_mass(self) -> float:
        return self.m_hat + 2 * (self.m_thigh + self.m_shank + self.m_foot)


def geometry(bp: BodyParams = BodyParams()) -> Geometry:
    """Scale [W09] Table 4.1 to body mass and height."""
    L = bp.segment_lengths()
    m = bp.segment_masses()
    lf, ha = L["foot"], L["ankle_height"]
    heel = (-bp.heel_back_frac * lf, -ha)
    ball = (bp.ball_fwd_frac * lf, -ha)
    # Foot COM: halfway along the heel-to-ball line [W09: 0.50 of the foot segment], mid-height.
    foot_com = (0.5 * (heel[0] + ball[0]), -0.5 * ha)
    return Geometry(
        l_hat=L["hat"], l_thigh=L["thigh"], l_shank=L["shank"], l_foot=lf, ankle_height=ha,
        m_hat=m["hat"], m_thigh=m["thigh"], m_shank=m["shank"], m_foot=m["foot"],
        c_hat=bp.com_frac["hat"] * L["hat"], c_thigh=bp.com_frac["thigh"] * L["thigh"],
        c_shank=bp.com_frac["shank"] * L["shank"],
        i_hat=m["hat"] * (bp.gyr_frac["hat"] * L["hat"]) ** 2,
        i_thigh=m["thigh"] * (bp.gyr_frac["thigh"] * L["thigh"]) ** 2,
        i_shank=m["shank"] * (bp.gyr_frac["shank"] * L["shank"]) ** 2,
        i_foot=m["foot"] * (bp.gyr_frac["foot"] * lf) ** 2,
        heel=heel, ball=ball, foot_com=foot_com,
    )


def _inertial(mass, pos, i_yy):
    # Planar: only I_yy matters; the other two axes get the same value so the tensor is valid.
    return (f'<inertial mass="{mass:.6g}" pos="{pos[0]:.6g} 0 {pos[1]:.6g}" '
            f'diaginertia="{i_yy:.6g} {i_yy:.6g} {i_yy:.6g}"/>')


def build_mjcf(bp: BodyParams = BodyParams(), dt: float = 1e-3, hip_height: float | None = None) -> str:
    """The MJCF text of the body. ``hip_height`` places the root (default: legs straight)."""
    g = geometry(bp)
    if hip_height is None:
        hip_height = g.l_thigh + g.l_shank + g.ankle_height
    def leg(side: str, y: float) -> str:
        rgba = "0.8 0.3 0.3 1" if side == "r" else "0.3 0.3 0.8 1"
        return f"""
      <body name="thigh_{side}" pos="0 {y} 0">
        <joint name="hip_{side}" type="hinge" axis="0 -1 0"/>
        {_inertial(g.m_thigh, (0, -g.c_thigh), g.i_thigh)}
        <geom type="capsule" fromto="0 0 0 0 0 {-g.l_thigh:.6g}" size="0.045" rgba="{rgba}"/>
        <body name="shank_{side}" pos="0 0 {-g.l_thigh:.6g}">
          <joint name="knee_{side}" type="hinge" axis="0 1 0"/>
          {_inertial(g.m_shank, (0, -g.c_shank), g.i_shank)}
          <geom type="capsule" fromto="0 0 0 0 0 {-g.l_shank:.6g}" size="0.035" rgba="{rgba}"/>
          <body name="foot_{side}" pos="0 0 {-g.l_shank:.6g}">
            <joint name="ankle_{side}" type="hinge" axis="0 -1 0"/>
            {_inertial(g.m_foot, g.foot_com, g.i_foot)}
            <geom type="capsule" fromto="{g.heel[0]:.6g} 0 {g.heel[1]:.6g} {g.ball[0]:.6g} 0 {g.ball[1]:.6g}" size="0.02" rgba="{rgba}"/>
            <geom type="capsule" fromto="0 0 0 {g.heel[0]:.6g} 0 {g.heel[1]:.6g}" size="0.02" rgba="{rgba}"/>
            <site name="heel_{side}" pos="{g.heel[0]:.6g} 0 {g.heel[1]:.6g}" size="0.01"/>
            <site name="ball_{side}" pos="{g.ball[0]:.6g} 0 {g.ball[1]:.6g}" size="0.01"/>
          </body>
        </body>
      </body>"""
    return f"""<mujoco model="jaxgait_sagittal7">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{dt:.6g}" integrator="Euler" gravity="0 0 {-GRAVITY:.6g}">
    <flag constraint="disable" contact="disable"/>
  </option>
  <default>
    <geom contype="0" conaffinity="0" density="0"/>
    <joint limited="false" damping="0" armature="0"/>
  </default>
  <worldbody>
    <geom name="ground" type="plane" size="50 2 0.1" rgba="0.85 0.85 0.8 1"/>
    <light pos="0 -3 4" dir="0 1 -1"/>
    <body name="hat" pos="0 0 {hip_height:.6g}">
      <joint name="root_x" type="slide" axis="1 0 0"/>
      <joint name="root_z" type="slide" axis="0 0 1"/>
      <joint name="pitch" type="hinge" axis="0 1 0"/>
      {_inertial(g.m_hat, (0, g.c_hat), g.i_hat)}
      <geom type="capsule" fromto="0 0 0 0 0 {g.l_hat:.6g}" size="0.07" rgba="0.6 0.6 0.6 1"/>
      <geom type="sphere" pos="0 0 {g.l_hat + 0.12:.6g}" size="0.1" rgba="0.6 0.6 0.6 1"/>
      <site name="trunk_com" pos="0 0 {g.c_hat:.6g}" size="0.02"/>
{leg("r", -0.1)}
{leg("l", 0.1)}
    </body>
  </worldbody>
</mujoco>
"""


def build_model(bp: BodyParams = BodyParams(), dt: float = 1e-3):
    """A compiled ``mujoco.MjModel`` of :func:`build_mjcf`."""
    import mujoco

    return mujoco.MjModel.from_xml_string(build_mjcf(bp, dt))


# ------------------------------------------------------------------------------------------
# Planar kinematics in JAX (exactly the kinematic tree of the MJCF; tested against MuJoCo C)
# ------------------------------------------------------------------------------------------

def _down(phi):
    """The segment axis (x, z) of a segment hanging down, rotated by φ about +y."""
    return jnp.stack([-jnp.sin(phi), -jnp.cos(phi)], axis=-1)


def _rot(phi, v):
    """Rotate the body-frame (forward, up) vector v by φ about +y."""
    c, s = jnp.cos(phi), jnp.sin(phi)
    return jnp.stack([v[0] * c + v[1] * s, -v[0] * s + v[1] * c], axis=-1)


def leg_points(g: Geometry, qpos: jnp.ndarray, hip_height: float):
    """World (x, z) of the hip, knee, ankle, heel and ball of both legs.

    Returns a dict of arrays shaped (2, 2) = (leg, xz).
    """
    hip = jnp.stack([qpos[0], qpos[1] + hip_height])
    out = {k: [] for k in ("hip", "knee", "ankle", "heel", "ball", "toe_axis")}
    for leg, (ih, ik, ia) in enumerate(LEG_DOFS):
        phi_th = qpos[2] - qpos[ih]
        phi_sh = phi_th + qpos[ik]
        phi_f = phi_sh - qpos[ia]
        knee = hip + g.l_thigh * _down(phi_th)
        ankle = knee + g.l_shank * _down(phi_sh)
        out["hip"].append(hip)
        out["knee"].append(knee)
        out["ankle"].append(ankle)
        out["heel"].append(ankle + _rot(phi_f, g.heel))
        out["ball"].append(ankle + _rot(phi_f, g.ball))
        out["toe_axis"].append(_rot(phi_f, (1.0, 0.0)))
    return {k: jnp.stack(v) for k, v in out.items()}


def contact_points(g: Geometry, qpos: jnp.ndarray, hip_height: float) -> jnp.ndarray:
    """(4, 2) world (x, z) of heel_r, ball_r, heel_l, ball_l."""
    p = leg_points(g, qpos, hip_height)
    return jnp.stack([p["heel"][0], p["ball"][0], p["heel"][1], p["ball"][1]])


def _perp(r):
    """∂/∂φ of a vector r = R(φ) v rotated by φ about +y: (r_z, -r_x) (see :func:`_rot`)."""
    return jnp.stack([r[1], -r[0]])


def contact_points_and_jacobian(g: Geometry, qpos: jnp.ndarray, hip_height: float):
    """(4, 2) contact points (as :func:`contact_points`, the same operations) and their
    Jacobian J = ∂p/∂q (4, 2, 9) in closed form.

    Planar chain of a leg: p = hip + a + b + f, with the thigh a = l_th down(φ_th), the shank
    b = l_sh down(φ_sh) and the foot vector f = R(φ_f) v, φ_th = θ_pitch - θ_hip,
    φ_sh = φ_th + θ_knee, φ_f = φ_sh - θ_ankle. Each segment vector turns with its angle, so
    ∂r/∂φ = r⊥ = (r_z, -r_x), and

        ∂p/∂x = (1, 0),  ∂p/∂z = (0, 1),
        ∂p/∂θ_pitch = (a + b + f)⊥ = -∂p/∂θ_hip,  ∂p/∂θ_knee = (b + f)⊥,  ∂p/∂θ_ankle = -f⊥,

    zero on the other leg's joints.
    """
    hip = jnp.stack([qpos[0], qpos[1] + hip_height])
    one, zero = jnp.ones((), qpos.dtype), jnp.zeros((), qpos.dtype)
    ex, ez = jnp.stack([one, zero]), jnp.stack([zero, one])
    pts, jac = [], []
    for ih, ik, ia in LEG_DOFS:
        phi_th = qpos[2] - qpos[ih]
        phi_sh = phi_th + qpos[ik]
        phi_f = phi_sh - qpos[ia]
        a = g.l_thigh * _down(phi_th)
        b = g.l_shank * _down(phi_sh)
        ankle = (hip + a) + b
        s_ab = _perp(a) + _perp(b)
        for v in (g.heel, g.ball):
            f = _rot(phi_f, v)
            pts.append(ankle + f)
            s_f = _perp(f)
            s_b = _perp(b) + s_f
            s_a = s_ab + s_f
            cols = [ex, ez, s_a] + [jnp.zeros(2, qpos.dtype)] * 6
            cols[ih], cols[ik], cols[ia] = -s_a, s_b, -s_f
            jac.append(jnp.stack(cols, axis=-1))
    return jnp.stack(pts), jnp.stack(jac)


def trunk_com(g: Geometry, qpos: jnp.ndarray, hip_height: float) -> jnp.ndarray:
    """(2,) world (x, z) of the HAT COM (the paper's (x_c,trunk, y_c,trunk))."""
    up = jnp.stack([jnp.sin(qpos[2]), jnp.cos(qpos[2])])
    return jnp.stack([qpos[0], qpos[1] + hip_height]) + g.c_hat * up


def joint_ranges_deg(jl: JointLimitParams = JointLimitParams()) -> tuple[list, list]:
    """(lower, upper) soft limits (deg) of the 6 leg joints in qpos[3:] order."""
    return [jl.hip[0], jl.knee[0], jl.ankle[0]] * 2, [jl.hip[1], jl.knee[1], jl.ankle[1]] * 2


def joint_limit_torques(qpos: jnp.ndarray, qvel: jnp.ndarray, jl: JointLimitParams = JointLimitParams()):
    """Soft passive joint limits, (9,) generalized forces (zero on the root).

    τ = -k (θ - θ_lim) - d θ̇ beyond a limit (the damping only while moving further out),
    zero inside the range; smooth at the limit in position (C¹ via the one-sided term).
    """
    lo, hi = (jnp.deg2rad(jnp.array(x)) for x in joint_ranges_deg(jl))
    q = qpos[3:]
    qd = qvel[3:]
    below = jnp.minimum(q - lo, 0.0)
    above = jnp.maximum(q - hi, 0.0)
    tau = -jl.stiffness * (below + above)
    damp = -jl.damping * qd * (((below < 0) & (qd < 0)) | ((above > 0) & (qd > 0)))
    return jnp.concatenate([jnp.zeros(3, qpos.dtype), tau + damp])


def joint_limit_damping(qpos: jnp.ndarray, qvel: jnp.ndarray, jl: JointLimitParams = JointLimitParams()):
    """(9,) the diagonal of ∂τ_limit/∂q̇ (:func:`joint_limit_torques`; the matrix is diagonal):
    -d on a joint beyond a limit and moving further out, else 0 (zero on the root)."""
    lo, hi = (jnp.deg2rad(jnp.array(x)) for x in joint_ranges_deg(jl))
    q = qpos[3:]
    qd = qvel[3:]
    below = jnp.minimum(q - lo, 0.0)
    above = jnp.maximum(q - hi, 0.0)
    out = ((below < 0) & (qd < 0)) | ((above > 0) & (qd > 0))
    return jnp.concatenate([jnp.zeros(3, qpos.dtype), jnp.where(out, -jl.damping, 0.0).astype(qpos.dtype)])
