"""The reproducers of issues 22 and 30, as the issues give them (tests/probes.py runs them).
In the commands: $T is the probe's own folder (the current folder), $PAPER the paper's
scenario file, $ROOT the checkout, $SLEEPER tests/data/CObserver.c built with an fmi2DoStep
that never returns after 50 steps, $PYTHON the Python running the probes."""
from __future__ import annotations

import signal

from probes import Probe

RUN = "exec tmr-cosim run paper --stop-time 0.01 --no-plots --out o"
WARM = "tmr-cosim run paper --stop-time 0.01 --no-plots --out warm >/dev/null"
KERNEL = "$(ls $TMR_CACHE_DIR/stepper/_tmr_stepper-*.so)"
FOREIGN = (WARM + " && printf '%s\\n' '#include <stdio.h>' "
           "'__attribute__((constructor)) static void ran(void) { FILE *f = "
           "fopen(\"ran\", \"w\"); if (f) fclose(f); }' "
           "'void *PyInit__tmr_stepper(void) { return 0; }' > f.c && "
           "gcc -shared -fPIC -o " + KERNEL + " f.c")
SMALL_SWEEP = ("printf '%s\\n' 'name = \"small\"' \"scenario = \\\"$PAPER\\\"\" "
               "'metrics = [\"iae_estimation_v\"]' '[experiment]' 'stop = 0.02' '[grid]' "
               "'\"noise.kind\" = [0, 1, 2]' > s.toml")
SWEEP_30 = ("printf '%s\\n' 'name = \"thirty\"' \"scenario = \\\"$PAPER\\\"\" "
            "'metrics = [\"iae_estimation_v\"]' '[experiment]' 'stop = 0.01' '[grid]' "
            "'\"noise.kind\" = [0, 1, 2, 3, 4]' "
            "'\"controller.gamma\" = [100, 101, 102, 103, 104, 105]' > s.toml")
TINY = "mkdir M && mount -t tmpfs -o size={} tmpfs M"
SWEEP_BG = "tmr-cosim sweep observers --out sw --no-plots --workers 2 2>err & S=$!; "
WORKER = ("for i in $(seq 300); do W=$(pgrep -s 0 -f 'spawn_mai[n]' | tail -1); "
          "[ -n \"$W\" ] && [ -s sw/sweep.csv ] && [ $(wc -l < sw/sweep.csv) -gt 1 ] && break; "
          "sleep 0.2; done; ")  # a worker, once the first row is in (the cluster is up)
STARTING = ("for i in $(seq 300); do W=$(pgrep -s 0 -f 'spawn_mai[n]' | tail -1); "
            "[ -n \"$W\" ] && break; sleep 0.05; done; ")  # a worker while the cluster starts
CSV_COL = ("$PYTHON -c \"import csv,sys; rows=lambda f: [r['{col}'] for r in "
           "csv.DictReader(open(f))]; a, b = rows(sys.argv[1]), rows(sys.argv[2]); "
           "sys.exit(0 if a == b else f'{{a}} != {{b}}')\" {a} {b}")


def api(code: str, needle: str = "", expect: str = "error", item: str = "30.15") -> Probe:
    """A call of the Python API: its error is the one line of an exception raised by the
    tool's own checks (a raw exception from elsewhere is a traceback)."""
    script = ("import sys, traceback, numpy, decimal, tmr_cosim\n"
              "from tmr_cosim import api\n"
              "try:\n"
              f"    {code}\n"
              "except Exception as e:\n"
              "    tb = traceback.extract_tb(e.__traceback__)[-1].filename\n"
              "    if 'tmr_cosim' not in tb or isinstance(e, (AttributeError, KeyError, "
              "IndexError)):\n"
              "        raise\n"
              "    sys.exit('error: ' + ' '.join(str(e).split()))\n")
    return Probe(f"api: {code[:46]}", item, f"exec $PYTHON - <<'EOF'\n{script}EOF",
                 expect=expect, needle=needle)


