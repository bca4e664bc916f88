"""Crash-safe file output: atomic writes, checkpoints and the version record.

Every file is written to a temporary file in the same directory, flushed and fsync'ed, then moved
over the target with ``os.replace`` (atomic on POSIX and Windows). A kill at any moment leaves
either the old file or the new one, never a torn one.

A checkpoint is one ``.npz`` file holding named arrays plus a JSON metadata record (stored as
the uint8 array ``__meta__``). :func:`load_checkpoint` raises :class:`CheckpointError` with a
one-line message for a missing, truncated or corrupt file.
"""
from __future__ import annotations

import io
import json
import math
import os
import platform
import tempfile
import zipfile
from importlib import metadata
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

CHECKPOINT_FORMAT = 1
_META_KEY = "__meta__"


class CheckpointError(ValueError):
    """A checkpoint that cannot be read (missing, truncated, corrupt or of another format)."""


# --------------------------------------------------------------------------------------------
# Atomic writes
# --------------------------------------------------------------------------------------------

def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: Mode of the files written (0666 less the umask, as open() would give; mkstemp gives 0600).
_FILE_MODE = 0o666 & ~_umask()


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same dir + fsync + os.replace)."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        if hasattr(os, "fchmod"):
            os.fchmod(fd, _FILE_MODE)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(directory)
    return path


def atomic_write_text(path, text: str, encoding: str = "utf-8") -> Path:
    return atomic_write_bytes(path, text.encode(encoding))


def to_jsonable(obj: Any) -> Any:
    """numpy / jax values to plain Python; non-finite floats to None (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, (str, bool)) or obj is None:
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    if hasattr(obj, "__array__"):
        a = np.asarray(obj)
        return to_jsonable(a.item() if a.ndim == 0 else a.tolist())
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def atomic_write_json(path, obj: Any, indent: int = 2) -> Path:
    text = json.dumps(to_jsonable(obj), indent=indent, allow_nan=False) + "\n"
    return atomic_write_text(path, text)


def read_json(path) -> Any:
    """Read a JSON file; a missing or malformed one raises ValueError with a one-line message."""
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: cannot read JSON ({str(e).splitlines()[0]})") from None


# --------------------------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------------------------

class Checkpoint(NamedTuple):
    arrays: dict[str, np.ndarray]
    meta: dict


def save_checkpoint(path, arrays: dict, meta: dict | None = None) -> Path:
    """Save named arrays and a JSON-able metadata dict to one ``.npz`` file, atomically."""
    if _META_KEY in arrays:
        raise ValueError(f"array name {_META_KEY!r} is reserved")
    meta = {"format": CHECKPOINT_FORMAT, **(meta or {})}
    meta_bytes = json.dumps(to_jsonable(meta), allow_nan=False).encode("utf-8")
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()},
             **{_META_KEY: np.frombuffer(meta_bytes, dtype=np.uint8)})
    return atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path) -> Checkpoint:
    """Load a checkpoint written by :func:`save_checkpoint`; raise CheckpointError if unusable."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: np.array(z[k]) for k in z.files}   # reads (and CRC-checks) every member
        meta = json.loads(arrays.pop(_META_KEY).tobytes().decode("utf-8"))
    except KeyError:
        raise CheckpointError(f"corrupt checkpoint {path}: no metadata record") from None
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, UnicodeDecodeError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise CheckpointError(f"corrupt or truncated checkpoint {path}: {msg}") from None
    if not isinstance(meta, dict) or meta.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"checkpoint {path} has an unknown format {meta.get('format')!r}"
                              if isinstance(meta, dict) else f"corrupt checkpoint {path}: bad metadata")
    return Checkpoint(arrays, meta)


# --------------------------------------------------------------------------------------------
# Versions
# --------------------------------------------------------------------------------------------

_DISTRIBUTIONS = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "optax", "numpy", "jaxgait")


def machine_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else ``platform.processor()``: the machine that
    a benchmark's absolute times belong to."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def versions() -> dict[str, str | None]:
    """Versions of Python and of the packages a result depends on (None if not installed)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in _DISTRIBUTIONS:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    if out["jaxgait"] is None:
        try:
            from . import __version__ as v  # type: ignore[attr-defined]
            out["jaxgait"] = str(v)
        except Exception:
            pass
    return out
