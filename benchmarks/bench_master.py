#!/usr/bin/env python3
"""Benchmark: the co-simulation master against the plain-Python loop and fmpy's simple API.

Contenders, all on ``scenarios/paper.toml`` (noise-free, h = 0.1 ms), in one process:

``reference``  the sampled reference model (:mod:`tmr_cosim.reference_model`): same equations,
               same RK4 sub-steps, same semantics, no FMI.  The baseline.
``cosim``      the FMUs driven by our master (one set and one get per block per step), recording
               at the scenario's output interval.
``simple``     the same FMUs driven through fmpy's everyday API the simple way:
               ``FMU2Slave.setReal/getReal`` per connection, one variable at a time, in the
               same Gauss-Seidel order (no recording).

and, for the breakdown, ``master`` (our master with no-op FMI functions) and ``slaves`` (the
blocks' slave classes as in-process Python objects, no FMI).

Each contender runs ``--repeats`` times over ``--stop`` s (default 1 s = 10 000 steps; the
ratios do not depend on the length, the memory does not grow with it: results are streamed).
Printed: median wall time of the stepping loop, microseconds per communication step, the
ratios, a breakdown of the co-simulation's step (the master's bookkeeping with no-op FMI calls;
the price of one FMI call into a PythonFMU slave times the calls per step; the blocks' Python as
the remainder), and the peak memory (max RSS) of a child process running a whole scenario through the
CLI (``--memory-stop``, default 10 s, at two output intervals; ``--memory-stop 120`` for the full
run).

    python benchmarks/bench_master.py [--stop 1] [--repeats 5] [--memory-stop 10]
"""
from __future__ import annotations

import argparse
import importlib
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from tmr_cosim.build import ensure_built  # noqa: E402
from tmr_cosim.fmu import FMUCache  # noqa: E402
from tmr_cosim.master import Execution  # noqa: E402
from tmr_cosim.reference_model import LoopConfig, SampledLoop  # noqa: E402
from tmr_cosim.scenario import check, read  # noqa: E402


def run_reference(sc) -> float:
    loop = SampledLoop(LoopConfig.from_scenario(sc))
    t = time.perf_counter()
    loop.run()
    return time.perf_counter() - t


def run_cosim(sc, cache, out) -> float:
    checked = check(sc, cache)
    return Execution(checked, out, cache=cache, quiet=True).run().loop_time


def _initialized(sc, checked, cache, name, prefix):
    """Block ``name`` instantiated as ``prefix + name``, set up with its scenario parameters,
    through Initialization Mode (no inputs set: the benchmarks need no consistent start)."""
    inst = cache.instantiate(prefix + name, checked.paths[name])
    inst.setup(sc.experiment.start, sc.experiment.stop)
    inst.set_parameters(sc.block(name).parameters)
    inst.enter_initialization()
    inst.exit_initialization()
    return inst


def run_simple(sc, cache) -> float:
    """fmpy's FMU2Slave API, one setReal/getReal per connection and variable."""
    checked = check(sc, cache)
    insts = {name: _initialized(sc, checked, cache, name, "simple_") for name in checked.order}
    vr = {n: {p: v.vr for p, v in i.interface.variables.items()} for n, i in insts.items()}
    conns = {n: [(vr[c.dst][c.dst_port], c.src, vr[c.src][c.src_port])
                 for c in sc.connections if c.dst == n] for n in checked.order}
    outs = {n: sorted({c.src_port for c in sc.connections if c.src == n}) for n in checked.order}
    latest = {n: {vr[n][p]: insts[n].slave.getReal([vr[n][p]])[0] for p in outs[n]}
              for n in checked.order}
    h, t0, n_steps = sc.experiment.step, sc.experiment.start, sc.experiment.n_steps
    t = time.perf_counter()
    for k in range(n_steps):
        tk = t0 + k * h
        for name in checked.order:
            slave = insts[name].slave
            for dst_vr, src, src_vr in conns[name]:
                slave.setReal([dst_vr], [latest[src][src_vr]])
            slave.doStep(tk, h)
            for port in outs[name]:
                latest[name][vr[name][port]] = slave.getReal([vr[name][port]])[0]
    loop = time.perf_counter() - t
    for inst in insts.values():
        inst.terminate()
        inst.free()
    return loop


def _block_class(model: str):
    """The slave class of ``blocks/<model>.py``, imported into this process."""
    if str(ROOT / "blocks") not in sys.path:
        sys.path.insert(0, str(ROOT / "blocks"))
    return getattr(importlib.import_module(model), model)


