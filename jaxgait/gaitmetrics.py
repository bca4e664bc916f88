"""Gait metrics of a recorded rollout against the gait data (issue 10 §4): pure numpy functions.

The inputs are the decimated frames of ``Simulator.evaluate(..., record=True).trajectory`` for
one individual: ``time`` (T,) s, ``qpos`` (T, 9), ``act`` (T, 2, 9), ``grf`` (T, 4, 2) N
(contact points heel_r, ball_r, heel_l, ball_l; columns (F_x, F_z)), ``alive`` (T,), and
optionally ``load_peak`` (T, 2) N, each foot's largest load over the steps of a frame (the GRF
peak is taken from it).

* **Heel strikes** (:func:`heel_strike_times`) follow the simulator's own rule: a foot is
  loaded when its vertical load F_z,heel + F_z,ball rises above ``on`` (N) and unloaded when it
  falls to ``off`` or below (hysteresis); a rising edge after at least ``min_swing`` s unloaded
  is a heel strike. Its time is the linear interpolation of the crossing of ``on`` between the
  two frames around it.
* **Strides** are the intervals between consecutive right heel strikes inside the alive part of
  the run; the metrics use the last :data:`N_STRIDES` of them (:func:`last_strides`), and are
  None when there are fewer than 2.
* **Cycle averages** (:func:`cycle_average`): each stride is time-normalised onto
  pct = 0, 1, ..., 100 (heel strike to heel strike, the data's convention) and the strides are
  averaged.
* **Joint angles against the data** (:func:`compare_cycles`): correlation and RMS difference per
  joint after ONE common circular phase shift of the simulated cycle, the one that maximises the
  summed correlation of the joints.
"""
from __future__ import annotations

import numpy as np

#: Strides averaged (the last ones of the run): enough to smooth stride-to-stride variation,
#: few enough to describe the gait the run ends with.
N_STRIDES = 5
#: Window of the GRF peak (s): the last 10 s of the run, as issue 10 §4 states the target.
GRF_WINDOW_S = 10.0
#: Points of a normalised cycle (pct = 0, 1, ..., 100), the grid of :mod:`jaxgait.gaitdata`.
CYCLE_POINTS = 101


def foot_loads(grf) -> np.ndarray:
    """(T, 4, 2) contact forces -> (T, 2) vertical load of the right and left foot (N)."""
    g = np.asarray(grf, dtype=np.float64)
    if g.ndim != 3 or g.shape[1:] != (4, 2):
        raise ValueError(f"grf must have shape (T, 4, 2), got {g.shape}")
    return np.stack([g[:, 0, 1] + g[:, 1, 1], g[:, 2, 1] + g[:, 3, 1]], axis=1)


def contact_flag(load, on: float, off: float, initially_on: bool = True) -> np.ndarray:
    """(T,) bool foot-contact flag with hysteresis: set where load > on, cleared where
    load <= off, unchanged in between (``initially_on`` before the first decision)."""
    f = np.asarray(load, dtype=np.float64)
    decided = np.where(f > on, 1, np.where(f <= off, 0, -1))
    idx = np.where(decided >= 0, np.arange(f.size), -1)
    last = np.maximum.accumulate(idx) if f.size else idx
    return np.where(last >= 0, decided[np.maximum(last, 0)] == 1, bool(initially_on))


def heel_strike_times(time, load, *, on: float, off: float, min_swing: float,
                      initially_on: bool = True, t_start: float | None = None) -> np.ndarray:
    """(K,) heel-strike times (s) of one foot from its vertical load (see the module docstring).

    Args:
      time: (T,) increasing frame times (s).
      load: (T,) vertical load of the foot (N).
      on, off: load thresholds (N), off < on.
      min_swing: minimum unloaded time before a touchdown counts (s).
      initially_on: contact state before the first frame (the simulator starts at heel strike
        with both feet loaded).
      t_start: time of the state before the first frame, where an initially unloaded foot was
        last loaded (default: time[0]).
    """
    t = np.asarray(time, dtype=np.float64)
    f = np.asarray(load, dtype=np.float64)
    if t.shape != f.shape or t.ndim != 1:
        raise ValueError(f"time and load must be (T,) arrays, got {t.shape}, {f.shape}")
    if not off < on:
        raise ValueError(f"off ({off}) must be below on ({on})")
    flag = contact_flag(f, on, off, initially_on)
    prev = np.concatenate([[bool(initially_on)], flag[:-1]])
    rise = np.flatnonzero(flag & ~prev)
    fall = np.flatnonzero(~flag & prev)
    t0 = t[0] if t_start is None else float(t_start)
    # time the foot was last unloaded before each rising edge (the simulator's t_off)
    k = np.searchsorted(fall, rise) - 1
    t_off = np.where(k >= 0, t[fall[np.maximum(k, 0)]], t0)
    ok = t[rise] - t_off > min_swing
    rise = rise[ok]
    # crossing of `on` between frames i-1 and i (linear interpolation)
    i0 = np.maximum(rise - 1, 0)
    f0, f1 = f[i0], f[rise]
    w = np.where((rise > 0) & (f1 > f0), (on - f0) / np.where(f1 > f0, f1 - f0, 1.0), 1.0)
    return t[i0] + np.clip(w, 0.0, 1.0) * (t[rise] - t[i0])


