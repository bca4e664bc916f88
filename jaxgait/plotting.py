"""Figures of jaxgait: the paper's Fig. 3 (GA cost), Fig. 4 (activations vs EMG), Fig. 5 (stick
figures) and a joint-angle comparison of a rollout with the gait data.

Every function draws on its own :class:`matplotlib.figure.Figure` with the Agg canvas (no pyplot
state, no display needed, the global backend is left alone) and writes a PNG atomically: the
figure is saved to a temporary file in the target's directory, then moved over the target with
``os.replace``, so an interrupted call leaves either the old file or the new one.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .params import GRAVITY, JOINT_NAMES, MUSCLE_NAMES, N_MUSCLES

RIGHT_COLOR = "tab:red"
LEFT_COLOR = "tab:blue"
EMG_COLOR = "0.35"


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------

def _new_figure(figsize, dpi=120) -> Figure:
    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path) -> Path:
    """Save ``fig`` as PNG to ``path`` atomically (:func:`jaxgait.io.atomic_write_bytes`)."""
    from .io import atomic_write_bytes

    path = Path(path)
    (path.parent if str(path.parent) else Path(".")).mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return atomic_write_bytes(path, buf.getvalue())


def _pct_axis(T: int, pct) -> np.ndarray:
    if pct is None:
        return np.linspace(0.0, 100.0, T)
    p = np.asarray(pct, dtype=np.float64)
    if p.shape != (T,):
        raise ValueError(f"pct must have shape ({T},), got {p.shape}")
    return p


def _bursts(emg, i: int, label: str):
    if emg is None:
        return None
    for key in (MUSCLE_NAMES[i] if i < len(MUSCLE_NAMES) else None, label):
        if key is not None and key in emg:
            return [(float(a), float(b)) for a, b in emg[key]]
    return []


# --------------------------------------------------------------------------------------------
# Fig. 4: activation profiles with EMG on/off bars
# --------------------------------------------------------------------------------------------

def plot_activations(profile, path, *, pct=None, emg=None, toe_off_pct=None, title=None,
                     labels=MUSCLE_NAMES) -> Path:
    """Fig. 4 of [KJ]: the nine activation profiles over the gait cycle.

    Args:
      profile: (T, 9) activations (one leg), muscles in :data:`MUSCLE_NAMES` order.
      path: the PNG to write.
      pct: (T,) % of the cycle; default ``linspace(0, 100, T)``.
      emg: optional dict muscle name -> list of (on, off) bursts in % (e.g.
        :func:`jaxgait.gaitdata.load_emg_timing`); drawn as a bar above each trace.
      toe_off_pct: draws the stance (black) / swing (white) bar on top and a dotted toe-off line.
      title: figure title.
      labels: names printed beside the traces (the numbers 1-9 on the left follow the paper).
    """
    a = np.asarray(profile, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != N_MUSCLES or a.shape[0] < 2:
        raise ValueError(f"profile must have shape (T >= 2, {N_MUSCLES}), got {a.shape}")
    labels = tuple(labels)
    if len(labels) != N_MUSCLES:
        raise ValueError(f"labels must have {N_MUSCLES} names, got {len(labels)}")
    p = _pct_axis(a.shape[0], pct)

    # rows: [phase bar], then per muscle [emg bar], trace
    rows, ratios = [], []
    if toe_off_pct is not None:
        rows.append(("phase", None))
        ratios.append(0.35)
    for i in range(N_MUSCLES):
        if emg is not None:
            rows.append(("emg", i))
            ratios.append(0.22)
        rows.append(("trace", i))
        ratios.append(1.0)
    fig = _new_figure((6.4, 1.0 + 0.95 * N_MUSCLES))
    gs = fig.add_gridspec(len(rows), 1, height_ratios=ratios, hspace=0.12,
                          left=0.12, right=0.80, top=0.94 if title else 0.97, bottom=0.06)
    axes = {}
    share = None
    for r, (kind, i) in enumerate(rows):
        ax = fig.add_subplot(gs[r, 0], sharex=share)
        share = share or ax
        axes[(kind, i)] = ax
        ax.set_xlim(0.0, 100.0)
        ax.tick_params(labelbottom=False, labelsize=7)
        if kind != "trace":
            ax.set_ylim(0.0, 1.0)
            ax.set_yticks([])
            for s in ("top", "right", "left", "bottom"):
                ax.spines[s].set_visible(False)
            ax.tick_params(bottom=False)

    if toe_off_pct is not None:
        to = float(np.clip(toe_off_pct, 0.0, 100.0))
        ax = axes[("phase", None)]
        ax.broken_barh([(0.0, to)], (0.1, 0.8), facecolor="black", edgecolor="black")
        ax.broken_barh([(to, 100.0 - to)], (0.1, 0.8), facecolor="white", edgecolor="black")
        ax.text(100.5, 0.5, "stance / swing", fontsize=7, va="center", ha="left")

    for i in range(N_MUSCLES):
        ax = axes[("trace", i)]
        y = a[:, i]
        finite = np.isfinite(y)
        peak = float(np.max(y[finite])) if finite.any() else 0.0
        top = max(peak, 1e-3) * 1.12
        ax.fill_between(p, 0.0, np.where(finite, y, np.nan), color="0.80", lw=0)
        ax.plot(p, y, color="black", lw=1.1)
        ax.set_ylim(0.0, top)
        ax.set_yticks([0.0, peak] if peak > 0 else [0.0])
        ax.set_yticklabels(["0", f"{peak:.2g}"] if peak > 0 else ["0"], fontsize=6)
        ax.spines["top"].set_visible(False)
        ax.spines["right"].set_visible(False)
        ax.text(-0.10, 0.5, str(i + 1), transform=ax.transAxes, fontsize=11, fontweight="bold",
                ha="center", va="center")
        ax.text(1.02, 0.5, labels[i].replace("_", " "), transform=ax.transAxes, fontsize=7.5,
                ha="left", va="center")
        if toe_off_pct is not None:
            ax.axvline(float(toe_off_pct), color="0.4", lw=0.7, ls=":")
        bursts = _bursts(emg, i, labels[i])
        if bursts is not None:
            eax = axes[("emg", i)]
            spans = [(on, off - on) for on, off in bursts if off > on]
            eax.broken_barh([(0.0, 100.0)], (0.15, 0.7), facecolor="white", edgecolor="0.75", lw=0.5)
            if spans:
                eax.broken_barh(spans, (0.15, 0.7), facecolor=EMG_COLOR, edgecolor=EMG_COLOR)
    last = axes[("trace", N_MUSCLES - 1)]
    last.tick_params(labelbottom=True)
    last.set_xlabel("% of gait cycle (0 = heel strike)", fontsize=8)
    fig.text(0.02, 0.5, "activation a", rotation=90, va="center", fontsize=8)
    if emg is not None:
        fig.text(0.80, 0.015, "grey bars: EMG on (Perry 1992)", fontsize=6.5, ha="right")
    if title:
        fig.suptitle(title, fontsize=9)
    return save_figure(fig, path)


# --------------------------------------------------------------------------------------------
# Fig. 3: GA cost history
# --------------------------------------------------------------------------------------------

def plot_cost_history(best, mean, path, *, reference=None, reference_label="paper's s",
                      title="GA: best and mean cost per generation (cf. Kim & Jo Fig. 3)") -> Path:
    """Fig. 3 of [KJ]: best and mean cost per generation (log y if the range is wide).

    ``reference``: an optional cost drawn as a dashed line (e.g. the paper's s under the same
    cost), labelled ``reference_label``; ignored when None or not finite.
    """
    from matplotlib.ticker import MaxNLocator

    b = np.asarray(best, dtype=np.float64).ravel()
    m = np.asarray(mean, dtype=np.float64).ravel()
    if b.size == 0 or b.shape != m.shape:
        raise ValueError(f"best and mean must be non-empty and of one length, got {b.shape}, {m.shape}")
    g = np.arange(1, b.size + 1)
    fig = _new_figure((5.0, 3.5))
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(g, m, "o-", ms=3, color="tab:blue", label="mean cost")
    ax.plot(g, b, "s-", ms=3, color="tab:red", label="best cost")
    vals = np.concatenate([b, m])
    if reference is not None and np.isfinite(reference):
        ax.axhline(float(reference), color="gray", ls="--", lw=1, label=reference_label)
        vals = np.append(vals, float(reference))
    vals = vals[np.isfinite(vals)]
    if vals.size and vals.min() > 0 and vals.max() / vals.min() > 10.0:
        ax.set_yscale("log")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("generation")
    ax.set_ylabel("cost C")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


# --------------------------------------------------------------------------------------------
# Fig. 5: stick figures
# --------------------------------------------------------------------------------------------

def plot_stick_figure(trajectory, path, *, index=0, geometry=None, hip_height=None, t_window=None,
                      n_frames=12, offset=None, min_spacing=0.35, show_grf=True, title=None) -> Path:
    """Fig. 5 of [KJ]: sequential stick-figure clips of one recorded rollout.

    Args:
      trajectory: dict of ``Simulator.evaluate(s, record=True).trajectory``: ``time`` (P, T),
        ``qpos`` (P, T, 9), optionally ``grf`` (P, T, 4, 2), ``trunk_com`` (P, T, 2),
        ``alive`` (P, T). Arrays without the leading P axis are accepted too.
      index: which individual (row of P).
      geometry: :class:`jaxgait.body.Geometry` (default: the default body).
      hip_height: hip height of qpos root_z = 0 (default: l_thigh + l_shank + ankle_height).
      t_window: (t0, t1) in s (default: the time the individual was alive).
      n_frames: number of clips, spread evenly over the window.
      offset: extra x shift (m) per clip; default: just enough that clips are ``min_spacing`` m
        apart on average (0 when the body walks forward that much by itself).
      show_grf: draw the contact forces (green arrows) if ``grf`` is present.
    """
    import jax

    from . import body

    if geometry is None:
        geometry = body.geometry()
    if hip_height is None:
        hip_height = geometry.l_thigh + geometry.l_shank + geometry.ankle_height
    qpos_all = np.asarray(trajectory["qpos"], dtype=np.float64)
    batched = qpos_all.ndim == 3
    sel = (lambda v: v[index]) if batched else (lambda v: v)
    qpos = sel(qpos_all)
    if qpos.ndim != 2 or qpos.shape[1] != body.NQ or qpos.shape[0] < 1:
        raise ValueError(f"trajectory['qpos'] must have shape (P, T, {body.NQ}), got {qpos_all.shape}")
    T = qpos.shape[0]
    time = np.asarray(sel(np.asarray(trajectory["time"], dtype=np.float64))) if "time" in trajectory \
        else np.arange(T, dtype=np.float64)
    alive = np.ones(T, bool)
    if trajectory.get("alive") is not None:
        alive = np.asarray(sel(np.asarray(trajectory["alive"]))).astype(bool)
    grf = None
    if show_grf and trajectory.get("grf") is not None:
        grf = np.asarray(sel(np.asarray(trajectory["grf"], dtype=np.float64)))
    finite = np.all(np.isfinite(qpos), axis=1)

    if t_window is None:
        ok = alive & finite
        idx_ok = np.flatnonzero(ok)
        t0, t1 = (time[idx_ok[0]], time[idx_ok[-1]]) if idx_ok.size else (time[0], time[-1])
    else:
        t0, t1 = float(t_window[0]), float(t_window[1])
    n = max(1, int(n_frames))
    targets = np.linspace(t0, t1, n) if n > 1 else np.array([t0])
    frames = np.unique([int(np.argmin(np.abs(time - t))) for t in targets])
    frames = frames[finite[frames]]
    if frames.size == 0:
        raise ValueError("no finite frame of the trajectory in the window")

    pts = jax.vmap(lambda q: body.leg_points(geometry, q, hip_height))(qpos[frames])
    pts = {k: np.asarray(v, dtype=np.float64) for k, v in pts.items()}          # (F, 2, 2)
    com = np.asarray(jax.vmap(lambda q: body.trunk_com(geometry, q, hip_height))(qpos[frames]))
    pitch = qpos[frames, 2]
    hip = pts["hip"][:, 0, :]
    head = hip + geometry.l_hat * np.stack([np.sin(pitch), np.cos(pitch)], axis=1)

    if offset is None:
        travel = (hip[-1, 0] - hip[0, 0]) / max(frames.size - 1, 1)
        offset = max(0.0, min_spacing - travel) if frames.size > 1 else 0.0
    shift = offset * np.arange(frames.size)

    fig = _new_figure((max(6.0, 0.75 * frames.size + 1.5), 3.4))
    ax = fig.add_subplot(1, 1, 1)
    fz_max = None
    if grf is not None:
        g = grf[frames]
        fz_max = float(np.nanmax(np.abs(g[..., 1]))) if np.isfinite(g).any() else None
    for k, f in enumerate(frames):
        dx = np.array([shift[k], 0.0])
        ax.plot(*np.stack([hip[k], head[k]]).T + dx[:, None], color="black", lw=2.2,
                solid_capstyle="round")
        ax.plot(*(com[k] + dx), "o", color="black", ms=3)
        for leg, color in ((1, LEFT_COLOR), (0, RIGHT_COLOR)):      # right leg drawn on top
            chain = np.stack([pts["hip"][k, leg], pts["knee"][k, leg], pts["ankle"][k, leg],
                              pts["heel"][k, leg], pts["ball"][k, leg], pts["ankle"][k, leg]])
            ax.plot(chain[:, 0] + dx[0], chain[:, 1], color=color, lw=1.5, solid_joinstyle="round")
        if grf is not None and fz_max and fz_max > 0:
            contacts = np.stack([pts["heel"][k, 0], pts["ball"][k, 0], pts["heel"][k, 1], pts["ball"][k, 1]])
            scale = 0.35 / fz_max
            for c, F in zip(contacts, grf[f]):
                if np.all(np.isfinite(F)) and np.hypot(*F) > 1e-3 * fz_max:
                    ax.annotate("", xy=(c[0] + dx[0] + scale * F[0], c[1] + scale * F[1]),
                                xytext=(c[0] + dx[0], c[1]),
                                arrowprops=dict(arrowstyle="->", color="tab:green", lw=0.8))
        ax.text(hip[k, 0] + dx[0], -0.08, f"{time[f]:.2f}", fontsize=6, ha="center", va="top")
    xs = np.concatenate([pts[k][:, :, 0].ravel() + np.repeat(shift, 2) for k in ("heel", "ball", "knee")]
                        + [head[:, 0] + shift])
    lo, hi = float(np.nanmin(xs)) - 0.2, float(np.nanmax(xs)) + 0.2
    ax.axhline(0.0, color="0.3", lw=1.0)
    ax.fill_between([lo, hi], -0.05, 0.0, color="0.85", lw=0)
    ax.set_xlim(lo, hi)
    ax.set_ylim(-0.14, max(float(np.nanmax(head[:, 1])), 1.0) + 0.1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)" + (f"; clips shifted by {offset:.2f} m each" if offset > 0 else ""), fontsize=8)
    ax.set_ylabel("z (m)", fontsize=8)
    ax.tick_params(labelsize=7)
    died = np.flatnonzero(~alive)
    note = f"; fell at t = {time[died[0]]:.2f} s" if died.size else ""
    ax.set_title(title or f"sequential clips, t = {time[frames[0]]:.2f}-{time[frames[-1]]:.2f} s "
                          f"(right leg red, left blue){note}", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


# --------------------------------------------------------------------------------------------
# Joint angles of a rollout vs the gait data
# --------------------------------------------------------------------------------------------

def plot_joint_angles(time, qpos, gait, path, *, grf=None, index=0, phase0=0.0, title=None) -> Path:
    """Simulated hip/knee/ankle angles of both legs vs the gait data (deg), and vertical GRF.

    Args:
      time: (T,) s (or (P, T): row ``index`` is used).
      qpos: (T, 9) (or (P, T, 9)) in the :mod:`jaxgait.body` layout.
      gait: :class:`jaxgait.gaitdata.GaitData`; its cycle is repeated every ``gait.stride_time``
        s, the right leg at phase ``phase0 + t / stride_time`` and the left half a cycle later
        (the simulator starts the right leg at heel strike).
      grf: optional (T, 4, 2) (or (P, T, 4, 2)) contact forces (heel_r, ball_r, heel_l, ball_l;
        x, z) in N: a fourth panel with each leg's vertical force in body weights, beside the
        data's (stance only) if it has GRF.
    """
    from .body import LEG_DOFS

    t = np.asarray(time, dtype=np.float64)
    q = np.asarray(qpos, dtype=np.float64)
    if q.ndim == 3:
        q = q[index]
    if t.ndim == 2:
        t = t[index]
    if q.ndim != 2 or q.shape[1] != 9 or t.shape != (q.shape[0],):
        raise ValueError(f"time (T,) and qpos (T, 9) expected, got {np.shape(time)}, {np.shape(qpos)}")
    g = None
    if grf is not None:
        g = np.asarray(grf, dtype=np.float64)
        if g.ndim == 4:
            g = g[index]
        if g.shape != (q.shape[0], 4, 2):
            raise ValueError(f"grf must have shape (T, 4, 2), got {g.shape}")
    n_rows = 3 + (g is not None)
    fig = _new_figure((6.4, 1.9 * n_rows + 0.4))
    axes = [fig.add_subplot(n_rows, 1, r + 1) for r in range(n_rows)]
    for ax in axes[1:]:
        ax.sharex(axes[0])
    phase = phase0 + t / float(gait.stride_time)
    data_r = np.degrees(gait.sample(phase).angles)
    data_l = np.degrees(gait.sample(phase - 0.5).angles)
    for j, name in enumerate(JOINT_NAMES):
        ax = axes[j]
        ax.plot(t, np.degrees(q[:, LEG_DOFS[0][j]]), color=RIGHT_COLOR, lw=1.2, label="sim right")
        ax.plot(t, np.degrees(q[:, LEG_DOFS[1][j]]), color=LEFT_COLOR, lw=1.2, label="sim left")
        ax.plot(t, data_r[:, j], color=RIGHT_COLOR, lw=0.9, ls="--", alpha=0.7, label="data right")
        ax.plot(t, data_l[:, j], color=LEFT_COLOR, lw=0.9, ls="--", alpha=0.7, label="data left")
        unit = {"hip": "flexion +", "knee": "flexion +", "ankle": "dorsiflexion +"}.get(name, "")
        ax.set_ylabel(f"{name} (deg)\n{unit}", fontsize=8)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    axes[0].legend(fontsize=6.5, ncol=4, loc="upper right")
    if g is not None:
        ax = axes[3]
        bw = float(gait.body_mass) * GRAVITY
        ax.plot(t, (g[:, 0, 1] + g[:, 1, 1]) / bw, color=RIGHT_COLOR, lw=1.2, label="sim right")
        ax.plot(t, (g[:, 2, 1] + g[:, 3, 1]) / bw, color=LEFT_COLOR, lw=1.2, label="sim left")
        if gait.grf is not None:
            from .gaitdata import fourier_eval
            if "grf_vert_BW" in gait.coeffs:
                for shift, color, side in ((0.0, RIGHT_COLOR, "right"), (-0.5, LEFT_COLOR, "left")):
                    pct = 100.0 * np.mod(phase + shift, 1.0)
                    stance = pct <= float(gait.toe_off_pct)
                    vert = np.where(stance, fourier_eval(gait.coeffs["grf_vert_BW"], pct), np.nan)
                    ax.plot(t, vert, color=color, lw=0.9, ls="--", alpha=0.7, label=f"data {side}")
        ax.set_ylabel("vertical GRF (BW)", fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, ncol=4, loc="upper right")
        ax.tick_params(labelsize=7)
    axes[-1].set_xlabel("time (s)", fontsize=8)
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


# --------------------------------------------------------------------------------------------
# Animation: side view of the stick figure at real time (gait.gif), and one frame of it (PNG)
# --------------------------------------------------------------------------------------------

#: Frames per second of gait.gif; 100 / GIF_FPS is a whole number of centiseconds (the GIF
#: delay unit), so the animation runs at exactly real time.
GIF_FPS = 25
#: GRF arrow length per body weight (m / BW).
GRF_ARROW_M_PER_BW = 0.5


def animation_frames(time, fps: float = GIF_FPS, t_window=None) -> tuple[np.ndarray, np.ndarray]:
    """(indices, target times) of the recorded frames nearest to t0, t0 + 1/fps, ... <= t1.

    time: (T,) increasing frame times (s); t_window: (t0, t1), default the whole recording.
    """
    t = np.asarray(time, dtype=np.float64)
    t0, t1 = (t[0], t[-1]) if t_window is None else (float(t_window[0]), float(t_window[1]))
    n = int(np.floor((t1 - t0) * fps + 1e-9)) + 1
    targets = t0 + np.arange(max(n, 1)) / fps
    idx = np.clip(np.searchsorted(t, targets), 0, t.size - 1)
    prev = np.maximum(idx - 1, 0)
    idx = np.where(np.abs(t[prev] - targets) <= np.abs(t[idx] - targets), prev, idx)
    return idx, targets


def _skeleton(qpos, geometry, hip_height) -> dict:
    """(F, ...) world points of the stick figure for (F, 9) qpos: leg_points, head, trunk COM."""
    import jax

    from . import body

    q = np.asarray(qpos, dtype=np.float64)
    pts = jax.vmap(lambda x: body.leg_points(geometry, x, hip_height))(q)
    pts = {k: np.asarray(v, dtype=np.float64) for k, v in pts.items()}          # (F, 2, 2)
    hip = pts["hip"][:, 0, :]
    pts["head"] = hip + geometry.l_hat * np.stack([np.sin(q[:, 2]), np.cos(q[:, 2])], axis=1)
    pts["com"] = np.asarray(jax.vmap(lambda x: body.trunk_com(geometry, x, hip_height))(q))
    return pts


class _GaitScene:
    """One matplotlib figure of the side view whose artists are updated frame by frame."""

    def __init__(self, pts, grf, body_weight, *, figsize=(6.4, 3.0), dpi=80):
        self.pts, self.grf, self.bw = pts, grf, float(body_weight)
        self.fig = _new_figure(figsize, dpi=dpi)
        ax = self.ax = self.fig.add_axes([0.0, 0.0, 1.0, 1.0])
        top = max(float(np.nanmax(pts["head"][:, 1])) + 0.15, 1.0)
        x_all = pts["hip"][:, 0, 0]
        lo, hi = float(np.nanmin(x_all)) - 3.0, float(np.nanmax(x_all)) + 3.0
        ax.fill_between([lo, hi], -0.3, 0.0, color="0.88", lw=0)
        ax.axhline(0.0, color="0.3", lw=1.0)
        ticks = np.arange(np.floor(lo * 2) / 2, hi, 0.5)
        ax.vlines(ticks, -0.06, 0.0, color="0.45", lw=0.8)
        for x in ticks[np.isclose(np.mod(ticks, 1.0), 0.0)]:
            ax.text(x, -0.09, f"{x:.0f} m", fontsize=6, ha="center", va="top", color="0.4")
        ax.set_ylim(-0.22, top)
        # equal scales on x and y: the x window's half width follows from the figure's shape
        self.half = 0.5 * (top + 0.22) * figsize[0] / figsize[1]
        ax.set_axis_off()
        self.trunk, = ax.plot([], [], color="black", lw=3.0, solid_capstyle="round")
        self.head, = ax.plot([], [], "o", color="black", ms=9)
        self.com, = ax.plot([], [], "o", color="white", mec="black", ms=3.5)
        self.legs = [ax.plot([], [], color=c, lw=2.0, solid_joinstyle="round")[0]
                     for c in (LEFT_COLOR, RIGHT_COLOR)]          # right leg drawn on top
        self.arrows = ax.quiver(np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4), color="tab:green",
                                angles="xy", scale_units="xy", scale=1.0, width=0.006, zorder=5)
        self.label = ax.text(0.02, 0.96, "", transform=ax.transAxes, fontsize=8, va="top")

    def draw(self, k: int, t: float):
        p = self.pts
        hip, head = p["hip"][k, 0], p["head"][k]
        self.trunk.set_data([hip[0], head[0]], [hip[1], head[1]])
        self.head.set_data([head[0]], [head[1]])
        self.com.set_data([p["com"][k, 0]], [p["com"][k, 1]])
        for artist, leg in zip(self.legs, (1, 0)):
            chain = np.stack([p[n][k, leg] for n in ("hip", "knee", "ankle", "heel", "ball", "ankle")])
            artist.set_data(chain[:, 0], chain[:, 1])
        contacts = np.stack([p["heel"][k, 0], p["ball"][k, 0], p["heel"][k, 1], p["ball"][k, 1]])
        text = f"t = {t:5.2f} s"
        if self.grf is not None:
            g = np.nan_to_num(self.grf[k]) * (GRF_ARROW_M_PER_BW / self.bw)
            self.arrows.set_offsets(contacts)
            self.arrows.set_UVC(g[:, 0], g[:, 1])
            loads = (self.grf[k, 0, 1] + self.grf[k, 1, 1], self.grf[k, 2, 1] + self.grf[k, 3, 1])
            text += f"   vertical GRF: right {loads[0] / self.bw:4.2f}, left {loads[1] / self.bw:4.2f} BW"
        self.label.set_text(text)
        self.ax.set_xlim(hip[0] - self.half, hip[0] + self.half)
        self.fig.canvas.draw()


def _individual(trajectory, index: int) -> dict:
    """time (T,), qpos (T, 9) and grf (T, 4, 2) (None if absent) of one individual."""
    from . import body

    qpos = np.asarray(trajectory["qpos"], dtype=np.float64)
    batched = qpos.ndim == 3
    pick = lambda v: None if v is None else np.asarray(v, dtype=np.float64)[index] if batched \
        else np.asarray(v, dtype=np.float64)                           # noqa: E731
    out = {"time": pick(trajectory["time"]), "qpos": pick(qpos), "grf": pick(trajectory.get("grf"))}
    if out["qpos"].ndim != 2 or out["qpos"].shape[1] != body.NQ:
        raise ValueError(f"trajectory['qpos'] must have shape (P, T, {body.NQ}), got {qpos.shape}")
    return out


def _scene(one: dict, idx, geometry, hip_height, body_weight, **kw) -> _GaitScene:
    """The scene of the frames ``idx`` of one individual's trajectory (:func:`_individual`)."""
    from . import body

    geometry = body.geometry() if geometry is None else geometry
    if hip_height is None:
        hip_height = geometry.l_thigh + geometry.l_shank + geometry.ankle_height
    q = one["qpos"][idx]
    q = np.where(np.isfinite(q), q, 0.0)
    grf = None if one["grf"] is None else one["grf"][idx]
    return _GaitScene(_skeleton(q, geometry, hip_height), grf, body_weight, **kw)