def run_slaves_in_process(sc) -> float:
    """The blocks' slave classes (``blocks/*.py``) as plain Python objects, no FMI: a loop in
    the master's Gauss-Seidel order calls their ``set_real``, ``do_step`` and ``get_real`` with
    lists, as PythonFMU's bridge would.  The blocks' Python cost outside FMI (with this loop's
    own list building, a few us)."""
    checked = check(sc, FMUCache())
    slaves = {}
    for name in checked.order:
        slave = _block_class(checked.interfaces[name].model_name)(instance_name=name)
        for key, value in sc.block(name).parameters.items():
            setattr(slave, key, type(getattr(slave, key))(value))
        slave.setup_experiment(sc.experiment.start)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        slaves[name] = slave
    vr = {n: {p: v.vr for p, v in checked.interfaces[n].variables.items()} for n in slaves}
    latest = {n: {} for n in slaves}
    rows = []
    for name in checked.order:
        ins = [c for c in sc.connections if c.dst == name]
        outs = sorted({c.src_port for c in sc.connections if c.src == name})
        out_vrs = [vr[name][p] for p in outs]
        latest[name].update(zip(outs, slaves[name].get_real(out_vrs)))
        rows.append((slaves[name], [vr[name][c.dst_port] for c in ins],
                     [(latest[c.src], c.src_port) for c in ins], out_vrs, outs, latest[name]))
    h, t0 = sc.experiment.step, sc.experiment.start
    t = time.perf_counter()
    for k in range(sc.experiment.n_steps):
        tk = t0 + k * h
        for slave, in_vrs, srcs, out_vrs, outs, mine in rows:
            if in_vrs:
                slave.set_real(in_vrs, [src[port] for src, port in srcs])
            slave.do_step(tk, h)
            if out_vrs:
                mine.update(zip(outs, slave.get_real(out_vrs)))
    return time.perf_counter() - t


def _noop(*args):
    return 0


class _MasterOnly(Execution):
    """The master's own bookkeeping: the FMUs are instantiated and initialized as usual, then
    the FMI functions of the stepping loop are replaced by a Python no-op returning ok."""

    def _initialize(self):
        super()._initialize()
        for p in self.plans:
            p.set_real = p.get_real = p.do_step = _noop


def run_master_only(sc, cache, out) -> float:
    return _MasterOnly(check(sc, cache), out, cache=cache, quiet=True).run().loop_time


def calls_per_step(sc, cache, out) -> int:
    """fmi2SetReal + fmi2DoStep + fmi2GetReal calls of one communication step of our master."""
    checked = check(sc, cache)
    ex = Execution(checked, out, cache=cache, quiet=True)
    ex._instantiate()
    try:
        return sum((p.n_in > 0) + 1 + (p.n_link > 0) for p in ex.plans)
    finally:
        ex._free()


def per_call_us(fn, args, calls, repeats=5) -> float:
    """Median over ``repeats`` runs of the us per ``fn(*args)`` in a loop of ``calls``."""
    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(calls):
            fn(*args)
        runs.append((time.perf_counter() - t) / calls)
    return 1e6 * statistics.median(runs)


def fmi_call_price(sc, cache, calls=20000) -> float:
    """Median us of one ``fmi2GetReal`` of no variables into each block of the scenario, through
    the master's raw (cffi) functions: the fixed price of crossing into a PythonFMU slave and
    back (cffi, PythonFMU's C++ bridge, and a Python ``get_real`` that returns ``[]``)."""
    checked = check(sc, cache)
    prices = []
    for name in checked.order:
        inst = _initialized(sc, checked, cache, name, "price_")
        buf = inst.real_buffers([])
        prices.append(per_call_us(inst._get_real, (inst.component, buf.vrs, 0, buf.values),
                                  calls))
        inst.terminate()
        inst.free()
    return statistics.median(prices)


def price_parts(cache, calls=200000) -> tuple:
    """us of (a cffi call of ``fmi2GetTypesPlatform``, plain C in every FMU; the Python
    ``get_real([])`` of a block, on an in-process instance of the Noise slave class): the
    parts of :func:`fmi_call_price` that are not PythonFMU's C++ bridge."""
    from cffi import FFI
    inst = cache.instantiate("price_parts", ROOT / "fmus" / "Noise.fmu")
    ffi = FFI()
    ffi.cdef("const char *fmi2GetTypesPlatform(void);")
    platform_fn = ffi.dlopen(inst.slave.dll._name).fmi2GetTypesPlatform
    slave = _block_class("Noise")(instance_name="price_parts")
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    prices = per_call_us(platform_fn, (), calls), per_call_us(slave.get_real, ([],), calls)
    inst.free()
    return prices


def python_call_price(calls=200000) -> float:
    """us of calling the no-op of :class:`_MasterOnly` with four arguments."""
    return per_call_us(_noop, (None, None, 0, None), calls)


