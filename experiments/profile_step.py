"""Profile of one simulation step (issue 12 §1): where the time of ``simulation.step`` goes.

For each batch size P, one config preset's controller and muscle set, on the current device:

* each stage of the step timed alone (jitted, ``vmap`` over P, inside a ``lax.scan`` of
  ``--steps`` iterations, so that dispatch is not counted; the stage's inputs are two real
  mid-gait states of the batch, alternated between iterations, and its outputs are summed into
  the carry, so that XLA can neither hoist it out of the loop nor drop it). The harness's own
  cost (the same loop around the identity of the stage's inputs) is subtracted. A stage alone
  is not its cost inside the step (XLA fuses across stages there): the stage figures are for
  orientation, the full step is the measure;
* the full step (``lax.scan`` of the step itself, as in a rollout) and bare ``mjx.step`` of
  the same MJCF at the same batch (zero applied forces; the same states). Everything (stages,
  harnesses, full steps, bare) is timed round-robin for ``--window`` s, best of each, so that
  the load of a shared machine hits all of it alike;
* the kernels of the compiled step: the instructions of
  ``jax.jit(vmap(step)).lower(state).compile().as_text()`` that the runtime launches one by
  one (every instruction outside fused computations and reducers, except parameter, constant,
  tuple, get-tuple-element and bitcast), split into ``fusion`` / ``custom-call`` / ``while``
  / other opcodes.

Stages (µs per step of the whole batch):

    contact      contact points, their Jacobian J and velocities J q̇, the GRF (and, new: ∂F/∂v)
    muscles      l_MTC(θ), F_SE, M(θ), τ = Mᵀ F_SE of both legs
    controller   the sensors and the controller's step (excitations u)
    implicit D   the velocity-dependent forces Q(q̇) and D = ∂Q/∂q̇ (old: jacfwd of Q)
    dynamics     the MJX part: old mjx.forward + full_m; new kinematics, com_pos, crb, com_vel, rne
    solve        (M - dt D) q̈ = qfrc_smooth and the Euler update
    muscle ODE   activation and CE steps
    bookkeeping  anchors, foot events, clock, trunk COM, barrier, penalties, the freeze (_safety)

``--levers SECONDS`` times instead the full step of each lever of issue 12 §2 switched on in
turn (:data:`VARIANTS`: the old step, + the analytic implicit matrix, + the MJX stages, + the
closed-form contact Jacobian; and the default with a delay-line slot freeze), round-robin in
one process next to bare ``mjx.step``.

``--impl old`` profiles the step as it was before issue 12 (a verbatim copy below:
:func:`step_old`); ``--impl new`` the current ``jaxgait.simulation.step``; ``both`` (default)
both in the same run, side by side.

    python experiments/profile_step.py --batches 1 64 --out profile_cpu.json
    python experiments/profile_step.py --device gpu --batches 4096 65536 --out profile_gpu.json
    python experiments/profile_step.py --levers 60 --batches 1 64
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxgait import body, contact, muscles  # noqa: E402
from jaxgait import simulation as S  # noqa: E402
from jaxgait.control.base import Composite  # noqa: E402
from jaxgait.cost import barrier  # noqa: E402
from jaxgait.io import machine_name  # noqa: E402

STAGES = ("contact", "muscles", "controller", "implicit D", "dynamics", "solve", "muscle ODE",
          "bookkeeping")


# ------------------------------------------------------------------------------------------
# The step before issue 12 (verbatim copy of jaxgait/simulation.py at the lead's refactor of
# 2026-12-16; only the module prefixes S., body., contact., ... added). Reference for timing
# and for tests/test_step_exact.py.
# ------------------------------------------------------------------------------------------

def _contact_kinematics_old(st, qpos, qvel):
    fk = lambda q: body.contact_points(st.geom, q, st.hip_height)
    pos = fk(qpos)
    J = jax.jacfwd(fk)(qpos)                   # (4, 2, 9)
    vel = jnp.einsum("pcq,q->pc", J, qvel)
    return pos, vel, J


def _leg_muscles_old(st, theta, l_ce):
    l_mtc = muscles.mtc_length(theta, st.mp)
    f_se = muscles.tendon_force(l_mtc - l_ce, st.mp)
    M = muscles.moment_arms(theta, st.mp)
    return l_mtc, f_se, M.T @ f_se


def _safety_old(st, state, new, com, grf):
    finite = jnp.all(jnp.array([jnp.all(jnp.isfinite(x)) for x in
                                (new.qpos, new.qvel, new.act, new.l_ce, new.anchor)]))
    fell = S.fell_over(st, state, new.qpos, com)
    alive = state.alive & finite & ~fell
    just_died = state.alive & ~alive
    keep_new = state.alive & finite
    out = jax.tree_util.tree_map(lambda a, b: jnp.where(keep_new, a, b), new, state)
    out = dataclasses.replace(out, alive=alive, fallen=state.fallen | (state.alive & finite & fell),
                              diverged=state.diverged | (state.alive & ~finite),
                              fall_time=jnp.where(just_died, new.t, state.fall_time))
    return out, jnp.where(keep_new, grf, 0.0)


def _torque_parts(ctrl, ctrl_state):
    torque_parts = Composite(parts=tuple(p for p in ctrl.parts if getattr(p, "torque_output", False)))
    sub_states = tuple(s for p, s in zip(ctrl.parts, ctrl_state) if getattr(p, "torque_output", False))
    return torque_parts, sub_states


def _applied_old(st, params, tables, state, pos, J, f_se, load):
    """The old step's applied(q̇) closure."""
    qpos = state.qpos
    torque_parts, sub_states = _torque_parts(st.controller, state.ctrl)

    def applied(qv):
        g_, _ = contact.contact_forces(pos, jnp.einsum("pcq,q->pc", J, qv), state.anchor,
                                       st.body_weight, st.cp)
        q = jnp.einsum("pcq,pc->q", J, g_) + body.joint_limit_torques(qpos, qv, st.jl)
        r = jnp.zeros((2, 3), qpos.dtype)
        if torque_parts.parts:
            _, d = torque_parts.step(params, sub_states, S.sensors_of(st, state, qv, f_se, load, pos),
                                     st.env, tables)
            r = d.tau
            q = q.at[3:6].add(r[0]).at[6:9].add(r[1])
        return q, r
    return applied


