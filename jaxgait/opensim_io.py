"""OpenSim storage (``.sto``) export of a simulated trajectory.

The file follows OpenSim's Storage format (readable by the GUI's "Load Motion", the Plot tool
and ``opensim.Storage`` / ``TimeSeriesTable``)::

    jaxgait
    version=1
    nRows=<rows>
    nColumns=<columns, time included>
    inDegrees=yes
    endheader
    time<TAB>pelvis_tilt<TAB>...
    0.000000<TAB>...

Coordinates use the names of OpenSim's sagittal gait models (gait10dof18musc / gait2392):
``pelvis_tilt``, ``pelvis_tx``, ``pelvis_ty``, ``hip_flexion_r``, ``knee_angle_r``,
``ankle_angle_r`` and the ``_l`` ones. OpenSim's signs: hip flexion +, knee angle NEGATIVE in
flexion, ankle dorsiflexion +, pelvis_tilt + for a backward (posterior) tilt, i.e. a rotation
about the +z axis (pointing to the subject's right) that takes forward (+x) towards up (+y).
Rotational columns are in degrees (``inDegrees=yes``), translations in metres. Activations are
``<muscle>_r/activation`` and ``<muscle>_l/activation`` (0..1).

The mapping from the project's qpos lives in :func:`qpos_to_opensim` (one table, easy to adapt).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .io import atomic_write_text
from .params import MUSCLE_NAMES

#: Project qpos layout (see jaxgait.simulation): index -> (OpenSim name, sign, is_rotation).
#: Project convention: radians, hip flexion +, knee flexion +, ankle dorsiflexion +,
#: root_pitch = forward lean of the trunk + (so pelvis_tilt = -root_pitch).
QPOS_TO_OPENSIM: tuple[tuple[int, str, float, bool], ...] = (
    (2, "pelvis_tilt", -1.0, True),
    (0, "pelvis_tx", 1.0, False),
    (1, "pelvis_ty", 1.0, False),
    (3, "hip_flexion_r", 1.0, True),
    (4, "knee_angle_r", -1.0, True),
    (5, "ankle_angle_r", 1.0, True),
    (6, "hip_flexion_l", 1.0, True),
    (7, "knee_angle_l", -1.0, True),
    (8, "ankle_angle_l", 1.0, True),
)


def qpos_to_opensim(qpos, *, in_degrees: bool = True) -> dict[str, np.ndarray]:
    """(T, 9) project qpos -> {OpenSim coordinate name: (T,) values} (degrees if in_degrees)."""
    q = np.asarray(qpos, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] < 9:
        raise ValueError(f"qpos must be (T, 9), got {q.shape}")
    scale = 180.0 / math.pi if in_degrees else 1.0
    return {name: sign * q[:, i] * (scale if rot else 1.0) for i, name, sign, rot in QPOS_TO_OPENSIM}


def activation_columns(act) -> dict[str, np.ndarray]:
    """(T, 18) or (T, 2, 9) activations (right leg then left, Table 1 order) -> column dict."""
    a = np.asarray(act, dtype=np.float64)
    n = len(MUSCLE_NAMES)
    if a.ndim == 3:
        a = a.reshape(a.shape[0], -1)
    if a.ndim != 2 or a.shape[1] != 2 * n:
        raise ValueError(f"act must be (T, {2 * n}), got {a.shape}")
    cols = {f"{m}_r/activation": a[:, i] for i, m in enumerate(MUSCLE_NAMES)}
    cols.update({f"{m}_l/activation": a[:, n + i] for i, m in enumerate(MUSCLE_NAMES)})
    return cols


def trajectory_columns(trajectory: dict, index: int = 0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(time, columns) of individual ``index`` of a recorded Summary.trajectory."""
    time = np.asarray(trajectory["time"], dtype=np.float64)
    qpos = np.asarray(trajectory["qpos"])
    act = np.asarray(trajectory["act"])
    if qpos.ndim == 3:                 # batched: (P, T, 9)
        qpos, act = qpos[index], act[index]
    if time.ndim == 2:
        time = time[index]
    cols = qpos_to_opensim(qpos)
    cols.update(activation_columns(act))
    return time, cols


def write_sto(path, time, columns: dict, *, in_degrees: bool = True, name: str = "jaxgait") -> Path:
    """Write an OpenSim storage file atomically. ``columns``: {label: (T,) array}."""
    t = np.asarray(time, dtype=np.float64).reshape(-1)
    labels = list(columns)
    data = [np.asarray(columns[k], dtype=np.float64).reshape(-1) for k in labels]
    for k, c in zip(labels, data):
        if c.shape != t.shape:
            raise ValueError(f"column {k!r} has {c.shape[0]} rows, time has {t.shape[0]}")
        if any(ch in k for ch in "\t\n\r"):
            raise ValueError(f"column label {k!r} contains a tab or newline")
    table = np.column_stack([t, *data]) if data else t[:, None]
    lines = [name.splitlines()[0] if name else "jaxgait", "version=1", f"nRows={table.shape[0]}",
             f"nColumns={table.shape[1]}", f"inDegrees={'yes' if in_degrees else 'no'}",
             "endheader", "\t".join(["time", *labels])]
    lines += ["\t".join(f"{x:.8g}" for x in row) for row in table]
    return atomic_write_text(path, "\n".join(lines) + "\n")


def read_sto(path) -> tuple[dict, np.ndarray, dict[str, np.ndarray]]:
    """Read a storage file: (header dict, time (T,), {label: (T,)}). Handles OpenSim's own files."""
    text = Path(path).read_text(encoding="utf-8").splitlines()
    header: dict[str, str] = {}
    try:
        end = next(i for i, line in enumerate(text) if line.strip() == "endheader")
    except StopIteration:
        raise ValueError(f"{path}: no 'endheader' line") from None
    for i, line in enumerate(text[:end]):
        if "=" in line:
            k, v = line.split("=", 1)
            header[k.strip()] = v.strip()
        elif i == 0:
            header["name"] = line.strip()
    labels = text[end + 1].split("\t")
    rows = [line for line in text[end + 2:] if line.strip()]
    table = np.array([[float(x) for x in r.split("\t")] for r in rows], dtype=np.float64)
    table = table.reshape(len(rows), len(labels))
    if "nRows" in header and int(header["nRows"]) != table.shape[0]:
        raise ValueError(f"{path}: nRows={header['nRows']} but {table.shape[0]} rows")
    return header, table[:, 0], {k: table[:, j] for j, k in enumerate(labels) if j > 0}
