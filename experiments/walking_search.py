"""Search for a walking controller configuration (issue 4 §6, "Walking target").

Random search over the genome (9 scales s + tuned gains) of a controller configuration, on a short
horizon, then re-evaluation of the best on long horizons. Prints fall time, mean speed and heel
strikes. Usage:  python experiments/walking_search.py [--P 256] [--T 3] [--seed 0] [--conf NAME]
"""
from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxgait import simulation as S
from jaxgait.params import ControllerParams, MuscleParams, SimParams

np.set_printoptions(precision=3, suppress=True, linewidth=200)

TUNED = ("kp", "bp", "theta_des", "track_kp", "track_kd", "track_cv", "track_cd", "swing_comp")
#: + swing-leg knee / ankle target offsets (ControllerParams.swing_knee / swing_ankle)
TUNED_SW = TUNED + ("swing_knee", "swing_ankle", "swing_pf_cut")

CONFS = {
    # SIMBICON-like: stance hip = trunk PD (GLU+HAM / HFL), swing-hip compensation, world-frame
    # swing-hip tracking with c_v, c_d feedback, knee/ankle PD of the data trajectory.
    "simbicon": dict(tracking=True, stance_weighted=True, phase_reset=True, track_world_hip=True,
                     swing_comp_on=True, flexor_muscles=(0,), extensor_muscles=(1, 7)),
    # + one contact-driven gait clock (heel strike sets both phases; hold in late swing).
    "simbicon_sync": dict(tracking=True, stance_weighted=True, phase_reset=False, phase_sync=True,
                          track_world_hip=True, swing_comp_on=True, flexor_muscles=(0,),
                          extensor_muscles=(1, 7)),
}
#           9 scales s                      kp   bp   th_des t_kp t_kd  cv    cd   comp
LO = np.array([0.0] * 9 + [1.0, 0.05, 0.0, 5.0, 0.2, 0.0, 0.0, 0.0])
HI = np.array([1.5] * 9 + [15.0, 1.5, 0.25, 40.0, 3.0, 0.5, 1.5, 1.5])
CONFS["simbicon_swing"] = CONFS["simbicon_sync"]
LO_SW = np.concatenate([LO, [0.0, 0.0, 0.0]])
HI_SW = np.concatenate([HI, [0.5, 0.4, 1.0]])


def bounds(conf):
    return (LO_SW, HI_SW) if conf == "simbicon_swing" else (LO, HI)


def make(conf, T, width=1.0, robust=1, reduce="max"):
    tuned = TUNED_SW if conf == "simbicon_swing" else TUNED
    ctrl = ControllerParams(tuned=tuned, **CONFS[conf])
    return S.Simulator(sim_params=SimParams(t_final=T, robust_samples=robust, robust_reduce=reduce),
                       controller=ctrl, muscle_params=MuscleParams(width=width))


def ga_robust(conf, T, P, gens, seed, K, x0=None, log=print):
    """GA on the robust cost (SimParams.robust_samples = K, worst case over K initial conditions)."""
    from jaxgait import ga
    sim = make(conf, T, robust=K)
    lo, hi = bounds(conf)
    gp = ga.GAParams(population=P, lo=tuple(lo), hi=tuple(hi), dim=len(lo), elite=4)
    st = ga.init(jax.random.PRNGKey(seed), gp, x0)
    for gen in range(gens):
        t0 = time.time()
        pop, st = ga.ask(st, gp)
        f = np.asarray(sim.cost(pop))
        st = ga.tell(st, pop, jnp.asarray(f), gp)
        o = np.argsort(f)
        log(f"gen {gen} ({time.time() - t0:.0f} s): best {f[o[0]]:.2f} {f[o[1]]:.2f} {f[o[2]]:.2f} "
            f"median {np.median(f):.1f}  genome {np.asarray(pop[o[0]])}", flush=True)
        np.save(f"/tmp/ws/rga_{conf}_{seed}.npy", np.asarray(pop)[o])
        np.save(f"/tmp/ws/rga_{conf}_{seed}_f.npy", f[o])
    return st


def report(out, genomes, k=10):
    ft = np.asarray(out.fall_time)
    hs = np.asarray(out.heel_strikes).sum(-1)
    v = np.asarray(out.mean_speed)
    print("fall-time quantiles 50/90/99/100 %:", np.quantile(ft, [0.5, 0.9, 0.99, 1.0]))
    order = np.lexsort((-hs, -ft))
    for i in order[:k]:
        print(np.asarray(genomes[i]), f"fall {ft[i]:.2f}  hs {hs[i]}  v {v[i]:.2f}")
    return order


def ga_search(conf, T, P, gens, seed, x0_path=None, log=print):
    """GA (jaxgait.ga) on the paper's cost (Simulator.cost) over genome = (s, tuned gains)."""
    from jaxgait import ga
    from jaxgait.cost import cost as cost_fn
    sim = make(conf, T)
    gp = ga.GAParams(population=P, lo=tuple(LO), hi=tuple(HI), dim=len(LO), elite=4)
    x0 = None if x0_path is None else np.load(x0_path)[:P // 4]
    st = ga.init(jax.random.PRNGKey(seed), gp, x0)
    for gen in range(gens):
        pop, st = ga.ask(st, gp)
        out = sim.evaluate(pop)
        f = cost_fn(out, sim.l_dist, sim.cost_params)
        st = ga.tell(st, pop, f, gp)
        i = int(jnp.argmin(f))
        log(f"gen {gen}: best {float(f[i]):.2f} mean {float(jnp.mean(f)):.2f}  fall {float(out.fall_time[i]):.2f}"
            f"  hs {np.asarray(out.heel_strikes[i]).sum()}  v {float(out.mean_speed[i]):.2f}  genome {np.asarray(pop[i])}",
            flush=True)
        np.save(f"/tmp/ws/ga_{conf}_{seed}.npy", np.asarray(pop)[np.argsort(np.asarray(f))])
    return st


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--P", type=int, default=256)
    ap.add_argument("--T", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--conf", default="simbicon")
    ap.add_argument("--ga", type=int, default=0, help="GA generations (0: random search)")
    ap.add_argument("--x0", default=None)
    ap.add_argument("--K", type=int, default=0, help="robust GA with K initial conditions")
    a = ap.parse_args()
    if a.K:
        x0 = None
        if a.x0:
            x0 = np.load(a.x0)[:a.P // 2]
            lo, hi = bounds(a.conf)
            if x0.shape[1] < len(lo):      # extend a 17-gene population with zero extra genes
                x0 = np.concatenate([x0, np.zeros((len(x0), len(lo) - x0.shape[1]))], 1)
            x0 = jnp.asarray(x0, jnp.float32)
        ga_robust(a.conf, a.T, a.P, a.ga, a.seed, a.K, x0)
        raise SystemExit
    if a.ga:
        ga_search(a.conf, a.T, a.P, a.ga, a.seed, a.x0)
        raise SystemExit
    sim = make(a.conf, a.T)
    g = jax.random.uniform(jax.random.PRNGKey(a.seed), (a.P, len(LO)), minval=LO, maxval=HI)
    t0 = time.time()
    out = sim.evaluate(g)
    jax.block_until_ready(out.x_final)
    print(f"P={a.P} T={a.T}: {time.time() - t0:.1f} s")
    order = report(out, g)
    np.save(f"/tmp/ws/best_{a.conf}_{a.seed}.npy", np.asarray(g)[order[:32]])