def step_old(st, mx, data, params, tables, state):
    """jaxgait.simulation.step before issue 12 (jacfwd contact Jacobian, jacfwd(applied) for D,
    mjx.forward + full_m, tree_map freeze)."""
    ctrl = st.controller
    qpos, qvel = state.qpos, state.qvel
    pos, vel, J = _contact_kinematics_old(st, qpos, qvel)
    grf, w = contact.contact_forces(pos, vel, state.anchor, st.body_weight, st.cp)
    load = jnp.stack([grf[0, 1] + grf[1, 1], grf[2, 1] + grf[3, 1]])

    thetas = S._legs(qpos)
    l_mtc, f_se, tau_legs = jax.vmap(lambda th, lc: _leg_muscles_old(st, th, lc))(thetas, state.l_ce)

    sensors = S.sensors_of(st, state, qvel, f_se, load, pos)
    ctrl_state, drive = ctrl.step(params, state.ctrl, sensors, st.env, tables)
    u = jnp.clip(drive.u, 0.0, 1.0)
    applied = _applied_old(st, params, tables, state, pos, J, f_se, load)

    q_ext, tau_res = applied(qvel)
    tau_lim = body.joint_limit_torques(qpos, qvel, st.jl)
    pen = jnp.stack([jnp.mean(state.act ** 3),
                     jnp.sum(jnp.maximum(load / st.body_weight - st.costp.grf_max_bw, 0.0) ** 2),
                     jnp.sum((tau_lim / 100.0) ** 2)])
    q_mus = jnp.zeros(9, qpos.dtype).at[3:6].set(tau_legs[0]).at[6:9].set(tau_legs[1])
    tau_sq = state.tau_sq + st.dt * jnp.stack([jnp.sum(tau_res ** 2), jnp.sum(tau_legs ** 2)])
    q_push = S._push_force(st, state) if st.sp.push_force else 0.0
    data = data.replace(qpos=qpos, qvel=qvel, qfrc_applied=q_ext + q_mus + q_push)
    if st.sp.integrator == "mjx_euler":
        data = S.import_mjx().step(mx, data)
        qpos_new, qvel_new = data.qpos, data.qvel
    else:
        D, _ = jax.jacfwd(applied, has_aux=True)(qvel)
        data = S.import_mjx().forward(mx, data)
        M = S.import_mjx().full_m(mx, data)
        qacc = jnp.linalg.solve(M - st.dt * D, data.qfrc_smooth)
        qvel_new = qvel + st.dt * qacc
        qpos_new = qpos + st.dt * qvel_new

    act = muscles.activation_step(state.act, u, st.dt, st.ap)
    l_ce = jax.vmap(lambda l, lm, a: S.ce_step(l, lm, a, st.dt, st.mp))(state.l_ce, l_mtc, act)
    anchor = contact.update_anchor(pos, vel, state.anchor, w, st.dt, st.cp)

    on, strike, t_off = S.foot_events(st, state, load)
    phase0 = st.clock.update(state.phase0, state.t, strike, on, st.dt, st.stride_time)

    t = state.t + st.dt
    com = body.trunk_com(st.geom, qpos_new, st.hip_height)
    new = dataclasses.replace(
        state, qpos=qpos_new, qvel=qvel_new, act=act, l_ce=l_ce, v_ce=(l_ce - state.l_ce) / st.dt,
        anchor=anchor, t=t, phase0=phase0, ctrl=ctrl_state, foot_on=on, t_off=t_off,
        heel_strikes=state.heel_strikes + strike.astype(jnp.int32),
        y_min=jnp.minimum(state.y_min, com[1]), y_max=jnp.maximum(state.y_max, com[1]),
        barrier_sum=state.barrier_sum + barrier(com[1], state.y_init, st.costp) * st.dt,
        tau_sq=tau_sq, pen_sum=state.pen_sum + st.dt * pen,
    )
    return _safety_old(st, state, new, com, grf)


