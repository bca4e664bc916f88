"""The muscle-reflex controller of Geyer & Herr (2010), a :class:`~jaxgait.control.base.Part`.

Stance and swing laws of [GH10] per leg (legs i = 0 right, 1 left; j the other leg), with the
rectus femoris and short-head biceps pathways of SCONE's 9-muscle GH2010 controller [SC18].
Notation: S_m the excitation u of muscle m, F̃_m = F_SE,m / F_max,m, l̃_m = l_CE,m / l_opt,m,
[x]⁺ = max(x, 0), x(-Δt) the value Δt ago (Δt_H = 5 ms hip, Δt_K = 10 ms knee, Δt_A = 20 ms
ankle), θ the trunk's forward lean (pitch), φ_k = π - θ_knee the interior knee angle of [GH10]
(π straight), F̃_leg = F_y / (m g) a foot's vertical load in body weights.

Stance (sensors.contact true)::

    S_SOL = s0_stance + sol_gf F̃_SOL(-Δt_A)
    S_GAS = s0_stance + gas_gf F̃_GAS(-Δt_A)
    S_TA  = s0_stance + ta_gl [l̃_TA(-Δt_A) - ta_loff]⁺ - ta_sol F̃_SOL(-Δt_A)
    S_VAS = s0_vas + vas_gf F̃_VAS(-Δt_K) - vas_kphi Δφ_k(-Δt_K) - DS_i vas_kbw F̃_leg,j(-Δt_K)
            Δφ_k = φ_k - vas_phi_off while φ_k > vas_phi_off and φ̇_k > 0 (extending), else 0
    b     = trunk_kp (θ(-Δt_H) - theta_des) + trunk_kd θ̇(-Δt_H)           (trunk-balance PD)
    S_GLU = s0_bal + [ b]⁺ F̃_leg,i(-Δt_H) - DS_i ds_delta
    S_HAM = s0_bal + [ b]⁺ F̃_leg,i(-Δt_H)
    S_HFL = s0_bal + [-b]⁺ F̃_leg,i(-Δt_H) + DS_i ds_delta
    S_BFSH = s0_stance

Swing::

    S_HFL = s0_swing + hfl_klean (θ_TO,i - theta_des) + hfl_gl [l̃_HFL(-Δt_H) - hfl_loff]⁺
            - hamhfl_g [l̃_HAM(-Δt_H) - ham_loff]⁺
    S_GLU = s0_swing + glu_gf F̃_GLU(-Δt_H)
    S_HAM = s0_swing + ham_gf F̃_HAM(-Δt_H)
    S_BFSH = s0_swing + bfsh_hamgf F̃_HAM(-Δt_K)                          ([SC18])
    S_TA  = s0_swing + ta_gl [l̃_TA(-Δt_A) - ta_loff]⁺
    S_SOL = S_GAS = S_VAS = s0_swing

Both phases: S_RF = s0 (of the phase) + rf_gl [l̃_RF(-Δt_H) - rf_loff]⁺  ([SC18]).

DS_i = 1 while leg i is the *trailing* leg of double support (both feet loaded and leg j touched
down last), θ_TO,i the (delayed) lean at leg i's last take-off. Stance/swing and DS switch on
the undelayed contact flags (SCONE: ``leg_load_sensor_delay = 0``). The excitations are not
clipped here (the simulator clips u to [0, 1]).

Choices (docs/controllers.md): length terms and the two signs of the trunk PD are clipped at
zero per term (SCONE clips only the sum); the trunk PD is scaled by the leg's load F̃_leg
([GH10]; SCONE does not scale it); the VAS over-extension term is [GC06]'s directional k_φ Δφ_k
(SCONE switches VAS F+ off past the same 10° instead); ``vas_kbw`` = 1.2 is not confirmed by
the sources read here ([SG15]'s analogue scales the trailing leg's stance F+ by
(1 - 1.0 F̃_leg,j)⁺, ``setCtrlPar.m``: ``Tr_St_sup = 1``).

Sources
-------
* [GH10] Geyer H., Herr H. (2010) A muscle-reflex model that encodes principles of legged
  mechanics produces human walking dynamics and muscle activities. IEEE TNSRE 18(3):263-273.
* [GC06] Geyer's parameter script ``ControlParams.m`` ("H.Geyer, 5 October 2006"), as
  redistributed in ``nitishthatte/Neuromuscular-Transfemoral-Prosthesis-Model`` (IntactModel/):
  delays 5/10/20 ms, GainSOL 1.2/F_max, GainGAS 1.1/F_max, GainTA 1.1, LceOffsetTA 1 - 0.5 w
  (= 0.72), GainSOLTA 0.4/F_max, GainVAS 1.5/F_max, PreStimVAS 0.08, GainKneeOverExt 2,
  kneeAngleOffset 10°, PosGainGG 1/(30°) = 1.91/rad, SpeedGainGG 0.2 s/rad, PreStimGG 0.05,
  phiHATref 6°, pre-stimulations 0.01. (Its swing laws are not [GH10]'s.)
* [SC18] SCONE (opensim-org/SCONE), ``scenarios/Examples/data/ControllerGH2010M18.scone``
  ("Gait controller adapted from [Geyer & Herr 2010] by Thomas Geijtenbeek", H0918 9-muscle
  model): start values SOL KF 1.2, GAS KF 1.1, TA KL 1.1 / L0 0.71, SOL→TA KF -0.3, VAS KF 1.15
  with C0 0.09 (S_0,VAS), trunk KP 1.91 / KV 0.25 / P0 -0.105 rad / C0 0.05 (S_0,BAL), Liftoff
  C0 ±0.25 (ΔS), swing HFL KL 0.35 / L0 0.6, k_lean 1.15, HAM→HFL KL -4.0 / L0 0.85, HAM KF
  0.65, GLU KF 0.4; rect_fem KL 1 / L0 1.0 (all states, 5 ms), hamstrings→bifemsh KF 0.65
  (swing, 10 ms).
* [SG15] Song S., Geyer H. (2015) A neural circuitry that emphasizes spinal feedback generates
  diverse behaviours of human locomotion. J Physiol 593(16):3493-3511 (cross-check only).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ..sensors import Sensors
from . import delay
from .base import Drive, Env, Param, Tables
from .paper import THETA_DES as _PAPER_THETA_DES

#: Muscle indices (jaxgait.params.MUSCLE_NAMES order).
HFL, GLU, BFSH, VAS, TA, SOL, RF, HAM, GAS = range(9)

#: Neural delays of [GH10] / [GC06] (s): hip (short), knee (mid), ankle (long).
DELAY_HIP, DELAY_KNEE, DELAY_ANKLE = 0.005, 0.010, 0.020

#: θ_des, the trunk's forward-lean reference: θ_ref of [GH10] = phiHATref = 6° [GC06]
#: (SCONE: P0 = -0.105 rad of pelvis_tilt, backward +). The very Param of the paper's trunk
#: controller (jaxgait.control.paper.THETA_DES), so that compositions share it.
THETA_DES = _PAPER_THETA_DES


def _p(name, default, lo, hi, doc):
    return Param(name, float(default), float(lo), float(hi), doc)


#: The parameters (published start values; bounds [0, 3×] for gains, a range around offsets).
PARAMS: tuple[Param, ...] = (
    # pre-stimulations
    _p("s0_stance", 0.01, 0.0, 0.1, "S_0 of SOL, GAS, TA, BFSH, RF in stance; [GH10]/[GC06] 0.01"),
    _p("s0_swing", 0.01, 0.0, 0.1, "S_0 of every muscle in swing; [GH10]/[GC06] 0.01"),
    _p("s0_vas", 0.09, 0.0, 0.3, "S_0,VAS in stance; [SC18] C0 0.09 ([GC06] 0.08)"),
    _p("s0_bal", 0.05, 0.0, 0.15, "S_0,BAL of HFL, GLU, HAM in stance; [SC18] C0 0.05, [GC06] 0.05"),
    # stance: ankle
    _p("sol_gf", 1.2, 0.0, 3.6, "G_SOL · F_max,SOL, SOL F+ (stance); [GH10], [GC06], [SC18] 1.2"),
    _p("gas_gf", 1.1, 0.0, 3.3, "G_GAS · F_max,GAS, GAS F+ (stance); [GH10], [GC06], [SC18] 1.1"),
    _p("ta_gl", 1.1, 0.0, 3.3, "G_TA · l_opt,TA, TA L+ (stance, swing); [GH10], [GC06], [SC18] 1.1"),
    _p("ta_loff", 0.71, 0.4, 1.2, "l_off,TA / l_opt,TA; [SC18] 0.71, [GC06] 1 - w/2 = 0.72"),
    _p("ta_sol", 0.3, 0.0, 0.9, "G_SOLTA · F_max,SOL, SOL F- on TA (stance); [SC18] 0.3 ([GC06] 0.4)"),
    # stance: knee
    _p("vas_gf", 1.15, 0.0, 3.45, "G_VAS · F_max,VAS, VAS F+ (stance); [SC18] 1.15 ([GC06] 1.5)"),
    _p("vas_kphi", 2.0, 0.0, 6.0, "k_φ (1/rad), knee over-extension inhibition of VAS; [GC06] 2"),
    _p("vas_phi_off", math.radians(170.0), math.radians(150.0), math.pi,
       "φ_k,off (rad, interior, π straight); [GC06] 10° short of straight (= 170°)"),
    _p("vas_kbw", 1.2, 0.0, 3.6,
       "k_bw · m g, VAS inhibition by the leading leg's load in double support; [GH10] "
       "(value 1.2 unverified; not in [SC18] or [GC06])"),
    # stance: trunk balance, double support
    _p("trunk_kp", 1.91, 0.0, 5.73, "k_p (1/rad), trunk-balance PD; [GC06] 1/(30°), [SC18] 1.91"),
    _p("trunk_kd", 0.2, 0.0, 0.75, "k_d (s/rad), trunk-balance PD; [GC06] 0.2 ([SC18] 0.25)"),
    THETA_DES,
    _p("ds_delta", 0.25, 0.0, 0.75, "ΔS, trailing leg HFL +ΔS / GLU -ΔS; [SC18] Liftoff C0 ±0.25"),
    # swing
    _p("hfl_gl", 0.35, 0.0, 1.05, "G_HFL · l_opt,HFL, HFL L+ (swing); [SC18] 0.35"),
    _p("hfl_loff", 0.6, 0.3, 1.2, "l_off,HFL / l_opt,HFL; [SC18] 0.6"),
    _p("hfl_klean", 1.15, 0.0, 3.45, "k_lean (1/rad), HFL by the take-off lean (swing); [SC18] 1.15"),
    _p("hamhfl_g", 4.0, 0.0, 12.0, "G_HAMHFL · l_opt,HAM, HAM L+ inhibiting HFL (swing); [SC18] 4.0"),
    _p("ham_loff", 0.85, 0.5, 1.3, "l_off,HAM / l_opt,HAM; [SC18] 0.85"),
    _p("ham_gf", 0.65, 0.0, 1.95, "G_HAM · F_max,HAM, HAM F+ (swing); [SC18] 0.65"),
    _p("glu_gf", 0.4, 0.0, 1.2, "G_GLU · F_max,GLU, GLU F+ (swing); [SC18] 0.4"),
    # RF and BFSH ([SC18] H0918 additions)
    _p("rf_gl", 1.0, 0.0, 3.0, "RF L+ gain · l_opt,RF (stance, swing); [SC18] rect_fem KL 1"),
    _p("rf_loff", 1.0, 0.5, 1.5, "l_off,RF / l_opt,RF; [SC18] rect_fem L0 1.0"),
    _p("bfsh_hamgf", 0.65, 0.0, 1.95,
       "HAM F+ on BFSH · F_max,HAM (swing, knee delay); [SC18] hamstrings→bifemsh KF 0.65"),
)

# Columns of the delayed signals, per leg, within each group.
_A_SOL, _A_GAS, _A_TA = range(3)                                  # ankle group (Δt_A)
_K_VAS, _K_PHI, _K_DPHI, _K_HAM, _K_LOAD = range(5)               # knee group (Δt_K)
_H_HFL, _H_HAM_L, _H_HAM_F, _H_GLU, _H_RF, _H_LOAD, _H_TH, _H_DTH = range(8)   # hip group (Δt_H)
#: The groups' columns in the one delay line (ankle, knee, hip side by side).
_GROUPS = (slice(0, 3), slice(3, 8), slice(8, 16))


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ReflexState:
    """State of :class:`Reflex` (one individual).

    Attributes:
      line:     one DelayLine of (2, 16) per sample, n = the longest of the three delays in
                steps (round(20 ms / dt)), read at each signal group's own delay
                (:func:`delay.step_taps`): columns 0–2 the ankle group (Δt_A) F̃_SOL, F̃_GAS,
                l̃_TA; 3–7 the knee group (Δt_K) F̃_VAS, φ_k, φ̇_k, F̃_HAM, F̃_leg; 8–15 the hip
                group (Δt_H) l̃_HFL, l̃_HAM, F̃_HAM, F̃_GLU, l̃_RF, F̃_leg, θ, θ̇ (θ, θ̇ repeated
                per leg).
      lean_to:  (2,) θ_TO, the delayed trunk lean at each leg's last take-off (rad).
      contact:  (2,) bool, the contact flags of the previous step.
      trailing: (2,) bool, the leg is the trailing leg of the current double support.
    """

    line: delay.DelayLine
    lean_to: jax.Array
    contact: jax.Array
    trailing: jax.Array


def _norm(env: Env, dtype):
    f_max = jnp.asarray(np.asarray(env.mp.f_max, np.float64), dtype)
    l_opt = jnp.asarray(np.asarray(env.mp.l_opt, np.float64), dtype)
    return f_max, l_opt


def _signals(s: Sensors, env: Env):
    """The (2, k) signals of the three delay groups at this step (normalised): ankle (2, 3),
    knee (2, 5), hip (2, 8)."""
    dt = s.theta.dtype
    f_max, l_opt = _norm(env, dt)
    f = s.f_se / f_max                  # F̃ (2, 9)
    l = s.l_ce / l_opt                  # l̃ (2, 9)
    load = s.load.astype(dt) / env.body_weight
    phi_k = jnp.pi - s.theta[:, 1]      # interior knee angle [GH10] (π straight)
    dphi_k = -s.theta_dot[:, 1]
    ankle = jnp.stack([f[:, SOL], f[:, GAS], l[:, TA]], axis=1)
    knee = jnp.stack([f[:, VAS], phi_k, dphi_k, f[:, HAM], load], axis=1)
    two = jnp.ones((2,), dt)
    hip = jnp.stack([l[:, HFL], l[:, HAM], f[:, HAM], f[:, GLU], l[:, RF], load,
                     two * s.pitch, two * s.pitch_rate], axis=1)
    return ankle, knee, hip


def _pos(x):
    return jnp.maximum(x, 0.0)


@dataclass(frozen=True)
class Reflex:
    """[GH10]'s muscle-reflex controller (see the module docstring for the laws).

    Static configuration: the three neural delays (s); buffer sizes follow from ``env.dt``.
    """

    name: str = "reflex"
    delay_hip: float = DELAY_HIP
    delay_knee: float = DELAY_KNEE
    delay_ankle: float = DELAY_ANKLE

    @property
    def params(self) -> tuple[Param, ...]:
        return PARAMS

    def n_steps(self, dt: float) -> tuple[int, int, int]:
        """(n_hip, n_knee, n_ankle) delay-line lengths at time step dt."""
        return (delay.n_steps(self.delay_hip, dt), delay.n_steps(self.delay_knee, dt),
                delay.n_steps(self.delay_ankle, dt))

    def init(self, p: dict, sensors: Sensors, env: Env, tables: Tables | None = None) -> ReflexState:
        """Delay lines filled with the initial sensors; θ_TO = the initial lean; the trailing
        leg of an initial double stance is the one further behind (smaller hip flexion)."""
        contact = jnp.asarray(sensors.contact, bool)
        hip_angle = sensors.theta[:, 0]
        behind = hip_angle < hip_angle[::-1]
        return ReflexState(
            line=delay.init(jnp.concatenate(_signals(sensors, env), axis=1), max(self.n_steps(env.dt))),
            lean_to=jnp.broadcast_to(sensors.pitch, (2,)).astype(sensors.theta.dtype),
            contact=contact, trailing=contact & contact[::-1] & behind)

    def step(self, p: dict, state: ReflexState, sensors: Sensors, env: Env,
             tables: Tables | None = None) -> tuple[ReflexState, Drive]:
        """One control step: excitations u (2, 9) from the delayed sensors; τ = 0."""
        n_hip, n_knee, n_ankle = self.n_steps(env.dt)
        line, rows = delay.step_taps(state.line, jnp.concatenate(_signals(sensors, env), axis=1),
                                     (n_ankle, n_knee, n_hip))
        a, k, h = (r[:, g] for r, g in zip(rows, _GROUPS))

        contact = jnp.asarray(sensors.contact, bool)
        touchdown = contact & ~state.contact
        takeoff = state.contact & ~contact
        double = contact & contact[::-1]
        trailing = double & (state.trailing | (touchdown[::-1] & state.contact))
        lean_to = jnp.where(takeoff, h[:, _H_TH], state.lean_to)

        u = _excitations({n: jnp.reshape(p[n], ()) for n in _NAMES}, a, k, h, contact,
                         trailing, lean_to)
        new = ReflexState(line=line, lean_to=lean_to,
                          contact=contact, trailing=trailing)
        return new, Drive(u=u.astype(sensors.theta.dtype),
                          tau=jnp.zeros((2, 3), sensors.theta.dtype))


_NAMES = tuple(prm.name for prm in PARAMS)


def _excitations(g: dict, a, k, h, contact, trailing, lean_to) -> jax.Array:
    """u (2, 9) from the delayed signals a (2, 3), k (2, 5), h (2, 8) (module docstring laws)."""
    st = contact.astype(a.dtype)
    sw = 1.0 - st
    ds = trailing.astype(a.dtype)
    load_other = k[::-1, _K_LOAD]                       # F̃_leg,j(-Δt_K)

    # stance
    b = g["trunk_kp"] * (h[:, _H_TH] - g["theta_des"]) + g["trunk_kd"] * h[:, _H_DTH]
    w = h[:, _H_LOAD]
    over = (k[:, _K_PHI] > g["vas_phi_off"]) & (k[:, _K_DPHI] > 0.0)
    dphi = jnp.where(over, k[:, _K_PHI] - g["vas_phi_off"], 0.0)
    ta_len = g["ta_gl"] * _pos(a[:, _A_TA] - g["ta_loff"])
    st_u = {
        HFL: g["s0_bal"] + _pos(-b) * w + ds * g["ds_delta"],
        GLU: g["s0_bal"] + _pos(b) * w - ds * g["ds_delta"],
        HAM: g["s0_bal"] + _pos(b) * w,
        VAS: g["s0_vas"] + g["vas_gf"] * k[:, _K_VAS] - g["vas_kphi"] * dphi
             - ds * g["vas_kbw"] * load_other,
        SOL: g["s0_stance"] + g["sol_gf"] * a[:, _A_SOL],
        GAS: g["s0_stance"] + g["gas_gf"] * a[:, _A_GAS],
        TA: g["s0_stance"] + ta_len - g["ta_sol"] * a[:, _A_SOL],
        BFSH: g["s0_stance"],
        RF: g["s0_stance"],
    }
    # swing
    sw_u = {
        HFL: g["s0_swing"] + g["hfl_klean"] * (lean_to - g["theta_des"])
             + g["hfl_gl"] * _pos(h[:, _H_HFL] - g["hfl_loff"])
             - g["hamhfl_g"] * _pos(h[:, _H_HAM_L] - g["ham_loff"]),
        GLU: g["s0_swing"] + g["glu_gf"] * h[:, _H_GLU],
        HAM: g["s0_swing"] + g["ham_gf"] * h[:, _H_HAM_F],
        BFSH: g["s0_swing"] + g["bfsh_hamgf"] * k[:, _K_HAM],
        TA: g["s0_swing"] + ta_len,
        VAS: g["s0_swing"], SOL: g["s0_swing"], GAS: g["s0_swing"], RF: g["s0_swing"],
    }
    rf_len = g["rf_gl"] * _pos(h[:, _H_RF] - g["rf_loff"])
    cols = [st * st_u[m] + sw * sw_u[m] + (rf_len if m == RF else 0.0) for m in range(9)]
    return jnp.stack([jnp.broadcast_to(c, (2,)) for c in cols], axis=1)
