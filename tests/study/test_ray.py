"""The Ray executor on a local Ray instance started here: same rows as the local executor,
a killed worker retried then recorded, artefacts built once, outputs through Ray, resume."""

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from optics_sim.study import load_study, read_parts, run_study

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.ray

COLUMNS = ("key", "status", "psnr_db", "ssim", "psnr_per_frame", "noise.sigma", "mask.kind", "seed")


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, object_store_memory=200 * 2**20, log_to_driver=False)
    yield
    ray.shutdown()


def _study(tmp_path: Path, base: str, extra: str = "", *, keep: bool = False) -> Path:
    path = tmp_path / "study.toml"
    path.write_text(f"""
masks = ["spca", "random"]
repeats = 2
{extra}
[study]
name = "tiny"
keep_outputs = {str(keep).lower()}
{base}
[axes]
{AXES[base]}
""")
    return path


IDEAL = '[base]\nmodel = "ideal"\nscene = { rows = 32, cols = 32 }\nmask = { T = 4 }'
BENCH = ('[base]\nmodel = "bench"\nscene = { rows = 24, cols = 24 }\nmask = { T = 4 }\n'
         'camera = { quality = "draft" }\nrender = { engine = "light_trace" }')


#: an axis each model uses (the other model's settings are refused)
AXES = {IDEAL: '"noise.sigma" = [0.0, 0.02]', BENCH: '"camera.signal_e" = [3000.0, 6000.0]'}


def _results(out: Path) -> list[tuple]:
    return sorted(tuple(json.dumps(r[c]) for c in COLUMNS) for r in read_parts(out).values())


@pytest.mark.parametrize("base", [IDEAL, BENCH], ids=["ideal", "bench"])
def test_ray_gives_the_same_rows_as_the_local_executor(tmp_path, base):
    path = _study(tmp_path, base, 'methods = ["nni"]')
    run_study(path, tmp_path / "local", workers=1, progress=False)
    summary = run_study(path, tmp_path / "ray", executor="ray", progress=False)
    assert summary["ok"] == 8
    local, remote = read_parts(tmp_path / "local"), read_parts(tmp_path / "ray")
    if base == IDEAL:
        assert _results(tmp_path / "local") == _results(tmp_path / "ray")
    else:
        # The render's parallel sums agree to their last digits only (docs/render.md).
        assert sorted(local) == sorted(remote)
        for key, row in local.items():
            assert remote[key]["psnr_db"] == pytest.approx(row["psnr_db"], abs=1e-3)
            assert remote[key]["seed"] == row["seed"] and remote[key]["mask.kind"] == row["mask.kind"]
    rows = remote.values()
    assert os.getpid() not in {r["pid"] for r in rows}
    if base == BENCH:
        # Eight points of one optical setup: its calibration is built once on the cluster.
        built = [k for r in rows for k in r["artifacts_built"].split() if k.startswith("calibration-")]
        assert len(built) == 1


def test_outputs_come_back_through_ray_and_a_restart_resumes(tmp_path):
    path = _study(tmp_path, IDEAL, 'methods = ["nni"]', keep=True)
    out = tmp_path / "out"
    assert run_study(path, out, executor="ray", progress=False)["ok"] == 8
    rows = read_parts(out)
    # the noise-free points' second repeat is their first's run (its outputs are that run's)
    keys = sorted(k for k, r in rows.items() if "repeat_of" not in r)
    assert len(keys) == 6 and all(rows[k]["repeat_of"] in keys for k in rows.keys() - set(keys))
    assert sorted(p.name for p in (out / "points").iterdir()) == keys
    assert all((out / "points" / k / "metrics.json").is_file() for k in keys)
    (out / "parts" / f"{keys[0]}.json").unlink()  # as if the driver had stopped before it
    again = run_study(path, out, executor="ray", progress=False)
    assert (again["skipped"], again["ran"], again["shared"], again["ok"]) == (5, 1, 2, 8)


def _wait_for(path: Path, timeout_s: float = 120.0) -> str:
    deadline = time.monotonic() + timeout_s
    while not path.is_file() or not path.read_text():
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.05)
    return path.read_text()


def test_a_killed_worker_is_retried_then_its_point_recorded_as_failed(tmp_path):
    from optics_sim.study.executors import ray_rows

    points = load_study(_study(tmp_path, IDEAL)).points()[:3]
    marks = str(tmp_path)

    def run(point, out_dir, keep):
        """Point 1 waits to be killed (its attempts leave their PIDs); the others finish."""
        if point.index != 1:
            return {"key": point.key, "point": point.index, "status": "ok", "pid": os.getpid()}
        attempt = len(list(Path(marks).glob("attempt-*")))
        Path(marks, f"attempt-{attempt}").write_text(str(os.getpid()))
        time.sleep(600)

    def killer(attempts):
        for attempt in range(attempts):
            os.kill(int(_wait_for(Path(marks, f"attempt-{attempt}"))), signal.SIGKILL)

    thread = threading.Thread(target=killer, args=(2,), daemon=True)
    thread.start()
    rows = {r["point"]: r for r in ray_rows(points, marks, False, None, run=run, max_retries=1)}
    thread.join(10)
    assert sorted(rows) == [0, 1, 2]
    assert rows[1]["status"] == "error" and "worker process died" in rows[1]["error"]
    assert rows[0]["status"] == rows[2]["status"] == "ok"
    assert len(list(tmp_path.glob("attempt-*"))) == 2  # the first try and one retry


def test_a_killed_worker_whose_retry_succeeds_gives_a_normal_row(tmp_path):
    from optics_sim.study.executors import ray_rows

    points = load_study(_study(tmp_path, IDEAL)).points()[:2]
    marks = str(tmp_path)

    def run(point, out_dir, keep):
        attempt = len(list(Path(marks).glob(f"attempt-{point.index}-*")))
        if point.index == 1 and attempt == 0:
            Path(marks, f"attempt-1-{attempt}").write_text(str(os.getpid()))
            time.sleep(600)
        return {"key": point.key, "point": point.index, "status": "ok", "pid": os.getpid()}

    thread = threading.Thread(target=lambda: os.kill(int(_wait_for(Path(marks, "attempt-1-0"))), signal.SIGKILL),
                              daemon=True)
    thread.start()
    rows = {r["point"]: r for r in ray_rows(points, marks, False, None, run=run, max_retries=2)}
    assert rows[1]["status"] == "ok" and rows[1]["pid"] != int(Path(marks, "attempt-1-0").read_text())