# ------------------------------------------------------------------------------------------
# Stages, each a pure function of one individual (vmapped by the harness)
# ------------------------------------------------------------------------------------------

def _bookkeeping(st, state, pos, vel, w, load, grf, qpos_new, qvel_new, act, l_ce, ctrl_state,
                 tau_res, tau_legs, safety):
    """Everything of a step after the solve and the muscle ODE (both implementations share it
    up to the freeze, ``safety``)."""
    qpos, qvel = state.qpos, state.qvel
    tau_lim = body.joint_limit_torques(qpos, qvel, st.jl)
    pen = jnp.stack([jnp.mean(state.act ** 3),
                     jnp.sum(jnp.maximum(load / st.body_weight - st.costp.grf_max_bw, 0.0) ** 2),
                     jnp.sum((tau_lim / 100.0) ** 2)])
    tau_sq = state.tau_sq + st.dt * jnp.stack([jnp.sum(tau_res ** 2), jnp.sum(tau_legs ** 2)])
    anchor = contact.update_anchor(pos, vel, state.anchor, w, st.dt, st.cp)
    on, strike, t_off = S.foot_events(st, state, load)
    phase0 = st.clock.update(state.phase0, state.t, strike, on, st.dt, st.stride_time)
    com = body.trunk_com(st.geom, qpos_new, st.hip_height)
    new = dataclasses.replace(
        state, qpos=qpos_new, qvel=qvel_new, act=act, l_ce=l_ce, v_ce=(l_ce - state.l_ce) / st.dt,
        anchor=anchor, t=state.t + st.dt, phase0=phase0, ctrl=ctrl_state, foot_on=on, t_off=t_off,
        heel_strikes=state.heel_strikes + strike.astype(jnp.int32),
        y_min=jnp.minimum(state.y_min, com[1]), y_max=jnp.maximum(state.y_max, com[1]),
        barrier_sum=state.barrier_sum + barrier(com[1], state.y_init, st.costp) * st.dt,
        tau_sq=tau_sq, pen_sum=state.pen_sum + st.dt * pen)
    return safety(st, state, new, com, grf)


def _mjx_old(st, mx, data, qpos, qvel, qfrc):
    mjx = S.import_mjx()
    d = mjx.forward(mx, data.replace(qpos=qpos, qvel=qvel, qfrc_applied=qfrc))
    return mjx.full_m(mx, d), d.qfrc_smooth


def _solve(st, M, D, f, qpos, qvel):
    qacc = jnp.linalg.solve(M - st.dt * D, f)
    qvel_new = qvel + st.dt * qacc
    return qpos + st.dt * qvel_new, qvel_new


def stages_old(st, mx, data, params, tables):
    """name -> (function of one individual's inputs, name of its inputs in the ``inputs`` dict)."""
    def contact_(qpos, qvel, anchor):
        pos, vel, J = _contact_kinematics_old(st, qpos, qvel)
        grf, w = contact.contact_forces(pos, vel, anchor, st.body_weight, st.cp)
        return pos, vel, J, grf, w

    def muscles_(qpos, l_ce):
        return jax.vmap(lambda th, lc: _leg_muscles_old(st, th, lc))(S._legs(qpos), l_ce)

    def controller_(p, state, f_se, load, pos):
        sensors = S.sensors_of(st, state, state.qvel, f_se, load, pos)
        cs, drive = st.controller.step(p, state.ctrl, sensors, st.env, tables)
        return cs, jnp.clip(drive.u, 0.0, 1.0)

    def implicit_(p, state, pos, J, f_se, load):
        applied = _applied_old(st, p, tables, state, pos, J, f_se, load)
        q_ext, tau_res = applied(state.qvel)
        D, _ = jax.jacfwd(applied, has_aux=True)(state.qvel)
        return q_ext, tau_res, D

    return {
        "contact": (contact_, ("qpos", "qvel", "anchor")),
        "muscles": (muscles_, ("qpos", "l_ce")),
        "controller": (controller_, ("params", "state", "f_se", "load", "pos")),
        "implicit D": (implicit_, ("params", "state", "pos", "J", "f_se", "load")),
        "dynamics": (lambda q, v, f: _mjx_old(st, mx, data, q, v, f), ("qpos", "qvel", "qfrc")),
        "solve": (lambda M, D, f, q, v: _solve(st, M, D, f, q, v), ("M", "D", "qfrc_smooth", "qpos", "qvel")),
        "muscle ODE": (lambda a, u, l, lm: _muscle_ode(st, a, u, l, lm), ("act", "u", "l_ce", "l_mtc")),
        "bookkeeping": (lambda *a: _bookkeeping(st, *a, safety=_safety_old), _BOOK_IN),
    }


def _muscle_ode(st, act, u, l_ce, l_mtc):
    act = muscles.activation_step(act, u, st.dt, st.ap)
    return act, jax.vmap(lambda l, lm, a: S.ce_step(l, lm, a, st.dt, st.mp))(l_ce, l_mtc, act)