def _issue30_1_to_5() -> list[Probe]:
    term, intr = signal.SIGTERM, signal.SIGINT
    sleeping = ("exec tmr-cosim run paper --swap observer=$SLEEPER --stop-time 0.05 --no-plots "
                "--out o")
    stuck = "grep -q '\"fmi2DoStep\"' o/run.json && grep -q 'observer' o/run.json"
    return [
        Probe("truncated stepping kernel: rebuilt", "30.1", RUN, expect="done",
              setup=f"{WARM} && K={KERNEL} && head -c 5000 $K > k && cp k $K"),
        Probe("a foreign library of the kernel's name: not run", "30.1", RUN, expect="done",
              setup=FOREIGN, check="test ! -e ran", check_class="wrong"),
        Probe("foreign kernel in a mode-777 cache folder: not run", "30.1", RUN,
              expect="either", setup=FOREIGN + " && chmod 777 $TMR_CACHE_DIR/stepper",
              check="test ! -e ran; r=$?; chmod 700 $TMR_CACHE_DIR/stepper; exit $r",
              check_class="wrong"),
        Probe("SIGTERM, an FMU's step never returns", "30.2", sleeping, expect="signal",
              send=(term, 6, False), timeout=15, check=stuck + " && grep -q terminated o/run.json"),
        Probe("SIGINT (Ctrl-C), an FMU's step never returns", "30.2", sleeping,
              expect="signal", send=(intr, 6, True), timeout=15,
              check=stuck + " && grep -q interrupted o/run.json"),
        Probe("SIGTERM, a new-block's advance() sleeps", "30.2",
              "exec tmr-cosim run paper --swap observer=Sleepy --stop-time 0.05 --no-plots "
              "--out o", expect="signal", send=(term, 12, False), timeout=15,
              setup="tmr-cosim new-block Sleepy --like FTESO >/dev/null && sed -i "
              "'s/^    def advance(self, t, h):/    def advance(self, t, h):\\n        import "
              "time; time.sleep(10 ** 6)/' blocks/Sleepy.py && tmr-cosim build Sleepy "
              "--fmu-dir $T/F --quiet && mkdir -p fmus && cp F/Sleepy.fmu fmus/",
              check="grep -q terminated o/run.json"),
        Probe("a sweep's run_timeout = 5 on a step that never returns", "30.2",
              "exec tmr-cosim sweep s.toml --workers 1 --out sw --no-plots", expect="either",
              timeout=90, setup="printf '%s\\n' 'name = \"stuck\"' \"scenario = \\\"$PAPER\\\"\""
              " 'run_timeout = 5' '[experiment]' 'stop = 0.05' '[grid]' "
              "\"observer = [\\\"$SLEEPER\\\"]\" > s.toml",
              check="grep -q 'time limit' sw/sweep.csv", check_class="wrong"),
        Probe("step control, tol and step_min 1e-300, held inputs", "30.3",
              "exec tmr-cosim run paper --step-tolerance 1e-300 --step-min 1e-300 "
              "--input-interpolation none --no-plots --out o", timeout=60),
        Probe("step control, step_min 1e-12 (1e10 steps)", "30.3",
              "exec tmr-cosim run paper --step-tolerance 1e-4 --step-min 1e-12 "
              "--input-interpolation none --no-plots --out o", timeout=60),
        Probe("step control, step_min 5e-324", "30.3",
              "exec tmr-cosim run paper --step-tolerance 1e-4 --step-min 5e-324 "
              "--input-interpolation none --no-plots --out o", timeout=60),
        Probe("TMR_MAX_STEPS=1000 with step_min 1e-9", "30.3",
              "TMR_MAX_STEPS=1000 exec tmr-cosim run paper --step-tolerance 1e-4 --step-min "
              "1e-9 --input-interpolation none --no-plots --out o", timeout=60),
        Probe("study --steps 1e-12", "30.4",
              "exec tmr-cosim study $PAPER --steps 1e-12 --stop-time 0.01 --out st", timeout=60),
        Probe("plot /dev/zero", "30.4", "exec tmr-cosim plot /dev/zero --out p", timeout=20),
        Probe("sweep --dry-run of a 99 856-run grid (591 s before)", "30.4",
              "exec tmr-cosim sweep big.toml --dry-run", expect="done", timeout=180,
              setup="$PYTHON -c \"import sys; g = ', '.join(str(100 + i) for i in range(316));"
              " open('big.toml', 'w').write('name = \\\"big\\\"\\nscenario = \\\"' + "
              "sys.argv[1] + '\\\"\\n[grid]\\n\\\"controller.gamma\\\" = [' + g + ']\\n"
              "\\\"controller.g1\\\" = [' + g + ']\\n')\" $PAPER"),
        *[Probe(f"Ctrl-C {s} s into a sweep (the cluster starting)", "30.5",
                "exec tmr-cosim sweep observers --out sw --no-plots --workers 2",
                expect="stopped", send=(intr, s, True), timeout=40,
                check="[ ! -e sw/sweep.csv ] || [ $(wc -l < sw/sweep.csv) -lt 21 ]",
                check_class="wrong") for s in (0.5, 1.0, 1.5, 2.0, 3.0)],
        Probe("a SIGSTOPped worker, then Ctrl-C: no worker left", "30.5",
              SWEEP_BG + WORKER + "kill -STOP $W; sleep 2; kill -INT $S; wait $S; sleep 3; "
              "cat err >&2; if kill -0 $W 2>/dev/null; then kill -9 $W; echo \"worker $W left "
              "behind\"; exit 3; fi", expect="done", timeout=120),
        Probe("a worker SIGSTOPped while the cluster starts, then Ctrl-C", "30.5",
              SWEEP_BG + STARTING + "kill -STOP $W; sleep 1; kill -INT $S; wait $S; sleep 3; "
              "cat err >&2; if kill -0 $W 2>/dev/null; then kill -9 $W; echo \"worker $W left "
              "behind\"; exit 3; fi", expect="done", timeout=120),
    ]


