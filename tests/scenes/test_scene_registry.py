"""scenes.load_scene dispatch and scenes layering."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import scenes
from scenes import SCENES, SceneError, list_scenes, load_scene


def test_list_scenes_has_the_required_ones():
    assert {"fan", "spinner", "lightning", "bars", "moving_disc", "static_blocks"} <= set(
        list_scenes()
    )
    assert list_scenes()[: len(SCENES)] == sorted(SCENES) and "cacti:traffic48" in list_scenes()


def test_name_dispatches_to_the_generator():
    video = load_scene("fan", size="16x20", frames=3, seed=4, blades=3)
    np.testing.assert_array_equal(video, SCENES["fan"]((16, 20), 3, seed=4, blades=3))


def test_path_dispatches_to_load_video(tmp_path):
    data = np.random.default_rng(0).random((6, 8, 8)).astype(np.float32)
    np.save(tmp_path / "v.npy", data)
    np.testing.assert_array_equal(load_scene(tmp_path / "v.npy", frames=2, start=1), data[1:3])
    assert load_scene(str(tmp_path / "v.npy"), size=4, frames=6).shape == (6, 4, 4)


def test_unknown_name_lists_the_scenes():
    with pytest.raises(SceneError, match="fan.*lightning.*spinner"):
        load_scene("fann", size=8, frames=2)


def test_missing_path_is_not_taken_for_a_name(tmp_path):
    with pytest.raises(SceneError, match="gone.npy"):
        load_scene(tmp_path / "gone.npy", size=8, frames=2)


def test_procedural_scene_needs_size_and_frames():
    with pytest.raises(SceneError, match="size"):
        load_scene("fan", frames=2)
    with pytest.raises(SceneError, match="frames"):
        load_scene("fan", size=8)


def test_a_scenes_options_are_its_generators_keywords():
    assert scenes.scene_options("photo") == {"image": "camera", "motion": "pan", "speed": 1.0, "white_level": None}
    assert "blades" in scenes.scene_options("fan") and "seed" not in scenes.scene_options("fan")
    with pytest.raises(SceneError, match="scene.options.blade.*takes blades"):
        scenes.check_scene_options("fan", {"blade": 3}, prefix="scene.options")
    with pytest.raises(SceneError, match="scene.options.blades=0"):  # a value, by the generator
        scenes.check_scene_options("fan", {"blades": 0}, prefix="scene.options")
    # the values the generator takes, numpy numbers too (a JSON round trip made them strings)
    assert scenes.check_scene_options("fan", {"speed_rad_per_frame": np.float32(0.2)})
    assert load_scene("fan", size=16, frames=2, speed_rad_per_frame=np.float32(0.2)).shape == (2, 16, 16)


def test_load_scene_refuses_an_option_by_name_before_the_generator_runs():
    with pytest.raises(SceneError, match="options.blade.*takes blades"):
        load_scene("fan", size=8, frames=2, blade=3)
    with pytest.raises(SceneError, match="options.blades.*takes start"):
        load_scene("no_such.npy", size=8, frames=2, blades=3)
    with pytest.raises(SceneError, match="seed=-1"):
        load_scene("fan", size=8, frames=2, seed=-1)


def test_scenes_imports_nothing_of_ours():
    for source in Path(scenes.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(source.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            for name in names:
                assert name.split(".")[0] not in {"optics_sim", "reconstruct"}, source.name


def test_dataset_videos_are_scenes(cacti_dir):
    from scenes.data import verify

    assert "cacti:drop40" in list_scenes()
    assert set(verify("cacti")) == {"drop40", "runner40", "traffic48"}
    video = load_scene("cacti:drop40", size=32, frames=4)
    assert video.shape == (4, 32, 32)


def test_a_missing_dataset_says_how_to_get_it(tmp_path, monkeypatch):
    monkeypatch.setenv("COSUP_DATA", str(tmp_path))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with pytest.raises(SceneError, match="optics-sim data fetch cacti"):
        load_scene("cacti:drop40", size=8, frames=2)
    with pytest.raises(SceneError, match="cacti:drop40"):
        load_scene("cacti:nothing", size=8, frames=2)


def test_a_truncated_dataset_file_is_named_as_such(tmp_path, monkeypatch, cacti_dir):
    """It read as a .mat without its 'orig' array: a wrong file, not a truncated one."""
    from scenes import data

    (tmp_path / "cacti").mkdir()
    (tmp_path / "cacti" / "drop40.mat").write_bytes((cacti_dir / "drop40.mat").read_bytes()[:100_000])
    monkeypatch.setenv("COSUP_DATA", str(tmp_path))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with pytest.raises(SceneError, match="scene='cacti:drop40'.*SHA-256 differs.*data fetch cacti"):
        load_scene("cacti:drop40", size=8, frames=2)
    assert "no runner40.mat in" in data.verify("cacti")["runner40"]


def test_another_readable_video_under_a_dataset_name_is_refused(tmp_path, monkeypatch):
    """A random video saved as cacti/drop40.mat ran as drop40 (20.9 against 30.8 dB), its
    configuration the same as the real one's."""
    import scipy.io

    (tmp_path / "cacti").mkdir()
    orig = np.random.default_rng(0).integers(0, 256, (16, 16, 8), dtype=np.uint8)
    scipy.io.savemat(tmp_path / "cacti" / "drop40.mat", {"orig": orig})
    monkeypatch.setenv("COSUP_DATA", str(tmp_path))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert load_scene(str(tmp_path / "cacti" / "drop40.mat"), frames=2).shape == (2, 16, 16)  # as a path: fine
    with pytest.raises(SceneError, match="scene='cacti:drop40'.*its pinned file.*SHA-256 differs"):
        load_scene("cacti:drop40", size=8, frames=2)


