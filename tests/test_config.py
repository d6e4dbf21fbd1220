import numpy as np
import pytest

import scenes
from optics_sim.config import config_hash, dump_toml, load_toml, replace_dotted
from optics_sim.run.config import RunConfig, SceneConfig
from optics_sim.run.pipeline import load_scene_video
from physics._validate import ParameterError


def test_toml_round_trip_and_hash():
    config = replace_dotted(RunConfig(), "camera.signal_e", 3000.0)
    again = load_toml(RunConfig, dump_toml(config))
    assert again == config
    assert config_hash(again) == config_hash(config) != config_hash(RunConfig())


def test_a_setting_the_model_does_not_use_is_refused():
    """A run (or a study's axis) would record it and change nothing."""
    with pytest.raises(ParameterError, match=r"noise.sigma=0.01.*model = 'bench' does not use"):
        replace_dotted(RunConfig(), "noise.sigma", 0.01)
    with pytest.raises(ParameterError, match=r"bench.defocus_um=500.0.*model = 'ideal' does not use"):
        replace_dotted(RunConfig(model="ideal"), "bench.defocus_um", 500.0)
    with pytest.raises(ParameterError, match=r"render.spp"):
        load_toml(RunConfig, 'model = "ideal"\n[render]\nspp = 4\n')
    assert replace_dotted(RunConfig(model="ideal"), "noise.sigma", 0.01).noise.sigma == 0.01


def test_unknown_and_bad_keys_are_named():
    with pytest.raises(ParameterError, match="mask.colour"):
        load_toml(RunConfig, "[mask]\ncolour = 3\n")
    with pytest.raises(ParameterError, match="mask.T"):
        load_toml(RunConfig, "[mask]\nT = 'many'\n")
    with pytest.raises(ParameterError, match="scene.nope"):
        replace_dotted(RunConfig(), "scene.nope", 1)
    with pytest.raises(ParameterError, match="noise.sigma"):
        replace_dotted(RunConfig(), "noise.sigma", -2.0)


@pytest.mark.parametrize("text, name", [
    ("[sensor]\npitch_um = -1.0\n", "sensor.pitch_um"),  # not "pitch_um", which [bench.dmd] has too
    ("[exposure]\nframe_rate_hz = -1.0\n", "exposure.frame_rate_hz"),
    ("[bench.galvo]\nsine_duty = 5.0\n", "bench.galvo.sine_duty"),  # not "galvo.sine_duty"
    ("[mask]\nT = 0\n", "mask.T"),
])
def test_a_files_bad_value_is_named_as_set_names_it(text, name):
    with pytest.raises(ParameterError) as info:
        load_toml(RunConfig, text)
    assert info.value.name == name
    dotted, value = name, float(text.split("= ")[1])
    with pytest.raises(ParameterError) as again:
        replace_dotted(RunConfig(), dotted, value)
    assert again.value.name == name


def test_a_run_sets_a_procedural_scenes_options():
    """The suite's photographs in motion, from a run's configuration; videos take their own options only."""
    config = replace_dotted(RunConfig(scene=SceneConfig("photo", 32, 32)), "scene.options.motion", "rotate")
    assert load_toml(RunConfig, dump_toml(config)) == config
    video = load_scene_video(config.scene, 4)
    np.testing.assert_array_equal(video, scenes.load_scene("photo", size=(32, 32), frames=4, motion="rotate"))
    assert not np.array_equal(video, scenes.load_scene("photo", size=(32, 32), frames=4))
    with pytest.raises(ParameterError, match="scene.options.spin"):
        SceneConfig("photo", options={"spin": 1})
    with pytest.raises(ParameterError, match="scene.options.motion='spin'.*'rotate'"):
        load_scene_video(SceneConfig("photo", 32, 32, options={"motion": "spin"}), 4)
    with pytest.raises(ParameterError, match="scene.options.motion.*the video 'cacti:drop40'.*white_level"):
        SceneConfig("cacti:drop40", options={"motion": "pan"})
    with pytest.raises(ParameterError, match="scene.options.white_level=-1"):
        SceneConfig("v.npy", options={"white_level": -1})
    with pytest.raises(ParameterError, match="scene.options.variable='x'.*.mat"):
        SceneConfig("v.npy", options={"variable": "x"})
    with pytest.raises(ParameterError, match="scene.name=''"):
        SceneConfig("")


def test_a_runs_video_takes_its_white_level(tmp_path):
    """12-bit data in 16-bit containers: white_level = 4095 reads it at its own scale."""
    data = (np.arange(4 * 16 * 16).reshape(4, 16, 16) % 4096).astype(np.uint16)
    np.save(tmp_path / "v.npy", data)
    config = SceneConfig(str(tmp_path / "v.npy"), 16, 16, options={"white_level": 4095})
    np.testing.assert_allclose(load_scene_video(config, 4), data / 4095.0, atol=1e-6)