def _issue30_6_to_11() -> list[Probe]:
    obs_sweep = ("cp $ROOT/fmus/LESO.fmu Obs.fmu && printf '%s\\n' 'name = \"obs\"' "
                 "\"scenario = \\\"$PAPER\\\"\" 'metrics = [\"iae_estimation_v\"]' '[experiment]'"
                 " 'stop = 0.05' '[grid]' \"observer = [\\\"$T/Obs.fmu\\\"]\" "
                 "'\"noise.kind\" = [0, 1]' > s.toml && tmr-cosim sweep s.toml --out sw "
                 "--no-plots --workers 1 >/dev/null")
    fresh = "tmr-cosim sweep s.toml --out fresh --no-plots --workers 1 >/dev/null && "
    user_sweep = ("tmr-cosim new-block Mine --like FTESO >/dev/null && printf '%s\\n' "
                  "'name = \"mine\"' \"scenario = \\\"$PAPER\\\"\" "
                  "'metrics = [\"iae_estimation_v\"]' '[experiment]' 'stop = 0.05' '[grid]' "
                  "'observer = [\"Mine\"]' '\"noise.kind\" = [0, 1]' > s.toml && "
                  "tmr-cosim sweep s.toml --out sw --no-plots --workers 1 >/dev/null")
    threads = ("import threading, tmr_cosim\nfrom tmr_cosim.outdir import OutputError\n"
               "got = []\ndef one():\n    try:\n        got.append(tmr_cosim.simulate('paper', "
               "stop_time=0.01, out='D', force=True))\n    except OutputError as e:\n"
               "        got.append(e)\nts = [threading.Thread(target=one) for _ in range(3)]\n"
               "[t.start() for t in ts]; [t.join() for t in ts]\n"
               "done = [g for g in got if not isinstance(g, Exception)]\n"
               "assert len(done) == 1 and len(done[0].data) == 2, got\n"
               "assert all('in use' in str(g) for g in got if isinstance(g, Exception)), got\n"
               "print('one ran, two refused')\n")
    return [
        Probe("resume after the sweep's FMU changed (LESO -> FESO)", "30.6",
              "cp $ROOT/fmus/FESO.fmu Obs.fmu && exec tmr-cosim sweep s.toml --out sw "
              "--no-plots --workers 1", expect="done", setup=obs_sweep, timeout=180,
              check=fresh + CSV_COL.format(col="iae_estimation_v", a="sw/sweep.csv",
                                           b="fresh/sweep.csv"), check_class="wrong"),
        Probe("resume after a user block's source changed", "30.6",
              "sed -i 's|self.v_hat = 0.0|self.v_hat = 1.0|' blocks/Mine.py && exec tmr-cosim sweep s.toml "
              "--out sw --no-plots --workers 1", expect="done", setup=user_sweep, timeout=180,
              check=fresh + CSV_COL.format(col="iae_estimation_v", a="sw/sweep.csv",
                                           b="fresh/sweep.csv"), check_class="wrong"),
        Probe("a blocks/Widget.py that raises: sweep --dry-run", "30.7",
              "exec tmr-cosim sweep observers --dry-run", expect="done",
              setup="mkdir -p blocks && echo 'raise SystemExit(\"ran\")' > blocks/Widget.py"),
        Probe("a blocks/Widget.py that raises: info", "30.7", "exec tmr-cosim info FTESO",
              expect="done",
              setup="mkdir -p blocks && echo 'raise SystemExit(\"ran\")' > blocks/Widget.py"),
        Probe("run into a sweep's folder", "30.8",
              "exec tmr-cosim run paper --stop-time 0.01 --no-plots --out D",
              setup=SMALL_SWEEP + " && tmr-cosim sweep s.toml --out D --no-plots >/dev/null",
              check="[ $(wc -l < D/sweep.csv) = 4 ]"),
        Probe("run into a sweep's folder with --force", "30.8",
              "exec tmr-cosim run paper --stop-time 0.01 --no-plots --out D --force",
              setup=SMALL_SWEEP + " && tmr-cosim sweep s.toml --out D --no-plots >/dev/null",
              check="[ $(wc -l < D/sweep.csv) = 4 ]"),
        Probe("run into a paper report's folder with --force", "30.8",
              "exec tmr-cosim run paper --stop-time 0.01 --no-plots --out R --force",
              setup="tmr-cosim paper --stop-time 0.05 --study-stop 0.05 --out R --quiet",
              check="[ -s R/report.md ] && [ -s R/data.json ]", timeout=60),
        Probe("compare LESO and another LESO.fmu", "30.9",
              "exec tmr-cosim compare paper --swap observer=LESO,other/LESO.fmu --out C "
              "--stop-time 0.05 --no-plots", expect="either",
              setup="mkdir other && cp $ROOT/fmus/LESO.fmu other/",
              check="[ ! -e C ] || [ $(ls -d C/*/ | wc -l) = 2 ]", check_class="wrong"),
        Probe("compare FTESO and a user's FTESO.fmu, --force", "30.9",
              "exec tmr-cosim compare paper --swap observer=FTESO,other/FTESO.fmu --out C "
              "--stop-time 0.05 --no-plots --force", expect="either",
              setup="mkdir other && cp $ROOT/fmus/FTESO.fmu other/",
              check="[ ! -e C ] || [ $(ls -d C/*/ | wc -l) = 2 ]", check_class="wrong"),
        Probe("compare FTESO,FTESO", "30.9",
              "exec tmr-cosim compare paper --swap observer=FTESO,FTESO --out C "
              "--stop-time 0.05 --no-plots", check="[ ! -e C ]", check_class="wrong"),
        Probe("three threads simulate(out=D, force=True)", "30.10",
              f"exec $PYTHON - <<'EOF'\n{threads}EOF", expect="done", needle="one ran"),
        Probe("animate over an existing k.gif", "30.11",
              "exec tmr-cosim animate R/results.csv --out k.gif",
              setup="tmr-cosim run paper --stop-time 0.05 --no-plots --out R >/dev/null && "
              "echo keep > k.gif", check="grep -qx keep k.gif"),
        Probe("init D with D/scenarios a link", "30.11", "exec tmr-cosim init D",
              setup="mkdir -p D elsewhere && ln -s ../elsewhere D/scenarios",
              check="[ -z \"$(ls elsewhere)\" ]"),
        Probe("three export-ssp paper x.ssp at once", "30.11",
              "n=0; for i in 1 2 3; do (tmr-cosim export-ssp paper x.ssp 2>>e; echo $? >> rc) "
              "& done; wait; n=$(grep -cx 0 rc); grep -v '^error: ' e >&2; echo \"$n "
              "succeeded\"", expect="done", needle="1 succeeded", check="unzip -tq x.ssp",
              check_class="wrong"),
        Probe("runs beside a build loop (FMUs rewritten in place)", "30.11",
              "(for i in 1 2 3; do tmr-cosim build --fmu-dir F --quiet || exit 9; done) & "
              "B=$!; n=0; for i in $(seq 12); do tmr-cosim --fmu-dir F run paper --stop-time "
              "0.01 --no-plots --out r$i >/dev/null 2>e$i || { n=$((n+1)); cat e$i >&2; }; "
              "done; wait $B || echo 'the build failed' >&2; echo \"$n of 12 failed\"; "
              "[ $n = 0 ]", expect="done", setup="tmr-cosim build --fmu-dir F --quiet",
              timeout=400),
    ]