def test_fetch_checks_the_pinned_hash(tmp_path, monkeypatch):
    """A download whose bytes differ from the pinned SHA-256 is refused and not kept."""
    import io
    import urllib.request

    from scenes import data

    monkeypatch.setenv("COSUP_DATA", str(tmp_path / "none"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(urllib.request, "urlopen", lambda url, timeout: io.BytesIO(b"not the video"))
    with pytest.raises(SceneError, match="SHA-256"):
        data.fetch("cacti", log=lambda _msg: None)
    assert not list((tmp_path / "cache").rglob("*.mat")) and not list((tmp_path / "cache").rglob(".*part"))


def test_fetch_replaces_a_truncated_copy_in_the_cache_but_never_touches_the_users_folder(
        tmp_path, monkeypatch, cacti_dir):
    import io
    import shutil
    import urllib.request

    from scenes import data

    good = (cacti_dir / "drop40.mat").read_bytes()
    cache = tmp_path / "cache" / "cosup-toolkit" / "cacti"
    cache.mkdir(parents=True)
    for name in ("drop40.mat", "runner40.mat", "traffic48.mat"):
        shutil.copy(cacti_dir / name, cache / name)
    (cache / "drop40.mat").write_bytes(good[:1000])  # a download cut short
    monkeypatch.delenv("COSUP_DATA", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    fetched = []
    monkeypatch.setattr(urllib.request, "urlopen", lambda url, timeout: fetched.append(url) or io.BytesIO(good))
    assert "hash differs" in data.verify("cacti")["drop40"]
    data.fetch("cacti", log=lambda _msg: None)
    assert len(fetched) == 1 and data.verify("cacti")["drop40"].startswith("ok")
    users = tmp_path / "mine" / "cacti"
    users.mkdir(parents=True)
    (users / "drop40.mat").write_bytes(good[:1000])
    monkeypatch.setenv("COSUP_DATA", str(tmp_path / "mine"))
    with pytest.raises(SceneError, match="COSUP_DATA"):
        data.fetch("cacti", log=lambda _msg: None)
    assert (users / "drop40.mat").read_bytes() == good[:1000] and len(fetched) == 1
