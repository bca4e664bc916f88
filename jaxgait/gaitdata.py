"""Reference gait data: one gait cycle of joint angles, joint moments and ground reaction forces.

This module is plain numpy (file I/O, no jax). It loads the embedded default, a Fourier fit of
the Winter (2009) appendix trial (``data/winter2009_gait_fourier.csv``, made by
``experiments/fit_gait_data.py``), or the user's own data, and it reads the EMG on/off table of
Perry (1992) (``data/emg_perry1992.csv``). ``docs/data.md`` describes the data and the formats.

Conventions (the project's, see :mod:`jaxgait.muscles`)
-------------------------------------------------------
* Right leg. ``pct`` is % of the gait cycle, 0 = right heel strike, 100 = the next right heel
  strike.
* Angles (rad): hip flexion +, knee flexion +, ankle dorsiflexion +; the hip angle is the thigh
  relative to the trunk.
* Moments: internal (muscle) joint moments in N·m/kg, *angle-aligned*: positive = hip flexor,
  knee flexor, ankle dorsiflexor moment (joint power = moment × angular velocity).
* GRF (optional): ground on the right foot, in body weights, columns (vertical +up,
  anterior-posterior +anterior).

Every loaded cycle is represented by a Fourier series per quantity (period = 100 %)::

    value(p) = Σ_k cos_k cos(2π k p / 100) + sin_k sin(2π k p / 100),   k = 0..K.

The Fourier file stores the coefficients; any other data (CSV, OpenSim) are fitted by weighted
least squares (:func:`fourier_fit`). All arrays of :class:`GaitData` are the series evaluated on
the grid ``pct = 0, 1, ..., 100`` (101 points; row 100 equals row 0, the cycle is periodic), and
``velocities`` are its analytic derivative. ``sample`` evaluates the same series at any phase.
"""
from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, NamedTuple

import numpy as np

from .params import MUSCLE_NAMES

__all__ = [
    "GaitDataError", "GaitData", "BothLegs", "GaitSample",
    "load_gait", "write_gait_csv", "load_emg_timing", "emg_on_mask",
    "fourier_fit", "fourier_eval", "read_csv_columns",
    "ANGLE_COLUMNS", "MOMENT_COLUMNS", "GRF_COLUMNS", "QUANTITIES", "DEFAULT_HARMONICS",
    "PCT_GRID", "DATA_DIR", "DEFAULT_GAIT_PATH", "DEFAULT_EMG_PATH",
]

DATA_DIR = Path(__file__).resolve().parent.parent / "data"
DEFAULT_GAIT_PATH = DATA_DIR / "winter2009_gait_fourier.csv"
DEFAULT_EMG_PATH = DATA_DIR / "emg_perry1992.csv"

ANGLE_COLUMNS = ("hip_angle_deg", "knee_angle_deg", "ankle_angle_deg")
MOMENT_COLUMNS = ("hip_moment_Nm_per_kg", "knee_moment_Nm_per_kg", "ankle_moment_Nm_per_kg")
GRF_COLUMNS = ("grf_vert_BW", "grf_ap_BW")
VELOCITY_COLUMNS = ("hip_velocity_rad_per_s", "knee_velocity_rad_per_s", "ankle_velocity_rad_per_s")
QUANTITIES = ANGLE_COLUMNS + MOMENT_COLUMNS + GRF_COLUMNS

#: Harmonics used when a sampled cycle (CSV, OpenSim) is fitted, unless the file's
#: ``# harmonics: K`` line or the ``harmonics=`` argument says otherwise.
DEFAULT_HARMONICS = {"angle": 8, "moment": 12, "grf": 12}

#: The standard grid: 0, 1, ..., 100 % (101 points, the last equal to the first).
PCT_GRID = np.arange(101, dtype=np.float64)

MIN_ROWS = 10
#: Largest gap (in % of the cycle, the wrap-around included) allowed between samples of a
#: cycle given in ``pct``.
MAX_PCT_GAP = 10.0

# Metadata: attribute name -> header keys accepted (the first is the one written).
_META_KEYS = {
    "body_mass": ("body_mass_kg", "body_mass"),
    "speed": ("speed_mps", "speed"),
    "stride_time": ("stride_time_s", "stride_time"),
    "toe_off_pct": ("toe_off_pct",),
}

_OPENSIM_ANGLES = ("hip_flexion_r", "knee_angle_r", "ankle_angle_r")
_OPENSIM_MOMENTS = ("hip_flexion_r_moment", "knee_angle_r_moment", "ankle_angle_r_moment")
#: OpenSim signs -> project signs (knee angle negative in flexion, knee moment + = extensor).
_OPENSIM_SIGN = np.array([1.0, -1.0, 1.0])

_CONVENTIONS = (
    "right leg; pct 0 = right heel strike, 100 = next right heel strike; angles deg, hip flexion +, "
    "knee flexion +, ankle dorsiflexion +, hip = thigh relative to trunk; moments internal, N*m/kg, "
    "angle-aligned (+ = hip flexor, knee flexor, ankle dorsiflexor); GRF ground on right foot, BW, "
    "vertical +up, AP +anterior; velocities rad/s"
)


class GaitDataError(ValueError):
    """A gait or EMG data file is missing, unreadable or malformed. The message is one line that
    names the file and the problem."""


def _err(path, msg: str) -> GaitDataError:
    return GaitDataError(f"{path}: {msg}")


