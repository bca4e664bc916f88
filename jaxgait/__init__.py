"""jaxgait: differentiable, batched sagittal-plane musculoskeletal gait simulation in JAX/MJX.

After Kim & Jo (KAIST), "Simulation of human locomotion using a musculoskeletal model".
Stages, one module each: :mod:`gaitdata` (typical gait data), :mod:`muscles` (Hill-type MTUs),
:mod:`qp` (bounded QP), :mod:`activations` (activation estimation), :mod:`body` (MJCF body),
:mod:`contact` (ground), :mod:`controller` (trunk feedback), :mod:`simulation` (MJX rollout),
:mod:`ga` (genetic algorithm), :mod:`refine` (gradient refinement), :mod:`train` (CLI).
"""
import logging as _logging
import os as _os

# MuJoCo's optional Warp backend is not used; silence its import notice.
_logging.getLogger("mujoco").setLevel(_logging.ERROR)

__version__ = "0.1.0"
