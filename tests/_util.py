"""Helpers shared by the test files (imported as ``from _util import ...``)."""
from __future__ import annotations

import os


def snapshot(root):
    """{relative path: (size, mtime_ns)} of everything under root (dirs included)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = os.path.join(dirpath, name)
            st = os.stat(p)
            out[os.path.relpath(p, root)] = (st.st_size if name in filenames else -1, st.st_mtime_ns)
    return out