def gait_animation(trajectory, *, body_weight: float, index=0, geometry=None, hip_height=None,
                   fps: float = GIF_FPS, t_window=None, dpi=80) -> list:
    """Frames (PIL images, palette mode) of the side-view animation of one recorded rollout.

    Frame k shows the recorded frame nearest to t0 + k / fps (:func:`animation_frames`), so
    played at ``fps`` frames per second it runs at real time. The camera follows the hip; the
    ground has a tick every 0.5 m; green arrows are the contact forces on the heel and ball
    points (:data:`GRF_ARROW_M_PER_BW` m per body weight ``body_weight``, N). Other arguments
    as :func:`plot_stick_figure`.
    """
    from PIL import Image

    one = _individual(trajectory, index)
    idx, targets = animation_frames(one["time"], fps, t_window)
    scene = _scene(one, idx, geometry, hip_height, body_weight, dpi=dpi)
    frames = []
    for k, t in enumerate(targets):
        scene.draw(k, float(t))
        rgb = np.asarray(scene.fig.canvas.buffer_rgba())[..., :3]
        frames.append(Image.fromarray(rgb).convert("P", palette=Image.Palette.ADAPTIVE, colors=64))
    return frames


def write_gait_gif(trajectory, path, *, body_weight: float, fps: float = GIF_FPS, **kw) -> Path:
    """Write the side-view animation (:func:`gait_animation`) as a looping GIF, atomically."""
    from .io import atomic_write_bytes

    if not (100.0 / fps).is_integer():
        raise ValueError(f"fps must divide 100 (GIF delays are in 1/100 s), got {fps}")
    frames = gait_animation(trajectory, body_weight=body_weight, fps=fps, **kw)
    buf = io.BytesIO()
    frames[0].save(buf, format="GIF", save_all=True, append_images=frames[1:],
                   duration=int(round(1000.0 / fps)), loop=0, disposal=1)
    return atomic_write_bytes(path, buf.getvalue())


def plot_gait_frame(trajectory, path, t: float, *, body_weight: float, index=0, geometry=None,
                    hip_height=None, dpi=150) -> Path:
    """One frame of :func:`gait_animation` (the recorded frame nearest to ``t`` s) as a PNG."""
    one = _individual(trajectory, index)
    k = int(np.argmin(np.abs(one["time"] - t)))
    scene = _scene(one, np.array([k]), geometry, hip_height, body_weight, dpi=dpi)
    scene.draw(0, float(one["time"][k]))
    return save_figure(scene.fig, path)


__all__ = ["plot_activations", "plot_cost_history", "plot_stick_figure", "plot_joint_angles",
           "gait_animation", "write_gait_gif", "plot_gait_frame", "animation_frames", "save_figure"]
