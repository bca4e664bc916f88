"""The one parameter module of jaxgait.

Every constant of the model lives here, in a frozen dataclass, with its source. Where the paper
(Kim & Jo, "Simulation of human locomotion using a musculoskeletal model", KAIST) gives a number
it is used as printed; where it is silent, the value is taken from a cited source and marked
``[not in paper]``. ``docs/parameters.md`` lists the same choices in prose.

References
----------
* [KJ]   Kim T., Jo S., Simulation of human locomotion using a musculoskeletal model (KAIST).
* [GH10] Geyer H., Herr H. (2010) A muscle-reflex model that encodes principles of legged
         mechanics produces human walking dynamics and muscle activities. IEEE TNSRE 18(3):263-273.
* [vSB93] van Soest A.J., Bobbert M.F. (1993) The contribution of muscle properties in the
         control of explosive movements. Biol Cybern 69:195-204.
* [Z89]  Zajac F.E. (1989) Muscle and tendon: properties, models, scaling, and application to
         biomechanics and motor control. Crit Rev Biomed Eng 17:359-411.
* [W09]  Winter D.A. (2009) Biomechanics and Motor Control of Human Movement, 4th ed., Wiley,
         Table 4.1 (anthropometry) and Appendix A (the gait trial).
* [P92]  Perry J. (1992) Gait Analysis: Normal and Pathological Function, SLACK.
* [GC06] Geyer H., parameter files of the [GH10] model (BodyMechParams.m, ControlParams.m,
         "H. Geyer, 5 October 2006"), as redistributed in the public repository
         nitishthatte/Neuromuscular-Transfemoral-Prosthesis-Model (folder IntactModel/).
* [SG15] Song S., Geyer H. (2015) A neural circuitry that emphasizes spinal feedback generates
         diverse behaviours of human locomotion. J Physiol 593(16):3493-3511; its parameter file
         nms_MechInit.m (Song 2014, "modified from Hartmut Geyer").
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field

import numpy as np

# --------------------------------------------------------------------------------------------
# Constants of the rollout that belong to no parameter class
# --------------------------------------------------------------------------------------------

#: Gravity (m/s²): standard gravity (9.80665) rounded to 9.81, as in the body's MJCF
#: (:func:`jaxgait.body.build_mjcf`); body weight m g uses the same value.
GRAVITY: float = 9.81
#: Largest time step (s) the simulator and the config accept [numerical choice of this project;
#: a sanity bound, 40 × the default SimParams.dt].
DT_MAX: float = 0.01
#: Each foot's share of the body weight in the foot loads of the initial state (the first
#: sensor reading, before any contact force) [numerical choice of this project]: 0.5 = standing
#: equally on both feet.
INITIAL_LOAD_SHARE: float = 0.5
#: Regulariser (N) of the load-weighted stance-foot x of the sensors (SIMBICON's d): the mean of
#: the two feet enters with this weight beside the feet's vertical loads, so d stays defined with
#: both feet in the air [numerical choice of this project].
STANCE_LOAD_REG_N: float = 1.0
#: Phase (cycles) at which the contact-driven gait clock holds until the swing foot lands
#: (ControllerParams.phase_hold, ControllerSpec.phase_hold, control.clock.Clock.hold) [numerical
#: choice of this project: late swing].
PHASE_HOLD: float = 0.97

# --------------------------------------------------------------------------------------------
# Muscles
# --------------------------------------------------------------------------------------------

#: Muscle names in the order of the paper's Table 1 / Table 2 (index i = 1..9 -> 0..8).
#: The names follow from Table 2's signs in the project's angle convention (hip flexion +,
#: knee flexion +, ankle dorsiflexion +; see :mod:`jaxgait.muscles`). Rows 7 and 8 are rectus
#: femoris (hip flexor + knee extensor) and hamstrings (hip extensor + knee flexor): the knee term
#: 0.06(1 - cos θ_k) is even in θ_k, so no angle convention can make row 7 a knee flexor. Their
#: Table 1 values also match [GH10]'s HAM (F_max 3000 N, l_opt 0.10 m, l_slack 0.31 m) for row 8.
MUSCLE_NAMES: tuple[str, ...] = (
    "iliopsoas",          # 1  HFL in [GH10]: hip flexor
    "gluteus",            # 2  GLU: hip extensor
    "biceps_femoris_sh",  # 3  BFSH: knee flexor
    "vasti",              # 4  VAS: knee extensor
    "tibialis_anterior",  # 5  TA: ankle dorsiflexor
    "soleus",             # 6  SOL: ankle plantarflexor
    "rectus_femoris",     # 7  RF: hip flexor, knee extensor
    "hamstrings",         # 8  HAM: hip extensor, knee flexor
    "gastrocnemius",      # 9  GAS: knee flexor, ankle plantarflexor
)
MUSCLE_SHORT: tuple[str, ...] = ("HFL", "GLU", "BFSH", "VAS", "TA", "SOL", "RF", "HAM", "GAS")
N_MUSCLES = 9
JOINT_NAMES: tuple[str, ...] = ("hip", "knee", "ankle")
N_JOINTS = 3

#: Expected sign of each muscle's moment arm (rows: muscles, cols: hip, knee, ankle) in the
#: project convention: +1 the muscle moves the joint towards a positive angle (flexion /
#: dorsiflexion), -1 towards a negative one, 0 it does not cross the joint.
ANATOMICAL_ACTION = np.array(
    [
        [+1, 0, 0],   # iliopsoas: hip flexion
        [-1, 0, 0],   # gluteus: hip extension
        [0, +1, 0],   # BFSH: knee flexion
        [0, -1, 0],   # vasti: knee extension
        [0, 0, +1],   # tibialis anterior: dorsiflexion
        [0, 0, -1],   # soleus: plantarflexion
        [+1, -1, 0],  # rectus femoris: hip flexion, knee extension
        [-1, +1, 0],  # hamstrings: hip extension, knee flexion
        [0, +1, -1],  # gastrocnemius: knee flexion, plantarflexion
    ],
    dtype=np.int8,
)


@dataclass(frozen=True)
class MuscleParams:
    """Hill-type muscle-tendon unit parameters, per muscle (shape (9,)) and shared constants.

    Symbols: F_max (``f_max``), l_opt (``l_opt``), l_slack (``l_slack``), θ_o (``theta_o``),
    w (``width``), c, v_max = 12 l_opt (``vmax_factor``), K, N, ε (``ref_strain``).
    """

    # Table 1 of [KJ], as printed.
    f_max: tuple[float, ...] = (3000.0, 2000.0, 400.0, 6000.0, 1000.0, 5000.0, 1000.0, 3000.0, 1500.0)
    l_opt: tuple[float, ...] = (0.11, 0.11, 0.13, 0.08, 0.06, 0.04, 0.08, 0.10, 0.05)
    l_slack: tuple[float, ...] = (0.10, 0.13, 0.10, 0.23, 0.24, 0.26, 0.35, 0.31, 0.40)
    theta_o: tuple[float, ...] = (
        math.pi / 6, math.pi / 6, math.pi / 9, math.pi / 3, 5 * math.pi / 9,
        math.pi / 2, math.pi / 6, math.pi / 6, math.pi / 2,
    )
    #: Table 2 of [KJ]: lever lengths (m) of the linear hip terms and the cosine knee/ankle terms.
    r_hip: float = 0.08
    r_knee: float = 0.06
    r_knee_bi: float = 0.06
    r_ta: float = 0.03
    r_ankle: float = 0.06
    #: c = ln(0.05) in [KJ]: f_l = 0.05 at |l_CE - l_opt| = w l_opt.
    c: float = math.log(0.05)
    #: w, width of f_l.  [not in paper] 0.56 from [GH10] (Table: "w = 0.56"), also [vSB93].
    width: float = 0.56
    #: |v_max| = 12 l_opt per second, [KJ] ("v_max set to -12 l_opt"); shortening is negative.
    #: A float (every muscle) or a tuple of 9 (per muscle, e.g. soleus 6 l_opt/s in [GH10]).
    vmax_factor: float | tuple = 12.0
    #: K, curvature constant, [KJ]: 5.
    K: float = 5.0
    #: N, eccentric force enhancement at l̇_CE = -v_max, [KJ]: 1.5.
    N: float = 1.5
    #: ε, SE strain at F_max.  [not in paper] 0.04 from [GH10] ("ε_ref = 0.04"); [Z89] gives 0.033.
    ref_strain: float = 0.04
    #: Which l_MTC(θ) the muscles follow: "kimjo" (Table 2 of [KJ], the two slips fixed) or
    #: "gh10" (the geometry of [GH10]/[SG15], :class:`GH10Geometry`). The class defaults above
    #: are [KJ]'s Table 1 as printed; :func:`muscle_set` gives the full set of each geometry.
    geometry: str = "kimjo"
    #: How the simulator steps l̇_CE = g(l_CE) (:func:`jaxgait.muscles.ce_step`) [not in paper]:
    #: "linear_implicit" (l_CE + dt g / (1 - dt g'), the "kimjo" set, unchanged) or
    #: "backward_euler" (the root of l_new = l_CE + dt g(l_new), by bisection; the "gh10" set).
    #: The linearly implicit step chatters at low activation while the MTC lengthens: past the
    #: lengthening clip of f_v⁻¹ g is flat (g' = 0), one step slackens the tendon, the next
    #: re-tensions it (docs/parameters.md, issue 9 §3).
    ce_solver: str = "linear_implicit"
    #: Bisection steps of the "backward_euler" CE step [not in paper]: 16
    #: (``muscles.CE_BISECTION_STEPS``) shrink its bracket of width dt (v_max + v_len) to a few
    #: float32 ulps of l_MTC. ``[muscle] ce_bisection_steps`` in a config; saved runs keep 16.
    ce_bisection_steps: int = 16
    #: Keep that step's Newton polish inside the bisection's final bracket [not in paper]. Off:
    #: the step of every saved run. On, 12 bisection steps land as close to the root as 16
    #: (4e-6 l_opt at worst on random states, against 1.4e-3 unclipped; docs/benchmarks.md).
    ce_clip_polish: bool = False

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k), dtype=np.float64)
                for k in ("f_max", "l_opt", "l_slack", "theta_o")}

    def vmax(self) -> np.ndarray:
        """(9,) |v_max| (m/s) = vmax_factor × l_opt."""
        return np.broadcast_to(np.asarray(self.vmax_factor, np.float64), (N_MUSCLES,)) * \
            np.asarray(self.l_opt, np.float64)


@dataclass(frozen=True)
class GH10Geometry:
    """Muscle-tendon geometry of [GH10] (values of [GC06]) with RF and BFSH of [SG15].

    Per muscle (rows, :data:`MUSCLE_NAMES` order) and joint (columns: hip, knee, ankle), with
    the muscle's anatomical action A (:data:`ANATOMICAL_ACTION`) and GH10's interior joint
    angles φ (180° = straight hip and knee; ankle 90° = foot perpendicular to the shank; in the
    project convention φ_hip = π - θ_hip, φ_knee = π - θ_knee, φ_ankle = π/2 - θ_ankle):

        hip (constant arm):  Δl_j = -A ρ r0 (θ - θ_ref),   θ_ref = π - φ_ref
        knee, ankle:         Δl_j = A ρ r0 [sin(φ - φ_max) - sin(φ_ref - φ_max)]
        l_MTC = l_opt + l_slack + Σ_j Δl_j

    so the fibre sits at l_opt with a slack tendon at the reference posture, and the moment
    arm -∂l_MTC/∂θ is A ρ r0 cos(φ - φ_max) (A ρ r0 at the hip). Deviation from [GH10]
    (docs/parameters.md): [GH10] applies the torque with the arm r0 cos(φ - φ_max) while the
    excursion is ρ times smaller (ρ lumps pennation and compliance); we keep one
    energy-consistent arm, M = -∂l_MTC/∂θ (virtual work, as the rest of the simulator), so our
    torques are the excursion's: ρ × [GH10]'s arm.

    r0 (m), φ_max and φ_ref (deg), ρ: [GC06] Table (SOL, GAS, TA, VAS, HAM, GLU, HFL) and [SG15]
    nms_MechInit.m (RF, BFSH). [not in the sources] BFSH's φ_max: taken equal to its φ_ref
    (160°), as [GC06] does for HAM's knee arm (φ_max = φ_ref = 180°). 0 = the muscle does not
    cross the joint.
    """

    r0: tuple = (
        (0.10, 0.00, 0.00),   # HFL   [GC06]
        (0.10, 0.00, 0.00),   # GLU   [GC06]
        (0.00, 0.04, 0.00),   # BFSH  [SG15]
        (0.00, 0.06, 0.00),   # VAS   [GC06]
        (0.00, 0.00, 0.04),   # TA    [GC06]
        (0.00, 0.00, 0.05),   # SOL   [GC06]
        (0.08, 0.06, 0.00),   # RF    [SG15]
        (0.08, 0.05, 0.00),   # HAM   [GC06]
        (0.00, 0.05, 0.05),   # GAS   [GC06]
    )
    phi_max_deg: tuple = (
        (0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0),
        (0.0, 160.0, 0.0),
        (0.0, 165.0, 0.0),
        (0.0, 0.0, 80.0),
        (0.0, 0.0, 110.0),
        (0.0, 165.0, 0.0),
        (0.0, 180.0, 0.0),
        (0.0, 140.0, 110.0),
    )
    phi_ref_deg: tuple = (
        (180.0, 0.0, 0.0),
        (150.0, 0.0, 0.0),
        (0.0, 160.0, 0.0),
        (0.0, 125.0, 0.0),
        (0.0, 0.0, 110.0),
        (0.0, 0.0, 80.0),
        (170.0, 125.0, 0.0),
        (155.0, 180.0, 0.0),
        (0.0, 165.0, 80.0),
    )
    rho: tuple = (
        (0.5, 0.0, 0.0),
        (0.5, 0.0, 0.0),
        (0.0, 0.7, 0.0),
        (0.0, 0.7, 0.0),
        (0.0, 0.0, 0.7),
        (0.0, 0.0, 0.5),
        (0.3, 0.5, 0.0),
        (0.7, 0.7, 0.0),
        (0.0, 0.7, 0.7),
    )


def gh10_rho_per_muscle() -> tuple[float, ...]:
    """ρ of each muscle of :class:`GH10Geometry` (that of the last joint it crosses: knee for RF,
    whose hip ρ differs; ankle for GAS, whose two agree)."""
    return tuple(float([r for r in row if r][-1]) for row in GH10Geometry().rho)


#: The muscle sets, by name (``--muscles``). "gh10" is the default of the CLIs and the Simulator.
MUSCLE_SETS = ("gh10", "kimjo", "gh10_r0")
DEFAULT_MUSCLES = "gh10"
#: The sets that differ in geometry (reported side by side by ``python -m jaxgait.activations``).
GEOMETRIES = ("gh10", "kimjo")


def muscle_set_name(mp: "MuscleParams") -> str:
    """The name of the set that ``mp`` is (:data:`MUSCLE_SETS`), else its geometry + "+custom"."""
    for name in MUSCLE_SETS:
        if muscle_set(name) == mp:
            return name
    return f"{mp.geometry}+custom"


def muscle_set(name: str, **overrides) -> "MuscleParams":
    """The :class:`MuscleParams` of a named muscle set, with scalar ``overrides``.

    * ``"kimjo"``: [KJ] Tables 1-2 as printed (two slips of Table 2 fixed, docs/parameters.md).
    * ``"gh10_r0"``: ``"gh10"`` with [GH10]'s joint torques, kept energy-consistent. [GH10]
      applies a muscle's force with the arm r0 cos(φ - φ_max) while its excursion is ρ r0 Δsin
      (ρ lumps pennation and compliance); ``"gh10"`` keeps one arm, -∂l_MTC/∂θ = ρ r0 cos(...),
      so its joint torques are ρ × [GH10]'s (SOL half as strong at the ankle). The same torques
      as [GH10]'s come out of the one energy-consistent arm when the unit's force is F_max / ρ:
      normalised to its own F_max the CE–SE dynamics are identical, and ρ r0 · (F_max / ρ) F̃ =
      r0 F_max F̃. So this set is ``"gh10"`` with F_max / ρ per muscle (:func:`gh10_rho_per_muscle`;
      exact for every muscle but RF, whose ρ is 0.3 at the hip and 0.5 at the knee: the knee's
      is used). [not in the sources] the reading of [GH10]'s torque law as a force scale.
    * ``"gh10"``: [GH10]'s geometry (:class:`GH10Geometry`) and [GC06]'s F_max, l_opt, l_slack,
      v_max (SOL 6 l_opt/s, the others 12), RF and BFSH of [SG15]. Table 1 of [KJ] agrees with
      [GC06] on every l_opt and l_slack except BFSH's l_opt (0.13 m; [SG15] 0.12 m) and on
      F_max of VAS, HAM and GAS; it differs on F_max of HFL (3000 N; [GC06] 2000), GLU (2000;
      1500), BFSH (400; [SG15] 350), TA (1000; 800), SOL (5000; 4000) and RF (1000; [SG15]
      1200): the source's values are used.
    """
    if name == "kimjo":
        return MuscleParams(geometry="kimjo", **overrides)
    if name == "gh10":
        base = dict(
            geometry="gh10",
            f_max=(2000.0, 1500.0, 350.0, 6000.0, 800.0, 4000.0, 1200.0, 3000.0, 1500.0),
            l_opt=(0.11, 0.11, 0.12, 0.08, 0.06, 0.04, 0.08, 0.10, 0.05),
            l_slack=(0.10, 0.13, 0.10, 0.23, 0.24, 0.26, 0.35, 0.31, 0.40),
            vmax_factor=(12.0, 12.0, 12.0, 12.0, 12.0, 6.0, 12.0, 12.0, 12.0),
            ce_solver="backward_euler",
        )
        return MuscleParams(**{**base, **overrides})
    if name == "gh10_r0":
        gh10 = muscle_set("gh10")
        f_max = tuple(float(f) / r for f, r in zip(gh10.f_max, gh10_rho_per_muscle()))
        return dataclasses.replace(gh10, **{"f_max": f_max, **overrides})
    raise ValueError(f"unknown muscle geometry {name!r} (choose from {', '.join(MUSCLE_SETS)})")


@dataclass(frozen=True)
class ActivationParams:
    """Activation dynamics of [KJ] Eq. (1) (after [Z89]):

        ȧ = (u - (β + (1 - β) u) a) / τ_act,   δ ≤ a ≤ 1.
    """

    #: τ_act (s). [not in paper] 15 ms, inside the 12-20 ms range given by [Z89].
    tau_act: float = 0.015
    #: β = τ_act / τ_deact. [not in paper] 0.25 ([Z89]: deactivation about 4x slower), τ_deact = 60 ms.
    beta: float = 0.25
    #: δ, baseline activation. [not in paper] 0.01, the pre-stimulation of [GH10].
    delta: float = 0.01


# --------------------------------------------------------------------------------------------
# Body (Winter 2009 Table 4.1 anthropometry)
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BodyParams:
    """Segment data as fractions of body mass M and height H, from [W09] Table 4.1.

    Lengths: thigh = greater trochanter -> femoral condyles (0.530 H - 0.285 H), leg = femoral
    condyles -> medial malleolus (0.285 H - 0.039 H), HAT = greater trochanter -> glenohumeral
    joint (0.818 H - 0.530 H), ankle height 0.039 H, foot length 0.152 H.
    COM positions are fractions of segment length from the proximal end, ρ the radius of gyration
    about the COM as a fraction of segment length.
    """

    #: Body mass (kg): the Winter (2009) appendix subject.
    mass: float = 56.7
    #: Height (m). [not in the Winter tables] default 1.65 m; scaled anthropometry follows H.
    height: float = 1.65
    mass_frac: dict = field(default_factory=lambda: {"hat": 0.678, "thigh": 0.100, "shank": 0.0465, "foot": 0.0145})
    len_frac: dict = field(default_factory=lambda: {"hat": 0.288, "thigh": 0.245, "shank": 0.246,
                                                    "foot": 0.152, "ankle_height": 0.039})
    com_frac: dict = field(default_factory=lambda: {"hat": 0.626, "thigh": 0.433, "shank": 0.433, "foot": 0.50})
    gyr_frac: dict = field(default_factory=lambda: {"hat": 0.496, "thigh": 0.323, "shank": 0.302, "foot": 0.475})
    #: Heel and ball contact points relative to the ankle, as fractions of foot length:
    #: heel 0.19 foot-lengths behind the ankle, ball (metatarsal heads) 0.81 - 0.19 ahead
    #: [not in paper; the foot segment of [W09] spans heel to toe with the ankle ~19 % from the heel].
    heel_back_frac: float = 0.19
    ball_fwd_frac: float = 0.60

    def segment_lengths(self) -> dict[str, float]:
        return {k: v * self.height for k, v in self.len_frac.items()}

    def segment_masses(self) -> dict[str, float]:
        return {k: v * self.mass for k, v in self.mass_frac.items()}


@dataclass(frozen=True)
class JointLimitParams:
    """Soft passive joint limits (torque = -k (θ - θ_lim) - d θ̇ past the limit, then zero).

    [not in paper] Modelled after [GH10]'s soft limits (knee hyperextension at 0°, ankle and hip
    ranges): k = 17.2 N·m/deg ≈ 985 N·m/rad and damping 0.1 N·m·s/deg ≈ 5.7 N·m·s/rad ([GH10]
    appendix: "k = 0.3 N·m/deg, w_max = 1°/s" on the soft stop is the same order). Angles in the
    project convention (deg): (lower, upper).
    """

    hip: tuple[float, float] = (-40.0, 120.0)
    knee: tuple[float, float] = (0.0, 140.0)
    ankle: tuple[float, float] = (-45.0, 30.0)
    stiffness: float = 985.0  # N·m/rad
    damping: float = 5.7      # N·m·s/rad


#: The vertical ground-contact laws (ContactParams.normal_law).
NORMAL_LAWS = ("gh10", "hunt_crossley")


@dataclass(frozen=True)
class ContactParams:
    """Ground contact of [KJ] §2.2 ("nonlinear spring-damper without slipping; dynamic friction
    once it slips"), implemented with the law of [GH10] (appendix, ground contact):

        F_y = -k_y Δy (1 - ẏ / v_max,y)          (only while Δy < 0, F_y ≥ 0),
        F_x = -k_x Δx (1 - ẋ / v_max,x)          (stiction: spring to the touchdown point),
        F_x = -μ_slide F_y · sgn(ẋ)              (sliding, once |F_x| > μ_stick F_y).

    [not in paper] Constants of [GH10]'s body-mechanics parameter script [GC06]
    (BodyMechParams.m / NMS_Model_MechInit.m, section 4 "Ground Interaction Model"): k_y = m g / 0.01 m and k_x = m g / 0.1 m per contact point (m the whole
    body's mass, so a flat foot carrying the body weight sinks 5 mm), v_max = 0.03 m/s,
    μ_stick = 0.9, μ_slide = 0.8, v_lim = 0.01 m/s.  Smoothing for gradients: see
    :mod:`jaxgait.contact`.

    Runs saved without a ``contact`` table in their config (all runs before 2026-12-16, 21 h UTC)
    were made with twice [GC06]'s stiffnesses (k_y = 2 m g / 0.01 m, k_x = 2 m g / 0.1 m, then
    cited as [GC06]'s: :data:`LEGACY_CONTACT`) and re-simulate with them
    (:meth:`jaxgait.config.TrainConfig.from_dict`); a config sets any constant under ``[contact]``
    and a saved config records all of them.
    """

    ky_per_bw: float = 1.0 / 0.01
    kx_per_bw: float = 1.0 / 0.1
    vmax_y: float = 0.03
    vmax_x: float = 0.03
    mu_stick: float = 0.9
    mu_slide: float = 0.8
    v_lim: float = 0.01
    #: Smoothing width of the stick/slip switch, as a fraction of μ_stick F_y.
    slip_smooth: float = 0.05
    #: Penetration smoothing length (m) of the softplus used for Δy (gradients at touchdown).
    pen_smooth: float = 2e-4
    #: [numerical choice of this project] Width (m) of tanh(Δx / width), the smooth sgn(Δx) of the
    #: stiction damping term (:func:`jaxgait.contact.contact_forces`).
    stick_sign_smooth: float = 1e-4
    #: [numerical choice of this project] Floor (N) added to the width slip_smooth μ_stick F_y of
    #: the stick/slip sigmoid, so that the width stays > 0 at F_y = 0.
    slip_floor: float = 1.0
    #: [numerical choice of this project] Depth scale (m) of the anchor's contact weight
    #: c = 1 - exp(-d / anchor_depth) (0.02 mm; :func:`jaxgait.contact.update_anchor`).
    anchor_depth: float = 2e-5
    #: The vertical law: "gh10" (above, the default) or "hunt_crossley" [not in paper]:
    #: F_y = (k d)^{3/2} (1 - 3/2 c ẏ), the Hunt-Crossley law (Hunt & Crossley 1975) in the
    #: form of Hyfydy (SCONE's engine; hyfydy-doc user manual, "contact_force_hunt_crossley",
    #: whose k_hfd = ((4/3) √r k_OpenSim)^{2/3} folds the sphere radius into k). The horizontal
    #: stick/slip law above is kept with either.
    normal_law: str = "gh10"
    #: k (N^{2/3}/m) of "hunt_crossley": the ``default_material`` of SCONE's Hyfydy models
    #: (stiffness 11006.4, damping 1; seen in an HSA13T model file) taken for both the ground
    #: and the foot point; Hyfydy combines two materials as k1 k2 / (k1 + k2), so k = 5503.2
    #: (one point carrying 1 BW of 70 kg sinks 1.4 cm). [not verified] which material H0918's
    #: foot spheres use.
    hc_stiffness: float = 5503.2
    #: c (s/m) of "hunt_crossley": that material's damping 1 (Hyfydy combines two as the mean).
    hc_damping: float = 1.0

    def check(self) -> "ContactParams":
        """Self, or a ValueError naming the first constant out of its range."""
        if self.normal_law not in NORMAL_LAWS:
            raise ValueError(f"contact.normal_law must be one of {', '.join(NORMAL_LAWS)}, "
                             f"got {self.normal_law!r}")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "normal_law":
                continue
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"contact.{f.name} must be a finite number > 0, got {v!r}")
        if not 0 < self.mu_slide <= self.mu_stick:
            raise ValueError(f"contact friction needs 0 < mu_slide <= mu_stick, got "
                             f"{self.mu_slide} and {self.mu_stick}")
        return self


#: The contact of runs saved without a ``contact`` table (twice [GC06]'s stiffnesses; the other
#: constants as they were then, which are today's; see ContactParams).
LEGACY_CONTACT = {"ky_per_bw": 2.0 / 0.01, "kx_per_bw": 2.0 / 0.1, "vmax_y": 0.03, "vmax_x": 0.03,
                  "mu_stick": 0.9, "mu_slide": 0.8, "v_lim": 0.01, "slip_smooth": 0.05,
                  "pen_smooth": 2e-4, "normal_law": "gh10"}


@dataclass(frozen=True)
class ControllerParams:
    """Trunk-pitch feedback of [KJ] §2.4:

        u_d = diag(s) a_ff(φ) + (k_p (θ_pitch,des - θ_pitch) - b_p θ̇_pitch).

    [not in paper] The paper gives no k_p, b_p or θ_des and does not say which muscles the term
    drives. Choice: the feedback e = k_p (θ_des - θ_pitch) - b_p θ̇_pitch (θ_pitch = forward lean
    of the trunk, rad) is added to the hip flexors (iliopsoas, +e) and subtracted for the hip
    extensors (gluteus, -e) of both legs, each side clipped at zero: a trunk leaning forward
    (e < 0) recruits gluteus, which extends the hip and pulls the trunk back. Gains follow the
    order of [GH10]'s stance trunk reflex (k_p = 1.91 / rad, k_d = 0.2 s / rad).
    """

    kp: float = 1.91
    bp: float = 0.20
    theta_des: float = math.radians(6.0)
    #: Muscles that receive +e (flexor side) and -e (extensor side).
    flexor_muscles: tuple[int, ...] = (0,)
    extensor_muscles: tuple[int, ...] = (1,)
    #: Extension (off in the paper-faithful configuration): weight the trunk feedback by the
    #: leg's share of vertical ground load (stance-leg hip feedback, as in [GH10]).
    stance_weighted: bool = False
    #: Extension (off in the paper-faithful configuration): reset the leg's phase to 0 at its
    #: heel strike.
    phase_reset: bool = False
    #: Extension (off in the paper-faithful configuration): joint-angle tracking of the gait data through the
    #: monoarticular agonist/antagonist pairs (hip: iliopsoas/gluteus, knee: BFSH/vasti, ankle:
    #: tibialis anterior/soleus). Per joint j: e_j = k_t (θ_data,j(φ) - θ_j) + d_t (θ̇_data,j(φ) - θ̇_j),
    #: +e_j to the flexor/dorsiflexor, -e_j to the extensor/plantarflexor (clipped at 0). With
    #: ``stance_weighted`` the stance hip does trunk control instead of hip tracking, as in
    #: SIMBICON (Yin, Loken & van de Panne 2007) and the stance hip reflex of [GH10].
    tracking: bool = False
    track_kp: float = 5.0
    track_kd: float = 0.5
    #: With tracking: the hip tracks the thigh's angle to the vertical (world frame, the data's
    #: hip angle minus θ_pitch,des) instead of the hip angle relative to the trunk (SIMBICON).
    track_world_hip: bool = True
    #: With tracking: SIMBICON velocity feedback on the hip target, + c_v (ẋ - v_data) rad.
    track_cv: float = 0.0
    #: With tracking: SIMBICON position feedback on the hip target, + c_d d rad, d = hip x minus
    #: the load-weighted x of the stance foot (m) (Yin, Loken & van de Panne 2007, "SIMBICON",
    #: ACM TOG 26(3): θ_d = θ_d0 + c_d d + c_v v).
    track_cd: float = 0.0
    #: Extension (off in the paper-faithful configuration), with tracking: the stance hip
    #: cancels the swing hip's reaction on the trunk, τ_stance = -τ_torso - τ_swing (SIMBICON):
    #: each leg's trunk-feedback muscles get -swing_comp × the other leg's hip tracking
    #: excitation, weighted by the leg's load share.
    swing_comp_on: bool = False
    #: Extension (off in the paper-faithful configuration): one gait clock for both legs,
    #: driven by foot contact like SIMBICON's state machine (Yin et al. 2007): a heel strike of
    #: either leg sets its phase to 0 and the other leg's to 0.5; the clock holds at
    #: ``phase_hold`` (late swing) until the swing foot lands, so the swing leg never starts
    #: its stance trajectory in the air.
    phase_sync: bool = False
    phase_hold: float = PHASE_HOLD
    swing_comp: float = 1.0
    #: Extension (zero = off), with tracking: offsets (rad) added to the knee-flexion and
    #: ankle-dorsiflexion targets of a leg in proportion to its unloaded share (1 - load share),
    #: i.e. in swing: toe clearance, like the swing-phase TA length feedback and knee flexion of
    #: [GH10] and SIMBICON's swing targets (Yin et al. 2007).
    swing_knee: float = 0.0
    swing_ankle: float = 0.0
    #: Extension (zero = off): the soleus and gastrocnemius excitations of a leg are scaled by
    #: 1 - swing_pf_cut (1 - load share): plantarflexors silent in swing, as in [GH10] (SOL and
    #: GAS are driven by stance force feedback only), so the weak TA can lift the toe.
    swing_pf_cut: float = 0.0
    #: Extension (off in the paper-faithful configuration): ideal joint-torque "reserve"
    #: actuators beside the muscles, as the reserves of OpenSim's computed muscle control
    #: (Thelen & Anderson 2006, J Biomech 39:1107) driven by a SIMBICON balance law (Yin, Loken
    #: & van de Panne 2007, ACM TOG 26(3)):
    #:   knee, ankle:  τ_j = f_ff M_data,j(φ) + k_r (θ_data,j(φ) - θ_j) + d_r (θ̇_data,j - θ̇_j),
    #:   swing hip:    the same on the thigh's angle to the vertical ψ = θ_hip - θ_pitch, target
    #:                 ψ_data + c_d d + c_v (ẋ - v_data),
    #:   stance hip:   τ_torso - τ_swing hip, τ_torso = k_t (θ_des - θ_pitch) - d_t θ̇_pitch,
    #: blended by the legs' load shares, each clipped to ±reserve_max N·m. M_data is the data's
    #: joint moment (f_ff = reserve_ff, 0 = feedback only). Gains: SIMBICON's order for a
    #: human-sized biped (k_p = 300 N·m/rad, k_d = 30 N·m·s/rad). Their use is reported
    #: (metrics ``reserve_rms_nm``) and may be penalised in the cost (CostParams.lam_reserve),
    #: as CMC penalises reserves.
    reserve: bool = False
    reserve_kp: float = 300.0
    reserve_kd: float = 30.0
    reserve_ankle: float = 1.0
    reserve_torso_kp: float = 300.0
    reserve_torso_kd: float = 30.0
    reserve_cd: float = 0.0
    reserve_cv: float = 0.2
    reserve_ff: float = 0.0
    reserve_max: float = 300.0
    #: Names of gains (from controller.GAIN_NAMES) that the genome carries after the 9 scales,
    #: so that the GA tunes them too (empty = the paper: only s is tuned).
    tuned: tuple[str, ...] = ()


@dataclass(frozen=True)
class CostParams:
    """Cost of [KJ] §2.4:

        C = λ1 (x_c,trunk(t_f) - l_dist)² + λ2 mean_t[exp(α(y_c,trunk - y_o^u)) + exp(-α(y_c,trunk - y_o^d))]
            + λ_fall (1 - t_fall / t_f).

    [not in paper] The barrier is averaged over the whole trajectory (the paper does not say
    whether at t_f; the time average penalises a fall at any moment). l_dist = v_data t_f.
    y_o^u, y_o^d are offsets from the initial trunk COM height (m). λ_fall is the project's
    addition so that a fallen individual's cost is finite, large and ordered by survival time.
    """

    lam1: float = 1.0
    lam2: float = 1.0
    alpha: float = 40.0
    y_up: float = 0.10
    y_down: float = -0.12
    lam_fall: float = 100.0
    #: [not in paper] weight of the reserve actuators' mean square torque, + λ_r τ_res,RMS²
    #: (N·m)⁻² (ControllerParams.reserve; 0 = reserves free, as when only walking is asked).
    lam_reserve: float = 0.0
    exp_clip: float = 30.0
    #: [not in paper] Terms after SCONE's gait objective (opensim-org/SCONE,
    #: MeasureGait10Grf.scone: a minimum-speed gait measure, effort, vertical GRF above 1.4 BW;
    #: Ong et al. 2019 PLoS Comput Biol 15:e1006993), all 0 (off) in the paper's presets:
    #: + λ_v max(v_min - v_mean, 0)²   (m/s)
    lam_speed: float = 0.0
    v_min: float = 1.0
    #: + λ_e mean_t mean_i a_i³   (effort: mean cubed activation, 18 muscles)
    lam_effort: float = 0.0
    #: + λ_g mean_t Σ_feet max(F_y / (m g) - grf_max_bw, 0)²
    lam_grf: float = 0.0
    grf_max_bw: float = 1.4
    #: + λ_l mean_t Σ_joints (τ_limit / limit_scale_nm)²  (soft joint-limit torques in use)
    lam_limit: float = 0.0
    #: The torque scale (N·m) of the joint-limit term [numerical choice of this project: a round
    #: 100 N·m].
    limit_scale_nm: float = 100.0
    #: [not in paper, not in SCONE's objective] a stride-time band, after the walking target of
    #: issue 10 (the data's stride 0.99 s, Winter 2009's cycle, ± 15 %):
    #: + λ_s [max(T̂ - stride_max, 0)² + max(stride_min - T̂, 0)²]   (s⁻²)
    #: with T̂ = t_fall / max(mean heel strikes per foot, 1), the time walked per stride (a body
    #: that never steps gets T̂ = t_fall). 0 (off) in every preset.
    lam_stride: float = 0.0
    stride_min: float = 0.84
    stride_max: float = 1.14
    #: [not in paper, not in SCONE's objective] stride-to-stride drift, a measure of how far the
    #: gait is from a limit cycle (a periodic gait returns to the same state at each heel strike,
    #: the fixed point of its Poincaré map; a gait that is about to fall drifts away from it):
    #: + λ_d mean_k |W (z_k - z_{k-1})|²  over consecutive right heel strikes after the first
    #: drift_skip (k - 1 > drift_skip), with z the
    #: stride state of :func:`jaxgait.simulation.stride_state` (forward speed, trunk pitch and
    #: its rate, the six joint angles) and W its scales (DRIFT_SCALES). 0 (off) in every preset.
    lam_drift: float = 0.0
    #: Right heel strikes left out at the start (the transient from the initial state).
    drift_skip: int = 2
    #: [not in paper, not in SCONE's objective] joint-angle tracking of the gait data, a
    #: hybrid predictive/tracking objective (the correlation targets of issue 10 §4 are on
    #: these angles; docs/results.md §0.32 shows a search without it trading the ankle's
    #: shape for a lower heel-strike load):
    #: + λ_θ mean_t Σ_legs Σ_j w_j (θ_j(t) - θ̄_j(φ_leg(t)))²   (rad²)
    #: over hip, knee and ankle, with θ̄ the data's right-leg angles (Tables.ref) at the leg's
    #: own phase φ_leg = clip((t - t_HS,leg) / T_data, 0, 1), t_HS,leg the leg's last heel
    #: strike (the right leg's at t = 0 and the left leg's at -T_data/2 before the first:
    #: the initial state is the data's at those phases) and T_data the data's stride. It is
    #: the time-normalised error of each stride against the data, independent of the
    #: controller's clock. 0 (off) in every preset.
    lam_track: float = 0.0
    #: w_j of the tracking term: hip, knee, ankle.
    track_weights: tuple = (1.0, 1.0, 1.0)
    #: [not in paper, not in SCONE's objective] EMG timing: activation outside the EMG on-bursts
    #: of Perry 1992 (data/emg_perry1992.csv, the timing that the EMG agreement of issue 10 §4
    #: scores; docs/results.md §0.32 shows searches without it leaving HAM, HFL and BFSH on
    #: through stance and TA on all cycle):
    #: + λ_u mean_t (1/18) Σ_legs Σ_m (1 - on_m(φ_leg(t))) a_m(t)
    #: with on_m Perry's on/off mask of muscle m (linearly interpolated between the 1 % points
    #: of the cycle) and φ_leg the tracking term's phase of each leg (from its own last heel
    #: strike). 0 when every muscle is silent outside its bursts; a muscle at a = 1 all cycle
    #: adds its off-share (1 - the EMG's on-share). 0 (off) in every preset.
    lam_emg: float = 0.0
    #: [not in paper, not in SCONE's objective] EMG burst contrast, the agreement's shape: for
    #: each leg and muscle the mean activation outside its Perry bursts, ō_m, against the mean
    #: inside them, ī_m (each a time mean over the rollout at the leg's phase, as lam_emg's):
    #: + λ_b (1/18) Σ_legs Σ_m ō_m / (ō_m + ī_m + ε)
    #: in [0, 1): 0 for a muscle silent outside its bursts and active in them, 1/2 for one that
    #: is flat all cycle, → 1 for one active only outside them. Like the agreement's rule (a
    #: fraction of each muscle's own peak) it does not depend on the activation's scale, so a
    #: silent muscle is not its optimum (docs/results.md §0.34: under lam_emg alone VAS, RF,
    #: BFSH and GAS fell nearly silent and scored their always-active baselines). 0 (off) in
    #: every preset.
    lam_emg_burst: float = 0.0
    #: ε of the burst contrast: an activation level (our choice, below the reflex controllers'
    #: pre-stimulations of 0.01-0.1) under which a muscle counts as silent in and out of its
    #: bursts alike, so the ratio stays finite for a muscle at a = 0.
    emg_burst_eps: float = 1e-3
    #: [not in paper, not in SCONE's objective] EMG agreement, the score of issue 10 §4 itself
    #: made smooth: for each leg and muscle the rollout's mean activation p_b in each of B phase
    #: bins of its leg's cycle (φ_leg, the tracking term's phase), its peak P = max_b p_b over
    #: the bins reached, the soft "active" s_b = σ((p_b - f P) / (w P)) (f = 0.2, the rule of
    #: jaxgait.activations) and Perry's on-mask o_b at the bin's centre:
    #: + λ_A (1 - (1/18) Σ_legs Σ_m mean_b [o_b s_b + (1 - o_b)(1 - s_b)])
    #: the mean over the bins reached. As w → 0 the bracket is the agreement of the binned
    #: cycle (tests/test_track.py); like it, it is free of the activations' scale. What the
    #: burst contrast (lam_emg_burst) misses and this term sees: a muscle whose level outside
    #: its bursts is below a fifth of its peak scores as silent there, however small its burst
    #: (docs/results.md §0.36). 0 (off) in every preset.
    lam_emg_agree: float = 0.0
    #: B of the EMG agreement term: phase bins per cycle (our choice: 2 % each; Perry's
    #: bursts are given to 1 %).
    emg_agree_bins: int = 50
    #: w of the EMG agreement term: the sigmoid's width as a fraction of each muscle's peak
    #: (our choice: a twentieth, a quarter of the threshold f = 0.2, so that the term moves
    #: before a bin crosses the threshold).
    emg_agree_width: float = 0.05

    def check(self) -> "CostParams":
        """Self, or a ValueError (one line) naming the first weight or constant out of range:
        every weight λ ≥ 0, α and the torque scale > 0, y_o^d < y_o^u, 0 < stride_min < stride_max."""
        for name in ("lam1", "lam2", "lam_fall", "lam_reserve", "lam_speed", "lam_effort",
                     "lam_grf", "lam_limit", "lam_stride", "lam_drift", "lam_track", "lam_emg",
                     "lam_emg_burst", "lam_emg_agree"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"cost.{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.stride_min < self.stride_max:
            raise ValueError(f"cost.stride_min ({self.stride_min}) must be > 0 and below "
                             f"cost.stride_max ({self.stride_max})")
        for name in ("alpha", "limit_scale_nm", "emg_burst_eps", "emg_agree_width"):
            if not getattr(self, name) > 0:
                raise ValueError(f"cost.{name} must be > 0, got {getattr(self, name)}")
        b = self.emg_agree_bins
        if not (float(b).is_integer() and 2 <= b <= 1000):
            raise ValueError(f"cost.emg_agree_bins must be a whole number in 2..1000, got {b}")
        if not (self.drift_skip >= 0 and float(self.drift_skip).is_integer()):
            raise ValueError(f"cost.drift_skip must be a whole number >= 0, got {self.drift_skip}")
        w = self.track_weights
        if not (isinstance(w, tuple) and len(w) == 3 and all(float(x) >= 0 for x in w)):
            raise ValueError(f"cost.track_weights must be a tuple of 3 weights >= 0 (hip, knee, "
                             f"ankle), got {w!r}")
        if not self.y_down < self.y_up:
            raise ValueError(f"cost.y_down ({self.y_down}) must be below cost.y_up ({self.y_up})")
        return self


#: Relative size ε of a round-off replica's gene change (``evaluate --replicas`` and
#: SimParams.robust_replica_jitter): 10⁻⁶ moves a walker's rollout as much as float32 round-off
#: does (docs/results.md §0.5).
REPLICA_JITTER = 1e-6
#: Seed of ``evaluate --replicas``' draws (the robustness test's replicas); the search's replicas
#: draw from another (``simulation.REPLICA_SEED``), so that the test stays held out.
TEST_REPLICA_SEED = 0
#: The robustness test of issue 10 §5 as SimParams robust samples (``robust_design = "axes"``):
#: the nominal start, the initial forward speed × 1.1 and × 0.9, the initial trunk pitch ± 0.05
#: rad, and a horizontal push of ± 50 N on the trunk COM for 0.2 s from t = 5 s, in that order;
#: the runs of ``experiments/robustness.sh`` (experiments/robustness_runs.txt). One rollout
#: each (no round-off replicas). The selection's second round (``[selection] robustness``,
#: :func:`jaxgait.selection.choose_robust`) simulates them.
ROBUSTNESS_TEST = {"robust_samples": 7, "robust_design": "axes", "robust_dv": 0.10,
                   "robust_dpitch": 0.05, "robust_push": 50.0, "robust_push_t0": 5.0,
                   "robust_push_duration": 0.2, "robust_replicas": 1, "robust_reduce": "mean"}
#: The names of ROBUSTNESS_TEST's samples, in order (result.json's selection record).
ROBUSTNESS_TEST_SAMPLES = ("nominal", "speed+10%", "speed-10%", "pitch+0.05", "pitch-0.05", "push+50N", "push-50N")


@dataclass(frozen=True)
class SimParams:
    """Integration and safety settings of the rollout (see :mod:`jaxgait.simulation`)."""

    #: Time step (s), at most DT_MAX. 0.25 ms, chosen from the dt-halving convergence table of
    #: docs/simulation.md ("Integrator and time step"), which gives the errors of each dt.
    dt: float = 2.5e-4
    t_final: float = 5.0
    #: "implicit" (default): mjx.forward, then Euler linearly implicit in the velocity-dependent
    #: contact and joint-limit forces; "mjx_euler": plain mjx.step (explicit in those forces;
    #: needs dt ≲ 0.2 ms with the [GH10] contact damping).
    integrator: str = "implicit"
    #: Multi-rate stepping [not in paper] (issue 12 §2): the rigid-body terms that MJX computes
    #: (the mass matrix M(q) and the bias forces b(q, q̇) = Coriolis, centrifugal and gravity
    #: minus passive) are evaluated once per body step of ``substeps`` × dt and held over its
    #: sub-steps, while everything stiff (contact, tendon/CE, activation, the controller and the
    #: linearly implicit solve with (M - dt D)) runs at every sub-step of dt. 1 = MJX at every
    #: step (the default; saved runs re-simulate as they were trained). Only with the "implicit"
    #: integrator; t_final / dt, ``decimation`` and ``chunk`` must be multiples of it.
    #: docs/simulation.md has its convergence test.
    substeps: int = 1
    #: With substeps > 1 [not in paper] (issue 12 §2): where the bookkeeping runs — the trunk
    #: COM height's extremes and barrier, the fall and divergence checks and the freeze of a
    #: fallen or diverged individual. "substep" (the default; saved runs re-simulate as they were
    #: trained): after every step of dt. "body": once per body step, the barrier integrated by
    #: the rectangle rule over substeps × dt and a fall detected at the body step's end (at most
    #: (substeps - 1) dt late); a live individual's trajectory is unchanged. On a GPU at batch
    #: 4096 the step is bound by kernel launches (docs/benchmarks.md), and this bookkeeping is
    #: ~78 of the step's 209 kernels. A numerical choice.
    bookkeeping: str = "substep"
    #: The linear solve (M - dt D) q̈ = Q of the implicit step [not in paper]: "lu"
    #: (``jnp.linalg.solve``, partial pivoting; the default, so saved runs re-simulate as they were
    #: trained) or "gauss" (Gauss–Jordan unrolled over the 9 columns, no pivoting:
    #: ``simulation.gauss_jordan``; the same solution to float round-off, in a few fused kernels
    #: instead of LU's library calls, for the GPU) or "arrow" (block elimination over the root and
    #: the two uncoupled legs with 3 × 3 cofactor inverses: ``simulation.arrow_solve``; not with
    #: a joint-torque controller part). A numerical choice.
    solver: str = "lu"
    #: Inner loops of the step written out as straight-line code [not in paper] (issue 12 §2),
    #: so that XLA fuses their iterations: "none" (the default; saved runs re-simulate as they
    #: were trained), "ce" (the 16 bisection steps of the CE step,
    #: ``muscles.ce_step_backward_euler``: the same operations, the CE step bitwise the loop's,
    #: tests/test_geometry.py) or "all" (also the sub-step scan of a body step; XLA then fuses across sub-steps and
    #: the float round-off changes). On a GPU each iteration of a loop costs a round of
    #: kernel launches and a wait for its condition (docs/benchmarks.md). On the CPU backend the
    #: loops stay rolled whatever this says: there the unrolled code compiles ~3x longer and
    #: runs ~5x slower. A compilation choice.
    unroll: str = "none"
    #: Body steps per iteration of the rollout's loop (``jax.lax.scan``'s ``unroll``) [not in
    #: paper]: 1 (the default) is one body step per iteration; k > 1 writes k of them out, which
    #: XLA may fuse across. The same steps in the same order. A compilation choice.
    unroll_body: int = 1
    #: Record every ``decimation`` steps when a trajectory is requested.
    decimation: int = 10
    #: Fall detection: trunk COM below this fraction of its initial height.
    fall_height_frac: float = 0.65
    #: Joint far out of range: beyond the soft limit by this many degrees.
    joint_margin_deg: float = 30.0
    #: Robustness [not in paper]: the cost (Simulator.cost) of each genome is reduced over this
    #: many rollouts, the nominal one plus robust_samples - 1 from perturbed initial conditions
    #: (initial forward speed × (1 + δv), initial trunk pitch + δθ, with δv, δθ spread
    #: deterministically over [-robust_dv, robust_dv] × [-robust_dpitch, robust_dpitch]), all in
    #: the same vmapped call. 1 = the nominal rollout only. ``Simulator.evaluate`` always returns
    #: the nominal rollout's summary.
    robust_samples: int = 1
    robust_dv: float = 0.05
    robust_dpitch: float = 0.02
    #: How the K costs of a genome are reduced: "max" (worst case) or "mean".
    robust_reduce: str = "max"
    #: Where the K - 1 perturbed samples lie [not in paper]: "golden" (default; the
    #: low-discrepancy spread over the speed × pitch box above, no push) or "axes": first the
    #: ends of each axis, one perturbation at a time, in the order speed +dv, -dv, pitch +dθ,
    #: -dθ, push +F, -F (the pushes only with robust_push > 0), which are the perturbations of
    #: the robustness test of issue 10 §5 when dv = 0.1, dθ = 0.05, F = 50 N; further samples
    #: from the golden spread. SCONE likewise optimizes over the perturbations it is judged on.
    robust_design: str = "golden"
    #: The push of the "axes" design: a horizontal force ±robust_push (N) on the trunk COM from
    #: robust_push_t0 (s) for robust_push_duration (s), like ``evaluate --push``. 0 = no push samples.
    robust_push: float = 0.0
    robust_push_t0: float = 5.0
    robust_push_duration: float = 0.2
    #: Round-off replicas [not in paper]: each genome s is also rolled out as R - 1 copies
    #: s ⊙ (1 + ε z_r), z_r ~ N(0, I) drawn once (``Simulator.replica_offsets``, seed
    #: REPLICA_SEED), ε = robust_replica_jitter, each under every one of the robust_samples
    #: perturbations; the R × K costs are reduced together by ``robust_reduce``. A 10⁻⁶ change
    #: of the genes moves a walker's rollout as much as float32 round-off does (a batch of
    #: another size, another host: docs/results.md §0.5, §0.36), so a search whose cost sees R
    #: such copies prefers genomes that walk whichever way the last bits fall, instead of the
    #: luckiest draw. It is the replica test of ``evaluate --replicas`` (ε 10⁻⁶) put in the cost,
    #: with other draws (another seed) so that the test stays a held-out check. 1 = off.
    robust_replicas: int = 1
    robust_replica_jitter: float = REPLICA_JITTER
    #: Perturbation test [not in paper] (issue 10 §5, ``evaluate --push N,T0,DURATION``): a
    #: horizontal force ``push_force`` (N, + forward) on the trunk COM from ``push_t0`` (s) for
    #: ``push_duration`` (s). 0 N = off.
    push_force: float = 0.0
    push_t0: float = 0.0
    push_duration: float = 0.0
    #: Steps per chunk of the early-exit rollout (the GA cost stops once every individual of
    #: the batch has fallen, checked every ``chunk`` steps).
    chunk: int = 400
    #: Compaction of the early-exit rollout [not in paper] (issue 12 §2, "fallen individuals keep
    #: being simulated"): 0 (the default) steps the whole batch until its last individual has
    #: fallen. B > 0: at every chunk the live rollouts are sorted to the front, and when at most
    #: ``compact_tiles`` × B of them are alive, only ⌈n_alive / B⌉ tiles of B rollouts are stepped
    #: (gathered, stepped as one vmapped batch of B, scattered back), the others, all frozen, are
    #: left as they are. Each rollout takes the same steps in the same order; only the program and
    #: the batch it is stepped in change: in float64 the costs agree to 1e-12
    #: (tests/test_simulation.py), in float32 the round-off moves (74 % of the default search's
    #: costs bit for bit). Costs one more compilation of the chunk (batch B); a batch of at most
    #: B rollouts is stepped whole. On a GPU backend ``compact_tiles`` counts as 1 (one tile at
    #: most: there tiles of a small batch cost as much as the whole one, and run in turn).
    #: The cost path only (``Simulator.cost``, ``cost_fn(early_exit=True)``). Meant for one
    #: device: with the population sharded over several (jaxgait.sharding) the sort and the
    #: gathers span the devices, which is correct but moves the states between them.
    compact_tile: int = 0
    compact_tiles: int = 4
    #: Steps per ``jax.checkpoint`` segment of the differentiable rollout [not in paper]
    #: (``Simulator.cost_fn(early_exit=False)``, the path of ``jax.grad`` and ``--refine-steps``):
    #: reverse mode then stores one state per segment and recomputes a segment's steps while it
    #: runs backward through it, so its memory grows like n_steps / remat_chunk states plus
    #: remat_chunk steps of residuals, instead of n_steps steps of residuals, for about one more
    #: forward pass of compute (checkpointing, Griewank & Walther 2000, *ACM TOMS* 26(1):19-45;
    #: ``jax.checkpoint``). The value is the plain rollout's up to float round-off (the nested scan
    #: fuses differently: 1 ulp of the cost in a 0.2 s test). 0 = no checkpointing (the default,
    #: so every existing program compiles as before; 400 for long horizons: docs/benchmarks.md).
    remat_chunk: int = 0

    def check(self) -> None:
        """ValueError (one line) on a choice the rollout does not know (integrator,
        robust_reduce, robust_design), a robust push without a valid window, or a ``substeps``
        that is not an integer >= 1 or, when > 1, is not with the implicit integrator or does not
        divide t_final / dt, ``decimation``, ``chunk`` and ``remat_chunk`` (an integer >= 0);
        ``compact_tile`` an integer >= 0, ``compact_tiles`` >= 1.
        Also: t_final > 0, 0 < dt <= DT_MAX, dt <= t_final, 1 <= robust_samples <= 64,
        1 <= robust_replicas <= 64, 0 <= robust_replica_jitter <= 0.1. Called by the config's validation,
        ``evaluate`` and the Simulator (the one place these are checked)."""
        if not (math.isfinite(self.t_final) and self.t_final > 0):
            raise ValueError(f"t_final must be > 0 s, got {self.t_final}")
        if not (math.isfinite(self.dt) and 0 < self.dt <= DT_MAX):
            raise ValueError(f"dt must be in (0, {DT_MAX:g}] s, got {self.dt}")
        if self.dt > self.t_final:
            raise ValueError(f"dt ({self.dt}) must not exceed t_final ({self.t_final})")
        for name, allowed in (("integrator", ("implicit", "mjx_euler")), ("robust_reduce", ("max", "mean")),
                              ("robust_design", ("golden", "axes")), ("bookkeeping", ("substep", "body")),
                              ("solver", ("lu", "gauss", "arrow")), ("unroll", ("none", "ce", "all"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"sim.{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")
        if not 1 <= self.robust_samples <= 64:
            raise ValueError(f"sim.robust_samples must be in 1..64, got {self.robust_samples}")
        r = self.robust_replicas
        if isinstance(r, bool) or not isinstance(r, int) or not 1 <= r <= 64:
            raise ValueError(f"sim.robust_replicas must be an integer in 1..64, got {r!r}")
        if not (math.isfinite(self.robust_replica_jitter) and 0 <= self.robust_replica_jitter <= 0.1):
            raise ValueError(f"sim.robust_replica_jitter must be in [0, 0.1], got {self.robust_replica_jitter}")
        if self.robust_push and not (self.robust_push_t0 >= 0 and self.robust_push_duration > 0):
            raise ValueError("sim.robust_push_t0 must be >= 0 s and sim.robust_push_duration > 0 s")
        u = self.unroll_body
        if isinstance(u, bool) or not isinstance(u, int) or u < 1:
            raise ValueError(f"sim.unroll_body must be an integer >= 1, got {u!r}")
        n = self.substeps
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"sim.substeps must be an integer >= 1, got {n!r}")
        r = self.remat_chunk
        if isinstance(r, bool) or not isinstance(r, int) or r < 0:
            raise ValueError(f"sim.remat_chunk must be an integer >= 0, got {r!r}")
        for name, least in (("compact_tile", 0), ("compact_tiles", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < least:
                raise ValueError(f"sim.{name} must be an integer >= {least}, got {v!r}")
        if n == 1:
            return
        if self.integrator != "implicit":
            raise ValueError(f"sim.substeps = {n} needs the \"implicit\" integrator, got {self.integrator!r}")
        n_steps = int(round(self.t_final / self.dt))
        for name, v in (("t_final / dt", n_steps), ("decimation", self.decimation), ("chunk", self.chunk),
                        ("remat_chunk", self.remat_chunk)):
            if v % n:
                raise ValueError(f"sim.substeps = {n} must divide {name} = {v}")


#: The numerical choices of SimParams that every config records in its ``sim`` table
#: (config.build_config), so that a saved run keeps them whatever the defaults become, and the
#: values of the runs saved before they were recorded (the solver and loops since 2026-12-21,
#: the sub-steps and bookkeeping since 2026-12-22, the compaction since 2026-12-24; the defaults then, which are still
#: SimParams' own: the default run's ``[sim]`` table, config.DEFAULT_SIM, differs from them).
RECORDED_SIM = ("solver", "unroll", "unroll_body", "substeps", "bookkeeping", "compact_tile", "compact_tiles")
LEGACY_SIM = {"solver": "lu", "unroll": "none", "unroll_body": 1, "substeps": 1, "bookkeeping": "substep",
              "compact_tile": 0, "compact_tiles": 4}


@dataclass(frozen=True)
class EventParams:
    """Gait events and the fall rule of the rollout ([not in paper]; chosen for this model).

    The foot-contact flag has hysteresis: on when the foot's vertical load exceeds ``on_bw``
    body weights, off below ``off_bw``; a touchdown counts as a heel strike only after a swing
    of at least ``min_swing`` stride times (a bouncing foot is not a new step; a human swing is
    ~0.4 stride, [P92]). A trunk pitch beyond ``pitch_limit`` (rad, ~69°) is a fall.
    """

    on_bw: float = 0.05
    off_bw: float = 0.01
    min_swing: float = 0.2
    pitch_limit: float = 1.2


#: Scales of the stride state z (CostParams.lam_drift) [numerical choice of this project]: the
#: forward speed 0.1 m/s (the robustness test's ±10 % of ~1 m/s), the trunk pitch 0.05 rad (its
#: pitch perturbation), the pitch rate 0.5 rad/s, the six joint angles 0.1 rad (~6°, about the
#: RMS error of a good walker's joint angles against the data, docs/results.md §0). A change of
#: one scale in one stride adds 1 to the drift.
DRIFT_SCALES = (0.1, 0.05, 0.5) + (0.1,) * 6

#: The paper's optimised scale vector s ([KJ] §3).
PAPER_S: tuple[float, ...] = (4.0, 8.0, 2.57, 3.0, 0.69, 0.82, 6.71, 3.29, 4.67)


def replace(obj, **changes):
    """``dataclasses.replace`` re-exported, so users write ``params.replace(p, kp=2.0)``."""
    return dataclasses.replace(obj, **changes)


#: The feed-forward profile of the paper's controller (``Simulator(feedforward=...)``, config
#: ``feedforward``): "frame" = [KJ] §2.3-2.4, the frame estimate's a fed as the excitation;
#: "cycle" [not in paper] = the excitation u of the cycle estimate (:mod:`jaxgait.cycle_estimate`),
#: which the forward muscle model turns into the data's hip and knee torques (docs/results.md).
FEEDFORWARDS = ("frame", "cycle")


@dataclass(frozen=True)
class EstimationParams:
    """Activation estimation of [KJ] §2.3.

    γ, the weight of the regulariser γ‖x‖² of the QP. [not in paper] γ = 1 (N·m)²: with
    ‖A‖ ~ F_max r ~ 10² N·m the torque fit stays within ~1 N·m while x is kept small.
    ``active_fraction``: a muscle is "active" where a > this fraction of its peak over the cycle
    (the rule used for the EMG on/off agreement score; fixed before looking at the scores).

    ``tendon_velocity``: how l̇_CE is estimated. False: [KJ]'s l̇_SE ≈ 0, l̇_CE = l̇_MTC.
    True [not in paper]: l̇_CE = l̇_MTC - l̇_SE with l̇_SE the time derivative of the estimated
    l_SE(x*(θ(t), τ(t))) (one ``jax.jvp`` of the frame estimate in (θ̇, τ̇) through the QP's
    implicit derivative), the exact inverse of the Hill model of [KJ] §2.2 along the estimated
    force trajectory. None (default): True for the "gh10" muscle set, False for "kimjo" (the
    paper-faithful set keeps the paper's estimate bit for bit).
    ``tendon_rate_floor`` = x_min: l̇_SE = ε l_slack ẋ / (2 √max(x, x_min)). [not in paper] The
    quadratic SE has zero stiffness at slack, so its rate at a given ẋ is unbounded as x -> 0;
    below x_min = 1 % of F_max it is taken at the stiffness it has at x_min (docs/parameters.md).
    """

    gamma: float = 1.0
    active_fraction: float = 0.2
    tendon_velocity: bool | None = None
    tendon_rate_floor: float = 0.01

    def uses_tendon_velocity(self, mp: "MuscleParams") -> bool:
        """Whether the estimate for muscle set ``mp`` uses l̇_SE (see ``tendon_velocity``)."""
        if self.tendon_velocity is None:
            return mp.geometry == "gh10"
        return bool(self.tendon_velocity)


@dataclass(frozen=True)
class CycleEstimationParams:
    """The activation estimate over a whole cycle with activation dynamics
    (:mod:`jaxgait.cycle_estimate`). [not in paper] [KJ] §2.3 estimates each frame on its own.

    * ``iterations``, ``relaxation`` ω: the fixed point on the force gain g (g ← (1 - ω) g + ω ĝ,
      ĝ from the forward muscle model along the data). 8 and 0.5: the torque error of the forward
      model changes by < 0.5 point of the torque RMS after the 6th iteration on the embedded data
      (measured 2026-12-16, docs/results.md).
    * ``effort`` γ_a: the weight of ½ γ_a ‖a‖², (N·m)²; 0.01, negligible beside the torque term
      (the cost of a 0.1 N·m error) but it makes the activation of a muscle whose tendon is slack
      (g = 0) unique: the smallest the activation dynamics allow.
    * ADMM settings (:func:`jaxgait.admm.solve`, on the problem scaled to max diag P = 1): ρ = 0.1,
      ε_abs = ε_rel = 1e-6, at most 20000 steps per solve (float64); the objective then agrees with
      that at 1e-8 to 1e-7 of its value (measured on the embedded data).
    * ``warmup``: cycles of the forward model before the sampled one (as issue 9 §3's check).
    """

    iterations: int = 8
    relaxation: float = 0.5
    effort: float = 0.01
    rho: float = 0.1
    eps: float = 1e-6
    max_iter: int = 20000
    warmup: int = 1

    def check(self) -> "CycleEstimationParams":
        """Self, or a ValueError naming the first bad field."""
        for name, lo in (("iterations", 0), ("max_iter", 1), ("warmup", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"CycleEstimationParams.{name} must be an integer >= {lo}, got {v!r}")
        if not (0.0 < self.relaxation <= 1.0):
            raise ValueError(f"CycleEstimationParams.relaxation must be in (0, 1], got {self.relaxation}")
        for name in ("rho", "eps"):
            if not (getattr(self, name) > 0):
                raise ValueError(f"CycleEstimationParams.{name} must be > 0, got {getattr(self, name)}")
        if not (self.effort >= 0):
            raise ValueError(f"CycleEstimationParams.effort must be >= 0, got {self.effort}")
        return self
