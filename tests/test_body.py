"""The body model (jaxgait.body): MJCF, anthropometry, planar FK, joint conventions, MJX vs C.

All checks run on MuJoCo C (``mujoco``) and MJX on the CPU; no gait data is read.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxgait import body
from jaxgait.params import BodyParams

# [W09] Table 4.1, written out here independently of jaxgait.params (fractions of H and M).
WINTER_LEN = {"hat": 0.818 - 0.530, "thigh": 0.530 - 0.285, "shank": 0.285 - 0.039,
              "foot": 0.152, "ankle_height": 0.039}
WINTER_MASS = {"hat": 0.678, "thigh": 0.100, "shank": 0.0465, "foot": 0.0145}
WINTER_COM = {"hat": 0.626, "thigh": 0.433, "shank": 0.433}
WINTER_GYR = {"hat": 0.496, "thigh": 0.323, "shank": 0.302, "foot": 0.475}

FK_TOL = 2e-6
BODIES = ("hat", "thigh_r", "shank_r", "foot_r", "thigh_l", "shank_l", "foot_l")


def _seg(name: str) -> str:
    return name.split("_")[0]


@pytest.fixture(scope="module", params=[(56.7, 1.65), (80.0, 1.85)], ids=["winter", "tall"])
def bp(request):
    mass, height = request.param
    return BodyParams(mass=mass, height=height)


@pytest.fixture(scope="module")
def model(bp):
    return mujoco.MjModel.from_xml_string(body.build_mjcf(bp))


def test_mjcf_loads_and_has_the_planar_9_dof_layout(model):
    assert model.nq == model.nv == body.NQ == 9
    names = [model.joint(i).name for i in range(model.njnt)]
    assert tuple(names) == body.QPOS_NAMES
    assert [model.body(i).name for i in range(1, model.nbody)] == list(BODIES)
    # MuJoCo's constraint solver and contacts are off: ground and limits are our JAX forces.
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos))


def test_total_mass_and_segment_masses(model, bp):
    assert model.body_mass.sum() == pytest.approx(bp.mass, rel=1e-6)
    for name in BODIES:
        b = model.body(name)
        assert b.mass[0] == pytest.approx(WINTER_MASS[_seg(name)] * bp.mass, rel=1e-5), name


def test_segment_lengths_match_winter(model, bp):
    H = bp.height
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)        # qpos = 0: legs straight and vertical
    for side in "rl":
        hip = d.body(f"thigh_{side}").xpos
        knee = d.body(f"shank_{side}").xpos
        ankle = d.body(f"foot_{side}").xpos
        heel = d.site(f"heel_{side}").xpos
        ball = d.site(f"ball_{side}").xpos
        assert np.linalg.norm(knee - hip) == pytest.approx(WINTER_LEN["thigh"] * H, rel=1e-5)
        assert np.linalg.norm(ankle - knee) == pytest.approx(WINTER_LEN["shank"] * H, rel=1e-5)
        # heel and ball lie at ankle height below the ankle; the sole is flat at qpos = 0
        assert ankle[2] - heel[2] == pytest.approx(WINTER_LEN["ankle_height"] * H, rel=1e-5)
        assert heel[2] == pytest.approx(ball[2], abs=1e-9)
        assert heel[0] < ankle[0] < ball[0]
        # heel -> ball is the [W09] foot length times the model's heel/ball fractions
        assert ball[0] - heel[0] == pytest.approx(
            (bp.heel_back_frac + bp.ball_fwd_frac) * WINTER_LEN["foot"] * H, rel=1e-5)
        assert ball[0] - heel[0] < WINTER_LEN["foot"] * H
        # standing with straight legs puts the soles on the ground (root_z = 0)
        assert heel[2] == pytest.approx(0.0, abs=1e-6)
    # HAT: the trunk capsule spans hip -> glenohumeral joint, its COM at 0.626 of it
    hat_geom = [i for i in range(model.ngeom) if model.geom_bodyid[i] == model.body("hat").id
                and model.geom_type[i] == mujoco.mjtGeom.mjGEOM_CAPSULE][0]
    assert 2 * model.geom_size[hat_geom][1] == pytest.approx(WINTER_LEN["hat"] * H, rel=1e-5)
    hip_z = d.body("hat").xpos[2]
    assert d.site("trunk_com").xpos[2] - hip_z == pytest.approx(
        WINTER_COM["hat"] * WINTER_LEN["hat"] * H, rel=1e-5)


def test_com_positions_and_inertias(model, bp):
    H, M = bp.height, bp.mass
    for name in BODIES:
        seg = _seg(name)
        b = model.body(name)
        L = WINTER_LEN[seg] * H
        m = WINTER_MASS[seg] * M
        assert b.inertia[1] == pytest.approx(m * (WINTER_GYR[seg] * L) ** 2, rel=1e-4), name
        if seg in WINTER_COM:
            sign = 1.0 if seg == "hat" else -1.0
            assert b.ipos[2] == pytest.approx(sign * WINTER_COM[seg] * L, rel=1e-5), name
            assert b.ipos[0] == 0.0
    # the HAT COM site and the HAT body COM coincide
    assert np.allclose(model.site("trunk_com").pos, model.body("hat").ipos)


def _random_qpos(rng, n):
    q = np.zeros((n, 9))
    q[:, 0] = rng.uniform(-1, 1, n)
    q[:, 1] = rng.uniform(-0.2, 0.1, n)
    q[:, 2] = rng.uniform(-0.6, 0.6, n)
    q[:, 3:] = rng.uniform(-1.2, 1.2, (n, 6))
    return q


def test_jax_fk_matches_mujoco_c(bp):
    """Tolerance 2e-6 m: build_mjcf writes lengths with 6 significant digits ("%.6g"), the JAX
    FK uses the exact geometry() floats (e.g. c_hat differs by 2e-7 m)."""
    model = mujoco.MjModel.from_xml_string(body.build_mjcf(bp))
    g = body.geometry(bp)
    hip_h = g.l_thigh + g.l_shank + g.ankle_height
    d = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    with jax.enable_x64(True):
        cp = jax.jit(lambda q: body.contact_points(g, q, hip_h))
        tc = jax.jit(lambda q: body.trunk_com(g, q, hip_h))
        lp = jax.jit(lambda q: body.leg_points(g, q, hip_h))
        for q in _random_qpos(rng, 20):
            d.qpos[:] = q
            mujoco.mj_kinematics(model, d)
            xz = lambda p: np.asarray(p)[[0, 2]]
            want_c = np.stack([xz(d.site(n).xpos) for n in body.CONTACT_NAMES])
            np.testing.assert_allclose(np.asarray(cp(jnp.asarray(q))), want_c, atol=FK_TOL)
            np.testing.assert_allclose(np.asarray(tc(jnp.asarray(q))), xz(d.site("trunk_com").xpos),
                                       atol=FK_TOL)
            np.testing.assert_allclose(np.asarray(tc(jnp.asarray(q))), xz(d.xipos[model.body("hat").id]),
                                       atol=FK_TOL)
            pts = lp(jnp.asarray(q))
            for leg, side in enumerate("rl"):
                np.testing.assert_allclose(np.asarray(pts["hip"][leg]), xz(d.body(f"thigh_{side}").xpos), atol=FK_TOL)
                np.testing.assert_allclose(np.asarray(pts["knee"][leg]), xz(d.body(f"shank_{side}").xpos), atol=FK_TOL)
                np.testing.assert_allclose(np.asarray(pts["ankle"][leg]), xz(d.body(f"foot_{side}").xpos), atol=FK_TOL)


@pytest.mark.parametrize("leg", [0, 1])
def test_joint_axis_conventions(leg):
    """hip + = flexion (knee ahead of the hip), knee + = flexion (ankle behind the thigh line),
    ankle + = dorsiflexion (toes up), pitch + = forward lean; in MuJoCo C and in the JAX FK."""
    model = body.build_model()
    g = body.geometry()
    hip_h = g.l_thigh + g.l_shank + g.ankle_height
    d = mujoco.MjData(model)
    ih, ik, ia = body.LEG_DOFS[leg]
    side = "rl"[leg]

    def pts(q):
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        c = {n: d.body(f"{n}_{side}").xpos[[0, 2]].copy() for n in ("thigh", "shank", "foot")}
        c["ball"] = d.site(f"ball_{side}").xpos[[0, 2]].copy()
        c["heel"] = d.site(f"heel_{side}").xpos[[0, 2]].copy()
        c["com"] = d.site("trunk_com").xpos[[0, 2]].copy()
        j = body.leg_points(g, jnp.asarray(q, jnp.float32), hip_h)
        c["jax_knee"], c["jax_ankle"], c["jax_ball"] = (np.asarray(j[k][leg]) for k in ("knee", "ankle", "ball"))
        return c

    a = 0.4
    q = np.zeros(9)
    p = pts(q)
    # hip flexion: the knee moves forward of the hip
    q1 = q.copy(); q1[ih] = a
    p1 = pts(q1)
    assert p1["shank"][0] > p1["thigh"][0] + 0.1 and p1["jax_knee"][0] > p1["thigh"][0] + 0.1
    # knee flexion: the ankle moves backward of the (vertical) thigh line
    q2 = q.copy(); q2[ik] = a
    p2 = pts(q2)
    assert p2["foot"][0] < p2["shank"][0] - 0.1 and p2["jax_ankle"][0] < p2["shank"][0] - 0.1
    # ankle dorsiflexion: the ball rises, the heel drops
    q3 = q.copy(); q3[ia] = a
    p3 = pts(q3)
    assert p3["ball"][1] > p["ball"][1] + 0.03 and p3["jax_ball"][1] > p["ball"][1] + 0.03
    assert p3["heel"][1] < p["heel"][1]
    # pitch: forward lean moves the trunk COM forward
    q4 = q.copy(); q4[2] = a
    assert pts(q4)["com"][0] > 0.1
    # the knee angle is measured relative to the thigh: flexing hip and knee by the same angle
    # leaves the shank vertical
    q5 = q.copy(); q5[ih] = a; q5[ik] = a
    p5 = pts(q5)
    assert p5["foot"][0] == pytest.approx(p5["shank"][0], abs=1e-9)


def test_mjx_step_matches_mj_step_for_the_same_applied_forces():
    """100 steps of mjx.step vs mj_step (Euler, constraints off) with the same qfrc_applied.

    Tolerance: 1e-10 (m, rad) on qpos and 1e-8 (m/s, rad/s) on qvel over all 100 steps, in
    float64 (measured: 1.5e-14 and 3.2e-13; the two run the same algorithm, only the order of
    floating-point operations differs)."""
    from mujoco import mjx

    model = body.build_model(dt=1e-3)
    rng = np.random.default_rng(1)
    q0 = np.zeros(9)
    q0[2] = 0.1
    q0[3:] = [0.3, 0.2, -0.1, -0.2, 0.4, 0.1]
    v0 = rng.normal(0, 0.5, 9)
    # joint torques of walking size and a vertical support force on the root
    F = rng.normal(0, 30.0, (100, 9))
    F[:, 1] += 500.0
    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:] = q0, v0
    want_q, want_v = [], []
    for k in range(100):
        d.qfrc_applied[:] = F[k]
        mujoco.mj_step(model, d)
        want_q.append(d.qpos.copy()); want_v.append(d.qvel.copy())
    want_q, want_v = np.array(want_q), np.array(want_v)
    assert np.abs(want_q - q0).max() > 0.01   # the forces did move the body

    with jax.enable_x64(True):
        mx = mjx.put_model(model)
        dx = mjx.make_data(mx).replace(qpos=jnp.asarray(q0), qvel=jnp.asarray(v0))
        assert dx.qpos.dtype == jnp.float64

        def one(dx, f):
            dx = mjx.step(mx, dx.replace(qfrc_applied=f))
            return dx, (dx.qpos, dx.qvel)

        _, (gq, gv) = jax.jit(lambda dx, F: jax.lax.scan(one, dx, F))(dx, jnp.asarray(F))
        gq, gv = np.asarray(gq), np.asarray(gv)
    assert gq.dtype == np.float64
    np.testing.assert_allclose(gq, want_q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(gv, want_v, rtol=0, atol=1e-8)
