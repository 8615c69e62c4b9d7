"""Hardening, round four (issue 35), the rest: a build that races, a damaged FMU in another
host, signals early, the watchdog's words, sweeps under load, big tables, strings in the CSV."""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def cli(*args, timeout=600, env=None, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "tmr_cosim.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout, env=env)


# ------------------------------------- item 9: builds started together, one builds, all run
_ENSURE = ("import sys; from pathlib import Path; from tmr_cosim.build import ensure_built; "
           "print('built', ensure_built(['Noise'], dest=Path(sys.argv[1]), quiet=True))")


def test_builds_started_together_build_once_and_all_succeed(tmp_path):
    dest = tmp_path / "fmus"
    procs = [subprocess.Popen([sys.executable, "-c", _ENSURE, str(dest)], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(4)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, outs
    said = sorted(out.strip() for out, _ in outs)
    assert said == sorted(["built []"] * 3 + ["built ['Noise']"]), outs  # one built, three reused
    assert sorted(p.name for p in dest.iterdir()) == [".tmr-build.lock", "Noise.fmu"]
    from tmr_cosim.build import stale

    assert not stale("Noise", dest)
    with zipfile.ZipFile(dest / "Noise.fmu") as zf:
        assert zf.testzip() is None


def test_an_fmu_is_written_under_a_name_of_its_own_process(tmp_path, monkeypatch):
    """Two processes writing one FMU never share a temporary file (the race's cause)."""
    from tmr_cosim import build, locking

    seen = []
    real = locking.temporary_name
    monkeypatch.setattr(locking, "temporary_name", lambda p: seen.append(real(p)) or seen[-1])
    build._write(tmp_path / "X.fmu", {"a.txt": b"a"})
    assert seen and str(os.getpid()) in seen[0].name and not seen[0].exists()
    with zipfile.ZipFile(tmp_path / "X.fmu") as zf:
        assert zf.read("a.txt") == b"a"


# ---------------------------- item 15: strings with commas, quotes and line breaks round-trip
NASTY = [' a,b "q" ', "line1\nline2", 'x\r\ny, "', "tab\there", ""]


@pytest.mark.parametrize("version", [2, 3])
def test_a_string_port_round_trips_through_results_csv(tmp_path, version):
    """TypedChain's label = s_in + ":" + count: a String input of commas, quotes, line breaks,
    a carriage return and outer blanks comes back from results.csv unchanged, read by the
    project's reader and by the csv module (the run ended in an internal error reading its
    own results.csv: a row spanning lines was taken for a torn one)."""
    import csv

    import cfmus
    from tmr_cosim.results import read_results

    if cfmus.compiler() is None:
        pytest.skip("no C compiler")
    fmu = cfmus.typed_chain(tmp_path / "f", version)
    for k, text in enumerate(NASTY):
        sc = tmp_path / f"chain{k}.toml"
        sc.write_text(f'name = "chain"\nconnections = []\n[experiment]\nstop = 0.3\nstep = 0.1\n'
                      f'[blocks.c]\nfmu = "{fmu}"\n')
        out = tmp_path / f"o{k}"
        r = cli("run", sc, "--set", f"c.s_in={text}", "--no-plots", "--out", out)
        assert r.returncode == 0 and "internal error" not in r.stderr, r.stderr
        got = read_results(out / "results.csv")
        assert len(got) == 4 and list(got["time"]) == pytest.approx([0, 0.1, 0.2, 0.3])
        assert list(got["c.label"]) == [f"{text}:{n}" for n in range(4)], got["c.label"]
        with open(out / "results.csv", newline="") as f:
            rows = list(csv.reader(f))
        col = rows[0].index("c.label")
        assert [row[col] for row in rows[1:]] == [f"{text}:{n}" for n in range(4)]


def test_a_row_torn_inside_a_quoted_string_is_skipped_with_a_warning(tmp_path):
    from tmr_cosim.results import read_results

    path = tmp_path / "results.csv"
    path.write_text('"time","c.s"\n0.0,"a\nb"\n0.1,"a\nb')  # the last row cut inside the string
    with pytest.warns(UserWarning, match="the last line is incomplete"):
        got = read_results(path)
    assert list(got["c.s"]) == ["a\nb"]
