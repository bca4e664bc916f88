"""The gait clock: each leg's phase φ for the phase-driven parts (the feed-forward a_ff(φ),
tracking and reserves read the data at φ).

    φ_leg(t) = t / T_stride + φ0_leg,    φ0 = (0, 0.5) at the right heel strike (t = 0)

Modes (static):

* ``free`` ([KJ]): φ advances at the data's stride frequency, the left leg half a cycle behind.
* ``reset`` (an extension): a heel strike of a leg sets that leg's phase to 0.
* ``sync`` (an extension): one clock for both legs, driven by foot contact like SIMBICON's
  state machine (Yin, Loken & van de Panne 2007): a heel strike of either leg sets its phase
  to 0 and the other's to 0.5; the clock holds at ``hold`` (late swing) until the swing foot
  lands, so the swing leg never starts its stance trajectory in the air.

State: φ0 (2,). The heel-strike events come from the simulator
(:func:`jaxgait.simulation.step`).
"""
from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp

from ..params import PHASE_HOLD

CLOCK_MODES = ("free", "reset", "sync")


@dataclass(frozen=True)
class Clock:
    mode: str = "free"
    hold: float = PHASE_HOLD

    def __post_init__(self):
        if self.mode not in CLOCK_MODES:
            raise ValueError(f"unknown clock {self.mode!r} (choose from {', '.join(CLOCK_MODES)})")

    def init(self, dtype=jnp.float32):
        """φ0 at the right heel strike: (0, 0.5)."""
        return jnp.array([0.0, 0.5], dtype)

    @staticmethod
    def phase(phase0, t, stride_time):
        """(2,) φ = t / T_stride + φ0 (cycles, not wrapped)."""
        return t / stride_time + phase0

    def update(self, phase0, t, strike, on, dt, stride_time):
        """φ0 after the step from t to t + dt, given this step's heel strikes (2,) and the
        foot-contact flags (2,) after it."""
        if self.mode == "reset":
            phase0 = jnp.where(strike, -t / stride_time, phase0)
        elif self.mode == "sync":
            tau = -t / stride_time
            phase0 = jnp.where(strike[0], jnp.stack([tau, tau + 0.5]), phase0)
            phase0 = jnp.where(strike[1] & ~strike[0], jnp.stack([tau + 0.5, tau]), phase0)
            frac = jnp.mod((t + dt) / stride_time + phase0, 1.0)
            hold = jnp.any((frac > self.hold) & ~on)
            phase0 = jnp.where(hold, phase0 - dt / stride_time, phase0)
        return phase0
