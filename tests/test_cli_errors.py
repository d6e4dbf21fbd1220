"""Every command-line failure is one line on stderr naming what was wrong, exit code 2 (1 internal), no traceback,
and no output folder, partial folder or stale file is left behind."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import scipy.io

import reconstruct
from optics_sim.cli import main

SMALL = ["--model", "ideal", "--scene", "moving_disc", "--size", "16x16", "--T", "4"]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Bad input files, by name."""
    root = tmp_path_factory.mktemp("bad")
    out = {}

    def put(name, data: bytes):
        out[name] = root / name
        out[name].write_bytes(data)

    np.save(root / "empty.npy", np.zeros((0, 8, 8), np.float32))
    np.save(root / "nan.npy", np.full((4, 8, 8), np.nan, np.float32))
    np.save(root / "flat.npy", np.zeros((8, 8), np.float32))
    scipy.io.savemat(root / "noorig.mat", {"video": np.zeros((8, 8, 4)), "other": np.zeros((8, 8, 4))})
    scipy.io.savemat(root / "good.mat", {"orig": np.random.default_rng(0).random((16, 16, 8))})
    good = (root / "good.mat").read_bytes()
    put("truncated.mat", good[: len(good) // 3])
    put("garbage.exr", b"\x76\x2f\x31\x01 this is not an image" * 20)
    put("empty.exr", b"")
    put("mask.txt.npy", b"1 0 1\n0 1 0\n")
    put("text.png", b"not a png at all")
    put("plain_file", b"x")
    mixed = root / "mixed"
    mixed.mkdir()
    import imageio.v3 as iio

    iio.imwrite(mixed / "a.png", np.zeros((8, 8), np.uint8))
    iio.imwrite(mixed / "b.png", np.zeros((9, 8), np.uint8))
    for name in ("empty.npy", "nan.npy", "flat.npy", "noorig.mat", "good.mat", "mixed"):
        out[name] = root / name
    out["measurement.npy"] = root / "measurement.npy"
    np.save(out["measurement.npy"], np.zeros((16, 19), np.float32))
    out["big.npy"] = root / "big.npy"
    np.save(out["big.npy"], np.zeros((4, 20, 20), np.float32))
    out["mask.npy"] = root / "mask.npy"
    np.save(out["mask.npy"], np.ones((16, 16), np.float32))
    (root / "empty_study.toml").write_text("# nothing to run\n[study]\nname = 'empty'\n")
    out["empty_study.toml"] = root / "empty_study.toml"
    (root / "bad.toml").write_text("[scene\nname = 3\n")
    out["bad.toml"] = root / "bad.toml"
    return out


CASES = [
    # (id, argv with {file} placeholders and {out}, substring of the message)
    ("T too small", ["run", "--T", "1"], "mask.T"),
    ("T above the maximum", ["mask", "--T", "600"], "mask.T"),
    ("T wider than the scene", ["run", *SMALL[:-2], "--T", "40"], "scene.cols"),
    ("bad size", ["run", "--size", "12xA"], "--size"),
    ("unknown scene name", ["run", "--model", "ideal", "--scene", "no_such_scene", "--size", "16x16", "--T", "4"],
     "no_such_scene"),
    ("missing video", ["run", "--model", "ideal", "--scene", "{dir}/gone.mp4", "--size", "16x16", "--T", "4"],
     "existing video"),
    ("empty video", ["run", "--model", "ideal", "--scene", "{empty.npy}", "--size", "16x16", "--T", "4"], "frames"),
    ("NaN video", ["run", "--model", "ideal", "--scene", "{nan.npy}", "--size", "16x16", "--T", "4"], "NaN"),
    ("2-D video", ["run", "--model", "ideal", "--scene", "{flat.npy}", "--size", "16x16", "--T", "4"], "(T, H, W)"),
    (".mat without orig", ["run", "--model", "ideal", "--scene", "{noorig.mat}", "--size", "16x16", "--T", "4"],
     "orig"),
    ("truncated .mat", ["run", "--model", "ideal", "--scene", "{truncated.mat}", "--size", "16x16", "--T", "4"],
     "truncated.mat"),
    ("mixed-size frames", ["run", "--model", "ideal", "--scene", "{mixed}", "--size", "16x16", "--T", "2"], "size"),
    ("a truth of another size", ["reconstruct", "{measurement.npy}", "--mask", "{mask.npy}", "--truth", "{big.npy}",
                                 "--out", "{out}"], "truth="),
    ("a galvo mirror that clips every ray", ["run", "--size", "24x24", "--T", "4", "--quality", "draft", "--set",
                                              "bench.galvo.mirror_diameter_mm=0.01"], "mirror_diameter_mm = 0.01"),
    ("unknown method option", ["run", *SMALL, "--option", "iterations=3"], "recon.options.iterations"),
    ("unknown method", ["run", *SMALL, "--method", "magic"], "--method"),
    ("photons overflow", ["run", *SMALL, "--photons", "1e20"], "noise.photons"),
    ("sigma overflow", ["run", *SMALL, "--noise-sigma", "1e39"], "noise.sigma"),
    ("unknown --set key", ["run", *SMALL, "--set", "scene.nope=1"], "scene.nope"),
    ("derived setting contradicted", ["run", "--size", "16x16", "--T", "4", "--set", "exposure.n_frames=8"],
     "mask.T"),
    ("render of T wider than the scene", ["render", "--size", "16x16", "--T", "40"], "scene.cols"),
    ("render of the ideal model", ["render", "--size", "16x16", "--T", "4", "--set", "model=ideal"], "model="),
    ("bad option value before the render", ["run", "--size", "16x16", "--T", "4", "--method", "gaptv", "--option",
                                            "iterations=0"], "recon.options.iterations"),
    ("mask narrower than T", ["mask", "--size", "4x4", "--T", "8"], "size=(4, 4)"),
    ("mask larger than a DMD", ["mask", "--size", "100000x100000", "--T", "8"], "at most 16384"),
    ("--set without a value", ["run", *SMALL, "--set", "camera.quality"], "--set="),
    ("a camera for the ideal model", ["run", *SMALL, "--camera", "cmv4000-colour"], "--camera="),
    ("missing config", ["run", "--config", "{dir}/none.toml"], "config"),
    ("invalid config", ["run", "--config", "{bad.toml}"], "TOML"),
    ("output under a file", ["run", *SMALL, "--out", "{plain_file}/run"], "--out="),
    ("missing measurement", ["reconstruct", "{dir}/none.exr", "--mask", "{mask.npy}"], "measurement"),
    ("garbage EXR", ["reconstruct", "{garbage.exr}", "--mask", "{mask.npy}"], "OpenEXR"),
    ("empty EXR", ["reconstruct", "{empty.exr}", "--mask", "{mask.npy}"], "OpenEXR"),
    ("text file as a mask", ["reconstruct", "{measurement.npy}", "--mask", "{mask.txt.npy}"], "mask"),
    ("text file as a PNG mask", ["reconstruct", "{measurement.npy}", "--mask", "{text.png}"], "mask"),
    ("T against the measurement", ["reconstruct", "{measurement.npy}", "--mask", "{mask.npy}", "--T", "7"], "T=7"),
    ("no mask for an ideal-model measurement", ["reconstruct", "{measurement.npy}"], "--mask"),
    ("field PSF without a calibration", ["reconstruct", "{measurement.npy}", "--mask", "{mask.npy}", "--field-psf"],
     "field_psf"),
    ("unknown distortion model", ["calibrate", "{dir}", "--distortion", "poly9", "--out", "{dir}/cal"],
     "distortion='poly9'"),
    ("empty study", ["study", "{empty_study.toml}"], "study"),
    ("missing study", ["study", "{dir}/none.toml"], "study"),
    ("not a study folder", ["plot", "{dir}"], "study folder"),
    ("unknown flag", ["run", "--colour", "red"], "unrecognized"),
]


def _expand(argv, files, out):
    mapping = {f"{{{k}}}": str(v) for k, v in files.items()}
    mapping["{dir}"] = str(next(iter(files.values())).parent)
    expanded = []
    for arg in argv:
        for key, value in mapping.items():
            arg = arg.replace(key, value)
        expanded.append(arg)
    if expanded[0] in ("run", "mask", "reconstruct", "study", "render", "optics") and "--out" not in expanded:
        expanded += ["--out", str(out)]
    return expanded


@pytest.mark.parametrize(("argv", "message"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_and_leaves_nothing(files, tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    try:
        code = main(_expand(argv, files, out))
    except SystemExit as exit_:  # argparse's own errors
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert not out.exists() and not list(tmp_path.glob(".*partial*"))


def test_an_existing_run_folder_is_refused_then_replaced_whole(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", *SMALL, "--method", "cubic", "--out", str(out)]) == 0
    (out / "stale_from_an_older_run.txt").write_text("old")
    assert main(["run", *SMALL, "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "stale_from_an_older_run.txt").exists()  # refused: untouched
    assert main(["run", *SMALL, "--out", str(out), "--overwrite"]) == 0
    assert not (out / "stale_from_an_older_run.txt").exists()
    assert '"nni"' in (out / "metrics.json").read_text() or "nni" in (out / "config.toml").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_overwrite_never_deletes_a_folder_of_other_files_or_the_working_directory(tmp_path, capsys, monkeypatch):
    mine = tmp_path / "notes"
    mine.mkdir()
    (mine / "thesis.tex").write_text("mine")
    assert main(["mask", "--T", "4", "--size", "16x16", "--out", str(mine), "--overwrite"]) == 2
    assert "--out=" in capsys.readouterr().err and (mine / "thesis.tex").read_text() == "mine"
    monkeypatch.chdir(mine)
    for out in (".", "..", str(mine)):
        assert main(["mask", "--T", "4", "--size", "16x16", "--out", out, "--overwrite"]) == 2
        assert "working directory" in capsys.readouterr().err
    assert sorted(p.name for p in mine.iterdir()) == ["thesis.tex"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes"]


def test_a_killed_run_leaves_no_folder_and_its_leftovers_go_on_the_next_run(tmp_path):
    out = tmp_path / "run"
    leftover = tmp_path / ".run.partial-killed"  # what a killed run leaves beside its folder
    leftover.mkdir()
    (leftover / "config.toml").write_text("half")

    @reconstruct.register_method("test_interrupted")
    def interrupted(y, operator):
        raise KeyboardInterrupt

    @reconstruct.register_method("test_interrupted_in_a_kernel")
    def interrupted_in_a_kernel(y, operator):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as err:  # as Dr.Jit re-raises Ctrl-C in a kernel's Python callback
            raise RuntimeError("drjit.custom(...): error while performing a custom differentiable operation") from err

    try:
        assert main(["run", *SMALL, "--method", "test_interrupted", "--out", str(out)]) == 130
        assert main(["run", *SMALL, "--method", "test_interrupted_in_a_kernel", "--debug", "--out", str(out)]) == 130
    finally:
        del reconstruct.METHODS["test_interrupted"], reconstruct.METHODS["test_interrupted_in_a_kernel"]
    assert not out.exists() and not leftover.exists() and not list(tmp_path.iterdir())


def test_an_internal_error_is_one_line_exit_1_and_debug_shows_it(tmp_path, capsys):
    @reconstruct.register_method("test_broken")
    def broken(y, operator):
        raise RuntimeError("a bug\nover two lines")

    try:
        assert main(["run", *SMALL, "--method", "test_broken", "--out", str(tmp_path / "a")]) == 1
        err = capsys.readouterr().err
        assert "internal error: RuntimeError: a bug over two lines" in err and len(err.strip().splitlines()) == 1
        with pytest.raises(RuntimeError, match="a bug"):
            main(["--debug", "run", *SMALL, "--method", "test_broken", "--out", str(tmp_path / "b")])
        with pytest.raises(RuntimeError, match="a bug"):  # after the command too
            main(["run", *SMALL, "--method", "test_broken", "--out", str(tmp_path / "b"), "--debug"])
    finally:
        del reconstruct.METHODS["test_broken"]
    assert not list(tmp_path.iterdir())


def test_the_installed_command_prints_no_traceback(tmp_path):
    done = subprocess.run([sys.executable, "-m", "optics_sim", "run", "--T", "1", "--out", str(tmp_path / "x")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "mask.T" in done.stderr and "Traceback" not in done.stderr
    done = subprocess.run([sys.executable, "-m", "optics_sim", "--help"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "reconstruct" in done.stdout


STUDY = textwrap.dedent(
    """
    [study]
    name = "{name}"
    [base]
    model = "ideal"
    scene = {{ name = "moving_disc", rows = 16, cols = 16 }}
    mask = {{ T = 4 }}
    [axes]
    "noise.sigma" = {values}
    """
)


def test_a_study_folder_holds_one_study_and_an_edit_drops_what_left_its_grid(tmp_path, capsys):
    from optics_sim.study import read_parts

    first, other, edited = tmp_path / "a.toml", tmp_path / "b.toml", tmp_path / "a2.toml"
    first.write_text(STUDY.format(name="a", values="[0.0, 0.01]"))
    other.write_text(STUDY.format(name="b", values="[0.0]"))
    edited.write_text(STUDY.format(name="a", values="[0.0, 0.02]"))
    out = tmp_path / "study"
    assert main(["study", str(first), "--out", str(out), "--workers", "1"]) == 0
    assert main(["plot", str(out)]) == 0 and (out / "plots").is_dir()
    before = read_parts(out)
    assert main(["study", str(other), "--out", str(out), "--workers", "1"]) == 2
    assert "holds study 'a'" in capsys.readouterr().err
    assert read_parts(out) == before
    assert main(["study", str(edited), "--out", str(out), "--workers", "1"]) == 0
    after = read_parts(out)
    assert len(after) == 2 and {r["noise.sigma"] for r in after.values()} == {0.0, 0.02}
    kept = [k for k in before if before[k]["noise.sigma"] == 0.0]
    assert after[kept[0]] == before[kept[0]]  # the unchanged point was not rerun
    assert not (out / "plots").exists()  # figures of the study before its edit are gone


def test_a_study_refuses_a_folder_of_other_files(tmp_path, capsys):
    path = tmp_path / "a.toml"
    path.write_text(STUDY.format(name="a", values="[0.0]"))
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    assert main(["study", str(path), "--out", str(tmp_path / "busy")]) == 2
    assert "other files" in capsys.readouterr().err


@pytest.mark.skipif(not hasattr(os, "getppid") or sys.platform == "win32", reason="POSIX parent processes")
def test_study_workers_exit_when_their_parent_is_killed(tmp_path):
    import signal
    import time

    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent(
        """
        import sys
        from optics_sim.study import run_study

        if __name__ == "__main__":
            run_study(sys.argv[1], sys.argv[2], workers=2, progress=False)
        """
    ))
    study = tmp_path / "s.toml"
    study.write_text('methods = ["test_sleep"]\n' + STUDY.format(name="sleepy", values="[0.0, 0.01]"))
    # the spawned workers import the registry afresh: they get the sleeping method from sitecustomize
    (tmp_path / "sitecustomize.py").write_text(
        "import time, reconstruct\nreconstruct.register_method('test_sleep')(lambda y, operator: time.sleep(600))\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    parent = subprocess.Popen([sys.executable, str(script), str(study), str(tmp_path / "out")], env=env)
    try:
        workers = []
        for _ in range(240):
            time.sleep(0.5)
            done = subprocess.run(["pgrep", "-P", str(parent.pid)], capture_output=True, text=True)
            workers = [int(p) for p in done.stdout.split()]
            if len(workers) >= 2:
                break
        assert workers, "the study started no workers"
        time.sleep(3)  # let the workers pick up their points
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=30)
        deadline = time.time() + 30
        while time.time() < deadline and any(_alive(pid) for pid in workers):
            time.sleep(0.5)
        assert not any(_alive(pid) for pid in workers)
    finally:
        if parent.poll() is None:
            parent.kill()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as stat:  # a zombie has exited
        return stat.read().split()[2] != "Z"


def test_a_wavefront_psf_with_a_tilted_sensor_is_refused_before_rendering(capsys):
    from optics_sim.cli import main

    assert main(["run", "--size", "32x32", "--T", "4", "--quality", "draft",
                 "--set", "render.diffraction_psf=wavefront", "--set", "bench.sensor_tilt_deg=[2, 0]",
                 "--out", "/nonexistent/never"]) == 2
    err = capsys.readouterr().err
    assert "bench.sensor_tilt_deg=(2.0, 0.0) is not allowed: (0, 0) with render.diffraction_psf" in err