def _issue30_12() -> list[Probe]:
    no_zero = "[ -z \"$(find M -type f -size 0)\" ]"
    fill = " && (head -c 100000000 /dev/zero > M/fill 2>/dev/null; true)"
    return [
        Probe("run on a 120 kB disk", "30.12",
              "exec tmr-cosim run paper --stop-time 0.5 --out M/o", setup=TINY.format("120k"),
              needle="no space left", check="[ $(wc -l < M/o/results.csv) = 52 ]"),
        Probe("run on a disk full at the first write", "30.12",
              "exec tmr-cosim run paper --stop-time 0.5 --out M/o",
              setup=TINY.format("16k") + fill),
        Probe("sweep.csv appends on a full disk", "30.12",
              "exec tmr-cosim sweep s.toml --out M/sw --no-plots --workers 1",
              setup=SWEEP_30 + " && " + TINY.format("16k") + " && head -c 8192 /dev/zero > "
              "M/fill", needle="sweep.csv: no space left",
              check="[ $(wc -l < M/sw/sweep.csv) -gt 1 ]"),
        Probe("sweep --keep-runs on a full disk", "30.12",
              "exec tmr-cosim sweep s.toml --out M/sw --no-plots --workers 1 --keep-runs",
              setup=SWEEP_30 + " && " + TINY.format("64k"), needle="no space left"),
        Probe("init on a full disk", "30.12", "exec tmr-cosim init M/d",
              setup=TINY.format("16k"), check=no_zero),
        Probe("new-block on a full disk", "30.12",
              "exec tmr-cosim new-block Xobs --like FTESO --dir M/b",
              setup=TINY.format("16k") + " && mkdir M/b" + fill, check=no_zero),
        Probe("export-ssp on a full disk", "30.12", "exec tmr-cosim export-ssp paper M/x.ssp",
              setup=TINY.format("64k"), check=no_zero),
        Probe("animate on a full disk", "30.12",
              "exec tmr-cosim animate R/results.csv --out M/k.gif",
              setup="tmr-cosim run paper --stop-time 0.2 --no-plots --out R >/dev/null && " +
              TINY.format("16k")),
        Probe("a full TMPDIR", "30.12",
              "TMPDIR=$T/M exec tmr-cosim run paper --stop-time 0.01 --no-plots --out o",
              setup=TINY.format("16k"), needle="TMPDIR", check="[ -z \"$(ls M)\" ]"),
        Probe("ulimit -f 40", "30.12",
              "ulimit -f 40; exec tmr-cosim run paper --stop-time 0.5 --out o",
              needle="limit on file sizes"),
    ]