def peak_memory_mb(stop: float, interval: float) -> float:
    """Max RSS of a child ``tmr-cosim run`` of the paper scenario, MB."""
    with tempfile.TemporaryDirectory() as tmp:
        code = ("import resource, sys; from tmr_cosim.cli import main; "
                f"rc = main(['run', {str(ROOT / 'scenarios' / 'paper.toml')!r}, '--stop-time', "
                f"'{stop}', '--output-interval', '{interval}', '--out', {tmp!r}, '--quiet', "
                "'--no-plots']); "
                "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); sys.exit(rc)")
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           cwd=ROOT)
        if r.returncode != 0:
            raise RuntimeError(r.stderr)
        return int(r.stdout.strip().splitlines()[-1]) / 1024.0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=1.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--memory-stop", type=float, default=10.0,
                    help="simulated seconds of the memory runs (120 for the full run)")
    ap.add_argument("--skip-memory", action="store_true")
    args = ap.parse_args()

    ensure_built(quiet=True)
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=args.stop)
    steps = sc.experiment.n_steps
    cache = FMUCache()
    times = {"reference": [], "cosim": [], "simple": [], "master": [], "slaves": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):  # interleaved, so that drifts in machine load hit all
            times["reference"].append(run_reference(sc))
            times["cosim"].append(run_cosim(sc, cache, Path(tmp) / f"run{i}"))
            times["simple"].append(run_simple(sc, cache))
            times["master"].append(run_master_only(sc, cache, Path(tmp) / f"master{i}"))
            times["slaves"].append(run_slaves_in_process(sc))
        n_calls = calls_per_step(sc, cache, Path(tmp) / "calls")
    price = fmi_call_price(sc, cache)
    noop = python_call_price()
    c_call, py_get = price_parts(cache)
    cache.cleanup()
    med = {k: statistics.median(v) for k, v in times.items()}

    print(f"# tmr-cosim master benchmark, {time.strftime('%Y-%m-%d')}, "
          f"{platform.processor() or platform.machine()}, Python {platform.python_version()}")
    print(f"# paper.toml, h = {sc.experiment.step:g} s, {args.stop:g} s simulated = {steps} "
          f"steps, {args.repeats} runs each, medians of the stepping loop")
    print(f"{'contender':<12}{'median [s]':>12}{'us/step':>10}{'min..max [s]':>20}")
    for k in ("reference", "cosim", "simple"):
        print(f"{k:<12}{med[k]:>12.3f}{1e6 * med[k] / steps:>10.1f}"
              f"{min(times[k]):>10.3f}..{max(times[k]):.3f}")
    ratios = [c / r for c, r in zip(times["cosim"], times["reference"])]
    speedups = [s / c for s, c in zip(times["simple"], times["cosim"])]
    print(f"cosim / reference = {med['cosim'] / med['reference']:.2f} "
          f"(per-run ratios median {statistics.median(ratios):.2f}; target <= 2)")
    print(f"simple / cosim    = {med['simple'] / med['cosim']:.2f} "
          f"(per-run ratios median {statistics.median(speedups):.2f}; target >= 3)")
    print(f"projected 120 s run at this step: cosim {1.2e6 * med['cosim'] / steps:.0f} s, "
          f"reference {1.2e6 * med['reference'] / steps:.0f} s")

    us = {k: 1e6 * v / steps for k, v in med.items()}
    master = us["master"] - n_calls * noop
    fmi = n_calls * price
    blocks = us["cosim"] - master - fmi
    print("# breakdown of one cosim step (us; the blocks' part is the remainder)")
    print(f"master's bookkeeping (FMI calls replaced by no-ops){master:>14.1f}")
    print(f"FMI calls: {n_calls} per step x {price:.2f} us (fmi2GetReal of nothing){fmi:>10.1f}")
    print(f"  one call = cffi {c_call:.2f} + PythonFMU's C++ bridge "
          f"{price - c_call - py_get:.2f} + the slave's get_real([]) {py_get:.2f}")
    print(f"blocks' Python: arithmetic + FMU adapters (remainder){blocks:>12.1f}"
          f"   (reference, all of it: {us['reference']:.1f})")
    print(f"  the same slave classes in process, no FMI (contender 'slaves'){us['slaves']:>6.1f}"
          f"   (the rest, {blocks - us['slaves']:.1f}, appears only behind the FMI bridge)")
    floor = us["reference"] + fmi
    print(f"floor with this FMI call price: reference + FMI calls = {floor:.1f} us/step, "
          f"ratio {floor / us['reference']:.2f} if master and adapters cost nothing")
    if not args.skip_memory:
        for interval in (1e-2, sc.experiment.step):
            mb = peak_memory_mb(args.memory_stop, interval)
            rows = round(args.memory_stop / interval) + 1
            print(f"peak memory (max RSS), {args.memory_stop:g} s run, output interval "
                  f"{interval:g} s ({rows} rows): {mb:.0f} MB (target < 300 MB)")


if __name__ == "__main__":
    main()
