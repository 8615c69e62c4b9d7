#!/usr/bin/env python3
"""Benchmark: the co-simulation master against the plain-Python loop and fmpy's simple API.

Contenders, all on ``scenarios/paper.toml`` (noise-free, h = 0.1 ms), on the compiled math
core where the build made one (docs/speed.md), in one process unless said:

``reference_pure``  the sampled reference model (:mod:`tmr_cosim.reference_model`): same
               equations, same RK4 sub-steps, same semantics, no FMI, on the pure-Python core
               (a child process with ``TMR_PURE_PYTHON=1``).  The baseline.
``cosim_pure`` the co-simulation below with the FMUs' pure-Python core (a child process, the
               same variable).
``reference``  the reference model on the compiled core (a child process).
``cosim``      the FMUs (with the project's runtime, tmr-fmi2) driven by our master (one set and
               one get per block per step), recording at the scenario's output interval, with
               the scenario's input interpolation (linear).
``held``       the same with ``input_interpolation = "none"``: what interpolation costs;
               ``reference_held`` is the reference model with held inputs.  The FMUs with
               PythonFMU's binary cannot interpolate: ``stock`` is a held-input loop.
``stock``      the same, with FMUs built with PythonFMU 0.7.0's stock binary instead
               (``build --runtime stock``), each run in a child process (the two runtimes'
               slave modules must not share a process), interleaved with the others.
``simple``     the tmr-fmi2 FMUs driven through fmpy's everyday API the simple way:
               ``FMU2Slave.setReal/getReal`` per connection, one variable at a time, in the
               same Gauss-Seidel order (no recording).

The master steps in its compiled kernel (``_tmr_stepper``, C, the GIL held through the FMI
calls); ``fmi2GetReal`` of one output of each block is timed both as the kernel makes it and
through cffi (as the master's Python loop makes it without the kernel) and split into cffi (a
call of the plain-C ``fmi2GetTypesPlatform``), the slave's Python (the same read in process:
the accessor tmr-fmi2 calls; ``get_real([vr])`` for the stock binary) and the runtime in
between, for both runtimes.

Each contender runs ``--repeats`` times over ``--stop`` s (default 1 s = 10 000 steps; the
ratios do not depend on the length, the memory does not grow with it: results are streamed).
Printed: median wall time of the stepping loop, microseconds per communication step, the
ratios, a breakdown of the co-simulation's step (the master's bookkeeping with no-op FMI calls;
the price of one FMI call into a PythonFMU slave times the calls per step; the blocks' Python as
the remainder), and the peak memory (max RSS) of a child process running a whole scenario through the
CLI (``--memory-stop``, default 10 s, at two output intervals; ``--memory-stop 120`` for the full
run).

    python benchmarks/bench_master.py [--stop 1] [--repeats 5] [--memory-stop 10] [--no-stock]
"""
from __future__ import annotations

import argparse
import importlib
import json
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
from tmr_cosim.locations import fmu_dir as _fmu_dir  # noqa: E402
from tmr_cosim.fmu import FMUCache  # noqa: E402
from tmr_cosim.master import Execution  # noqa: E402
from tmr_cosim.reference_model import LoopConfig, SampledLoop  # noqa: E402
from tmr_cosim.load import read  # noqa: E402
from tmr_cosim.scenario import check


def run_reference(sc) -> float:
    loop = SampledLoop(LoopConfig.from_scenario(sc))
    t = time.perf_counter()
    loop.run()
    return time.perf_counter() - t


def run_cosim(sc, cache, out, fmu_dir=None) -> float:
    checked = check(sc, cache, fmu_dir)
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


def calls_per_step(sc, cache, out) -> int:
    """fmi2SetReal + fmi2DoStep + fmi2GetReal calls of one communication step of our master."""
    checked = check(sc, cache)
    ex = Execution(checked, out, cache=cache, quiet=True)
    ex._instantiate()
    try:
        ex.algorithm.setup(ex.instances, ex.metrics.watched())
        return sum((p.n_in > 0) + 1 + (p.n_link > 0) for p in ex.algorithm.blocks)
    finally:
        ex._free()