_BOOK_IN = ("state", "pos", "vel", "w", "load", "grf", "qpos_new", "qvel_new", "act_new",
            "l_ce_new", "ctrl_new", "tau_res", "tau_legs")


def stages_new(st, mx, data, params, tables):
    """The stages of the current jaxgait.simulation.step (see its helpers)."""
    def contact_(qpos, qvel, anchor):
        pos, vel, J = S._contact_kinematics(st, qpos, qvel)
        return (pos, vel, J) + tuple(S._contact_law(st, pos, vel, anchor))

    def muscles_(qpos, l_ce):
        return jax.vmap(lambda th, lc: S._leg_muscles(st, th, lc))(S._legs(qpos), l_ce)

    def controller_(p, state, f_se, load, pos):
        sensors = S.sensors_of(st, state, state.qvel, f_se, load, pos)
        cs, drive = st.controller.step(p, state.ctrl, sensors, st.env, tables)
        return cs, jnp.clip(drive.u, 0.0, 1.0)

    def implicit_(p, state, pos, J, f_se, load, grf, dfdv):
        return S._implicit_terms(st, p, tables, state, pos, J, f_se, load, grf, dfdv)

    return {
        "contact": (contact_, ("qpos", "qvel", "anchor")),
        "muscles": (muscles_, ("qpos", "l_ce")),
        "controller": (controller_, ("params", "state", "f_se", "load", "pos")),
        "implicit D": (implicit_, ("params", "state", "pos", "J", "f_se", "load", "grf", "dfdv")),
        "dynamics": (lambda q, v, f: S._mjx_dynamics(mx, data, q, v, f), ("qpos", "qvel", "qfrc")),
        "solve": (lambda M, D, f, q, v: S._implicit_solve(st, M, D, f, q, v),
                  ("M", "D", "qfrc_smooth", "qpos", "qvel")),
        "muscle ODE": (lambda a, u, l, lm: _muscle_ode(st, a, u, l, lm), ("act", "u", "l_ce", "l_mtc")),
        "bookkeeping": (lambda *a: _bookkeeping(st, *a, safety=S._safety), _BOOK_IN),
    }


def stage_inputs(st, mx, data, params, tables, state):
    """The inputs of every stage at one individual's state (computed with the old step's
    pieces; both implementations agree on them to round-off)."""
    pos, vel, J = _contact_kinematics_old(st, state.qpos, state.qvel)
    grf, w = contact.contact_forces(pos, vel, state.anchor, st.body_weight, st.cp)
    load = jnp.stack([grf[0, 1] + grf[1, 1], grf[2, 1] + grf[3, 1]])
    l_mtc, f_se, tau_legs = jax.vmap(lambda th, lc: _leg_muscles_old(st, th, lc))(S._legs(state.qpos), state.l_ce)
    sensors = S.sensors_of(st, state, state.qvel, f_se, load, pos)
    ctrl_new, drive = st.controller.step(params, state.ctrl, sensors, st.env, tables)
    u = jnp.clip(drive.u, 0.0, 1.0)
    applied = _applied_old(st, params, tables, state, pos, J, f_se, load)
    q_ext, tau_res = applied(state.qvel)
    D, _ = jax.jacfwd(applied, has_aux=True)(state.qvel)
    q_mus = jnp.zeros(9, state.qpos.dtype).at[3:6].set(tau_legs[0]).at[6:9].set(tau_legs[1])
    qfrc = q_ext + q_mus
    M, f = _mjx_old(st, mx, data, state.qpos, state.qvel, qfrc)
    qpos_new, qvel_new = _solve(st, M, D, f, state.qpos, state.qvel)
    act_new, l_ce_new = _muscle_ode(st, state.act, u, state.l_ce, l_mtc)
    # ∂F/∂v per contact point (4, 2, 2), for the new implicit stage
    dfdv = jax.vmap(lambda e: jax.jvp(lambda v: contact.contact_forces(pos, v, state.anchor, st.body_weight,
                                                                         st.cp)[0], (vel,), (e,))[1],
                    out_axes=-1)(jnp.stack([jnp.tile(jnp.eye(2, dtype=vel.dtype)[k], (4, 1)) for k in range(2)]))
    return dict(params=params, state=state, qpos=state.qpos, qvel=state.qvel, anchor=state.anchor,
                l_ce=state.l_ce, act=state.act, pos=pos, vel=vel, J=J, grf=grf, w=w, load=load,
                f_se=f_se, l_mtc=l_mtc, tau_legs=tau_legs, u=u, ctrl_new=ctrl_new, tau_res=tau_res,
                D=D, qfrc=qfrc, M=M, qfrc_smooth=f, qpos_new=qpos_new, qvel_new=qvel_new,
                act_new=act_new, l_ce_new=l_ce_new, dfdv=dfdv)


# ------------------------------------------------------------------------------------------
# Harness
# ------------------------------------------------------------------------------------------