# --------------------------------------------------------------------------------------------
# Fourier series
# --------------------------------------------------------------------------------------------

def _design(pct: np.ndarray, K: int) -> np.ndarray:
    w = 2.0 * np.pi * np.asarray(pct, dtype=np.float64)[:, None] / 100.0 * np.arange(K + 1)[None, :]
    return np.concatenate([np.cos(w), np.sin(w[:, 1:])], axis=1)


def fourier_fit(pct, values, harmonics: int, weights=None) -> np.ndarray:
    """Least-squares Fourier series of period 100 through ``values`` sampled at ``pct``.

    Args:
      pct: (N,) % of the cycle.
      values: (N,) samples.
      harmonics: K; lowered to (N_eff - 1) // 2 if there are too few independent samples
        (N_eff = N, less one when both 0 and 100 are present).
      weights: (N,) least-squares weights. Default: 1, except that when the samples include
        both 0 % and 100 % (the same instant of a periodic cycle) each of the two gets 1/2, so
        the series at 0 % targets their mean.
    Returns:
      (K + 1, 2) array of (cos_k, sin_k), sin_0 = 0.
    """
    p = np.asarray(pct, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    both_ends = len(p) > 1 and abs(p[0]) < 1e-9 and abs(p[-1] - 100.0) < 1e-9
    if weights is None:
        weights = np.ones_like(p)
        if both_ends:
            weights[0] = weights[-1] = 0.5
    n_eff = len(p) - 1 if both_ends else len(p)
    K = max(0, min(int(harmonics), (n_eff - 1) // 2))
    A = _design(p, K)
    sw = np.sqrt(np.asarray(weights, dtype=np.float64))
    sol, *_ = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)
    c = np.zeros((K + 1, 2))
    c[:, 0] = sol[: K + 1]
    c[1:, 1] = sol[K + 1:]
    return c


def fourier_eval(coeffs, pct, derivative: int = 0) -> np.ndarray:
    """Evaluate a series from :func:`fourier_fit` (or the Fourier file) at ``pct`` (any shape).

    ``derivative=n`` gives the n-th derivative with respect to pct (per %^n).
    """
    c = np.asarray(coeffs, dtype=np.float64)
    p = np.asarray(pct, dtype=np.float64)
    k = np.arange(c.shape[0])
    om = 2.0 * np.pi * k / 100.0
    ph = p[..., None] * om
    # d^n/dp^n of cos(ωp) = ω^n cos(ωp + nπ/2), of sin(ωp) = ω^n sin(ωp + nπ/2)
    s = derivative * np.pi / 2.0
    scale = om ** derivative if derivative else np.ones_like(om)
    return np.sum(scale * (c[:, 0] * np.cos(ph + s) + c[:, 1] * np.sin(ph + s)), axis=-1)


# --------------------------------------------------------------------------------------------
# GaitData
# --------------------------------------------------------------------------------------------

class BothLegs(NamedTuple):
    """Both legs' cycles, leg 0 = right, leg 1 = left = right shifted by half a cycle."""

    angles: np.ndarray      # (2, T, 3) rad
    velocities: np.ndarray  # (2, T, 3) rad/s
    torques: np.ndarray     # (2, T, 3) N·m
    moments: np.ndarray     # (2, T, 3) N·m/kg
    grf: np.ndarray | None  # (2, T, 2) BW or None


class GaitSample(NamedTuple):
    """The cycle evaluated at arbitrary phases (see :meth:`GaitData.sample`)."""

    angles: np.ndarray      # (..., 3) rad
    velocities: np.ndarray  # (..., 3) rad/s
    moments: np.ndarray     # (..., 3) N·m/kg
    torques: np.ndarray     # (..., 3) N·m


def _readonly(a):
    if a is None:
        return None
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False, repr=False)
class GaitData:
    """One gait cycle of the right leg (see the module docstring for conventions).

    Attributes:
      pct: (T,) % of the cycle; the loaders give 0, 1, ..., 100 (T = 101, last row = first).
      angles: (T, 3) hip, knee, ankle angles, rad.
      moments: (T, 3) internal angle-aligned joint moments, N·m/kg.
      velocities: (T, 3) angular velocities, rad/s (analytic derivative of the series).
      grf: (T, 2) ground reaction force (vertical, AP) in BW, or None.
      body_mass: kg.  speed: m/s.  stride_time: s (one full cycle).  toe_off_pct: % of the cycle.
      source: where the data came from.
      coeffs: quantity name -> (K + 1, 2) Fourier coefficients (see :func:`fourier_eval`);
        angles in deg, moments in N·m/kg, GRF in BW. If not given, they are fitted to the arrays
        with :data:`DEFAULT_HARMONICS` (velocities given then are kept as given).
    """

    pct: np.ndarray
    angles: np.ndarray
    moments: np.ndarray
    velocities: np.ndarray
    grf: np.ndarray | None
    body_mass: float
    speed: float
    stride_time: float
    toe_off_pct: float
    source: str = ""
    coeffs: Mapping[str, np.ndarray] | None = field(default=None, repr=False)

    def __post_init__(self):
        pct = _readonly(self.pct)
        T = pct.shape[0]
        for name, width in (("angles", 3), ("moments", 3), ("velocities", 3), ("grf", 2)):
            a = _readonly(getattr(self, name))
            if a is None and name == "grf":
                continue
            if a is None or a.shape != (T, width):
                raise ValueError(f"GaitData.{name} must have shape ({T}, {width}), got "
                                 f"{None if a is None else a.shape}")
            object.__setattr__(self, name, a)
        object.__setattr__(self, "pct", pct)
        for name in ("body_mass", "speed", "stride_time", "toe_off_pct"):
            object.__setattr__(self, name, float(getattr(self, name)))
        _check_meta_values({k: getattr(self, k) for k in _META_KEYS}, "GaitData", ValueError)
        if self.coeffs is None:
            cols = {}
            for j, q in enumerate(ANGLE_COLUMNS):
                cols[q] = np.degrees(self.angles[:, j])
            for j, q in enumerate(MOMENT_COLUMNS):
                cols[q] = self.moments[:, j]
            if self.grf is not None:
                for j, q in enumerate(GRF_COLUMNS):
                    cols[q] = self.grf[:, j]
            coeffs = {q: fourier_fit(pct, v, _default_harmonics(q)) for q, v in cols.items()}
        else:
            coeffs = {q: _readonly(c) for q, c in self.coeffs.items()}
        object.__setattr__(self, "coeffs", coeffs)

    def __repr__(self) -> str:
        src = self.source if len(self.source) <= 60 else self.source[:57] + "..."
        return (f"GaitData(T={self.pct.shape[0]}, body_mass={self.body_mass:g}, speed={self.speed:g}, "
                f"stride_time={self.stride_time:g}, toe_off_pct={self.toe_off_pct:g}, "
                f"grf={'yes' if self.grf is not None else 'no'}, source={src!r})")

    # -- derived quantities ------------------------------------------------------------------
    @property
    def torques(self) -> np.ndarray:
        """(T, 3) joint torques, N·m = moments × body_mass."""
        return self.moments * self.body_mass

    @property
    def stride_frequency(self) -> float:
        """Strides (full cycles) per second, 1 / stride_time."""
        return 1.0 / self.stride_time

    @property
    def harmonics(self) -> dict[str, int]:
        """Number of harmonics K of each quantity's series."""
        return {q: c.shape[0] - 1 for q, c in self.coeffs.items()}

    def _eval(self, p, derivative=0):
        ang = np.stack([fourier_eval(self.coeffs[q], p, derivative) for q in ANGLE_COLUMNS], -1)
        mom = np.stack([fourier_eval(self.coeffs[q], p) for q in MOMENT_COLUMNS], -1)
        grf = None
        if all(q in self.coeffs for q in GRF_COLUMNS):
            grf = np.stack([fourier_eval(self.coeffs[q], p) for q in GRF_COLUMNS], -1)
        return ang, mom, grf

    def sample(self, phase) -> GaitSample:
        """Evaluate the cycle at ``phase`` (fraction of the cycle, any shape; wrapped into
        [0, 1)), e.g. for the simulator's initial state. Angles in rad, velocities in rad/s."""
        p = 100.0 * np.mod(np.asarray(phase, dtype=np.float64), 1.0)
        ang, mom, _ = self._eval(p)
        dang, _, _ = self._eval(p, derivative=1)
        vel = np.radians(dang) * 100.0 / self.stride_time
        return GaitSample(np.radians(ang), vel, mom, mom * self.body_mass)

    def both_legs(self) -> BothLegs:
        """Both legs on the ``pct`` grid: leg 0 = right, leg 1 = left, taken as the right leg
        shifted by half a cycle (left(p) = right(p - 50 %), a periodic shift)."""
        right = (self.angles, self.velocities, self.moments, self.grf)
        s = self.sample((self.pct - 50.0) / 100.0)
        _, _, grf_l = self._eval(np.mod(self.pct - 50.0, 100.0))
        ang = np.stack([right[0], s.angles])
        vel = np.stack([right[1], s.velocities])
        mom = np.stack([right[2], s.moments])
        grf = None if self.grf is None else np.stack([self.grf, grf_l])
        return BothLegs(ang, vel, mom * self.body_mass, mom, grf)

    def with_metadata(self, **kw) -> "GaitData":
        """A copy with new ``body_mass``, ``speed``, ``stride_time``, ``toe_off_pct`` or
        ``source``. Moments stay in N·m/kg (torques follow body_mass); velocities are rescaled
        when stride_time changes (angles per % of cycle are kept)."""
        allowed = set(_META_KEYS) | {"source"}
        bad = sorted(set(kw) - allowed)
        if bad:
            raise TypeError(f"with_metadata() got unexpected keyword(s) {bad}; allowed: {sorted(allowed)}")
        vel = self.velocities
        if "stride_time" in kw:
            vel = vel * (self.stride_time / float(kw["stride_time"]))
        return dataclasses.replace(self, velocities=vel, **kw)


def _default_harmonics(q: str) -> int:
    if q in ANGLE_COLUMNS:
        return DEFAULT_HARMONICS["angle"]
    if q in MOMENT_COLUMNS:
        return DEFAULT_HARMONICS["moment"]
    return DEFAULT_HARMONICS["grf"]


def _from_coeffs(coeffs: dict, meta: dict, source: str) -> GaitData:
    p = PCT_GRID
    ang = np.stack([fourier_eval(coeffs[q], p) for q in ANGLE_COLUMNS], -1)
    dang = np.stack([fourier_eval(coeffs[q], p, 1) for q in ANGLE_COLUMNS], -1)
    mom = np.stack([fourier_eval(coeffs[q], p) for q in MOMENT_COLUMNS], -1)
    grf = None
    if all(q in coeffs for q in GRF_COLUMNS):
        grf = np.stack([fourier_eval(coeffs[q], p) for q in GRF_COLUMNS], -1)
    vel = np.radians(dang) * 100.0 / meta["stride_time"]
    return GaitData(pct=p, angles=np.radians(ang), moments=mom, velocities=vel, grf=grf,
                    body_mass=meta["body_mass"], speed=meta["speed"],
                    stride_time=meta["stride_time"], toe_off_pct=meta["toe_off_pct"],
                    source=source, coeffs=coeffs)


# --------------------------------------------------------------------------------------------
# Reading text tables
# --------------------------------------------------------------------------------------------

def _read_text(path) -> str:
    p = Path(path)
    if not p.exists():
        raise _err(path, "file not found")
    if not p.is_file():
        raise _err(path, "not a regular file")
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise _err(path, f"cannot read file ({e.strerror or e})") from None
    if not raw.strip():
        raise _err(path, "file is empty")
    nul = raw.find(b"\x00")
    if nul >= 0:
        raise _err(path, f"not a text file (NUL byte at offset {nul})")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise _err(path, f"not a text file (invalid UTF-8 at byte {e.start})") from None
    return text


_META_RE = re.compile(r"^#\s*([A-Za-z_][A-Za-z0-9_]*)\s*:\s*(.*?)\s*$")


class _Table(NamedTuple):
    meta: dict          # lower-case key -> str value, from '# key: value' lines
    header: list        # column names
    header_line: int    # 1-based line number of the header
    rows: list          # [(line_number, [field, ...]), ...]


def _parse_csv(text: str, path) -> _Table:
    meta, header, header_line, rows = {}, None, 0, []
    for n, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            m = _META_RE.match(s)
            if m:
                meta.setdefault(m.group(1).lower(), m.group(2))
            continue
        fields = [f.strip() for f in s.split(",")]
        if header is None:
            header, header_line = fields, n
            dup = sorted({f for f in fields if fields.count(f) > 1})
            if dup:
                raise _err(path, f"duplicate column '{dup[0]}' in the header (line {n})")
            continue
        if len(fields) != len(header):
            raise _err(path, f"row {len(rows) + 1} (line {n}) has {len(fields)} fields, "
                             f"the header has {len(header)}")
        rows.append((n, fields))
    if header is None:
        raise _err(path, "file is empty (no header line, only comments)")
    return _Table(meta, header, header_line, rows)


def _missing_msg(missing) -> str:
    if len(missing) == 1:
        return f"missing column '{missing[0]}'"
    return "missing columns " + ", ".join(f"'{c}'" for c in missing)


def _require_columns(table: _Table, columns, path):
    missing = [c for c in columns if c not in table.header]
    if len(missing) == 1:
        raise _err(path, f"missing column '{missing[0]}'")
    if missing:
        raise _err(path, "missing columns " + ", ".join(f"'{c}'" for c in missing))


def _column(table: _Table, name: str, path) -> np.ndarray:
    j = table.header.index(name)
    out = np.empty(len(table.rows))
    for i, (n, fields) in enumerate(table.rows):
        s = fields[j]
        try:
            v = float(s)
        except ValueError:
            shown = s if len(s) <= 30 else s[:27] + "..."
            raise _err(path, f"malformed number '{shown}' in column '{name}' (row {i + 1}, line {n})") from None
        if not math.isfinite(v):
            kind = "NaN" if math.isnan(v) else "infinite value"
            raise _err(path, f"{kind} in column '{name}' (row {i + 1}, line {n})")
        out[i] = v
    return out


def _check_increasing(x: np.ndarray, name: str, lines, path):
    d = np.diff(x)
    bad = np.flatnonzero(~(d > 0))
    if bad.size:
        i = int(bad[0]) + 1
        raise _err(path, f"{name} is not increasing at row {i + 1} (line {lines[i]}): "
                         f"{x[i]:g} after {x[i - 1]:g}")


def read_csv_columns(path, columns=None, *, index_column=None) -> tuple[dict, dict]:
    """Read a '#'-commented numeric CSV table with validation.

    Args:
      path: the file.
      columns: names that must be present (default: all columns of the header).
      index_column: a column that must be strictly increasing (e.g. ``"pct"``).
    Returns:
      (metadata, {column: (N,) array}); metadata maps lower-case keys of ``# key: value`` lines
      to their string values.
    Raises:
      GaitDataError for every problem, with a one-line message naming the file.
    """
    table = _parse_csv(_read_text(path), path)
    cols = list(table.header) if columns is None else list(columns)
    _require_columns(table, cols, path)
    if len(table.rows) == 0:
        raise _err(path, "file is empty (no data rows)")
    if len(table.rows) < MIN_ROWS:
        raise _err(path, f"too few rows: {len(table.rows)} data rows, need at least {MIN_ROWS}")
    data = {c: _column(table, c, path) for c in cols}
    if index_column is not None:
        _check_increasing(data[index_column], index_column, [n for n, _ in table.rows], path)
    return table.meta, data


# --------------------------------------------------------------------------------------------
# Metadata
# --------------------------------------------------------------------------------------------

def _check_meta_values(meta: dict, path, exc=GaitDataError):
    def bad(msg):
        return exc(f"{path}: {msg}")
    for k, v in meta.items():
        if not math.isfinite(v):
            raise bad(f"metadata '{k}' is not finite ({v})")
    if meta["body_mass"] <= 0:
        raise bad(f"body_mass must be > 0 kg, got {meta['body_mass']:g}")
    if meta["stride_time"] <= 0:
        raise bad(f"stride_time must be > 0 s, got {meta['stride_time']:g}")
    if meta["speed"] < 0:
        raise bad(f"speed must be >= 0 m/s, got {meta['speed']:g}")
    if not 0 < meta["toe_off_pct"] < 100:
        raise bad(f"toe_off_pct must be in (0, 100), got {meta['toe_off_pct']:g}")


def _resolve_meta(file_meta: dict, kwargs: dict, path, derived: dict | None = None) -> dict:
    """kwargs (not None) > '# key: value' header lines > values derived from the data."""
    out, missing = {}, []
    for name, keys in _META_KEYS.items():
        if kwargs.get(name) is not None:
            try:
                out[name] = float(kwargs[name])
            except (TypeError, ValueError):
                raise _err(path, f"{name}={kwargs[name]!r} is not a number") from None
            continue
        key = next((k for k in keys if k in file_meta), None)
        if key is not None:
            try:
                out[name] = float(file_meta[key])
            except ValueError:
                raise _err(path, f"malformed metadata '{key}: {file_meta[key]}' (not a number)") from None
            continue
        if derived and name in derived:
            out[name] = float(derived[name])
            continue
        missing.append(name)
    if missing:
        what = ", ".join(f"'{m}'" for m in missing)
        hint = ", ".join(f"{m}=" for m in missing)
        keys = ", ".join(f"'# {_META_KEYS[m][0]}: ...'" for m in missing)
        raise _err(path, f"missing metadata {what} (pass {hint} to load_gait or add {keys} header lines)")
    _check_meta_values(out, path)
    return out


def _harmonics_for(q: str, harmonics, file_meta: dict, path) -> int:
    if harmonics is None and "harmonics" in file_meta:
        try:
            harmonics = int(file_meta["harmonics"])
        except ValueError:
            raise _err(path, f"malformed metadata 'harmonics: {file_meta['harmonics']}' (not an integer)") from None
    if harmonics is None:
        return _default_harmonics(q)
    if isinstance(harmonics, Mapping):
        group = "angle" if q in ANGLE_COLUMNS else "moment" if q in MOMENT_COLUMNS else "grf"
        return int(harmonics.get(q, harmonics.get(group, _default_harmonics(q))))
    if int(harmonics) < 0:
        raise _err(path, f"harmonics must be >= 0, got {harmonics}")
    return int(harmonics)


# --------------------------------------------------------------------------------------------
# Loaders
# --------------------------------------------------------------------------------------------

def _is_opensim(text: str) -> bool:
    for i, line in enumerate(text.splitlines()):
        if line.strip().lower() == "endheader":
            return True
        if i > 200:
            break
    return False


def _first_header_fields(text: str) -> list:
    for line in text.splitlines():
        s = line.strip()
        if s and not s.startswith("#"):
            return [f.strip() for f in s.split(",")]
    return []


def _load_fourier(path, text: str, kwargs: dict) -> GaitData:
    table = _parse_csv(text, path)
    _require_columns(table, ("quantity", "k", "cos", "sin"), path)
    if not table.rows:
        raise _err(path, "file is empty (no coefficient rows)")
    jq = table.header.index("quantity")
    ks = _column(table, "k", path)
    cs = _column(table, "cos", path)
    ss = _column(table, "sin", path)
    per_q: dict[str, dict[int, tuple]] = {}
    for i, (n, fields) in enumerate(table.rows):
        q = fields[jq]
        k = ks[i]
        if k != int(k) or k < 0:
            raise _err(path, f"k must be a non-negative integer, got '{fields[table.header.index('k')]}' (row {i + 1}, line {n})")
        if int(k) in per_q.setdefault(q, {}):
            raise _err(path, f"duplicate coefficient {q} k={int(k)} (row {i + 1}, line {n})")
        per_q[q][int(k)] = (cs[i], ss[i] if k > 0 else 0.0)
    missing = [q for q in ANGLE_COLUMNS + MOMENT_COLUMNS if q not in per_q]
    if missing:
        raise _err(path, "missing quantity " + ", ".join(f"'{q}'" for q in missing))
    coeffs = {}
    for q in QUANTITIES:
        if q not in per_q:
            continue
        K = max(per_q[q])
        gaps = [k for k in range(K + 1) if k not in per_q[q]]
        if gaps:
            raise _err(path, f"quantity '{q}' has no coefficient for k={gaps[0]} (k must run 0..{K})")
        coeffs[q] = np.array([per_q[q][k] for k in range(K + 1)])
    if ("grf_vert_BW" in coeffs) != ("grf_ap_BW" in coeffs):
        coeffs.pop("grf_vert_BW", None)
        coeffs.pop("grf_ap_BW", None)
    meta = _resolve_meta(table.meta, kwargs, path)
    return _from_coeffs(coeffs, meta, table.meta.get("source", str(path)))


def _resample_time(t: np.ndarray, cols: dict, t_start, t_end, path):
    """Cut [t_start, t_end] out of a time series and resample it onto PCT_GRID."""
    t0 = t[0] if t_start is None else float(t_start)
    t1 = t[-1] if t_end is None else float(t_end)
    tol = 0.01 * float(np.median(np.diff(t))) + 1e-9
    if not t1 > t0:
        raise _err(path, f"t_end ({t1:g} s) must be after t_start ({t0:g} s)")
    if t0 < t[0] - tol or t1 > t[-1] + tol:
        raise _err(path, f"cycle {t0:g}-{t1:g} s is outside the file's time range {t[0]:g}-{t[-1]:g} s")
    inside = int(np.count_nonzero((t >= t0 - tol) & (t <= t1 + tol)))
    if inside < MIN_ROWS:
        raise _err(path, f"too few rows: {inside} samples in the cycle {t0:g}-{t1:g} s, need at least {MIN_ROWS}")
    tg = t0 + PCT_GRID / 100.0 * (t1 - t0)
    return {c: np.interp(tg, t, v) for c, v in cols.items()}, t1 - t0


def _fit_all(pct, cols: dict, harmonics, file_meta, path) -> dict:
    return {q: fourier_fit(pct, v, _harmonics_for(q, harmonics, file_meta, path))
            for q, v in cols.items()}


def _load_plain_csv(path, text: str, kwargs: dict, harmonics, t_start, t_end) -> GaitData:
    table = _parse_csv(text, path)
    if "pct" in table.header:
        index = "pct"
    elif "time_s" in table.header:
        index = "time_s"
    else:
        raise _err(path, "missing column 'pct' (or 'time_s')")
    _require_columns(table, ANGLE_COLUMNS + MOMENT_COLUMNS, path)
    if len(table.rows) == 0:
        raise _err(path, "file is empty (no data rows)")
    if len(table.rows) < MIN_ROWS:
        raise _err(path, f"too few rows: {len(table.rows)} data rows, need at least {MIN_ROWS}")
    names = list(ANGLE_COLUMNS + MOMENT_COLUMNS)
    if all(c in table.header for c in GRF_COLUMNS):
        names += list(GRF_COLUMNS)
    x = _column(table, index, path)
    lines = [n for n, _ in table.rows]
    _check_increasing(x, index, lines, path)
    cols = {c: _column(table, c, path) for c in names}
    derived = {}
    if index == "pct":
        if t_start is not None or t_end is not None:
            raise _err(path, "t_start/t_end need a 'time_s' column; this file is indexed by 'pct'")
        if x[0] < 0 or x[-1] > 100:
            raise _err(path, f"pct must lie in [0, 100], got {x[0]:g}..{x[-1]:g}")
        gaps = np.diff(np.concatenate([x, [x[0] + 100.0]]))
        if gaps.max() > MAX_PCT_GAP + 1e-9:
            raise _err(path, f"pct does not cover one full cycle 0-100 % (gap of {gaps.max():g} % "
                             f"after {x[int(np.argmax(gaps))]:g} %; at most {MAX_PCT_GAP:g} % allowed)")
        pct = x
    else:
        cols, derived["stride_time"] = _resample_time(x, cols, t_start, t_end, path)
        pct = PCT_GRID
    meta = _resolve_meta(table.meta, kwargs, path, derived)
    coeffs = _fit_all(pct, cols, harmonics, table.meta, path)
    return _from_coeffs(coeffs, meta, table.meta.get("source", str(path)))


class _Storage(NamedTuple):
    header: dict   # lower-case key -> value, from 'key=value' lines before endheader
    in_degrees: bool | None
    columns: dict  # label -> (N,) array


def _read_opensim(path, text: str | None = None) -> _Storage:
    if text is None:
        text = _read_text(path)
    lines = text.splitlines()
    end = next((i for i, l in enumerate(lines) if l.strip().lower() == "endheader"), None)
    if end is None:
        raise _err(path, "no 'endheader' line (not an OpenSim .mot/.sto file)")
    header = {}
    for l in lines[:end]:
        if "=" in l:
            k, v = l.split("=", 1)
            header[k.strip().lower()] = v.strip()
    in_deg = None
    if "indegrees" in header:
        v = header["indegrees"].lower()
        if v not in ("yes", "no"):
            raise _err(path, f"inDegrees must be 'yes' or 'no', got '{header['indegrees']}'")
        in_deg = v == "yes"
    body = [(i + 1, l) for i, l in enumerate(lines[end + 1:], start=end + 1) if l.strip()]
    if not body:
        raise _err(path, "file is empty (no column labels after 'endheader')")
    (hn, hl), data = body[0], body[1:]
    labels = hl.split("\t") if "\t" in hl else hl.split()
    labels = [s.strip() for s in labels]
    if not data:
        raise _err(path, "file is empty (no data rows)")
    n_rows = len(data)
    vals = np.empty((n_rows, len(labels)))
    for r, (n, l) in enumerate(data):
        f = l.split()
        if len(f) != len(labels):
            raise _err(path, f"row {r + 1} (line {n}) has {len(f)} fields, the header has {len(labels)}")
        for j, s in enumerate(f):
            try:
                v = float(s)
            except ValueError:
                shown = s if len(s) <= 30 else s[:27] + "..."
                raise _err(path, f"malformed number '{shown}' in column '{labels[j]}' (row {r + 1}, line {n})") from None
            if not math.isfinite(v):
                kind = "NaN" if math.isnan(v) else "infinite value"
                raise _err(path, f"{kind} in column '{labels[j]}' (row {r + 1}, line {n})")
            vals[r, j] = v
    cols = {lab: vals[:, j] for j, lab in enumerate(labels)}
    if "time" not in cols:
        raise _err(path, "missing column 'time'")
    if n_rows < MIN_ROWS:
        raise _err(path, f"too few rows: {n_rows} data rows, need at least {MIN_ROWS}")
    _check_increasing(cols["time"], "time", [n for n, _ in data], path)
    return _Storage(header, in_deg, cols)


def _load_opensim(path, text: str, kwargs: dict, harmonics, moments_path, t_start, t_end) -> GaitData:
    ik = _read_opensim(path, text)
    missing = [c for c in _OPENSIM_ANGLES if c not in ik.columns]
    if missing:
        hint = ""
        if all(c in ik.columns for c in _OPENSIM_MOMENTS):
            hint = " (an inverse-dynamics file? give the IK file as path and this one as moments=)"
        raise _err(path, _missing_msg(missing) + hint)
    if ik.in_degrees is None:
        raise _err(path, "no 'inDegrees=yes|no' line in the header (angle units unknown)")
    t = ik.columns["time"]
    to_deg = 1.0 if ik.in_degrees else 180.0 / math.pi
    ang = {q: _OPENSIM_SIGN[j] * to_deg * ik.columns[c]
           for j, (q, c) in enumerate(zip(ANGLE_COLUMNS, _OPENSIM_ANGLES))}
    ang, stride = _resample_time(t, ang, t_start, t_end, path)
    t0 = t[0] if t_start is None else float(t_start)
    t1 = t[-1] if t_end is None else float(t_end)

    if moments_path is not None:
        id_path = moments_path
        id_ = _read_opensim(moments_path)
    elif all(c in ik.columns for c in _OPENSIM_MOMENTS):
        id_path, id_ = path, ik
    else:
        raise _err(path, "no joint moments: an IK file has none, pass the inverse-dynamics "
                         ".sto as load_gait(..., moments='ID.sto')")
    missing = [c for c in _OPENSIM_MOMENTS if c not in id_.columns]
    if missing:
        raise _err(id_path, _missing_msg(missing))
    if kwargs.get("body_mass") is None:
        raise _err(id_path, "moments are in N*m: pass body_mass= (kg) to load_gait to normalise them")
    bm = float(kwargs["body_mass"])
    if not (math.isfinite(bm) and bm > 0):
        raise _err(id_path, f"body_mass must be > 0 kg, got {bm:g}")
    mom = {q: _OPENSIM_SIGN[j] * id_.columns[c] / bm
           for j, (q, c) in enumerate(zip(MOMENT_COLUMNS, _OPENSIM_MOMENTS))}
    mom, _ = _resample_time(id_.columns["time"], mom, t0, t1, id_path)

    meta = _resolve_meta({}, kwargs, path, {"stride_time": stride})
    cols = {**ang, **mom}
    coeffs = _fit_all(PCT_GRID, cols, harmonics, {}, path)
    src = f"OpenSim {path}" + (f" + {moments_path}" if moments_path is not None else "")
    if t_start is not None or t_end is not None:
        src += f", t = {t0:g}-{t1:g} s"
    return _from_coeffs(coeffs, meta, src)


def load_gait(path=None, *, moments=None, body_mass=None, speed=None, stride_time=None,
              toe_off_pct=None, t_start=None, t_end=None, harmonics=None) -> GaitData:
    """Load one gait cycle.

    Args:
      path: None for the embedded default (``data/winter2009_gait_fourier.csv``, Winter 2009
        appendix trial), or a file of one of these kinds (detected from the content):

        * a Fourier coefficient file (columns ``quantity,k,cos,sin``, as written by
          ``experiments/fit_gait_data.py``);
        * a plain CSV with columns ``pct`` (0..100) or ``time_s``, ``hip_angle_deg``,
          ``knee_angle_deg``, ``ankle_angle_deg``, ``hip_moment_Nm_per_kg``,
          ``knee_moment_Nm_per_kg``, ``ankle_moment_Nm_per_kg`` and optionally ``grf_vert_BW``,
          ``grf_ap_BW`` (other columns are ignored), with ``# key: value`` metadata lines
          (``body_mass_kg``, ``speed_mps``, ``stride_time_s``, ``toe_off_pct``, ``source``,
          ``harmonics``), as written by :func:`write_gait_csv`;
        * an OpenSim IK ``.mot``/``.sto`` (header up to ``endheader``, ``inDegrees=yes|no``,
          columns ``time``, ``hip_flexion_r``, ``knee_angle_r``, ``ankle_angle_r``).
      moments: OpenSim only: the inverse-dynamics ``.sto`` (``hip_flexion_r_moment``,
        ``knee_angle_r_moment``, ``ankle_angle_r_moment``, N·m). OpenSim's knee angle (negative
        in flexion) and knee moment (+ = extensor) are negated; moments are divided by
        ``body_mass``, which must then be given.
      body_mass, speed, stride_time, toe_off_pct: metadata (kg, m/s, s, %). They override the
        file's; whatever neither gives is an error. ``stride_time`` defaults to the cycle's
        duration for time-indexed data.
      t_start, t_end: time-indexed data (``time_s`` CSV, OpenSim): the cycle, heel strike to
        the next heel strike of the right leg, in s. Default: the whole file is one cycle.
      harmonics: Fourier harmonics K used to fit sampled data: an int for all quantities, or a
        dict by quantity or by group (``angle``, ``moment``, ``grf``). Default: the file's
        ``# harmonics:`` line, else :data:`DEFAULT_HARMONICS`. Ignored for the Fourier file.
    Returns:
      A :class:`GaitData` on the 101-point grid 0..100 %.
    Raises:
      GaitDataError: with a one-line message naming the file and the problem.
    """
    if path is None:
        path = DEFAULT_GAIT_PATH
    kwargs = dict(body_mass=body_mass, speed=speed, stride_time=stride_time, toe_off_pct=toe_off_pct)
    text = _read_text(path)
    if _is_opensim(text):
        return _load_opensim(path, text, kwargs, harmonics, moments, t_start, t_end)
    if moments is not None:
        raise _err(path, "moments= is only for OpenSim IK files (this file is not one: no 'endheader' line)")
    fields = _first_header_fields(text)
    if all(c in fields for c in ("quantity", "k", "cos", "sin")):
        if t_start is not None or t_end is not None:
            raise _err(path, "t_start/t_end do not apply to a Fourier coefficient file")
        return _load_fourier(path, text, kwargs)
    return _load_plain_csv(path, text, kwargs, harmonics, t_start, t_end)


def write_gait_csv(gait: GaitData, path) -> Path:
    """Write ``gait`` as a plain CSV (the format :func:`load_gait` reads), atomically (a temp
    file in the same directory, then ``os.replace``).

    Columns: ``pct``, angles (deg), moments (N·m/kg), GRF (BW, if any) and velocities (rad/s;
    informational, :func:`load_gait` recomputes them). Values are written with 17 significant
    digits and the header records the metadata and ``harmonics`` (the largest K of the series),
    so that loading the file gives back the same arrays.
    """
    path = Path(path)
    cols = ["pct", *ANGLE_COLUMNS, *MOMENT_COLUMNS]
    data = [gait.pct, *np.degrees(gait.angles).T, *gait.moments.T]
    if gait.grf is not None:
        cols += list(GRF_COLUMNS)
        data += list(gait.grf.T)
    cols += list(VELOCITY_COLUMNS)
    data += list(gait.velocities.T)
    K = max(gait.harmonics.values())
    source = " ".join(str(gait.source).split())
    lines = [
        "# jaxgait gait cycle, written by jaxgait.gaitdata.write_gait_csv",
        f"# source: {source}",
        f"# conventions: {_CONVENTIONS}",
        f"# body_mass_kg: {gait.body_mass!r}",
        f"# speed_mps: {gait.speed!r}",
        f"# stride_time_s: {gait.stride_time!r}",
        f"# toe_off_pct: {gait.toe_off_pct!r}",
        f"# harmonics: {K}",
        ",".join(cols),
    ]
    arr = np.stack(data, axis=1)
    lines += [",".join(f"{v:.17g}" for v in row) for row in arr]
    text = "\n".join(lines) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    from .io import atomic_write_text
    return atomic_write_text(path, text)


# --------------------------------------------------------------------------------------------
# EMG timing
# --------------------------------------------------------------------------------------------

def load_emg_timing(path=None) -> dict[str, list[tuple[float, float]]]:
    """EMG on/off bursts (% of the gait cycle) per muscle, in :data:`MUSCLE_NAMES` order.

    Default file: ``data/emg_perry1992.csv`` (Perry 1992; columns
    ``muscle,burst,on_pct,off_pct,source_muscles``). A burst that wraps across heel strike is two
    bursts, e.g. gluteus (0, 24) and (94, 100).
    """
    if path is None:
        path = DEFAULT_EMG_PATH
    table = _parse_csv(_read_text(path), path)
    _require_columns(table, ("muscle", "on_pct", "off_pct"), path)
    if not table.rows:
        raise _err(path, "file is empty (no data rows)")
    on = _column(table, "on_pct", path)
    off = _column(table, "off_pct", path)
    jm = table.header.index("muscle")
    out: dict[str, list] = {}
    for i, (n, fields) in enumerate(table.rows):
        m = fields[jm]
        if m not in MUSCLE_NAMES:
            raise _err(path, f"unknown muscle '{m}' (row {i + 1}, line {n}); expected one of {', '.join(MUSCLE_NAMES)}")
        if not (0 <= on[i] <= off[i] <= 100):
            raise _err(path, f"burst must satisfy 0 <= on_pct <= off_pct <= 100, got {on[i]:g}-{off[i]:g} (row {i + 1}, line {n})")
        out.setdefault(m, []).append((float(on[i]), float(off[i])))
    missing = [m for m in MUSCLE_NAMES if m not in out]
    if missing:
        raise _err(path, "no bursts for muscle " + ", ".join(f"'{m}'" for m in missing))
    return {m: sorted(out[m]) for m in MUSCLE_NAMES}


def emg_on_mask(timing: Mapping[str, list], pct) -> np.ndarray:
    """(9, T) bool: muscle i (:data:`MUSCLE_NAMES` order) is on at pct[t], i.e. on <= pct <= off
    for one of its bursts (both ends inclusive, so 0 and 100 agree for wrapping bursts). Muscles
    absent from ``timing`` are off everywhere. ``pct`` is in % of the cycle (0..100)."""
    p = np.asarray(pct, dtype=np.float64)
    mask = np.zeros((len(MUSCLE_NAMES), p.shape[0]), dtype=bool)
    for i, m in enumerate(MUSCLE_NAMES):
        for on, off in timing.get(m, ()):
            mask[i] |= (p >= on) & (p <= off)
    return mask