def _bench_calls():
    """``_bench_calls`` (bench_calls.c beside this script), compiled once into the cache."""
    import hashlib
    import importlib.util
    import shutil
    import sysconfig

    from tmr_cosim import runtime

    source = Path(__file__).with_name("bench_calls.c")
    key = hashlib.sha256(source.read_bytes() + sys.version.encode()).hexdigest()[:16]
    target = runtime.cache_dir() / f"_bench_calls-{key}{sysconfig.get_config_var('EXT_SUFFIX')}"
    if not target.is_file():
        target.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
            shutil.copyfile(source, Path(tmp) / source.name)
            out = runtime._compile(Path(tmp), source.name, target.name, "bench_calls.c",
                                   "bench", [], [])
            out.replace(target)
    spec = importlib.util.spec_from_file_location("_bench_calls", target)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def per_call_us(fn, args, calls, repeats=5) -> float:
    """Median over ``repeats`` runs of the us per ``fn(*args)`` in a loop of ``calls``."""
    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(calls):
            fn(*args)
        runs.append((time.perf_counter() - t) / calls)
    return 1e6 * statistics.median(runs)


def _first_output(inst) -> str:
    return next(n for n, v in inst.interface.variables.items() if v.causality == "output")


def fmi_call_price(sc, cache, fmu_dir=None, calls=20000) -> float:
    """Median over the scenario's blocks of the us of one ``fmi2GetReal`` of one output,
    through the master's raw (cffi) functions: cffi, the runtime, the slave's Python."""
    checked = check(sc, cache, fmu_dir)
    prices = []
    for name in checked.order:
        inst = _initialized(sc, checked, cache, name, "price_")
        buf = inst.real_buffers([_first_output(inst)])
        prices.append(per_call_us(inst._get_real, (inst.component, buf.vrs, 1, buf.values),
                                  calls))
        inst.terminate()
        inst.free()
    return statistics.median(prices)


def cffi_call_price(cache, fmu_dir=None, calls=200000) -> float:
    """us of a cffi call of ``fmi2GetTypesPlatform`` (plain C in every FMU)."""
    from cffi import FFI

    ffi = FFI()
    ffi.cdef("const char *fmi2GetTypesPlatform(void);")
    inst = cache.instantiate("price_cffi", Path(fmu_dir or _fmu_dir()) / "Noise.fmu")
    platform_fn = ffi.dlopen(inst.slave.dll._name).fmi2GetTypesPlatform
    price = per_call_us(platform_fn, (), calls)
    inst.free()
    return price


def slave_read_price(sc, runtime: str, calls=200000) -> float:
    """Median over the blocks of the us of the slave's own Python for one read of one output,
    on in-process instances: the accessor that tmr-fmi2 calls, or ``get_real([vr])`` as
    PythonFMU's binary calls it (with a new list of value references every call)."""
    checked = check(sc, FMUCache())
    prices = []
    for name in checked.order:
        iface = checked.interfaces[name]
        slave = _block_class(iface.model_name)(instance_name=name)
        slave.setup_experiment(0.0)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        vr = next(v.vr for v in iface.variables.values() if v.causality == "output")
        if runtime == "tmr":
            prices.append(per_call_us(slave._tmr_real_getter((vr,)), (), calls))
        else:
            prices.append(per_call_us(lambda: slave.get_real([vr]), (), calls))
    return statistics.median(prices)


def kernel_call_price(sc, cache, fmu_dir=None, calls=50000) -> float:
    """Median over the blocks of the us of one ``fmi2GetReal`` of one output made by the
    master's compiled stepping kernel (C, the GIL held, no cffi): runtime and slave."""
    from tmr_cosim import runtime
    from tmr_cosim.fmu import address

    try:
        module = _bench_calls()
    except runtime.RuntimeUnavailable:
        return float("nan")
    checked = check(sc, cache, fmu_dir)
    prices = []
    for name in checked.order:
        inst = _initialized(sc, checked, cache, name, "kprice_")
        buf = inst.real_buffers([_first_output(inst)])
        args = (address(inst._get_real), address(inst.component), address(buf.vrs),
                address(buf.values), 1, calls)
        prices.append(per_call_us(module.repeat_get, args, 1) / calls)
        inst.terminate()
        inst.free()
    return statistics.median(prices)


