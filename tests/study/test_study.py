"""Study files: parsing, validation before running, grid expansion, resume, executors, plots."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from datasets import cacti_available

from optics_sim.cache import artifact_cache
from optics_sim.config import config_hash
from optics_sim.study import (
    load_study,
    parse_study,
    range_values,
    read_parts,
    run_study,
)
from physics._validate import ParameterError

BASE = {"model": "ideal", "scene": {"rows": 32, "cols": 32}, "mask": {"T": 4}}


def study_text(extra: str = "", axes: str = '"noise.sigma" = [0.0, 0.02]') -> str:
    return textwrap.dedent(
        f"""
        masks = ["spca", "random"]
        repeats = 2
        {extra}
        [study]
        name = "tiny"
        [base]
        model = "ideal"
        scene = {{ rows = 32, cols = 32 }}
        mask = {{ T = 4 }}
        noise = {{ sigma = 0.005 }}
        [axes]
        {axes}
        """
    )


def write(tmp_path: Path, text: str, name: str = "study.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_grid_is_the_product_with_the_last_dimension_fastest(tmp_path):
    study = load_study(write(tmp_path, study_text(axes='"noise.sigma" = [0.0, 0.02]\n"mask.T" = [4, 6, 8]')))
    points = study.points()
    assert len(points) == 2 * 2 * 3 * 2
    assert [p.params["repeat"] for p in points[:2]] == [0, 1]
    assert points[0].params == {"mask.kind": "spca", "noise.sigma": 0.0, "mask.T": 4, "repeat": 0}
    assert points[-1].params == {"mask.kind": "random", "noise.sigma": 0.02, "mask.T": 8, "repeat": 1}
    # Each point's configuration carries its coordinates, the repeat its noise seed, the key its hash.
    last = points[-1].config
    assert (last.mask.kind, last.noise.sigma, last.mask.T, last.seed) == ("random", 0.02, 8, 1)
    runs = [p for p in points if p.repeat_of is None]
    assert all(p.key == config_hash(p.config) for p in runs)
    assert len({p.key for p in points}) == len(points)
    # Without noise the seed changes nothing: the second repeat is the first's run, not run again.
    shared = [p for p in points if p.repeat_of is not None]
    assert len(shared) == 2 * 3 and all(p.params["noise.sigma"] == 0.0 and p.params["repeat"] == 1 for p in shared)
    assert points[1].repeat_of == points[0].key and points[1].config == points[0].config


def test_two_points_that_are_the_same_run_are_refused(tmp_path):
    """They were merged silently, which left grid cells without a row."""
    with pytest.raises(ParameterError, match=r"study grid=.*noise.sigma.: 0.0, .repeat.: 0} is there twice"):
        load_study(write(tmp_path, study_text(axes='"noise.sigma" = [0.0, 0, 0.02]'))).points()
    # repeat 1 of seed 0 is repeat 0 of seed 1
    with pytest.raises(ParameterError, match=r"the same run.*repeat"):
        load_study(write(tmp_path, study_text(axes='"seed" = [0, 1]'), "overlap.toml")).points()


def test_an_axis_over_a_setting_no_point_uses_is_refused(tmp_path):
    def study(axes):
        text = textwrap.dedent(f"""
            [study]
            name = "unused"
            [base]
            scene = {{ rows = 32, cols = 32 }}
            mask = {{ T = 4 }}
            [axes]
            {axes}
            """)
        return load_study(write(tmp_path, text, f"s{abs(hash(axes))}.toml")).points()

    with pytest.raises(ParameterError, match=r"axes.bench.galvo.sine_duty=.*changes nothing: the linear drive"):
        study('"bench.galvo.sine_duty" = [0.3, 0.6]')
    with pytest.raises(ParameterError, match=r"axes.render.spp=.*'mitsuba_forward' engine does not use it"):
        study('"render.spp" = [4, 64]')
    with pytest.raises(ParameterError, match=r"axes.scene.start=.*procedural scene 'fan'"):
        study('"scene.start" = [0, 5]')
    # used at some points: the sinusoidal ones
    both = study('"bench.galvo.drive" = ["linear", "sinusoidal"]\n"bench.galvo.sine_duty" = [0.3, 0.6]')
    assert len(both) == 4


def test_repeats_whose_seeds_no_point_uses_are_refused(tmp_path):
    """Repeats of a noise-free ideal model (or over a galvo jitter seed without jitter) ran the
    same point twice and showed a spread of zero."""
    def study(repeats, noise="", model="ideal"):
        text = (study_text(axes='"mask.T" = [4]').replace("repeats = 2", f"repeats = {repeats}")
                .replace("noise = { sigma = 0.005 }", noise).replace('model = "ideal"', f'model = "{model}"'))
        return load_study(write(tmp_path, text, f"s{abs(hash((repeats, noise, model)))}.toml")).points()

    with pytest.raises(ParameterError, match=r"repeats.seed_keys=\['seed'\].*ideal model without noise"):
        study(2)
    assert len(study(2, "noise = { sigma = 0.01 }")) == 4
    with pytest.raises(ParameterError, match=r"repeats.seed_keys=.*the galvo has no jitter"):
        study('{ count = 2, seed_keys = ["bench.galvo.jitter_seed"] }', model="bench")


def test_a_range_of_one_value_that_names_another_stop_is_refused():
    with pytest.raises(ParameterError, match=r"axis.num=1.*at least 2 to reach stop = 2"):
        range_values("axis", {"start": 1, "stop": 2, "num": 1})
    assert range_values("axis", {"start": 1, "stop": 1, "num": 1}) == (1.0,)


def test_linked_axis_sets_every_key(tmp_path):
    axes = '"scene.rows" = { start = 12, stop = 16, step = 2, keys = ["scene.rows", "scene.cols"] }'
    points = load_study(write(tmp_path, study_text(axes=axes))).points()
    assert sorted({(p.config.scene.rows, p.config.scene.cols) for p in points}) == [(12, 12), (14, 14), (16, 16)]


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ({"start": 4, "stop": 16, "step": 4}, (4, 8, 12, 16)),
        ({"start": 4, "stop": 15, "step": 4}, (4, 8, 12)),
        ({"start": 0.0, "stop": 0.3, "step": 0.1}, (0.0, 0.1, 0.2, 0.3)),
        ({"start": 1.0, "stop": 2.0, "num": 3}, (1.0, 1.5, 2.0)),
        ({"start": 1.0, "stop": 100.0, "num": 3, "log": True}, (1.0, 10.0, 100.0)),
        ({"start": 3, "stop": 1, "step": -1}, (3, 2, 1)),
    ],
)
def test_ranges(spec, expected):
    assert range_values("axes.x", spec) == pytest.approx(expected)


@pytest.mark.parametrize(
    ("axes", "extra", "key"),
    [
        ('"noise.sigmaa" = [0.0]', "", "noise.sigmaa"),
        ('"noise.sigma" = [0.0, -1.0]', "", "noise.sigma"),
        ('"mask.T" = [4, 2.5]', "", "mask.T"),
        ('"scene.nme" = ["fan"]', "", "scene.nme"),
        ('"noise.sigma" = { start = 0, stop = 1 }', "", "axes.noise.sigma"),
        ('"noise.sigma" = { start = 0, stop = 1, step = -0.1 }', "", "axes.noise.sigma.step"),
        ('"noise.sigma" = [0.0]', 'methods = ["no_such_method"]', "methods[0].method"),
        ('"noise.sigma" = [0.0]', 'methods = ["nni", { method = "gaptv", options = { iters = 3 } }]',
         "methods[1].options.iters"),  # where the file sets it, not recon.options.iters
        ('"noise.sigma" = [0.0]', 'scenes = ["no_such_scene"]', "scenes[0]"),
        ('"noise.sigma" = [0.0]', 'scenes = ["study.toml"]', "scenes[0]"),  # exists, not a video
        ('"mask.lattice" = ["square", "hexagonal"]', "", "mask.lattice"),
        ('"mask.kind" = ["spca"]', "", "axes.mask.kind"),  # masks = [...] sets it too
        ('"seed" = [0, 1]\n"mask.seed" = { values = [5, 6], keys = ["mask.seed", "seed"] }', "", "axes.mask.seed"),
        ('"noise" = [{ sigma = 0.1 }]', "", "axes.noise"),
        ('"noise.sigma" = [0.0]', "methods = []", "methods"),
        ('"noise.sigma" = [0.0]\n"mask.T" = [4]\n[plot]\nheatmaps = [["mask.T", "mask.T"]]', "", "plot.heatmaps"),
        ('"noise.sigma" = [0.0]', "repetitions = 3", "repetitions"),
        ('"noise.sigma" = [0.0]\n[plot]\nx = ["noise.photons"]', "", "plot.x"),
        ('"noise.sigma" = [0.0]\nrepeats = 3', "", "axes.repeats"),
        ('"noise.sigma" = [0.0]\n[plot]\nmetrics = ["psnr"]', "", "plot.metrics"),
        ('"noise.sigma" = [0.0]', 'scenes = [{ name = "photo", options = { motion = "spinn" } }]',
         "scenes[0].options.motion"),  # a value the scene refuses, before its point runs
    ],
)
def test_bad_study_is_an_error_naming_the_key_before_any_point_runs(tmp_path, axes, extra, key):
    path = write(tmp_path, study_text(extra=extra, axes=axes))
    with pytest.raises(ParameterError) as info:
        run_study(path, tmp_path / "out", workers=1, progress=False)
    assert info.value.name == key
    assert key in str(info.value)
    assert not (tmp_path / "out" / "parts").exists()


@pytest.mark.parametrize("repeats", [{"count": 3, "seed_keys": []}, {"count": 2, "seed_keys": ["mask.T"]},
                                     {"count": 2, "seed_keys": ["seed", "seed"]}])
def test_repeats_need_distinct_seeds_to_vary(repeats):
    with pytest.raises(ParameterError) as info:
        parse_study({"base": BASE, "repeats": repeats, "axes": {"noise.sigma": [0.0]}})
    assert info.value.name == "repeats.seed_keys"


def test_scenes_take_their_own_options_and_another_scene_not_the_bases(tmp_path):
    import pyarrow.parquet as pq

    text = textwrap.dedent(
        """
        scenes = ["photo", "fan", { name = "photo", options = { motion = "zoom", speed = 0.02 } }]
        [base]
        model = "ideal"
        scene = { name = "photo", rows = 32, cols = 32, options = { motion = "rotate" } }
        mask = { T = 4 }
        """
    )
    points = load_study(write(tmp_path, text)).points()
    assert [(p.config.scene.name, p.config.scene.options) for p in points] == [
        ("photo", {"motion": "rotate"}), ("fan", {}), ("photo", {"motion": "zoom", "speed": 0.02})]
    summary = run_study(write(tmp_path, text), tmp_path / "out", workers=1, progress=False)
    rows = pq.read_table(summary["results"]).to_pylist()
    assert summary["ok"] == 3 and [r["grid.scene.options"] for r in rows] == [
        '{"motion": "rotate"}', None, '{"motion": "zoom", "speed": 0.02}']
    for bad, key in ([{"name": "fan", "options": {"blade": 3}}], "scenes[0].options.blade"), \
                    ([{"name": "cacti:drop40", "options": {"speed": 1}}], "scenes[0].options.speed"):
        with pytest.raises(ParameterError) as info:
            parse_study({"base": BASE, "scenes": bad})
        assert info.value.name == key


def test_a_video_scene_takes_its_options_its_length_is_checked_and_its_content_keys_the_point(tmp_path):
    """A replaced video file reran no point of a resumed study; a video too short for T failed mid-study."""
    video = (np.arange(6 * 32 * 32).reshape(6, 32, 32) % 4096).astype(np.uint16)
    np.save(tmp_path / "v.npy", video)
    entry = [{"name": "v.npy", "options": {"white_level": 4095}}]
    study = parse_study({"base": BASE, "scenes": entry, "axes": {"mask.T": [4, 6]}}, root=tmp_path)
    first = [p.key for p in study.points()]
    # The study and its video moved to another folder (or machine): the same runs.
    (tmp_path / "moved").mkdir()
    np.save(tmp_path / "moved" / "v.npy", video)
    moved = parse_study({"base": BASE, "scenes": entry, "axes": {"mask.T": [4, 6]}}, root=tmp_path / "moved")
    assert [p.key for p in moved.points()] == first
    np.save(tmp_path / "v.npy", video[::-1])
    assert not set(first) & {p.key for p in study.points()}
    with pytest.raises(ParameterError, match="mask.T=8.*too few frames.*has 6"):
        parse_study({"base": BASE, "scenes": entry, "axes": {"mask.T": [4, 8]}}, root=tmp_path).points()
    with pytest.raises(ParameterError) as info:
        parse_study({"base": BASE, "scenes": [{"name": "v.npy", "options": {"white_level": "x"}}]}, root=tmp_path)
    assert info.value.name == "scenes[0].options.white_level"


def test_base_from_a_config_file(tmp_path):
    from optics_sim.config import dump_toml, from_dict
    from optics_sim.run.config import RunConfig

    (tmp_path / "config.toml").write_text(dump_toml(from_dict(RunConfig, {**BASE, "noise": {"photons": 50.0}})))
    study = parse_study({"base": "config.toml", "axes": {"seed": [1, 2]}}, root=tmp_path)
    assert [p.config.noise.photons for p in study.points()] == [50.0, 50.0]
    assert [p.config.seed for p in study.points()] == [1, 2]


def _run_with_a_failing_method(tmp_path, methods: list[str]) -> dict:
    """Run the tiny study over ``methods`` into ``tmp_path/out``; 'test_fails' raises (a solver that diverged)."""
    import reconstruct

    @reconstruct.register_method("test_fails")
    def _fails(y, operator, **options):
        raise RuntimeError("solver diverged")

    try:
        text = study_text(extra=f"methods = {json.dumps(methods)}")
        return run_study(write(tmp_path, text), tmp_path / "out", workers=1, progress=False)
    finally:
        del reconstruct.METHODS["test_fails"]


def test_run_writes_one_row_per_point_and_records_failures(tmp_path):
    import pyarrow.parquet as pq

    summary = _run_with_a_failing_method(tmp_path, ["nni", "test_fails"])
    assert (summary["points"], summary["ok"], summary["failed"]) == (16, 8, 8)
    table = pq.read_table(summary["results"]).to_pylist()
    assert len(table) == 16
    by_method = {m: [r for r in table if r["recon.method"] == m] for m in ("nni", "test_fails")}
    assert all(r["status"] == "ok" and r["psnr_db"] > 10 and 0 < r["ssim"] <= 1 for r in by_method["nni"])
    assert all(r["status"] == "error" and "solver diverged" in r["error"] for r in by_method["test_fails"])
    row = by_method["nni"][0]
    assert row["seconds.total"] >= row["seconds.reconstruction"] > 0
    assert row["versions.numpy"] and row["versions.python"]
    assert {"grid.mask.kind", "grid.noise.sigma", "grid.repeat", "noise.sigma", "seed", "mask.T"} <= set(row)
    assert len(row["psnr_per_frame"]) == 4
    assert "reconstruction (nni): PSNR" in row["log"]  # what the run printed
    # The noise seed differs between repeats, so their PSNRs differ for sigma > 0.
    noisy = [r for r in by_method["nni"] if r["noise.sigma"] > 0 and r["mask.kind"] == "spca"]
    assert {r["seed"] for r in noisy} == {0, 1} and noisy[0]["psnr_db"] != noisy[1]["psnr_db"]


KILLER = textwrap.dedent(
    """
    import os, sys
    import reconstruct
    from optics_sim.study import run_study

    @reconstruct.register_method("test_dies")
    def _dies(y, operator, **options):
        os._exit(9)  # the process is killed in the middle of this point

    run_study(sys.argv[1], sys.argv[2], workers=1, progress=False)
    """
)


def test_resume_after_a_kill_redoes_only_the_unfinished_point(tmp_path):
    import reconstruct

    path = write(tmp_path, study_text(extra='methods = ["nni", "test_dies"]', axes='"noise.sigma" = [0.01]'))
    out = tmp_path / "out"
    script = write(tmp_path, KILLER, "killer.py")
    done = subprocess.run([sys.executable, str(script), str(path), str(out)], capture_output=True, text=True)
    assert done.returncode == 9, done.stderr
    parts = read_parts(out)
    # Grid order is mask, method, repeat: the two spca/nni points finished before the kill in
    # point 2; the point in flight left nothing, not even a temporary file.
    assert sorted(r["point"] for r in parts.values()) == [0, 1]
    assert {r["recon.method"] for r in parts.values()} == {"nni"}
    assert not [p for p in (out / "parts").iterdir() if p.name.startswith(".")]
    before = {k: (out / "parts" / f"{k}.json").read_text() for k in parts}

    reconstruct.register_method("test_dies")(reconstruct.METHODS["nni"])
    try:
        summary = run_study(path, out, workers=1, progress=False)
    finally:
        del reconstruct.METHODS["test_dies"]
    assert (summary["skipped"], summary["ran"], summary["ok"]) == (2, 6, 8)
    after = read_parts(out)
    assert {k: (out / "parts" / f"{k}.json").read_text() for k in parts} == before
    assert {after[k]["pid"] for k in after if k not in parts} == {os.getpid()}


def test_repeats_of_a_noise_free_point_share_its_run(tmp_path):
    """They ran the same reconstruction again (an INR's minutes) for an identical row."""
    path = write(tmp_path, study_text(extra='methods = ["nni"]', axes='"noise.sigma" = [0.0, 0.02]')
                 .replace('masks = ["spca", "random"]', 'masks = ["spca"]'))
    out = tmp_path / "out"
    summary = run_study(path, out, workers=1, progress=False)
    assert (summary["points"], summary["ran"], summary["shared"], summary["ok"]) == (4, 3, 1, 4)
    rows = {r["point"]: r for r in read_parts(out).values()}
    assert rows[1]["repeat_of"] == rows[0]["key"] and rows[1]["grid.repeat"] == 1 and rows[1]["seed"] == 0
    assert rows[1]["psnr_db"] == rows[0]["psnr_db"] and rows[3]["psnr_db"] != rows[2]["psnr_db"]
    # The run's row gone (a point that failed and is retried): its repeat follows its new row.
    (out / "parts" / f"{rows[0]['key']}.json").unlink()
    (out / "parts" / f"{rows[1]['key']}.json").write_text(json.dumps({**rows[1], "psnr_db": -1.0}))
    again = run_study(path, out, workers=1, progress=False)
    assert (again["ran"], again["skipped"], again["shared"]) == (1, 2, 1)
    after = {r["point"]: r for r in read_parts(out).values()}
    assert after[1] == {**after[0], "key": rows[1]["key"], "point": 1, "grid.repeat": 1, "repeat_of": rows[0]["key"],
                        "wall_seconds": 0.0}


def test_failed_points_are_kept_unless_retried(tmp_path):
    import reconstruct

    @reconstruct.register_method("test_flaky")
    def _flaky(y, operator, **options):
        raise RuntimeError("transient")

    path = write(tmp_path, study_text(extra='methods = ["test_flaky"]', axes='"noise.sigma" = [0.01]'))
    try:
        assert run_study(path, tmp_path / "out", workers=1, progress=False)["failed"] == 4
        assert run_study(path, tmp_path / "out", workers=1, progress=False)["ran"] == 0
        reconstruct.METHODS["test_flaky"] = reconstruct.METHODS["nni"]
        summary = run_study(path, tmp_path / "out", workers=1, retry_failed=True, progress=False)
    finally:
        del reconstruct.METHODS["test_flaky"]
    assert (summary["ran"], summary["ok"], summary["failed"]) == (4, 4, 0)


TERMINATED = textwrap.dedent(
    """
    import os, signal, sys, time
    import reconstruct
    from optics_sim.cli import main

    @reconstruct.register_method("test_slow")
    def _slow(y, operator, **options):
        if os.path.exists(sys.argv[3]):
            os.kill(os.getpid(), signal.SIGTERM)  # as timeout or a scheduler sends it
            time.sleep(30)
        open(sys.argv[3], "w").close()
        return reconstruct.METHODS["nni"](y, operator)

    sys.exit(main(["study", sys.argv[1], "--out", sys.argv[2], "--workers", "1"]))
    """
)


def test_a_study_stopped_by_sigterm_writes_its_table_and_one_with_failures_exits_3(tmp_path):
    """SIGTERM left the table of a run's first rows (or none), and failed points exited with 0."""
    import reconstruct
    from optics_sim.cli import main

    path = write(tmp_path, study_text(extra='methods = ["test_slow"]', axes='"noise.sigma" = [0.01]'))
    script = write(tmp_path, TERMINATED, "terminated.py")
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, str(script), str(path), str(out), str(tmp_path / "flag")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 130 and "interrupted" in done.stderr, done.stderr
    assert len(read_parts(out)) == 1 and (out / "results.csv").read_text().count("\n") == 2

    @reconstruct.register_method("test_flaky")
    def _flaky(y, operator, **options):
        raise RuntimeError("transient")

    try:
        flaky = write(tmp_path, study_text(extra='methods = ["test_flaky"]', axes='"noise.sigma" = [0.01]'), "f.toml")
        assert main(["study", str(flaky), "--out", str(tmp_path / "flaky"), "--workers", "1"]) == 3
    finally:
        del reconstruct.METHODS["test_flaky"]


RESULT_COLUMNS = ("key", "status", "psnr_db", "ssim", "psnr_per_frame", "noise.sigma", "mask.kind", "seed")


def _results(out: Path) -> list[tuple]:
    return sorted(tuple(json.dumps(r[c]) for c in RESULT_COLUMNS) for r in read_parts(out).values())


def test_process_pool_gives_the_same_rows_as_in_process(tmp_path):
    path = write(tmp_path, study_text())
    one = run_study(path, tmp_path / "one", workers=1, progress=False)
    two = run_study(path, tmp_path / "two", workers=2, progress=False)
    assert one["ok"] == two["ok"] == 8
    assert _results(tmp_path / "one") == _results(tmp_path / "two")
    pids = {r["pid"] for r in read_parts(tmp_path / "two").values()}
    assert os.getpid() not in pids


def _dies_on_point_1(point, out_dir, keep):
    """A point runner whose process dies (as on running out of memory) at point 1."""
    if point.index == 1:
        os._exit(3)
    return {"key": point.key, "point": point.index, "status": "ok"}


def test_a_worker_that_dies_fails_only_its_point(tmp_path):
    from optics_sim.study.executors import local_rows

    points = load_study(write(tmp_path, study_text())).points()[:4]
    rows = {r["point"]: r for r in local_rows(points, str(tmp_path), False, 2, run=_dies_on_point_1)}
    assert sorted(rows) == [p.index for p in points]
    assert rows[1]["status"] == "error" and "worker process died" in rows[1]["error"]
    assert all(rows[p.index]["status"] == "ok" for p in points if p.index != 1)


def test_artifact_cache_builds_once_per_key(tmp_path):
    from physics.noise import NoiseConfig

    calls = []

    def build():
        calls.append(1)
        return {"n": len(calls)}

    first = artifact_cache(NoiseConfig(sigma=0.5), build, name="test", cache_dir=tmp_path)
    again = artifact_cache(NoiseConfig(sigma=0.5), build, name="test", cache_dir=tmp_path)
    other = artifact_cache(NoiseConfig(sigma=0.25), build, name="test", cache_dir=tmp_path)
    assert first == again == {"n": 1} and other == {"n": 2} and len(calls) == 2
    # Another process finds the artefact on disk instead of building it.
    code = (
        "import sys; from physics.noise import NoiseConfig; from optics_sim.cache import artifact_cache;"
        f"print(artifact_cache(NoiseConfig(sigma=0.5), lambda: sys.exit(3), name='test', cache_dir={str(tmp_path)!r}))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "{'n': 1}"


def test_a_store_shares_artefacts_and_a_failed_build_gives_its_claim_back():
    """The store protocol of the Ray executor, with the store actor's class used directly."""
    from optics_sim import cache
    from optics_sim.study.executors import _StoreActor

    store = _StoreActor()
    cache.use_store(store)
    try:
        with pytest.raises(RuntimeError, match="build failed"):
            artifact_cache({"k": 1}, lambda: (_ for _ in ()).throw(RuntimeError("build failed")), name="test")
        assert store.claim(cache.artifact_key({"k": 1}, "test"))  # given back, claimable again
        store.release(cache.artifact_key({"k": 1}, "test"))
        built = len(cache.BUILT)
        value = artifact_cache({"k": 1}, lambda: [1, 2], name="test")
        assert value == [1, 2] and store.keys() == [cache.artifact_key({"k": 1}, "test")]
        assert cache.BUILT[built:] == store.keys()
        cache._MEMORY.clear()  # as another worker: it reads the store instead of building
        assert artifact_cache({"k": 1}, lambda: pytest.fail("built twice"), name="test") == [1, 2]
    finally:
        cache.use_store(None)
        cache._MEMORY.clear()


def test_plots_show_the_mean_over_repeats(tmp_path):
    from optics_sim.study.plots import heatmap_grid, line_series, plot_study

    path = write(tmp_path, study_text(axes='"noise.sigma" = [0.0, 0.05]\n"mask.T" = [4, 6]'))
    run_study(path, tmp_path / "out", workers=1, progress=False)
    rows = list(read_parts(tmp_path / "out").values())
    series = {s.label: s for s in line_series(rows, "noise.sigma", [0.0, 0.05], "psnr_db")}
    assert set(series) == {"nni / spca", "nni / random"}
    spca = [r["psnr_db"] for r in rows if r["mask.kind"] == "spca" and r["noise.sigma"] == 0.05]
    assert series["nni / spca"].mean[1] == pytest.approx(sum(spca) / len(spca))
    assert list(series["nni / spca"].count) == [4, 4]
    grid = heatmap_grid(rows, "mask.T", [4, 6], "noise.sigma", [0.0, 0.05], "ssim")["nni / spca"]
    cell = [r["ssim"] for r in rows if r["mask.kind"] == "spca" and r["noise.sigma"] == 0.0 and r["mask.T"] == 6]
    assert grid.shape == (2, 2) and grid[0, 1] == pytest.approx(sum(cell) / len(cell))
    files = plot_study(tmp_path / "out")
    names = sorted(f.name for f in files)
    assert "vs_noise_sigma.png" in names and "vs_mask_T.pdf" in names
    assert "heatmap_psnr_db_noise_sigma_mask_T.png" in names
    assert all(f.stat().st_size > 1000 for f in files)
    # A failed point leaves its value's mean out (the mean of the rest was of other points than
    # its neighbours', a false step), in the lines and in the heat maps.
    failed = next(r for r in rows if r["mask.kind"] == "spca" and r["noise.sigma"] == 0.05 and r["mask.T"] == 6)
    rows = [{**r, "status": "error"} if r is failed else r for r in rows]
    series = {s.label: s for s in line_series(rows, "noise.sigma", [0.0, 0.05], "psnr_db")}
    assert series["nni / spca"].x == (0.0,) and series["nni / random"].x == (0.0, 0.05)
    grid = heatmap_grid(rows, "mask.T", [4, 6], "noise.sigma", [0.0, 0.05], "ssim")["nni / spca"]
    assert np.isnan(grid[1, 1]) and np.isfinite(grid).sum() == 3


def test_one_method_listed_with_two_option_sets_draws_two_lines(tmp_path):
    """Both variants carried the grid label 'gaptv': one line whose band was their difference."""
    from optics_sim.study.plots import line_series

    methods = 'methods = [{ method = "gaptv", options = { iterations = 2 } }, { method = "gaptv", options = ' \
              '{ iterations = 6 } }, "nni"]'
    path = write(tmp_path, study_text(extra=methods, axes='"noise.sigma" = [0.01, 0.05]')
                 .replace('masks = ["spca", "random"]', 'masks = ["spca"]').replace("repeats = 2", "repeats = 1"))
    run_study(path, tmp_path / "out", workers=1, progress=False)
    rows = list(read_parts(tmp_path / "out").values())
    labels = sorted(s.label for s in line_series(rows, "noise.sigma", [0.01, 0.05], "psnr_db"))
    assert labels == ['gaptv {"iterations": 2} / spca', 'gaptv {"iterations": 6} / spca', "nni / spca"]
    assert all(s.count.tolist() == [1, 1] for s in line_series(rows, "noise.sigma", [0.01, 0.05], "psnr_db"))


def test_an_edited_study_relabels_the_runs_it_keeps_and_its_plots_are_redrawn_whole(tmp_path):
    from optics_sim.study.plots import plot_study

    out = tmp_path / "out"
    run_study(write(tmp_path, study_text(axes='"noise.sigma" = [0.0, 0.02]')), out, workers=1, progress=False)
    first = plot_study(out)
    assert (out / "plots" / "vs_noise_sigma.png").is_file()
    # An axis at the base's value and the values reordered: the same eight runs, in a new grid.
    edited = study_text(axes='"noise.sigma" = [0.02, 0.0]\n"noise.photons" = [0.0]', extra="")
    edited += "[plot]\nx = [\"noise.photons\"]\nheatmaps = []\nformats = [\"svg\"]\n"
    summary = run_study(write(tmp_path, edited), out, workers=1, progress=False)
    assert (summary["ran"], summary["skipped"], summary["shared"]) == (0, 6, 2) and not (out / "plots").exists()
    rows = sorted(read_parts(out).values(), key=lambda r: r["point"])
    assert [r["point"] for r in rows] == list(range(8))
    assert all(r["grid.noise.photons"] == 0.0 for r in rows)
    assert [r["grid.noise.sigma"] for r in rows[:4]] == [0.02, 0.02, 0.0, 0.0]
    assert all(r["noise.sigma"] == r["grid.noise.sigma"] for r in rows)
    second = plot_study(out)
    assert sorted(p.name for p in (out / "plots").iterdir()) == ["vs_noise_photons.svg"]
    assert second != first and not list(out.glob(".plots*"))
    # An axis narrowed sets its runs aside, out of the table; widened again, they come back.
    narrowed = run_study(write(tmp_path, study_text(axes='"noise.sigma" = [0.02]')), out, workers=1, progress=False)
    assert (narrowed["points"], narrowed["ran"], narrowed["set_aside"]) == (4, 0, 4) and len(read_parts(out)) == 4
    assert len(list((out / "aside" / "parts").glob("*.json"))) == 4
    widened = run_study(write(tmp_path, study_text(axes='"noise.sigma" = [0.0, 0.02]')), out, workers=1,
                        progress=False)
    assert (widened["points"], widened["ran"]) == (8, 0) and not list((out / "aside" / "parts").glob("*.json"))
    assert (widened["set_aside"], widened["restored"]) == (0, 4)


def test_a_damaged_study_folder_is_named_not_an_internal_error(tmp_path):
    from optics_sim.study.plots import plot_study

    path = write(tmp_path, study_text())
    run_study(path, tmp_path / "out", workers=1, progress=False)
    part = sorted((tmp_path / "out" / "parts").glob("*.json"))[0]
    part.write_text("")
    with pytest.raises(ParameterError, match="damaged: delete it") as info:
        run_study(path, tmp_path / "out", workers=1, progress=False)
    assert info.value.name == "part" and str(part) in str(info.value)
    part.unlink()
    assert run_study(path, tmp_path / "out", workers=1, progress=False)["ran"] == 1
    (tmp_path / "out" / "study.json").write_text("{}")
    with pytest.raises(ParameterError, match="damaged"):
        plot_study(tmp_path / "out")
    (tmp_path / "out" / "study.json").write_text("{")
    with pytest.raises(ParameterError, match="damaged"):
        run_study(path, tmp_path / "out", workers=1, progress=False)


def test_plot_refuses_a_study_with_nothing_to_draw(tmp_path):
    from optics_sim.study.plots import plot_study

    _run_with_a_failing_method(tmp_path, ["test_fails"])
    with pytest.raises(ParameterError, match="none of its 8 has finished without an error"):
        plot_study(tmp_path / "out")
    text = study_text() + '[plot]\nmetrics = ["metrics.nothing"]\n'  # a column no row has
    run_study(write(tmp_path, text, "other.toml"), tmp_path / "other", workers=1, progress=False)
    with pytest.raises(ParameterError, match="plot.metrics='metrics.nothing'"):
        plot_study(tmp_path / "other")
    assert not (tmp_path / "other" / "plots").exists()


@pytest.mark.parametrize("path", sorted((Path(__file__).parents[2] / "docs" / "studies").glob("*.toml")),
                         ids=lambda p: p.name)
def test_shipped_example_studies_validate(path):
    if "cacti:" in path.read_text() and not cacti_available():
        pytest.skip("the study reads the CACTI videos, which are not at hand")
    assert load_study(path).points()


def test_a_study_folder_runs_one_study_at_a_time(tmp_path):
    """Two processes on one folder both ran every point; the second is refused while the first holds it."""
    from filelock import FileLock

    from optics_sim.study.runner import LOCK

    path, out = write(tmp_path, study_text(axes='"noise.sigma" = [0.01]')), tmp_path / "out"
    out.mkdir()
    with FileLock(out / LOCK, timeout=0):  # another study running in it
        with pytest.raises(ParameterError, match="no other optics-sim study is running in"):
            run_study(path, out, workers=1, progress=False)
    assert run_study(path, out, workers=1, progress=False)["ran"] == 4


def test_a_line_runs_in_the_order_of_x_and_the_points_not_drawn_are_counted(tmp_path, monkeypatch):
    """An axis given out of order drew its line back and forth; failed points vanished without a word."""
    from optics_sim.study import plots

    path = write(tmp_path, study_text(axes='"noise.sigma" = [0.05, 0.0, 0.02]', extra="").replace(
        'masks = ["spca", "random"]\nrepeats = 2', 'masks = ["spca"]'))
    run_study(path, tmp_path / "out", workers=1, progress=False)
    parts = plots.read_parts(tmp_path / "out")
    last = next(k for k, row in parts.items() if row["grid.noise.sigma"] == 0.02)  # left: 0.05, 0.0 in file order
    parts[last] = {**parts[last], "status": "failed"}
    monkeypatch.setattr(plots, "read_parts", lambda _: parts)
    figures = []
    monkeypatch.setattr(plots, "_save", lambda fig, stem, formats: figures.append(fig) or [stem])
    plots.plot_study(tmp_path / "out")
    line, still = figures[0].axes[0].lines
    assert list(line.get_xdata()) == sorted(line.get_xdata()) and len(line.get_xdata()) == 2
    assert "1 of 3 points failed: not drawn" in figures[0]._suptitle.get_text()
    # the floor drawn beside: a still photograph of the scene scores the same at every noise level
    assert still.get_label().startswith("a still of the scene")
    kept = [r for k, r in parts.items() if k != last]
    assert np.allclose(still.get_ydata(), kept[0]["metrics.still.psnr_db"])


def test_bench_repeats_draw_the_renders_noise_anew_by_default(tmp_path):
    """The render's Monte-Carlo noise is most of a bench shot's ('add'); repeats kept it and their spread
    understated the noise (render.seed moved PSNR by 0.24 dB, seed by 0.06 dB)."""
    text = textwrap.dedent("""
        repeats = 2
        [study]
        name = "repeats"
        [base]
        scene = { rows = 32, cols = 32 }
        mask = { T = 4 }
        [axes]
        "noise.sigma" = [0.01]
        """)
    bench = load_study(write(tmp_path, text.replace('"noise.sigma" = [0.01]', '"camera.signal_e" = [3000.0]')))
    assert [(p.config.seed, p.config.render.seed) for p in bench.points()] == [(0, 0), (1, 1)]
    ideal = load_study(write(tmp_path, text.replace("[base]", '[base]\nmodel = "ideal"'), "ideal.toml"))
    assert [(p.config.seed, p.config.render.seed) for p in ideal.points()] == [(0, 0), (1, 0)]


def test_an_unquoted_dotted_axis_and_a_plot_folder_are_named_as_written(tmp_path, capsys):
    from optics_sim.cli import main

    with pytest.raises(ParameterError, match=r'axes.noise=.*dotted name is quoted: "noise.sigma" = '):
        load_study(write(tmp_path, study_text(axes="noise.sigma = [0.0, 0.02]")))
    with pytest.raises(ParameterError, match=r"axes.noise.sigma.start=None .*needs start and stop"):
        load_study(write(tmp_path, study_text(axes='"noise.sigma" = {}'), "empty.toml"))
    assert main(["plot", str(tmp_path)]) == 2
    assert "optics-sim plot: error: DIR=" in capsys.readouterr().err  # a positional argument, not --out


def test_an_executor_option_the_executor_does_not_take_is_refused(tmp_path):
    """--workers with --ray (and a Ray address with the local executor) were ignored without a word."""
    path = write(tmp_path, study_text())
    with pytest.raises(ParameterError, match=r"workers=2 .*none with Ray"):
        run_study(path, tmp_path / "out", executor="ray", workers=2, progress=False)
    with pytest.raises(ParameterError, match=r"ray_address='auto' .*none with the local executor"):
        run_study(path, tmp_path / "out", executor="local", ray_address="auto", progress=False)
    assert not (tmp_path / "out").exists()


def test_worker_processes_are_refused_for_a_script_read_from_stdin(tmp_path):
    """Spawned workers run the main script again; from stdin every point failed as 'worker process died'."""
    script = textwrap.dedent(f"""
        from optics_sim.study import run_study
        from physics._validate import ParameterError
        try:
            run_study({str(write(tmp_path, study_text()))!r}, {str(tmp_path / "out")!r}, workers=2, progress=False)
        except ParameterError as err:
            print(err)
        """)
    done = subprocess.run([sys.executable, "-"], input=script, capture_output=True, text=True, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}, timeout=120)
    assert "workers=2 is not allowed: 1 when the main script is '<stdin>'" in done.stdout, done.stderr
    assert not (tmp_path / "out").exists()


def test_a_study_key_inside_a_table_is_told_where_it_belongs(tmp_path):
    text = study_text().replace('name = "tiny"', 'name = "tiny"\nrepeats = 2')
    with pytest.raises(ParameterError, match=r"study.repeats=2 .*unknown key.*put it above the first \[table\]"):
        load_study(write(tmp_path, text))


def test_rows_record_the_code_that_computed_them_and_a_resume_counts_the_others(tmp_path):
    from optics_sim.provenance import code_fingerprint

    path, out = write(tmp_path, study_text(axes='"noise.sigma" = [0.01]')), tmp_path / "out"
    assert run_study(path, out, workers=1, progress=False)["other_code"] == 0
    parts = read_parts(out)
    assert {row["versions.code"] for row in parts.values()} == {code_fingerprint()}
    key, row = next(iter(parts.items()))
    (out / "parts" / f"{key}.json").write_text(json.dumps({**row, "versions.code": "0" * 16}))
    summary = run_study(path, out, workers=1, progress=False)
    assert (summary["ran"], summary["other_code"]) == (0, 1)


def test_a_video_the_loader_refuses_is_refused_when_the_study_is_read(tmp_path):
    """An ambiguous .mat, 0-255 floats, a short GIF: each failed every point of it at run time."""
    import imageio.v3 as iio
    import scipy.io

    scipy.io.savemat(tmp_path / "two.mat", {"clip": np.zeros((32, 32, 8)), "bg": np.zeros((32, 32, 8))})
    np.save(tmp_path / "f255.npy", np.full((8, 32, 32), 200.0))
    iio.imwrite(tmp_path / "short.gif", (np.arange(3)[:, None, None] * 80 + np.zeros((3, 32, 32))).astype(np.uint8))
    for entry, name in (("two.mat", "scenes[0]"), ({"name": "two.mat", "options": {"variable": "nope"}},
                                                   "scenes[0].options.variable"), ("f255.npy", "scenes[0]")):
        with pytest.raises(ParameterError) as info:
            parse_study({"base": BASE, "scenes": [entry]}, root=tmp_path)
        assert info.value.name == name
    with pytest.raises(ParameterError, match="mask.T=4.*too few frames.*has 3"):
        parse_study({"base": BASE, "scenes": ["short.gif"]}, root=tmp_path).points()


def test_option_values_equal_as_numbers_are_one_point():
    """A TV weight of 1 and 1.0 ran twice under two keys (typed fields were already coerced)."""
    base = {**BASE, "recon": {"method": "gaptv", "options": {"iterations": 4}}}
    with pytest.raises(ParameterError, match="there twice.*two that coerce to one"):
        parse_study({"base": base, "axes": {"recon.options.tv_weight": [1, 1.0]}}).points()
    keys = [p.key for p in parse_study({"base": base, "axes": {"recon.options.tv_weight": [1, 2.0]}}).points()]
    assert len(set(keys)) == 2


def test_a_base_scenes_video_path_is_the_study_files(tmp_path, monkeypatch):
    """It resolved against the working folder at run time, fingerprint included."""
    (tmp_path / "vids").mkdir()
    np.save(tmp_path / "vids" / "v.npy", np.random.default_rng(0).random((6, 32, 32)).astype(np.float32))
    monkeypatch.chdir(tmp_path.parent)
    base = {**BASE, "scene": {"name": "vids/v.npy", "rows": 32, "cols": 32}}
    study = parse_study({"base": base}, root=tmp_path)
    assert study.base.scene.name == str((tmp_path / "vids" / "v.npy").resolve())
    assert len(study.points()) == 1


def test_the_photo_scenes_image_file_is_kept_absolute_and_keys_its_points(tmp_path):
    """Relative, it resolved against the working folder; replaced, the study reused its points."""
    import imageio.v3 as iio

    iio.imwrite(tmp_path / "img.png", (np.random.default_rng(0).random((40, 40)) * 255).astype(np.uint8))
    entry = [{"name": "photo", "options": {"image": "img.png", "motion": "pan"}}]
    study = parse_study({"base": BASE, "scenes": entry}, root=tmp_path)
    point = study.points()[0]
    assert point.config.scene.options["image"] == str((tmp_path / "img.png").resolve())
    iio.imwrite(tmp_path / "img.png", (np.random.default_rng(1).random((40, 40)) * 255).astype(np.uint8))
    assert study.points()[0].key != point.key