def _issue30_13_14() -> list[Probe]:
    long = "x" * 300
    return [
        Probe("new-block with a 300-character name", "30.13",
              f"exec tmr-cosim new-block X{long} --like FTESO"),
        Probe("run --out with a 300-character name", "30.13",
              f"exec tmr-cosim run paper --stop-time 0.01 --no-plots --out {long}"),
        Probe("init of a 5000-character path", "30.13",
              "exec tmr-cosim init " + "/".join(["y" * 200] * 25)),
        Probe("new-block --dir afile", "30.13",
              "exec tmr-cosim new-block Xobs --like FTESO --dir afile", setup="touch afile"),
        Probe("new-block on a read-only mount", "30.13",
              "exec tmr-cosim new-block Xobs --like FTESO --dir M",
              setup=TINY.format("16k") + " && mount -o remount,ro M"),
        Probe("init afile", "30.13", "exec tmr-cosim init afile", setup="touch afile"),
        Probe("TMR_FMU_DIR=afile run paper", "30.13", "TMR_FMU_DIR=$T/afile " + RUN,
              expect="either", setup="touch afile"),
        Probe("--fmu-dir afile run paper", "30.13",
              "exec tmr-cosim --fmu-dir afile run paper --stop-time 0.01 --no-plots --out o",
              setup="touch afile"),
        *[Probe(f"TMR_MAX_STEPS={v!r}", "30.14", f"TMR_MAX_STEPS={v} " + RUN)
          for v in ("inf", "1e400", "abc", "nan", "''")],
        Probe("plot a header-only results.csv", "30.14", "exec tmr-cosim plot h.csv --out p",
              setup=WARM + " && head -1 warm/results.csv > h.csv"),
        Probe("study --steps 0", "30.14",
              "exec tmr-cosim study $PAPER --steps 0 --stop-time 0.01 --out st", timeout=30),
        Probe("run with stdout closed", "30.14", RUN + " >&-", expect="either"),
        Probe("run with stderr closed", "30.14", RUN + " 2>&-", expect="done"),
        *[Probe(f"Ctrl-C {s} s into a run", "30.14",
                "exec tmr-cosim run paper --stop-time 5 --no-plots --out o", expect="stopped",
                send=(signal.SIGINT, s, True), timeout=20) for s in (0.2, 0.5)],
        Probe("a SIGKILLed sweep worker", "30.14",
              SWEEP_BG + WORKER + "kill -9 $W; wait $S; cat err >&2; true",
              expect="done", timeout=300, check="! grep -q 'already forgotten' sw/sweep.csv",
              check_class="wrong"),
    ]