def stock_child(what: str, fmu_dir: Path, stop: float, pure: bool = False) -> dict:
    """Runs this script as a child on the FMUs of ``fmu_dir`` (the stock ones, or with the
    pure-Python core: ``TMR_PURE_PYTHON=1``); returns what it printed (JSON)."""
    import os

    env = dict(os.environ, TMR_PURE_PYTHON="1") if pure else None
    r = subprocess.run([sys.executable, __file__, "--child", what, "--fmu-dir", str(fmu_dir),
                        "--stop", str(stop)], capture_output=True, text=True, cwd=ROOT, env=env)
    if r.returncode != 0 and not r.stdout.strip():
        raise RuntimeError(f"stock child {what} failed: {r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def child_main(what: str, fmu_dir: Path, stop: float) -> None:
    """One measurement on the FMUs in ``fmu_dir``, printed as JSON; then ``os._exit``, since
    PythonFMU's stock binary may crash the interpreter's teardown (the reason for tmr-fmi2)."""
    import os

    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=stop)
    cache = FMUCache()
    with tempfile.TemporaryDirectory() as tmp:
        if what == "cosim":
            out = {"loop": run_cosim(sc, cache, Path(tmp) / "run", fmu_dir)}
        elif what.startswith("reference"):
            import tmr_core

            held = sc.with_overrides(input_interpolation="none")
            out = {"loop": run_reference(held if what == "reference_held" else sc),
                   "core": tmr_core.core()}
        else:
            out = {"price": fmi_call_price(sc, cache, fmu_dir),
                   "cffi": cffi_call_price(cache, fmu_dir),
                   "kernel": kernel_call_price(sc, cache, fmu_dir)}
    print(json.dumps(out), flush=True)
    os._exit(0)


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
    ap.add_argument("--no-stock", action="store_true",
                    help="leave out the contenders with PythonFMU's stock binary")
    ap.add_argument("--child", choices=["cosim", "price", "reference", "reference_held"],
                    help=argparse.SUPPRESS)
    ap.add_argument("--fmu-dir", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child_main(args.child, Path(args.fmu_dir), args.stop)

    ensure_built(quiet=True, runtime="tmr")
    sc = read(ROOT / "scenarios" / "paper.toml").with_overrides(stop=args.stop)
    steps = sc.experiment.n_steps
    cache = FMUCache()
    names = ["reference_pure", "cosim_pure", "reference", "cosim", "reference_held", "held",
             "simple"]
    with_stock = not args.no_stock
    if with_stock:
        names.insert(2, "stock")
    times = {k: [] for k in names}
    with tempfile.TemporaryDirectory() as tmp:
        stock_dir = Path(tmp) / "stock_fmus"
        if with_stock:
            ensure_built(dest=stock_dir, quiet=True, runtime="stock")
        for i in range(args.repeats):  # interleaved, so that drifts in machine load hit all
            times["reference_pure"].append(
                stock_child("reference", _fmu_dir(), args.stop, pure=True)["loop"])
            times["cosim_pure"].append(
                stock_child("cosim", _fmu_dir(), args.stop, pure=True)["loop"])
            child = stock_child("reference", _fmu_dir(), args.stop)
            times["reference"].append(child["loop"])
            core = child["core"]
            times["reference_held"].append(
                stock_child("reference_held", _fmu_dir(), args.stop)["loop"])
            times["cosim"].append(run_cosim(sc, cache, Path(tmp) / f"run{i}"))
            times["held"].append(run_cosim(sc.with_overrides(input_interpolation="none"), cache,
                                           Path(tmp) / f"held{i}"))
            if with_stock:
                times["stock"].append(stock_child("cosim", stock_dir, args.stop)["loop"])
            times["simple"].append(run_simple(sc, cache))
        n_calls = calls_per_step(sc, cache, Path(tmp) / "calls")
        price = {"tmr": fmi_call_price(sc, cache)}
        c_call = {"tmr": cffi_call_price(cache)}
        k_price = {"tmr": kernel_call_price(sc, cache)}
        if with_stock:
            child = stock_child("price", stock_dir, args.stop)
            price["stock"], c_call["stock"] = child["price"], child["cffi"]
            k_price["stock"] = child["kernel"]
    py_read = {k: slave_read_price(sc, k) for k in price}
    cache.cleanup()
    med = {k: statistics.median(v) for k, v in times.items()}

    print(f"# tmr-cosim master benchmark, {time.strftime('%Y-%m-%d')}, "
          f"{platform.processor() or platform.machine()}, Python {platform.python_version()}")
    print(f"# the math core: {core} (the references run in child processes; *_pure: with "
          "TMR_PURE_PYTHON=1, the FMUs' core too)")
    print(f"# paper.toml, h = {sc.experiment.step:g} s, {args.stop:g} s simulated = {steps} "
          f"steps, {args.repeats} runs each, medians of the stepping loop")
    print(f"{'contender':<15}{'median [s]':>12}{'us/step':>10}{'min..max [s]':>20}")
    for k in names:
        print(f"{k:<15}{med[k]:>12.3f}{1e6 * med[k] / steps:>10.1f}"
              f"{min(times[k]):>10.3f}..{max(times[k]):.3f}")

    def ratio(a, b, label, target):
        per_run = statistics.median([x / y for x, y in zip(times[a], times[b])])
        print(f"{label:<22}= {med[a] / med[b]:.2f} (per-run ratios median {per_run:.2f}; "
              f"{target})")

    ratio("cosim", "reference_pure", "cosim / ref. (pure)", "the compiled FMUs against the "
          "plain-Python loop on the pure core; target <= 0.25")
    ratio("cosim_pure", "reference_pure", "cosim / ref., pure", "both on the pure core")
    ratio("cosim", "reference", "cosim / reference", f"both on the {core} core")
    ratio("reference", "reference_pure", "reference comp./pure", "the core compiled, no FMI")
    ratio("held", "reference_held", "held / reference", "held inputs")
    ratio("cosim", "held", "cosim / held", "input interpolation's cost; target <= 1.10")
    ratio("reference", "reference_held", "reference lin./held", "the same cost in plain Python")
    if with_stock:
        ratio("stock", "reference_held", "stock / reference", "PythonFMU's binary, held inputs")
        ratio("stock", "held", "stock / held", "what tmr-fmi2 gains, both held")
    ratio("simple", "cosim", "simple / cosim", "target >= 3")
    print(f"projected 120 s run at this step: cosim {1.2e6 * med['cosim'] / steps:.0f} s "
          f"(pure core {1.2e6 * med['cosim_pure'] / steps:.0f} s), reference "
          f"{1.2e6 * med['reference'] / steps:.0f} s (pure core "
          f"{1.2e6 * med['reference_pure'] / steps:.0f} s)")

    print("# one fmi2GetReal of one output (median over the blocks, us): made by the C kernel "
          "(runtime + slave) and through cffi (cffi + runtime + slave)")
    print(f"{'runtime':<30}{'kernel':>8}{'cffi path':>10}{'cffi':>7}{'slave':>7}"
          f"{'runtime share':>15}")
    for k, label in (("tmr", "tmr-fmi2"), ("stock", "PythonFMU 0.7.0 stock binary")):
        if k in price:
            share = k_price[k] - py_read[k]
            print(f"{label:<30}{k_price[k]:>8.2f}{price[k]:>10.2f}{c_call[k]:>7.2f}"
                  f"{py_read[k]:>7.2f}{share:>15.2f}")
    print(f"tmr-fmi2's share per call: {k_price['tmr'] - py_read['tmr']:.2f} us in the kernel, "
          f"{price['tmr'] - c_call['tmr'] - py_read['tmr']:.2f} us behind cffi (target <= 0.5)")
    us = {k: 1e6 * v / steps for k, v in med.items()}
    crossing = n_calls * (k_price["tmr"] - py_read["tmr"])
    print(f"# one cosim step: {us['cosim']:.1f} us = the reference's {us['reference']:.1f} + "
          f"{us['cosim'] - us['reference']:.1f}; of these, {n_calls} FMI crossings x "
          f"{k_price['tmr'] - py_read['tmr']:.2f} = {crossing:.1f} us in tmr-fmi2, the rest in "
          "the blocks' adapters and the master's loop")
    if not args.skip_memory:
        for interval in (1e-2, sc.experiment.step):
            mb = peak_memory_mb(args.memory_stop, interval)
            rows = round(args.memory_stop / interval) + 1
            print(f"peak memory (max RSS), {args.memory_stop:g} s run, output interval "
                  f"{interval:g} s ({rows} rows): {mb:.0f} MB (target < 300 MB)")


if __name__ == "__main__":
    main()
