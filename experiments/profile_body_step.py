"""Where a multi-rate body step's time goes (issue 12 §1 for the GPU search's step of today).

``experiments/profile_step.py`` profiles the plain step of dt. The GPU searches step with
``SimParams.substeps`` = N sub-steps per MJX evaluation, the bookkeeping once per body step,
the Gauss–Jordan solve and (on a GPU) the sub-step loop unrolled (``config.GPU_SIM`` plus the
``[sim]`` table of a config such as ``experiments/configs/default_gpu_scale_unroll.toml``). This
script times :func:`jaxgait.simulation.body_step` of such a config, ``vmap``ped over a batch of
P mid-gait states, inside a ``lax.scan`` of ``--steps`` body steps as in a rollout, beside
variants with one part of the sub-step removed (an upper bound on what cutting that part can
save, since XLA fuses across parts), and bare ``mjx.step`` at the same batch:

    full          body_step as configured
    no CE         the CE step replaced by l_CE ← l_CE (no bisection, no Newton polish)
    CE 8 bisections  the backward-Euler CE step with 8 bisection steps, not 16, before its
                  Newton polish (a lever: inexact, docs/benchmarks.md)
    CE 12 clipped    12 bisection steps and the polish kept in the bracket
                  (``[muscle] ce_bisection_steps = 12``, ``ce_clip_polish = true``)
    no control    the controller's step replaced by a constant excitation (no sensors' use, no
                  delay lines, no reflex laws)
    no contact    the contact law's forces and K = ∂F/∂v set to zero (points and J kept)
    rigid only    MJX's rigid-body terms (M, b) of the body step alone, once per body step
    no delay barrier  the delay lines' reads not held behind an ``optimization_barrier`` before
                  their write (``delay._held`` as on the CPU; on a GPU XLA may then copy a line
                  before writing it, docs/benchmarks.md)
    arrow solve   the 9 × 9 solve by block elimination over the uncoupled legs
                  (``simulation.arrow_solve``, ``[sim] solver = "arrow"``) in place of the
                  config's Gauss–Jordan (a lever, not a removal)
    JtKJ elementwise / JtKJ einsum  the contact's Jᵀ F and Jᵀ K J as broadcast products and sums
                  / as einsums, whatever the backend (``simulation.ELEMENTWISE_JTKJ``; by default
                  the GPU takes the first, the CPU the second)

Each is also compiled alone and its launched kernels counted
(:func:`profile_step.count_kernels`: the instructions of the compiled program outside fusions
and reducers), with the count per source function. Everything of one batch is timed
round-robin for ``--window`` s, best of each. Times are µs per body step of the whole batch and
µs per step of dt (body step / N); "bare / full" compares steps of dt with bare ``mjx.step``'s.

    python experiments/profile_body_step.py --config experiments/configs/default_gpu_scale_unroll.toml \
        --batches 4096 --out profile_body_gpu.json

Each variant is compiled twice (the scan and the one-step program whose kernels are counted): with
the GPU's unrolled step that took more than 150 s for five of them at batch 4096 (2026-12-24, one
H200), so give a GPU call minutes, or pick some with ``--variants``.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import profile_step as ps  # noqa: E402
from jaxgait import contact  # noqa: E402
from jaxgait import simulation as S  # noqa: E402
from jaxgait.control import delay  # noqa: E402
from jaxgait.control.base import Composite, Drive  # noqa: E402
from jaxgait.io import machine_name  # noqa: E402

VARIANTS = ("full", "no CE", "CE 8 bisections", "CE 12 clipped", "no control", "no contact", "rigid only",
            "no delay barrier", "arrow solve", "JtKJ elementwise", "JtKJ einsum")


def _ce_step(iters: int, clip: bool):
    """The backward-Euler CE step with ``iters`` bisection steps and the Newton polish clipped or
    not (the set's MuscleParams.ce_bisection_steps / ce_clip_polish, whatever the config says)."""
    def step(l, lm, a, dt, mp, unroll=False):
        from jaxgait.muscles import ce_step_backward_euler
        return ce_step_backward_euler(l, lm, a, dt, mp, iters=iters, unroll=unroll, clip_polish=clip)
    return step


def _constant_drive(self, p, state, sensors, env, tables):
    return state, Drive(u=jnp.full((2, 9), 0.1, sensors.theta.dtype), tau=jnp.zeros((2, 3), sensors.theta.dtype))


def _no_contact_law(st, pos, vel, anchor):
    grf, w, K = contact.contact_forces_and_jacobian(pos, vel, anchor, st.body_weight, st.cp)
    return jnp.zeros_like(grf), w, jnp.zeros_like(K)


PATCHES = {
    "full": (),
    "no CE": ((S, "ce_step", lambda l, lm, a, dt, mp, unroll=False: l),),
    "CE 8 bisections": ((S, "ce_step", _ce_step(8, False)),),
    "CE 12 clipped": ((S, "ce_step", _ce_step(12, True)),),
    "no control": ((Composite, "step", _constant_drive),),
    "no contact": ((S, "_contact_law", _no_contact_law),),
    "rigid only": (),
    "no delay barrier": ((delay, "_held", lambda ys, buf: (ys, buf)),),
    "arrow solve": ((S, "gauss_jordan", S.arrow_solve),),
    "JtKJ elementwise": ((S, "ELEMENTWISE_JTKJ", True),),
    "JtKJ einsum": ((S, "ELEMENTWISE_JTKJ", False),),
}


def _one_body_step(sim, name):
    """The variant's body step of one individual, (params, state) -> state (``vmap`` it)."""
    st, mx, d0, tables = sim.statics, sim.mx, sim.data0, sim.tables
    if name == "rigid only":
        def one(p, s):                       # q and q̇ both move, so nothing is loop-invariant
            M, b = S.rigid_terms(mx, d0, s.qpos, s.qvel)
            dq = 1e-9 * (b + M[0])
            return dataclasses.replace(s, qpos=s.qpos + dq, qvel=s.qvel + dq)
    else:
        def one(p, s):
            return S.body_step(st, mx, d0, p, tables, s)[0]
    return one


def compiled_scan(sim, name, params, states, steps: int):
    """The variant's program, compiled: a ``lax.scan`` of ``steps`` body steps over the batch,
    (params, states) -> states (the whole state out, so no part of a step is dead code)."""
    vone = jax.vmap(_one_body_step(sim, name))

    def run(params, state):
        return jax.lax.scan(lambda s, _: (vone(params, s), None), state, None, length=steps)[0]
    with ps._swap(*PATCHES[name]):
        return jax.jit(run).lower(params, states).compile()


def _variant(sim, name, params, states, steps, hlo_dir=None):
    """(the compiled scan of ``steps`` body steps over the batch, called; its one-body-step
    program's kernels); with ``hlo_dir`` the one-body-step program's compiled HLO text is
    written there too."""
    f = compiled_scan(sim, name, params, states, steps)
    with ps._swap(*PATCHES[name]):
        hlo = jax.jit(jax.vmap(_one_body_step(sim, name))).lower(params, states).compile().as_text()
    kernels = ps.count_kernels(hlo)
    if hlo_dir:
        P = int(states.t.shape[0])
        Path(hlo_dir).mkdir(parents=True, exist_ok=True)
        (Path(hlo_dir) / f"body_step_{P}_{name.replace(' ', '_')}.hlo.txt").write_text(hlo)
    return (lambda: f(params, states)), kernels


def profile(sim, cfg, P: int, steps: int, warmup: int, window: float, variants=VARIANTS,
            hlo_dir=None) -> dict:
    n = int(sim.statics.sp.substeps)
    _, params, states = ps.batch_states(sim, cfg, P, warmup)
    fns, row = {}, {"batch": P, "substeps": n, "steps": steps, "alive": int(jnp.sum(states.alive)),
                    "kernels": {}}
    for name in variants:
        fns[name], row["kernels"][name] = _variant(sim, name, params, states, steps, hlo_dir)
    bare = ps._bare(sim, states, steps * n)
    fns["bare"] = lambda: bare((states.qpos, states.qvel))
    best = ps._round_robin(fns, window)
    row["us_per_body_step"] = {k: best[k] / steps * 1e6 for k in variants}
    row["bare_mjx_step_us"] = best["bare"] / (steps * n) * 1e6
    row["bare_over_full"] = row["bare_mjx_step_us"] / (row["us_per_body_step"]["full"] / n)
    return row


def _print(row):
    n, bare = row["substeps"], row["bare_mjx_step_us"]
    print(f"\n## batch {row['batch']}, {n} sub-steps per body step (alive {row['alive']}/{row['batch']}); "
          f"bare mjx.step {bare:.1f} µs per step")
    print("| variant | µs / body step | µs / step of dt | bare / it | kernels (fusion / custom-call / while) |")
    print("|---|---:|---:|---:|---|")
    for k in row["us_per_body_step"]:
        t, kn = row["us_per_body_step"][k], row["kernels"][k]
        print(f"| {k} | {t:.1f} | {t / n:.1f} | {bare * n / t:.2f} | "
              f"{kn['kernels']} ({kn['fusion']} / {kn['custom-call']} / {kn['while']}) |")
    for k in [v for v in ("full", "rigid only") if v in row["kernels"]]:
        top = list(row["kernels"][k]["by_source"].items())[:14]
        print(f"kernels by source ({k}): " + ", ".join(f"{s} {c}" for s, c in top))
    sys.stdout.flush()


def load(ap: argparse.ArgumentParser, path: str):
    """(config, a 1 s Simulator of it) for ``--config path``; ``ap.error`` (exit 2) when the file
    cannot be read or is not a valid config."""
    from jaxgait.config import ConfigError, build_config, load_config_file
    from jaxgait.evaluate import build_simulator
    try:
        cfg = build_config(file_values=load_config_file(path), source=path)
    except (OSError, ConfigError) as e:
        ap.error(f"--config: {e}")
    return cfg, build_simulator(cfg, None, t_final=1.0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", required=True, help="TOML config whose controller, muscles and [sim] to profile")
    ap.add_argument("--batches", type=int, nargs="+", default=[64])
    ap.add_argument("--steps", type=int, default=50, help="body steps per timing")
    ap.add_argument("--warmup", type=int, default=400, help="plain steps into the gait first")
    ap.add_argument("--window", type=float, default=30.0, help="seconds of round-robin timing per batch")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS, metavar="NAME",
                    help=f"which to time (default all: {', '.join(VARIANTS)})")
    ap.add_argument("--out", default=None, help="write the rows as JSON here (atomically)")
    ap.add_argument("--hlo-dir", default=None, help="write each variant's compiled one-body-step HLO text here")
    args = ap.parse_args(argv)
    if any(b < 1 for b in args.batches) or args.steps < 1 or args.warmup < 0 or args.window < 0:
        ap.error("--batches and --steps must be >= 1, --warmup and --window >= 0")
    cfg, sim = load(ap, args.config)
    variants = ["full"] + [v for v in VARIANTS if v in args.variants and v != "full"]  # full: the reference
    dev = jax.devices()[0]
    meta = {"device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}", "machine": machine_name(),
            "config": args.config, "sim": {k: getattr(sim.statics.sp, k) for k in
                                           ("dt", "substeps", "bookkeeping", "solver", "unroll")},
            "unroll_in_effect": S._unroll(sim.statics), "jax": jax.__version__,
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    print(f"# body-step profile: {meta}", flush=True)
    rows = []
    for P in args.batches:
        rows.append(profile(sim, cfg, P, args.steps, args.warmup, args.window, variants, args.hlo_dir))
        _print(rows[-1])
    if args.out:
        from jaxgait.io import atomic_write_json
        atomic_write_json(args.out, {"meta": meta, "rows": rows})
    return rows


if __name__ == "__main__":
    main()
