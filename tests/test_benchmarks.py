"""The benchmark scripts run: each answers ``--help`` without running, the cheap ones run tiny.

Their tables live in docs/benchmarks.md; a script that no longer ran (a renamed operator
method, a study the parser came to refuse) left its table unreproducible unnoticed.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from datasets import cacti_available

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted(p for p in BENCHMARKS.glob("*.py") if not p.name.startswith("_"))

HELP = """
import runpy, sys
for path in sys.argv[1:]:
    sys.argv = [path, "--help"]
    try:
        runpy.run_path(path, run_name="__main__")
    except SystemExit as stop:
        if stop.code not in (0, None):
            raise
    else:
        raise AssertionError(f"{path} --help did not stop")
    print("HELP-OK", path)
"""


def _run(args: list[str], timeout: int) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(BENCHMARKS), str(BENCHMARKS.parent)])}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout, env=env,
                          cwd=BENCHMARKS.parent)


def test_every_benchmark_answers_help_without_running():
    done = _run(["-c", HELP, *map(str, SCRIPTS)], timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count("HELP-OK") == len(SCRIPTS)


@pytest.mark.parametrize("script, args, expect", [
    pytest.param("gaptv_speed.py", ["--T", "4", "--iterations", "2", "--repeats", "1"],
                 "| 4 | ours (torch, solver gap, space-time TV) |",
                 marks=pytest.mark.skipif(not cacti_available(), reason="needs the CACTI videos (COSUP_DATA)")),
    ("study_throughput.py", ["--points", "2", "--bench-points", "1", "--size", "16", "--no-ray"],
     "| ideal | local, 1 worker | - | 2 |"),
])
def test_a_cheap_benchmark_runs_tiny(script, args, expect):
    done = _run([str(BENCHMARKS / script), *args], timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert expect in done.stdout, done.stdout[-2000:]