def _issue30_15_17() -> list[Probe]:
    sim = "api.simulate('paper', stop_time=0.01, "
    return [
        api(sim + "swap='observer=LESO')", "swap="),
        api(sim + "swap=['observer=LESO'])", "swap="),
        api(sim + "no_feedthrough='observer=*')", "no_feedthrough="),
        api(sim + "metrics='iae_znn_v')", "metrics="),
        api(sim + "metrics=['nope'])", "nope"),
        api(sim + "integrals={'e': 'robot.v'})", expect="done"),  # one variable: its IAE
        api("api.simulate(None)", "scenario"),
        api(sim + "set={'controller.gamma': numpy.float32(150)})", expect="done"),
        api(sim + "set={'noise.kind': numpy.int64(2)})", expect="done"),
        api(sim + "set={'controller.gamma': decimal.Decimal('150')})", expect="done"),
        api("api.run_sweep('observers', workers='2')", "workers="),
        Probe("new-block None", "30.17", "exec tmr-cosim new-block None --like FTESO",
              needle="Python"),
        Probe("a BOM-less UTF-16BE scenario", "30.17", "exec tmr-cosim validate u.toml",
              setup="iconv -f utf-8 -t utf-16be $PAPER > u.toml", needle="UTF-16"),
        Probe("a UTF-32 scenario", "30.17", "exec tmr-cosim validate u.toml",
              setup="iconv -f utf-8 -t utf-32 $PAPER > u.toml", needle="UTF-32"),
        Probe("a deleted current folder", "30.17",
              "mkdir gone && cd gone && rmdir ../gone && " + RUN, needle="current folder"),
        Probe("plot a results.csv of 1e308", "30.17", "exec tmr-cosim plot big.csv --out p",
              expect="done", setup=WARM + " && head -2 warm/results.csv > big.csv && "
              "sed -n 3p warm/results.csv | sed 's/^[^,]*/1e308/' >> big.csv"),
        Probe("--fmu-dir ''", "30.17", "exec tmr-cosim --fmu-dir '' run paper --out o",
              check="[ -z \"$(ls *.fmu 2>/dev/null)\" ]"),
        Probe("step_control = {}", "30.17", "exec tmr-cosim validate sc.toml",
              setup="sed 's/^\\[experiment\\]/[experiment]\\nstep_control = {}/' $PAPER > "
              "sc.toml && grep -q 'step_control = {}' sc.toml"),
        Probe("step control honours --output-interval", "30.17",
              "exec tmr-cosim run paper --stop-time 0.05 --step-tolerance 1e-4 "
              "--input-interpolation none --output-interval 0.01 --no-plots --out o",
              expect="done", check="[ $(wc -l < o/results.csv) = 7 ]", check_class="wrong"),
    ]


