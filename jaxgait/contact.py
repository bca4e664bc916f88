"""Ground contact in JAX: the paper's nonlinear spring-damper with stick and slip.

[KJ] §2.2: "The ground reaction is modeled as nonlinear spring-damper system without slipping.
In case of slipping, dynamic frictional law is applied." We use the law of [GH10] (appendix),
one contact point at the heel and one at the ball of each foot, with constants in
:class:`jaxgait.params.ContactParams`:

    vertical      F_y = k_y d (1 - ẏ / v_max,y),  d = penetration depth ≥ 0, F_y ≥ 0
                  (or, ``normal_law = "hunt_crossley"``, F_y = (k d)^{3/2} (1 - 3/2 c ẏ), the
                  Hunt-Crossley law as Hyfydy / SCONE use it; :class:`ContactParams`)
    stiction      F_s = -k_x Δx (1 + sgn(Δx) ẋ / v_max,x),  Δx = x - x_0 (x_0: touchdown anchor;
                  sgn(Δx) smoothed as tanh(Δx / ``stick_sign_smooth``), 0.1 mm)
    sliding       F_d = -μ_slide F_y tanh(ẋ / v_lim)

Smoothing, so that gradients exist everywhere:

* d = σ softplus(-y / σ) with σ = ``pen_smooth`` (0.2 mm): C∞ at touchdown.
* F_x = w F_s + (1 - w) F_d with w = sigmoid((μ_stick F_y - |F_s|) / (ς μ_stick F_y + F_0)),
  ς = ``slip_smooth``, F_0 = ``slip_floor`` (1 N): the stick -> slip switch of [GH10] made continuous.
* sgn(ẋ) in sliding is tanh(ẋ / v_lim).
* The anchor x_0 moves with the point while it slides (weight 1 - w) and is reset to the point
  while out of contact (weight 1 - c, c = 1 - exp(-d / d_c), d_c = ``anchor_depth`` = 0.02 mm);
  between these it is held.
  (c reaches 1 to machine precision at stance depths of ~1 mm, so a sticking foot does not creep.)

All functions are pure and vectorised over the 4 contact points.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .params import ContactParams


def penetration(y, cp: ContactParams = ContactParams()):
    """d = σ softplus(-y/σ): smooth penetration depth (m) of points at height y (m)."""
    s = cp.pen_smooth
    return s * jax.nn.softplus(-y / s)


def normal_force(d, vy, body_weight, cp: ContactParams = ContactParams()):
    """F_y (N) of points at penetration d (m) and vertical velocity ẏ (m/s, up +), by
    ``cp.normal_law``: "gh10" k_y d (1 - ẏ / v_max,y); "hunt_crossley" (k d)^{3/2} (1 - 3/2 c ẏ);
    both clipped at 0 (the ground only pushes)."""
    if cp.normal_law == "hunt_crossley":
        f = (cp.hc_stiffness * d) ** 1.5 * (1.0 - 1.5 * cp.hc_damping * vy)
    else:
        f = cp.ky_per_bw * body_weight * d * (1.0 - vy / cp.vmax_y)
    return jnp.maximum(f, 0.0)


def contact_forces(pos, vel, anchor, body_weight, cp: ContactParams = ContactParams()):
    """Ground reaction forces on the contact points.

    Args:
      pos:    (4, 2) world (x, y) of the points (m).
      vel:    (4, 2) their velocities (m/s).
      anchor: (4,)   stiction anchors x_0 (m).
      body_weight: m g (N); the stiffnesses scale with it ([GC06]: k_y = m g / 0.01 m, k_x = m g / 0.1 m).
    Returns:
      force (4, 2) (F_x, F_y) on the points (N), and the stick weight w (4,).
    """
    kx = cp.kx_per_bw * body_weight
    d = penetration(pos[:, 1], cp)
    fy = normal_force(d, vel[:, 1], body_weight, cp)
    dx = pos[:, 0] - anchor
    f_stick = -kx * dx * (1.0 + jnp.tanh(dx / cp.stick_sign_smooth) * vel[:, 0] / cp.vmax_x)
    f_slide = -cp.mu_slide * fy * jnp.tanh(vel[:, 0] / cp.v_lim)
    lim = cp.mu_stick * fy
    w = jax.nn.sigmoid((lim - jnp.abs(f_stick)) / (cp.slip_smooth * lim + cp.slip_floor))
    fx = w * f_stick + (1.0 - w) * f_slide
    return jnp.stack([fx, fy], axis=-1), w


def contact_forces_and_jacobian(pos, vel, anchor, body_weight, cp: ContactParams = ContactParams()):
    """:func:`contact_forces` and its velocity Jacobian from one evaluation of the law.

    The points are independent, so ∂F/∂v is block diagonal: per point the 2 × 2 block
    K_p[a, b] = ∂F_a / ∂v_b (a, b ∈ {x, y}), from two forward-mode tangents (every point's v_x,
    then every point's v_y) of the same call.

    Returns:
      force (4, 2), stick weight w (4,), K (4, 2, 2).
    """
    f = lambda v: contact_forces(pos, v, anchor, body_weight, cp)[0]
    basis = jnp.eye(2, dtype=vel.dtype)
    tangents = jnp.broadcast_to(basis[:, None, :], (2,) + vel.shape)      # (b, point, component)

    def jvp(t):
        return jax.jvp(f, (vel,), (t,))

    # the jvp's primal is the law's value up to round-off (softplus's custom rule): the force
    # comes from the plain call, whose operations XLA shares with the tangents'
    _, dF = jax.vmap(jvp, out_axes=(None, -1))(tangents)                   # dF: (4, 2, b)
    force, w = contact_forces(pos, vel, anchor, body_weight, cp)
    return force, w, dF


def update_anchor(pos, vel, anchor, w, dt, cp: ContactParams = ContactParams()):
    """x_0 ← c (x_0 + (1 - w) ẋ dt) + (1 - c) x, with c = 1 - exp(-d / ``cp.anchor_depth``) the
    contact weight (0.02 mm)."""
    d = penetration(pos[:, 1], cp)
    c = -jnp.expm1(-d / cp.anchor_depth)
    held = anchor + (1.0 - w) * vel[:, 0] * dt
    return c * held + (1.0 - c) * pos[:, 0]