def last_strides(strikes, t_end: float, n: int = N_STRIDES) -> np.ndarray:
    """(S, 2) [start, end] times of the last ``n`` complete strides ending by ``t_end``."""
    s = np.asarray(strikes, dtype=np.float64)
    s = s[s <= t_end]
    pairs = np.stack([s[:-1], s[1:]], axis=1) if s.size >= 2 else np.zeros((0, 2))
    return pairs[-n:] if n > 0 else pairs[:0]


def cycle_average(time, x, strides, n_points: int = CYCLE_POINTS) -> np.ndarray:
    """Stride-averaged, time-normalised cycle of ``x``.

    Args:
      time: (T,) s.  x: (T, D) signals.  strides: (S, 2) [start, end] times, S >= 1.
    Returns:
      (n_points, D): x at pct = linspace(0, 100, n_points) of each stride (linear
      interpolation in time), averaged over the strides.
    """
    t = np.asarray(time, dtype=np.float64)
    v = np.asarray(x, dtype=np.float64)
    v = v[:, None] if v.ndim == 1 else v
    st = np.asarray(strides, dtype=np.float64).reshape(-1, 2)
    if st.shape[0] < 1:
        raise ValueError("need at least one stride")
    u = np.linspace(0.0, 1.0, n_points)
    tq = st[:, :1] + u[None, :] * (st[:, 1:] - st[:, :1])               # (S, n)
    cols = [np.interp(tq.ravel(), t, v[:, d]).reshape(tq.shape) for d in range(v.shape[1])]
    return np.stack(cols, axis=-1).mean(axis=0)


def _corr(a, b) -> np.ndarray:
    """Pearson correlation along axis -2 of (..., N, J) arrays -> (..., J) (nan if constant)."""
    a = a - a.mean(axis=-2, keepdims=True)
    b = b - b.mean(axis=-2, keepdims=True)
    den = np.sqrt((a ** 2).sum(axis=-2) * (b ** 2).sum(axis=-2))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, (a * b).sum(axis=-2) / np.where(den > 0, den, 1.0), np.nan)


def compare_cycles(sim_cycle, ref_cycle) -> dict:
    """Correlation and RMS of a simulated cycle against the data after one common phase shift.

    Args:
      sim_cycle, ref_cycle: (N, J) cycles on the same grid pct = linspace(0, 100, N) whose last
        row is the first one of the next cycle (periodic; the loaders' 101-point grid).
    Returns:
      dict with ``shift_pct`` (the simulated cycle is compared at pct + shift, shift in
      [0, 100)), ``corr`` (J,) and ``rms`` (J,) at that shift. The shift maximises the sum of
      the J correlations (joints whose simulated angle is constant count 0).
    """
    s = np.asarray(sim_cycle, dtype=np.float64)
    r = np.asarray(ref_cycle, dtype=np.float64)
    if s.shape != r.shape or s.ndim != 2 or s.shape[0] < 3:
        raise ValueError(f"cycles must be (N >= 3, J) of one shape, got {s.shape}, {r.shape}")
    m = s.shape[0] - 1                                 # one period without the duplicate row
    s, r = s[:m], r[:m]
    shifted = np.stack([np.roll(s, -k, axis=0) for k in range(m)])      # (m, m, J): s(p + k)
    c = _corr(shifted, r[None])                                         # (m, J)
    k = int(np.argmax(np.nan_to_num(c, nan=0.0).sum(axis=1)))
    rms = np.sqrt(np.mean((shifted[k] - r) ** 2, axis=0))
    return {"shift_pct": 100.0 * k / m, "corr": c[k], "rms": rms}


