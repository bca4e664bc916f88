"""Which kernels of a multi-rate body step take the time (issue 12 §1, the GPU's per-kernel view).

``experiments/profile_body_step.py`` times variants with one part of the sub-step removed; this
script measures the kernels themselves. It runs the same program (a ``lax.scan`` of ``--steps``
body steps of a config, ``vmap``ped over P mid-gait states) under ``jax.profiler.trace``, reads
the device's kernel events back with ``jax.profiler.ProfileData``, and sums their durations by
kernel name. Each name is then looked up in the compiled HLO of that program (a fusion's name is
its kernel's) and attributed to the innermost jaxgait/ or mjx/ function of its stack frame
(:func:`profile_step.count_kernels`'s rule), so the table says which source line costs what:

    python experiments/trace_body_step.py --config experiments/configs/default_gpu_scale_unroll.toml \\
        --batch 4096 --out trace_4096.json

Times are µs per body step of the whole batch (the trace's total over ``--repeats`` timed scans,
divided by their body steps), on the device that ran them. On a GPU the kernels' times sum to
what the untraced program takes (537 against 530 µs per body step at batch 4096 on one H200,
docs/benchmarks.md). On the CPU the events are XLA's thunks, which the same table reads, but the
tracer's cost per thunk swamps them (6.0 ms per body step traced at batch 64 against 0.9 ms
untraced on the 2-core EPYC): there the table ranks, it does not measure.
"""
from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402

import profile_body_step as pb  # noqa: E402
import profile_step as ps  # noqa: E402
from jaxgait.io import machine_name  # noqa: E402


def instruction_sources(hlo: str) -> dict[str, str]:
    """HLO instruction name -> its owner (innermost project / MJX frame) for every instruction of
    a compiled module's non-fusion computations (a fusion's name is its kernel's name)."""
    chain = ps._frames(hlo)
    fusion_roots = {}
    cur = None
    for line in hlo.splitlines():
        s = line.strip()
        if s.endswith("{") and "->" in s and "=" not in s.split("(")[0]:
            cur = s.split()[1 if s.startswith("ENTRY") else 0].lstrip("%")
        elif s.startswith("ROOT") and cur is not None:
            m = re.search(r"stack_frame_id=(\d+)", s)
            if m:
                fusion_roots[cur] = int(m.group(1))
    out = {}
    for line in hlo.splitlines():
        m = re.match(r"\s*(?:ROOT )?%?([\w.\-]+) = ", line)
        if not m:
            continue
        fid = re.search(r"stack_frame_id=(\d+)", line)
        if fid:
            f = int(fid.group(1))
        else:
            c = re.search(r"calls=%?([\w.\-]+)", line)
            f = fusion_roots.get(c.group(1)) if c else None
        out[m.group(1)] = ps._owner(chain(f)) if f else "?"
    return out


def kernel_events(trace_dir: str) -> Counter:
    """Kernel name -> total duration (ns) over the device planes of the trace in ``trace_dir``
    (the host's XLA thunks on the CPU)."""
    from jax.profiler import ProfileData
    files = sorted(Path(trace_dir).rglob("*.xplane.pb"))
    if not files:
        raise RuntimeError(f"no .xplane.pb under {trace_dir}")
    total = Counter()
    kernel_events.lines = Counter()
    for f in files:
        data = ProfileData.from_file(str(f))
        planes = [p for p in data.planes if p.name.startswith("/device:")] or \
                 [p for p in data.planes if p.name.startswith("/host:CPU")]
        for plane in planes:
            for line in plane.lines:
                if plane.name.startswith("/device:") and "stream" not in line.name.lower() \
                        and "kernel" not in line.name.lower():
                    continue                       # XLA op / module summary lines repeat the kernels
                kernel_events.lines[f"{plane.name} | {line.name}"] += 1
                for ev in line.events:
                    if not plane.name.startswith("/device:") and \
                            (ev.name.startswith("$") or ev.name.startswith("ThunkExecutor")):
                        continue                   # the host's Python frames and thunk-executor spans
                    total[ev.name] += ev.duration_ns
    return total


def trace(sim, cfg, P: int, steps: int, warmup: int, repeats: int, variant: str = "full",
          hlo_out: str | None = None) -> dict:
    _, params, states = ps.batch_states(sim, cfg, P, warmup)
    compiled = pb.compiled_scan(sim, variant, params, states, steps)    # profile_body_step's program
    hlo = compiled.as_text()                 # the program that runs below: its names are the kernels'
    if hlo_out:
        Path(hlo_out).write_text(hlo)

    def run():
        return compiled(params, states)
    for _ in range(2):
        jax.block_until_ready(run())
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        with jax.profiler.trace(d):
            for _ in range(repeats):
                jax.block_until_ready(run())
        wall = time.perf_counter() - t0
        ev = kernel_events(d)
    src = instruction_sources(hlo)
    n_body = steps * repeats
    by_kernel = {k: v / n_body / 1e3 for k, v in ev.most_common()}
    by_source = defaultdict(float)
    def owner(k):                  # kernels are named after their HLO instruction, "." -> "_"
        for name in (k, re.sub(r"_(\d+)$", r".\1", k), re.sub(r"_(\d+)$", "", k)):
            if name in src:
                return src[name]
        return "?"
    for k, us in by_kernel.items():
        by_source[owner(k)] += us
    return {"batch": P, "steps": steps, "repeats": repeats, "variant": variant,
            "wall_us_per_body_step": wall / n_body * 1e6,
            "kernel_us_per_body_step": sum(by_kernel.values()),
            "kernels_seen": len(by_kernel), "trace_lines": dict(kernel_events.lines),
            "by_source": dict(sorted(by_source.items(), key=lambda kv: -kv[1])),
            "top_kernels": {k: {"us": us, "source": owner(k)} for k, us in list(by_kernel.items())[:60]}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=50, help="body steps per scan")
    ap.add_argument("--repeats", type=int, default=3, help="scans inside the trace")
    ap.add_argument("--warmup", type=int, default=400)
    ap.add_argument("--variant", default="full", choices=pb.VARIANTS)
    ap.add_argument("--out", default=None)
    ap.add_argument("--hlo-out", default=None, help="write the traced program's compiled HLO text here")
    args = ap.parse_args(argv)
    if args.batch < 1 or args.steps < 1 or args.repeats < 1 or args.warmup < 0:
        ap.error("--batch, --steps and --repeats must be >= 1, --warmup >= 0")
    cfg, sim = pb.load(ap, args.config)
    dev = jax.devices()[0]
    row = trace(sim, cfg, args.batch, args.steps, args.warmup, args.repeats, args.variant, args.hlo_out)
    row["meta"] = {"device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}", "machine": machine_name(),
                   "config": args.config, "jax": jax.__version__,
                   "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    print(f"# {row['meta']}\nbatch {row['batch']}: wall {row['wall_us_per_body_step']:.1f} µs per body step, "
          f"kernels {row['kernel_us_per_body_step']:.1f} µs ({row['kernels_seen']} distinct)")
    for s, us in list(row["by_source"].items())[:30]:
        print(f"  {us:8.1f} µs  {s}")
    print("top kernels:")
    for k, v in list(row["top_kernels"].items())[:30]:
        print(f"  {v['us']:8.2f} µs  {k}  ({v['source']})")
    if args.out:
        from jaxgait.io import atomic_write_json
        atomic_write_json(args.out, row)
    return row


if __name__ == "__main__":
    main()
