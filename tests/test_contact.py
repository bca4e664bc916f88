"""Ground contact (jaxgait.contact): the [GH10] spring-damper with stick/slip, its smoothing,
gradients, and a body dropped onto the ground (energy bound, no rebound, static equilibrium).
The contact law inside the simulator's implicit step is tested in tests/test_integrator.py."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgait import contact
from jaxgait.params import ContactParams

CP = ContactParams()
BW = 56.7 * 9.81


def _forces(y, ydot=0.0, x=0.0, xdot=0.0, anchor=0.0, cp=CP):
    """Forces for 4 identical points; returns (F_x, F_y, w) of the first."""
    pos = jnp.stack([jnp.full(4, x), jnp.full(4, y)], -1)
    vel = jnp.stack([jnp.full(4, xdot), jnp.full(4, ydot)], -1)
    f, w = contact.contact_forces(pos, vel, jnp.full(4, anchor), BW, cp)
    return float(f[0, 0]), float(f[0, 1]), float(w[0])


def test_vertical_force_zero_above_ground():
    # beyond the smoothing (σ = 0.2 mm): negligible at 25 σ, exactly zero far above
    assert _forces(5e-3)[1] < 1e-6 * BW
    assert _forces(0.1)[1] == 0.0
    assert _forces(0.1, ydot=-2.0)[1] == 0.0
    assert _forces(0.1, xdot=1.0, anchor=-0.05)[0] == pytest.approx(0.0, abs=1e-6)
    # at the surface the softplus gives σ ln 2 of "penetration", i.e. a small force
    assert 0.0 < _forces(0.0)[1] < 0.2 * BW


def test_vertical_force_nonnegative_and_increasing_with_penetration():
    rng = np.random.default_rng(0)
    n = 4000
    pos = np.stack([rng.uniform(-1, 1, n), rng.uniform(-0.05, 0.02, n)], -1)
    vel = np.stack([rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)], -1)   # includes ẏ > v_max,y
    anchor = pos[:, 0] + rng.uniform(-0.05, 0.05, n)
    f, w = jax.vmap(lambda p, v, a: contact.contact_forces(p[None], v[None], a[None], BW, CP))(
        jnp.asarray(pos), jnp.asarray(vel), jnp.asarray(anchor))
    fy = np.asarray(f[:, 0, 1])
    assert np.all(fy >= 0.0) and np.all(np.isfinite(fy))
    assert np.all((np.asarray(w) >= 0) & (np.asarray(w) <= 1))
    # rising out of the ground faster than v_max,y: no pull (F_y = 0, the damper cannot stick)
    assert _forces(-0.005, ydot=2 * CP.vmax_y)[1] == 0.0
    # monotone in depth at ẏ = 0 (and at a moderate ẏ), and ~ k_y d deep in the ground
    depths = np.linspace(-0.02, 0.005, 200)
    for yd in (0.0, -0.1, 0.01):
        fys = np.array([_forces(y, ydot=yd)[1] for y in depths[::-1]])
        assert np.all(np.diff(fys) > 0.0)
    ky = CP.ky_per_bw * BW
    assert _forces(-0.01)[1] == pytest.approx(ky * 0.01, rel=1e-3)
    # damping: pressing into the ground (ẏ < 0) gives more force than rising out of it
    assert _forces(-0.005, ydot=-0.02)[1] > _forces(-0.005)[1] > _forces(-0.005, ydot=0.02)[1]


def test_friction_bounded_by_stick_cone():
    """|F_x| ≤ μ_stick F_y, plus the smoothing slack of the stick→slip sigmoid:
    (ς μ_stick F_y + 1 N) · max_k k σ(-k) ≤ 0.28 (ς μ_stick F_y + 1 N)."""
    rng = np.random.default_rng(1)
    n = 20000
    y = rng.uniform(-0.02, 0.002, n)
    x = rng.uniform(-0.5, 0.5, n)
    anchor = x + rng.normal(0, 1, n) * 10 ** rng.uniform(-5, -1, n)    # stick and slip regimes
    xd = rng.normal(0, 1, n) * 10 ** rng.uniform(-4, 0.5, n)
    yd = rng.uniform(-0.5, 0.03, n)
    pos = jnp.asarray(np.stack([x, y], -1))[:, None]
    vel = jnp.asarray(np.stack([xd, yd], -1))[:, None]
    f, _ = jax.vmap(lambda p, v, a: contact.contact_forces(p, v, a[None], BW, CP))(pos, vel, jnp.asarray(anchor))
    fx, fy = np.asarray(f[:, 0, 0], np.float64), np.asarray(f[:, 0, 1], np.float64)
    lim = CP.mu_stick * fy
    slack = 0.2785 * (CP.slip_smooth * lim + 1.0)
    assert np.all(np.abs(fx) <= lim + slack + 1e-3 * fy + 1e-3)
    # and both regimes are present in the sample
    assert np.mean(np.abs(fx) > 0.5 * lim) > 0.1
    assert np.mean(np.abs(fx) < 0.1 * lim) > 0.05


def test_stiction_spring_pulls_back_to_anchor():
    # small displacement from the touchdown point, at rest: a spring -k_x Δx (sticking, w ≈ 1)
    kx = CP.kx_per_bw * BW
    for dx in (1e-3, -1e-3):
        fx, fy, w = _forces(-0.005, x=dx, anchor=0.0)
        assert w > 0.99
        assert fx == pytest.approx(-kx * dx, rel=1e-3)
        assert abs(fx) < CP.mu_stick * fy


@pytest.mark.parametrize("xdot", [0.05, 0.3, -0.05, -1.0])
def test_sliding_force_opposes_velocity(xdot):
    # anchor far away: the stiction spring would exceed the cone -> sliding friction
    for anchor in (-0.2, 0.2):
        fx, fy, w = _forces(-0.005, xdot=xdot, x=0.0, anchor=anchor)
        assert w < 1e-3
        assert np.sign(fx) == -np.sign(xdot)
        assert abs(fx) == pytest.approx(CP.mu_slide * fy * np.tanh(abs(xdot) / CP.v_lim), rel=1e-3)
    # with the default v_lim, sliding at 5 cm/s already gives the full μ_slide F_y
    assert abs(_forces(-0.005, xdot=0.05, anchor=0.2)[0]) > 0.99 * CP.mu_slide * _forces(-0.005)[1]


def test_anchor_follows_sliding_and_resets_out_of_contact():
    """x_0 is reset to the point out of contact, moves with the point while sliding (w = 0) and
    is held while sticking (w = 1) -- at a stance penetration of 1.25 mm (an eighth of body
    weight on one point of [GC06]'s stiffness) and deeper."""
    with jax.enable_x64(True):
        pos = jnp.array([[0.3, 0.05], [0.1, -0.00125], [0.1, -0.00125], [0.1, -0.005]])
        vel = jnp.array([[1.0, 0.0], [0.5, 0.0], [0.0, 0.0], [0.0, 0.0]])
        anchor = jnp.array([0.0, 0.0, 0.099, 0.099])
        w = jnp.array([1.0, 0.0, 1.0, 1.0])
        new = np.asarray(contact.update_anchor(pos, vel, anchor, w, 1e-3, CP))
    assert new[0] == pytest.approx(0.3, abs=1e-6)            # out of contact: reset to the point
    assert new[1] == pytest.approx(0.0005, abs=1e-5)         # sliding: moves with the point
    assert new[2] == pytest.approx(0.099, abs=1e-6)          # sticking: held
    assert new[3] == pytest.approx(0.099, abs=1e-6)


@pytest.mark.parametrize("dt", [1e-3, 2.5e-4])
def test_no_creep_inside_the_friction_cone(dt):
    """[KJ]: "spring-damper without slipping". A 10 kg point held at a stance penetration
    (1.25 mm) and pushed sideways with half the stick limit must stay put: after the spring
    takes up the push (F/k_x ≈ 5.6 mm) it may not keep moving. Over 1 s it must stay within
    2 F/k_x of where it started, at any dt."""
    with jax.enable_x64(True):
        y = -0.00125
        _, fy, _ = _forces(y)
        push = 0.5 * CP.mu_stick * fy
        m = 10.0
        kx = CP.kx_per_bw * BW

        def one(c, _):
            x, v, x0 = c
            pos = jnp.array([[x, y]] * 4)
            vel = jnp.array([[v, 0.0]] * 4)
            f, w = contact.contact_forces(pos, vel, jnp.full(4, x0), BW, CP)
            x0n = contact.update_anchor(pos, vel, jnp.full(4, x0), w, dt, CP)[0]
            v = v + dt * (push + f[0, 0]) / m
            return (x + dt * v, v, x0n), x

        (x, v, x0), xs = jax.jit(lambda c: jax.lax.scan(one, c, None, length=int(round(1.0 / dt))))(
            (jnp.float64(0.0), jnp.float64(0.0), jnp.float64(0.0)))
    assert abs(float(x)) < 2 * push / kx, (float(x), push / kx)
    assert abs(float(v)) < 1e-3


def test_contact_gradients_finite_and_match_finite_differences():
    """jacfwd/jacrev of contact_forces vs central differences in float64 (h = 1e-8 m or m/s);
    rel. tolerance 1e-4 of the largest entry. Points include touchdown (y = 0), Δx = 0, the
    stick/slip transition and sliding."""
    with jax.enable_x64(True):
        pts = np.array([
            # x, y, xdot, ydot, anchor
            [0.00, -0.004, 0.0, -0.1, 0.0],     # sticking at Δx = 0
            [0.00, 0.000, 0.01, -0.2, -2e-4],   # touchdown
            [0.01, -0.003, 0.02, 0.0, 0.0],     # near the stick/slip switch
            [0.00, -0.006, 0.4, 0.01, 0.15],    # sliding
            [0.00, 0.0008, -0.3, -0.5, 0.001],  # just above the ground
        ])

        def f(z):
            z = z.reshape(-1, 5)
            F, w = contact.contact_forces(z[:, :2], z[:, 2:4], z[:, 4], BW, CP)
            return jnp.concatenate([F.ravel(), w])

        for p in pts:
            z = jnp.asarray(np.tile(p, 4).reshape(-1))
            J = np.asarray(jax.jacfwd(f)(z))
            Jr = np.asarray(jax.jacrev(f)(z))
            assert np.all(np.isfinite(J)) and np.all(np.isfinite(Jr))
            np.testing.assert_allclose(J, Jr, rtol=1e-10, atol=1e-8)
            h = 1e-8
            Jfd = np.stack([(np.asarray(f(z + h * e)) - np.asarray(f(z - h * e))) / (2 * h)
                            for e in np.eye(z.size)], -1)
            scale = np.abs(Jfd).max(axis=1, keepdims=True) + 1e-6
            assert np.all(np.abs(J - Jfd) <= 1e-4 * scale + 1e-6), (p, np.abs(J - Jfd).max())
        # |F_s| has a kink at Δx = 0 (it enters the stick/slip weight w): it must be negligible
        # next to the stiction stiffness k_x
        z0 = jnp.asarray(np.tile([0.0, -0.003, 0.02, 0.0, 0.0], 4))
        e = np.zeros(20); e[0] = 1.0
        h = 1e-9
        right = (np.asarray(f(z0 + h * e)) - np.asarray(f(z0))) / h
        left = (np.asarray(f(z0)) - np.asarray(f(z0 - h * e))) / h
        assert abs(right[0] - left[0]) < 1e-4 * CP.kx_per_bw * BW
        # gradients stay finite even in very deep / very fast contacts
        z = jnp.asarray(np.tile([0.0, -0.2, 5.0, -5.0, 1.0], 4))
        assert np.all(np.isfinite(np.asarray(jax.jacrev(f)(z))))


# --------------------------------------------------------------------------------------------
# Drop test
# --------------------------------------------------------------------------------------------

def _drop(h, dt=1e-4, t_end=1.0):
    """A body of mass M = BW/g on the 4 contact points (all at x = 0, anchors there), released
    at rest with the points h above the ground; semi-implicit Euler in float64. Returns the
    heights, vertical velocities and total F_y per step."""
    m = BW / 9.81

    def one(c, _):
        y, v = c
        pos = jnp.stack([jnp.zeros(4), jnp.full(4, y)], -1)
        vel = jnp.stack([jnp.zeros(4), jnp.full(4, v)], -1)
        f, _ = contact.contact_forces(pos, vel, jnp.zeros(4), BW, CP)
        fy = f[:, 1].sum()
        v = v + dt * (fy / m - 9.81)
        return (y + dt * v, v), (y + dt * v, v, fy)

    with jax.enable_x64(True):
        _, out = jax.jit(lambda y0: jax.lax.scan(one, (y0, jnp.float64(0.0)), None,
                                                 length=int(round(t_end / dt))))(jnp.float64(h))
    return tuple(np.asarray(x) for x in out)


@pytest.mark.parametrize("h", [0.05, 0.2])
def test_dropped_body_lands_without_rebound_and_settles_at_static_equilibrium(h):
    """The contact law alone, a body dropped from h: (i) the penetration stays below the
    undamped energy bound 4 · ½ k_y d² = M g (h + d) (the damper only adds force while pressing
    in, and the smoothed spring pushes at least k_y max(-y, 0)); (ii) no rebound: after the
    touchdown the upward velocity never exceeds v_max,y (F_y vanishes there) and the body never
    rises above the apex that speed allows, v_max,y² / (2 g), (measured: it never leaves the
    ground); (iii) after 2 s it rests at the static equilibrium, Σ F_y = M g and
    d = M g / (4 k_y) (the softplus smoothing shifts d by < 1e-6 m). At rest the damper is
    c = 4 k_y d / v_max,y = M g / v_max,y, overdamped, so the slow mode decays with
    c / (4 k_y) = M g / (4 k_y v_max,y), 0.08 s for [GC06]'s k_y: 2 s is 24 of them."""
    ys, vs, fys = _drop(h, t_end=2.0)
    m, g, ky = BW / 9.81, 9.81, CP.ky_per_bw * BW
    first = int(np.argmax(ys < 0.0))
    assert first > 0 and abs(first * 1e-4 - np.sqrt(2 * h / g)) < 2e-3     # free fall first
    d_bound = (m * g + np.sqrt((m * g) ** 2 + 8 * ky * m * g * h)) / (4 * ky)
    assert -ys.min() < d_bound
    assert -ys.min() > m * g / (4 * ky)                                    # it does sink in
    assert vs[first:].max() <= CP.vmax_y
    assert ys[first:].max() <= CP.vmax_y ** 2 / (2 * g)
    assert fys[-1] == pytest.approx(BW, rel=1e-6)
    assert ys[-1] == pytest.approx(-BW / (4 * ky), abs=1e-6)
    assert abs(vs[-1]) < 1e-6


@pytest.mark.xfail(strict=True, reason="contact.py: the stiction spring acts above the ground "
                   "(w = sigmoid(-|F_s| / 1 N) > 0 when F_y = 0 and x != x_0); reported, see "
                   "the test's docstring")
def test_no_horizontal_force_above_the_ground():
    """A point above the ground feels no force, whatever its anchor: F_y = 0 there, so no
    friction of either kind can act. The anchor of a swinging foot lags its point by one step's
    travel (update_anchor resets it to the point's position at the start of the step), e.g.
    0.3 m/s × 0.25 ms: today that gives |F_x| ≈ 0.01 N 10 cm above the ground (0.06 N at
    0.04 m/s, 10 µm): F_x = w F_s with w = sigmoid((0 - |F_s|) / 1 N) ≈ 0.5 for small |F_s|.
    (A fix: scale F_s by the contact weight c = 1 - exp(-d / 0.02 mm) of update_anchor.)"""
    for dx, xd in ((7.5e-5, 0.3), (1e-5, 0.04), (1e-3, 0.0)):
        fx, fy, _ = _forces(0.1, xdot=xd, x=dx, anchor=0.0)
        assert fy == 0.0
        assert abs(fx) < 1e-6, (dx, xd, fx)


# --------------------------------------------------------------------------------------------
# The Hunt-Crossley normal law (ContactParams.normal_law = "hunt_crossley")
# --------------------------------------------------------------------------------------------

HC = ContactParams(normal_law="hunt_crossley")
#: The law without the touchdown smoothing (σ = 1 µm instead of 0.2 mm, which is not small next
#: to the sub-millimetre depths of a slow bounce).
HC_SHARP = ContactParams(normal_law="hunt_crossley", pen_smooth=1e-6)


def _bounce(v_in, m=70.0, dt=5e-6, t_end=0.6):
    """A mass m on one contact point, arriving at the ground at v_in (m/s, downwards) without
    gravity; semi-implicit Euler in float64. Returns the velocity after it has left the ground
    (its height back at +20 µm, where the force is < 1e-9 N) and the deepest point."""
    def one(c, _):
        y, v = c
        pos = jnp.stack([jnp.zeros(1), jnp.full(1, y)], -1)
        vel = jnp.stack([jnp.zeros(1), jnp.full(1, v)], -1)
        f, _ = contact.contact_forces(pos, vel, jnp.zeros(1), BW, HC_SHARP)
        v = v + dt * f[0, 1] / m
        return (y + dt * v, v), (y + dt * v, v)

    with jax.enable_x64(True):
        _, (ys, vs) = jax.jit(lambda v0: jax.lax.scan(one, (jnp.float64(2e-5), v0), None,
                                                      length=int(round(t_end / dt))))(jnp.float64(-v_in))
    ys, vs = np.asarray(ys), np.asarray(vs)
    out = np.nonzero((ys > 2e-5) & (vs > 0))[0]
    assert out.size, "the point never left the ground"
    return float(vs[out[0]]), float(-ys.min())


@pytest.mark.parametrize("v_in", [0.003, 0.01])
def test_hunt_crossley_restitution_and_static_depth(v_in):
    """Hunt & Crossley (1975): F = (k d)^{3/2} (1 + 3/2 c ḋ) loses energy so that the
    coefficient of restitution is e ≈ 1 - c v_in for small c v_in (the relation Simbody and
    Hyfydy state for their dissipation c, s/m): checked to 2 % of 1 - e at c v_in ≤ 0.01,
    which a damping term without the 3/2 (1 - e ≈ 2/3 c v) would miss by 33 %. Without damping the depth at
    the deepest point is the undamped energy balance, 2/5 k^{3/2} d^{5/2} = ½ m v²; and a
    point carrying a weight W rests at d = W^{2/3} / k."""
    v_out, depth = _bounce(v_in)
    e = v_out / v_in
    assert 0.0 < e < 1.0
    assert (1.0 - e) / (HC.hc_damping * v_in) == pytest.approx(1.0, rel=0.02)
    k, m = HC.hc_stiffness, 70.0
    d_undamped = (1.25 * m * v_in ** 2 / k ** 1.5) ** 0.4
    assert depth < d_undamped and depth > 0.9 * d_undamped
    W = 686.0
    f = _forces(-W ** (2 / 3) / k, cp=HC)[1]
    assert f == pytest.approx(W, rel=1e-3)
    # the force never pulls, and is nil above the ground; the [GH10] law is the default
    assert _forces(-0.005, ydot=1.0, cp=HC)[1] == 0.0 and _forces(0.1, cp=HC)[1] == 0.0
    assert ContactParams().normal_law == "gh10"