def looped(fn, n_steps: int, example):
    """jit of: ``n_steps`` iterations of vmap(fn) on inputs alternating between two batches,
    outputs summed into the carry. The inputs of one individual are packed into one vector
    (``ravel_pytree``) and the outputs into another, so the harness costs a few kernels
    whatever the number of leaves (``example``: the inputs of one individual)."""
    from jax.flatten_util import ravel_pytree
    _, unravel = ravel_pytree(example)

    def one(flat):
        out = fn(*unravel(flat))
        return jnp.sum(ravel_pytree(jax.tree_util.tree_map(lambda x: x.astype(jnp.float32), out))[0])

    vf = jax.vmap(one)

    def run(pair):                                     # pair: (2, P, n) packed inputs
        def body_(c, i):
            return c + jnp.sum(vf(jax.lax.dynamic_index_in_dim(pair, i % 2, 0, False))), None
        acc, _ = jax.lax.scan(body_, jnp.zeros((), jnp.float32), jnp.arange(n_steps))
        return acc
    return jax.jit(run)


def pack(pair_inputs):
    """(2, P, n) packed inputs from a tuple of input pytrees with leading axes (2, P)."""
    from jax.flatten_util import ravel_pytree
    f = jax.vmap(jax.vmap(lambda *a: ravel_pytree(a)[0]))
    return f(*pair_inputs)


def _first(tree):
    return jax.tree_util.tree_map(lambda x: x[0, 0], tree)


# ------------------------------------------------------------------------------------------
# Kernel count
# ------------------------------------------------------------------------------------------

_SKIP = {"parameter", "constant", "tuple", "get-tuple-element", "bitcast"}
_INSTR = re.compile(r"^\s*(?:ROOT\s+)?%?[\w.\-]+\s*=\s*[^=]*?\s([a-z][\w\-]*)\(")


def _frames(hlo: str):
    """stack_frame_id -> list of "file:function" from the innermost frame outwards, from the
    FileNames / FunctionNames / FileLocations / StackFrames tables of compiled HLO text."""
    tables, cur = {"FileNames": {}, "FunctionNames": {}, "FileLocations": {}, "StackFrames": {}}, None
    for line in hlo.splitlines():
        s = line.strip()
        if s in tables:
            cur = tables[s]
            continue
        if not s or s.startswith(("%", "ENTRY", "HloModule")):
            cur = None if not s or s.startswith(("%", "ENTRY")) else cur
            continue
        if cur is not None:
            k, v = s.split(" ", 1)
            cur[int(k)] = v
    files = {k: v.strip('"') for k, v in tables["FileNames"].items()}
    funcs = {k: v.strip('"') for k, v in tables["FunctionNames"].items()}
    locs = {}
    for k, v in tables["FileLocations"].items():
        f = int(re.search(r"file_name_id=(\d+)", v).group(1))
        fn = int(re.search(r"function_name_id=(\d+)", v).group(1))
        locs[k] = f"{_short(files.get(f, '?'))}:{funcs.get(fn, '?')}"
    frames = {}
    for k, v in tables["StackFrames"].items():
        loc = int(re.search(r"file_location_id=(\d+)", v).group(1))
        par = re.search(r"parent_frame_id=(\d+)", v)
        frames[k] = (locs.get(loc, "?"), int(par.group(1)) if par else 0)

    def chain(i):
        out, seen = [], set()
        while i in frames and i not in seen:
            seen.add(i)
            out.append(frames[i][0])
            i = frames[i][1]
        return out
    return chain


def _owner(chain) -> str:
    """The innermost project or MJX frame of a stack (jax internals skipped)."""
    for f in chain:
        if f.startswith(("jaxgait/", "mjx/", "experiments/")):
            return f
    return chain[0] if chain else "?"


def count_kernels(hlo: str) -> dict:
    """Instructions launched one by one in compiled HLO text: those of every computation that
    is not a fusion body (``calls=`` of a fusion) nor a reducer (``to_apply=``); each is
    attributed to the innermost jaxgait/ or mjx/ function of its (fusion root's) stack frame."""
    comps, cur = {}, None
    for line in hlo.splitlines():
        s = line.strip()
        if s.endswith("{") and ("->" in s or s.startswith("ENTRY")) and "=" not in s.split("(")[0]:
            cur = (s.split()[1] if s.startswith("ENTRY") else s.split()[0]).lstrip("%")
            comps[cur] = []
            continue
        if s == "}":
            cur = None
            continue
        if cur is not None:
            comps[cur].append(s)
    inner = set()
    for lines in comps.values():
        for s in lines:
            op = _INSTR.match(s)
            for m in re.finditer(r"(calls|to_apply)=%?([\w.\-]+)", s):
                if m.group(1) == "to_apply" or (op and op.group(1) == "fusion"):
                    inner.add(m.group(2))
    chain = _frames(hlo)

    def frame_of(s):
        m = re.search(r"stack_frame_id=(\d+)", s)
        if m:
            return int(m.group(1))
        c = re.search(r"calls=%?([\w.\-]+)", s)
        if c and c.group(1) in comps:
            for t in comps[c.group(1)]:
                if t.startswith("ROOT"):
                    return frame_of(t) if "calls=" not in t or "stack_frame_id" in t else None
        return None

    ops, where = Counter(), Counter()
    for name, lines in comps.items():
        if name in inner:
            continue
        for s in lines:
            m = _INSTR.match(s)
            if m and m.group(1) not in _SKIP:
                ops[m.group(1)] += 1
                fid = frame_of(s)
                where[_owner(chain(fid)) if fid else "?"] += 1
    return {"kernels": sum(ops.values()), "fusion": ops.get("fusion", 0),
            "custom-call": ops.get("custom-call", 0), "while": ops.get("while", 0),
            "other": {k: v for k, v in sorted(ops.items()) if k not in ("fusion", "custom-call", "while")},
            "by_source": dict(where.most_common())}


