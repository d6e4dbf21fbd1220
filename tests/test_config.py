import pytest

from optics_sim.config import config_hash, dump_toml, load_toml, replace_dotted
from optics_sim.run.config import RunConfig
from physics._validate import ParameterError


def test_toml_round_trip_and_hash():
    config = replace_dotted(RunConfig(), "noise.sigma", 0.01)
    again = load_toml(RunConfig, dump_toml(config))
    assert again == config
    assert config_hash(again) == config_hash(config) != config_hash(RunConfig())


def test_unknown_and_bad_keys_are_named():
    with pytest.raises(ParameterError, match="mask.colour"):
        load_toml(RunConfig, "[mask]\ncolour = 3\n")
    with pytest.raises(ParameterError, match="mask.T"):
        load_toml(RunConfig, "[mask]\nT = 'many'\n")
    with pytest.raises(ParameterError, match="scene.nope"):
        replace_dotted(RunConfig(), "scene.nope", 1)
    with pytest.raises(ParameterError, match="noise.sigma"):
        replace_dotted(RunConfig(), "noise.sigma", -2.0)