def grf_peak(time, load, t_end: float, window: float = GRF_WINDOW_S) -> float | None:
    """max over feet and over [t_end - window, t_end] of the (T, 2) vertical loads (N)."""
    t = np.asarray(time, dtype=np.float64)
    f = np.asarray(load, dtype=np.float64)
    sel = (t >= t_end - window) & (t <= t_end)
    if not sel.any():
        return None
    v = f[sel]
    return float(np.max(v)) if np.all(np.isfinite(v)) else None


def gait_metrics(time, qpos, act, grf, alive, *, body_weight: float, ref_angles, on: float,
                 off: float, min_swing: float, emg_timing, n_strides: int = N_STRIDES,
                 joint_names=("hip", "knee", "ankle"), load_peak=None) -> dict:
    """The gait metrics of one recorded rollout (JSON-able; None where undefined).

    Args:
      time (T,), qpos (T, 9), act (T, 2, 9), grf (T, 4, 2), alive (T,): one individual's frames.
      body_weight: N.  ref_angles: (101, 3) the data's right-leg hip/knee/ankle angles (rad)
        over pct 0..100.  on, off, min_swing: the heel-strike rule (:func:`heel_strike_times`).
      emg_timing: EMG on/off bursts (:func:`jaxgait.gaitdata.load_emg_timing`).
      load_peak: (T, 2) or None: each foot's largest vertical load (N) over the simulation steps
        that frame stands for (the trajectory's ``load_peak``). The GRF peak is taken from it:
        a touchdown spike lasts ~10 ms, and frames every 5 ms miss most of its top. None: from
        the frames' own loads (``grf``).
    Returns:
      ``stride_time_s``, ``strides_used``, ``grf_vertical_peak_bw``, ``joint_angle_corr`` and
      ``joint_angle_rms_deg`` ({joint: value}), ``joint_angle_phase_shift_pct``,
      ``emg_agreement`` (mean over the 9 muscles) and ``emg_agreement_per_muscle``.
    """
    from .activations import agreement_scores

    t = np.asarray(time, dtype=np.float64)
    q = np.asarray(qpos, dtype=np.float64)
    a = np.asarray(act, dtype=np.float64)
    ok = np.asarray(alive, dtype=bool) & np.all(np.isfinite(q), axis=1)
    t_end = float(t[ok].max()) if ok.any() else float(t[0])
    loads = foot_loads(grf)
    strikes = heel_strike_times(t, loads[:, 0], on=on, off=off, min_swing=min_swing,
                                t_start=0.0)
    strides = last_strides(strikes, t_end, n_strides)
    peaks = loads if load_peak is None else np.asarray(load_peak, dtype=np.float64)
    peak = grf_peak(t[ok], peaks[ok], t_end) if ok.any() else None
    out = {"stride_time_s": None, "strides_used": int(strides.shape[0]),
           "grf_vertical_peak_bw": None if peak is None else peak / float(body_weight),
           "joint_angle_corr": None, "joint_angle_rms_deg": None,
           "joint_angle_phase_shift_pct": None, "emg_agreement": None,
           "emg_agreement_per_muscle": None}
    if strides.shape[0] < 2:
        return out
    out["stride_time_s"] = float(np.mean(strides[:, 1] - strides[:, 0]))
    sim_deg = cycle_average(t, np.degrees(q[:, 3:6]), strides)
    cmp = compare_cycles(sim_deg, np.degrees(np.asarray(ref_angles, dtype=np.float64)))
    fin = lambda x: float(x) if np.isfinite(x) else None          # noqa: E731
    out["joint_angle_corr"] = {j: fin(c) for j, c in zip(joint_names, cmp["corr"])}
    out["joint_angle_rms_deg"] = {j: fin(r) for j, r in zip(joint_names, cmp["rms"])}
    out["joint_angle_phase_shift_pct"] = cmp["shift_pct"]
    a_cycle = cycle_average(t, a[:, 0, :], strides)
    emg = agreement_scores(a_cycle, np.linspace(0.0, 100.0, a_cycle.shape[0]), emg_timing)
    out["emg_agreement"] = emg["mean"]
    out["emg_agreement_per_muscle"] = emg["per_muscle"]
    return out