def _short(path: str) -> str:
    """jaxgait/x.py, mjx/x.py, experiments/x.py, or the file name, for a source path."""
    parts = Path(path).parts
    for anchor in ("jaxgait", "experiments"):
        if anchor in parts:
            return "/".join(parts[parts.index(anchor):])
    if "mjx" in parts:
        return "mjx/" + Path(path).name
    return "jax" if "jax" in parts else Path(path).name


# ------------------------------------------------------------------------------------------
# Main
# ------------------------------------------------------------------------------------------

def build(preset: str, dt: float | None):
    from jaxgait.config import build_config
    from jaxgait.evaluate import build_simulator
    over = {} if dt is None else {"dt": dt}
    cfg = build_config(preset=preset, overrides=over)
    return cfg, build_simulator(cfg, None, t_final=1.0)


def batch_states(sim, cfg, P: int, warmup: int, seed: int = 0):
    """(genomes (P, D), param dicts (P, ...), states (P, ...)): the default genome × U(0.95, 1.05),
    ``warmup`` steps into the gait (old step)."""
    rng = np.random.default_rng(seed)
    g = np.asarray(cfg.default_genome(), np.float32)
    genomes = jnp.asarray(g[None] * rng.uniform(0.95, 1.05, (P, g.size)).astype(np.float32))
    st, v0 = sim.statics, jnp.asarray(sim.gait.speed, sim.dtype)
    params = jax.vmap(st.spec.param_dict)(genomes)
    init = jax.vmap(lambda p: S.initial_state(st, p, sim.tables, sim._q0, sim._qd0, v0))(params)

    @jax.jit
    def run(params, state):
        def one(s, _):
            return jax.vmap(lambda p, x: step_old(st, sim.mx, sim.data0, p, sim.tables, x)[0])(params, s), None
        return jax.lax.scan(one, state, None, length=warmup)[0]
    return genomes, params, run(params, init)


def profile(sim, cfg, P: int, steps: int, warmup: int, impls, window: float = 60.0):
    st, mx, d0, tables = sim.statics, sim.mx, sim.data0, sim.tables
    genomes, params, states = batch_states(sim, cfg, P, warmup)
    # two mid-gait batches for the alternating inputs: the state and the state 1 step later
    states2 = jax.jit(jax.vmap(lambda p, x: step_old(st, mx, d0, p, tables, x)[0]))(params, states)
    ins = [jax.jit(jax.vmap(lambda p, x: stage_inputs(st, mx, d0, p, tables, x)))(params, s)
           for s in (states, states2)]
    pair = {k: jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), ins[0][k], ins[1][k]) for k in ins[0]}
    def looped_call(fn, keys):
        args = tuple(pair[k] for k in keys)
        f, packed = looped(fn, steps, _first(args)), pack(args)
        return lambda: f(packed)

    row = {"batch": P, "steps": steps, "alive": int(np.sum(states.alive))}
    fns, harness_of = {}, {}
    for name in impls:
        stages = (stages_old if name == "old" else stages_new)(st, mx, d0, params, tables)
        step_fn = step_old if name == "old" else S.step
        for sname in STAGES:
            fn, keys = stages[sname]
            fns[(name, sname)] = looped_call(fn, keys)
            if keys not in harness_of:          # the same loop around the identity of the inputs
                harness_of[keys] = ("harness", keys)
                fns[("harness", keys)] = looped_call(lambda *a: a, keys)

        def full(params, state, step_fn=step_fn):
            def one(s, _):
                return step_fn(st, mx, d0, params, tables, s)[0], None
            return jax.lax.scan(one, state, None, length=steps)[0]
        vfull = jax.jit(jax.vmap(full))
        fns[(name, "full step")] = lambda vfull=vfull: vfull(params, states).qpos
        one_step = jax.jit(jax.vmap(lambda p, s, step_fn=step_fn: step_fn(st, mx, d0, p, tables, s)))
        row[name] = {"kernels": count_kernels(one_step.lower(params, states).compile().as_text())}
    bare = _bare(sim, states, steps)
    fns["bare"] = lambda: bare((states.qpos, states.qvel))
    best = {k: v / steps * 1e6 for k, v in _round_robin(fns, window).items()}
    row["bare_mjx_step_us"] = best["bare"]
    row["harness_us"] = {"+".join(k[1]): v for k, v in best.items() if k[0] == "harness"}
    for name in impls:
        stages = (stages_old if name == "old" else stages_new)(st, mx, d0, params, tables)
        res = row[name]
        for sname in STAGES:
            keys = stages[sname][1]
            res[sname] = max(best[(name, sname)] - best[harness_of[keys]], 0.0)
        res["stage sum"] = sum(res[s] for s in STAGES)
        res["full step"] = best[(name, "full step")]
        res["ratio_vs_bare"] = row["bare_mjx_step_us"] / res["full step"]
    return row