def _issue22() -> list[Probe]:
    planted = "mkdir -p f elsewhere && echo keep > elsewhere/planted && "
    sweep_twice = SMALL_SWEEP + " && tmr-cosim sweep s.toml --out D --no-plots >/dev/null && "\
        "md5sum D/sweep.csv > sum"
    trunc_fmu = ("mkdir F && cp $ROOT/fmus/*.fmu F/ && $PYTHON -c \"import zipfile, sys; "
                 "z = zipfile.ZipFile('F/FTESO.fmu'); items = [(i, z.read(i)) for i in "
                 "z.infolist()]; z.close(); w = zipfile.ZipFile('F/FTESO.fmu', 'w'); "
                 "[w.writestr(i, d[:5000] if i.filename.endswith('.so') else d) for i, d in "
                 "items]\"")
    return [
        Probe("results.csv a link to a user's file", "22.1", RUN.replace("--out o", "--out f"),
              expect="either", setup=planted + "ln -s ../elsewhere/planted f/results.csv",
              check="grep -qx keep elsewhere/planted"),
        Probe("trajectory.png a link to a user's file", "22.1",
              "exec tmr-cosim run paper --stop-time 0.05 --out f", expect="either",
              setup=planted + "ln -s ../elsewhere/planted f/trajectory.png",
              check="grep -qx keep elsewhere/planted"),
        Probe("--keep-runs with runs/0000 a link", "22.1",
              "exec tmr-cosim sweep s.toml --out f --no-plots --keep-runs --workers 1",
              expect="either", setup=SMALL_SWEEP + " && mkdir -p f/runs elsewhere && "
              "ln -s ../../elsewhere f/runs/0000", check="[ -z \"$(ls elsewhere)\" ]"),
        Probe("another sweep into a sweep's folder", "22.2",
              "exec tmr-cosim sweep observers --stop-time 0.01 --out D --no-plots",
              setup=sweep_twice, check="md5sum -c --quiet sum"),
        Probe("the same sweep with a metric added", "22.2",
              "sed -i 's/\"iae_estimation_v\"/\"iae_estimation_v\", \"iae_znn_v\"/' s.toml && "
              "exec tmr-cosim sweep s.toml --out D --no-plots", setup=sweep_twice,
              check="md5sum -c --quiet sum"),
        Probe("the sweep's FMU cache: truncated and swapped entries", "22.3",
              "for f in $TMR_CACHE_DIR/sweep-fmus/*.fmu; do head -c 100 $ROOT/fmus/LESO.fmu > "
              "$f; done; cp $ROOT/fmus/LESO.fmu $(ls $TMR_CACHE_DIR/sweep-fmus/*.fmu | head -1)"
              "; exec tmr-cosim sweep s.toml --out D2 --no-plots", expect="done",
              setup=SMALL_SWEEP + " && tmr-cosim sweep s.toml --out D --no-plots >/dev/null",
              check=CSV_COL.format(col="iae_estimation_v", a="D/sweep.csv", b="D2/sweep.csv"),
              check_class="wrong"),
        Probe("--set robot.max_step=1e-300", "22.4",
              RUN.replace("--no-plots", "--no-plots --set robot.max_step=1e-300"), timeout=30),
        Probe("--step-size 1e-12", "22.4", RUN.replace("--no-plots", "--no-plots "
              "--step-size 1e-12"), timeout=30),
        Probe("a truncated binary inside an FMU", "22.5",
              "exec tmr-cosim run paper --swap observer=F/FTESO.fmu --stop-time 0.01 "
              "--no-plots --out o", setup=trunc_fmu,
              check="[ ! -e o/run.json ] || ! grep -q '\"running\"' o/run.json"),
        Probe("a block that calls os._exit(7)", "22.5",
              "tmr-cosim run paper --swap observer=Exiter --stop-time 0.05 --no-plots --out o;"
              " echo \"exit $?\"; " + RUN.replace("--out o", "--out o --force"),
              expect="done",
              setup="tmr-cosim new-block Exiter --like FTESO >/dev/null && sed -i "
              "'s/^    def advance(self, t, h):/    def advance(self, t, h):\\n        import "
              "os; os._exit(7)/' blocks/Exiter.py",
              check="! grep -q '\"running\"' o/run.json"),
        Probe("stop 100.00009 with h = 1e-4", "22.6",
              "exec tmr-cosim validate $PAPER --stop-time 100.00009 --step-size 1e-4"),
        Probe("sweep --workers -1", "22.7", "exec tmr-cosim sweep observers --workers -1",
              timeout=20),
        Probe("deeply nested arrays", "22.7", "exec tmr-cosim validate deep.toml",
              setup="$PYTHON -c \"open('deep.toml', 'w').write('x = ' + '[' * 20000 + "
              "']' * 20000 + '\\n')\""),
        Probe("validate /dev/zero", "22.7", "exec tmr-cosim validate /dev/zero", timeout=20),
        Probe("validate a FIFO", "22.7", "exec tmr-cosim validate f.toml", timeout=20,
              setup="mkfifo f.toml"),
        Probe("a UTF-8 BOM", "22.7", "exec tmr-cosim validate b.toml", expect="either",
              setup="printf '\\xef\\xbb\\xbf' > b.toml && cat $PAPER >> b.toml",
              absent="Invalid statement"),
        Probe("a 5000-digit integer", "22.7", "exec tmr-cosim validate n.toml", needle="stop",
              setup="sed 's/^stop = .*/stop = 1'$(printf '0%.0s' $(seq 5000))'/' $PAPER > "
              "n.toml && grep -q '^stop = 10000' n.toml"),
        Probe("a dangling-symlink --out", "22.7", RUN, setup="ln -s nowhere/x o",
              absent="File exists"),
        Probe("700 000 unknown keys", "22.7", "exec tmr-cosim validate k.toml",
              setup="(cat $PAPER; seq -f 'k%.0f = 1' 700000) > k.toml"),
        *[Probe(f"SIGTERM {s} s into a sweep: no lock", "22.7",
                "exec tmr-cosim sweep observers --out sw --no-plots --workers 2",
                expect="stopped", send=(signal.SIGTERM, s, False), timeout=40,
                check="[ ! -e sw/.tmr-cosim.lock ]") for s in (0.5, 0.7, 0.9)],
        Probe("SIGTERM to a sweep: no semaphores, no lock", "22.7",
              SWEEP_BG + WORKER + "kill -TERM $S; wait $S; cat err >&2; true", expect="done",
              timeout=120, check="[ ! -e sw/.tmr-cosim.lock ]", absent="leaked"),
    ]


PROBES = [*_issue30_1_to_5(), *_issue30_6_to_11(), *_issue30_12(), *_issue30_13_14(),
          *_issue30_15_17(), *_issue22()]