def _round_robin(fns: dict, window: float) -> dict:
    """Best wall time of each no-argument function, run in turn for ``window`` s (after one
    compiling call each), so that a varying machine load hits all of them alike."""
    for f in fns.values():
        jax.block_until_ready(f())
    best = {k: float("inf") for k in fns}
    t_end = time.time() + window
    while True:
        for k, f in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f())
            best[k] = min(best[k], time.perf_counter() - t0)
        if time.time() > t_end:
            return best


class _swap:
    """Temporarily replace attributes of objects, given as (object, name, value) triples (one
    lever or variant of the step at a time, while it is traced)."""

    def __init__(self, *triples):
        self.triples, self.saved = triples, []

    def __enter__(self):
        for obj, name, value in self.triples:
            self.saved.append((obj, name, getattr(obj, name)))
            setattr(obj, name, value)

    def __exit__(self, *exc):
        for obj, name, value in reversed(self.saved):
            setattr(obj, name, value)


def _patched(**attrs):
    """:class:`_swap` of attributes of jaxgait.simulation."""
    return _swap(*((S, k, v) for k, v in attrs.items()))


#: The levers of issue 12 §2, each a variant of the full step: (name, step function, patches
#: of jaxgait.simulation applied while it is traced).
def _slot_freeze(keep, new, old):
    """A freeze tried and not kept: ``where(keep, new, old)`` leaf by leaf, except that a delay
    line of the controller (jaxgait.control.delay.DelayLine) is frozen through the one slot
    that the step wrote (a step pushes each line once, so new.data differs from old.data only
    at old.head): O(1) samples per line instead of n."""
    from jaxgait.control.delay import DelayLine

    def slot(n, o):
        h = o.head
        pick = lambda dn, do: jax.lax.dynamic_update_index_in_dim(
            dn, jnp.where(keep, jax.lax.dynamic_index_in_dim(dn, h, 0, False),
                          jax.lax.dynamic_index_in_dim(do, h, 0, False)), h, 0)
        return DelayLine(data=jax.tree_util.tree_map(pick, n.data, o.data), head=jnp.where(keep, n.head, h))

    def leaf(n, o):
        return slot(n, o) if isinstance(n, DelayLine) else jnp.where(keep, n, o)
    return jax.tree_util.tree_map(leaf, new, old, is_leaf=lambda x: isinstance(x, DelayLine))


def _full_freeze(keep, new, old):
    """The freeze before 2026-12-16 p.m.: ``where(keep, new, old)`` over every leaf, the
    controller's delay lines included."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), new, old)


_OLD_FREEZE = {"_freeze": _full_freeze}
VARIANTS = (
    ("old (before issue 12)", "old", {}),
    ("+ D = Jᵀ K J, one contact-law call", "new",
     {"_mjx_dynamics": lambda mx, data, q, v, f: _mjx_old(None, mx, data, q, v, f),
      "JACOBIAN_BY_JACFWD": True, **_OLD_FREEZE}),
    ("+ MJX stages only", "new", {"JACOBIAN_BY_JACFWD": True, **_OLD_FREEZE}),
    ("+ closed-form contact J", "new", {"JACOBIAN_BY_JACFWD": False, **_OLD_FREEZE}),
    ("+ MJX stages only, delay-line slot freeze", "new", {"JACOBIAN_BY_JACFWD": True, "_freeze": _slot_freeze}),
    ("+ MJX stages only, controller state not frozen (= new default)", "new", {"JACOBIAN_BY_JACFWD": True}),
)


def levers(sim, cfg, P: int, steps: int, window: float, warmup: int):
    """µs per step of each VARIANTS entry and of bare mjx.step, timed interleaved (round-robin
    for ``window`` s, best of each), so that the machine's load hits all of them alike."""
    st, mx, d0, tables = sim.statics, sim.mx, sim.data0, sim.tables
    _, params, states = batch_states(sim, cfg, P, warmup)
    fns = {}
    for label, which, patches in VARIANTS:
        step_fn = step_old if which == "old" else S.step
        with _patched(**patches):
            def full(params, state, step_fn=step_fn):
                return jax.lax.scan(lambda c, _: (step_fn(st, mx, d0, params, tables, c)[0], None),
                                    state, None, length=steps)[0]
            f = jax.jit(jax.vmap(full))
            jax.block_until_ready(f(params, states).qpos)      # traced and compiled here
        fns[label] = (lambda f=f: f(params, states).qpos)
    bare = _bare(sim, states, steps)
    fns["bare mjx.step"] = lambda: bare((states.qpos, states.qvel))
    best = _round_robin(fns, window)
    return {"batch": P, "steps": steps, "window_s": window,
            "us_per_step": {k: v / steps * 1e6 for k, v in best.items()}}


def _bare(sim, states, steps):
    mjx = S.import_mjx()
    mx, d0 = sim.mx, sim.data0

    def one(qpos, qvel):
        d = d0.replace(qpos=qpos, qvel=qvel, qfrc_applied=jnp.zeros_like(d0.qfrc_applied))
        d, _ = jax.lax.scan(lambda d, _: (mjx.step(mx, d), None), d, None, length=steps)
        return d.qpos
    f = jax.jit(jax.vmap(one))
    return lambda a: f(*a)


def _parse(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64])
    ap.add_argument("--dt", type=float, default=None, help="time step (s); default: the preset's")
    ap.add_argument("--steps", type=int, default=200, help="loop iterations per timing")
    ap.add_argument("--warmup", type=int, default=400, help="steps into the gait before profiling")
    ap.add_argument("--preset", default="default", help="config preset (controller, muscles)")
    ap.add_argument("--impl", choices=("old", "new", "both"), default="both")
    ap.add_argument("--window", type=float, default=60.0,
                    help="seconds of round-robin timing per batch (best of each function)")
    ap.add_argument("--levers", type=float, default=0.0, metavar="SECONDS",
                    help="instead of the stage profile: the full step of each lever variant "
                         "(VARIANTS) and bare mjx.step, timed round-robin for SECONDS per batch")
    ap.add_argument("--device", choices=("cpu", "gpu"), default=None,
                    help="require this backend (default: whatever jax picks)")
    ap.add_argument("--out", default=None, help="write the rows as JSON here (atomically)")
    args = ap.parse_args(argv)
    from jaxgait.config import PRESETS
    if args.preset not in PRESETS:
        ap.error(f"unknown preset {args.preset!r} (choose from {', '.join(sorted(PRESETS))})")
    if any(b < 1 for b in args.batches) or args.steps < 1 or args.warmup < 0:
        ap.error("--batches and --steps must be >= 1 and --warmup >= 0")
    if args.levers < 0 or args.window < 0:
        ap.error("--levers and --window must be >= 0 s")
    if args.dt is not None and not (0 < args.dt <= 0.01):
        ap.error(f"--dt must be in (0, 0.01] s, got {args.dt}")
    if args.device and jax.default_backend() != args.device:
        ap.error(f"--device {args.device}: jax's backend is {jax.default_backend()}")
    return args


def main(argv=None):
    args = _parse(argv)
    impls = ("old", "new") if args.impl == "both" else (args.impl,)
    cfg, sim = build(args.preset, args.dt)
    dev = jax.devices()[0]
    meta = {"device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}", "machine": machine_name(),
            "preset": args.preset, "muscles": cfg.muscles, "controller": list(cfg.controller.parts),
            "dt": sim.statics.dt, "steps": args.steps, "window_s": args.window, "warmup": args.warmup,
            "jax": jax.__version__, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    try:
        from importlib.metadata import version
        meta["mujoco"], meta["mujoco_mjx"] = version("mujoco"), version("mujoco-mjx")
    except Exception:  # noqa: BLE001
        pass
    rows = []
    print(f"# step profile: {meta}", flush=True)
    for P in args.batches:
        if args.levers:
            r = levers(sim, cfg, P, args.steps, args.levers, args.warmup)
            bare = r["us_per_step"]["bare mjx.step"]
            print(f"\n## batch {P}: full step, µs per step of the batch (best, round-robin {args.levers:g} s)")
            print("| variant | µs/step | bare mjx.step / it |\n|---|---:|---:|")
            for k, v in r["us_per_step"].items():
                print(f"| {k} | {v:.1f} | {bare / v:.2f} |")
            sys.stdout.flush()
        else:
            r = profile(sim, cfg, P, args.steps, args.warmup, impls, args.window)
            _print_row(r, impls)
        rows.append(r)
    if args.out:
        from jaxgait.io import atomic_write_json
        atomic_write_json(args.out, {"meta": meta, "rows": rows})
    return rows


def _print_row(r, impls):
    print(f"\n## batch {r['batch']} (µs per step of the batch; each stage's harness subtracted; "
          f"alive {r['alive']}/{r['batch']})")
    print("| stage | " + " | ".join(impls) + " |")
    print("|---|" + "---:|" * len(impls))
    for s in (*STAGES, "stage sum", "full step"):
        print(f"| {s} | " + " | ".join(f"{r[i][s]:.1f}" for i in impls) + " |")
    print(f"| bare mjx.step | " + " | ".join(f"{r['bare_mjx_step_us']:.1f}" for _ in impls) + " |")
    print(f"| bare / full | " + " | ".join(f"{r[i]['ratio_vs_bare']:.2f}" for i in impls) + " |")
    for key in ("kernels", "fusion", "custom-call", "while"):
        print(f"| {key} | " + " | ".join(str(r[i]["kernels"][key]) for i in impls) + " |")
    for i in impls:
        print(f"kernels by source ({i}): {r[i]['kernels']['by_source']}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
