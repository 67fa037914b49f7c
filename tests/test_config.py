"""Scenario configs: every shipped scenario loads; bad values are refused with the field named."""

import subprocess
import sys

import numpy as np
import pytest

from hybridnav.config import ScenarioConfig, load_scenario, load_toml, scenario_names
from hybridnav.errors import ConfigError, HybridnavError

PAPER_ROWS = {
    "reach2d", "reach2d-reward-t", "reach2d-moving", "reach2d-obstacles", "reach2d-obstacles-euclidean",
    "reach2d-obstacles-no-penalty", *(f"reach3d-obstacles-{k}" for k in (4, 8, 12, 16, 20)),
    *(f"search2d-groups-{g}" for g in range(1, 5)), *(f"search2d-moving-groups-{g}" for g in range(1, 5)),
    *(f"search2d-obstacles-groups-{g}" for g in range(1, 5)),
}


def test_every_paper_row_has_a_scenario():
    assert PAPER_ROWS <= set(scenario_names())


@pytest.mark.parametrize("name", scenario_names())
def test_shipped_scenarios_load_and_describe_themselves(name):
    cfg = load_scenario(name)
    assert cfg.name == name
    assert cfg.description
    assert cfg.paper.get("table"), "each shipped scenario names the paper's table it reproduces"


@pytest.mark.parametrize("field, value, words", [
    ("width", -3, "width must be an integer in"),
    ("dims", 4, "dims must be an integer in [2, 3], got 4"),
    ("task", "fly", "task must be one of"),
    ("distance", "chebyshev", "distance must be one of"),
    ("n_drones", 0, "n_drones must be an integer in"),
    ("obs_size", 21, "obs_size must be even"),
    ("obstacle_radius", float("nan"), "obstacle_radius must be a finite number"),
    ("reward_target", "yes", "reward_target must be true or false"),
    ("max_cycles", 2.5, "max_cycles must be an integer"),
    ("margin", 100, "margin 100 leaves no free cells"),
])
def test_bad_values_name_the_field_and_range(field, value, words):
    with pytest.raises(ConfigError, match=None) as e:
        load_scenario("reach2d", **{field: value})
    assert words in str(e.value)


def test_numpy_numbers_are_fields_and_bools_are_not():
    # A field set from an array (a sweep, a notebook) is a plain int afterwards: to_dict stays JSON.
    cfg = load_scenario("reach2d", n_drones=np.int64(3), obstacle_radius=np.float32(2.5), reward_target=np.bool_(False))
    assert type(cfg.n_drones) is int and type(cfg.obstacle_radius) is float and cfg.reward_target is False
    with pytest.raises(ConfigError, match=r"n_drones must be an integer in \[1, 64\], got True"):
        load_scenario("reach2d", n_drones=True)


def test_more_drones_than_free_cells_is_refused():
    with pytest.raises(ConfigError, match="more than the 4 free cells"):
        ScenarioConfig(width=12, height=12, margin=5, n_drones=5)


def test_unknown_key_in_toml_is_refused(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('task = "reach"\nspeed = 3\n')
    with pytest.raises(ConfigError, match="unknown key 'speed'"):
        load_toml(p)


def test_invalid_toml_and_missing_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("task = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_toml(p)
    with pytest.raises(ConfigError, match="unknown scenario"):
        load_scenario(str(tmp_path / "nope"))
    with pytest.raises(HybridnavError, match="cannot read"):
        load_toml(tmp_path / "nope.toml")


def test_override_of_unknown_field():
    with pytest.raises(ConfigError, match="unknown scenario field 'colour'"):
        load_scenario("reach2d", colour="red")


def test_config_round_trips_through_dict():
    from hybridnav.config import from_mapping

    cfg = load_scenario("reach3d-obstacles-8")
    assert from_mapping(cfg.to_dict()) == cfg


@pytest.mark.parametrize("content, words", [
    ("width = -1\n", "width must be an integer in [8, 2000], got -1"),
    ("nonsense = 1\n", "unknown key 'nonsense'"),
    ("dims = 2\nn_drones = 100000\n", "n_drones must be an integer in"),
    ('task = "reach"\ndims = 2\n[paper]\nx = 1\n[extra]\ny=2\n', "unknown key 'extra'"),
])
def test_cli_prints_one_line_error_exit_2(tmp_path, content, words):
    p = tmp_path / "s.toml"
    p.write_text(content)
    r = subprocess.run([sys.executable, "-m", "hybridnav.cli", "run", str(p)], capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0]


def test_cli_scenarios_lists_all():
    r = subprocess.run([sys.executable, "-m", "hybridnav.cli", "scenarios"], capture_output=True, text=True)
    assert r.returncode == 0
    names = [line.split()[0] for line in r.stdout.strip().splitlines()]
    assert names == scenario_names()


def test_3d_field_in_a_2d_scenario_is_refused(tmp_path):
    p = tmp_path / "flat.toml"
    p.write_text("dims = 2\nobs_levels = 3\n")
    with pytest.raises(ConfigError, match="obs_levels applies to 3D worlds only"):
        load_toml(p)


@pytest.mark.parametrize("value", [np.array([0.0, 0.0]), ["manhattan"], 3, None, b"manhattan"])
def test_a_choice_that_is_not_a_string_is_refused(value):
    # Found by the session command fuzz: reset(distance=array([0., 0.])) raised numpy's ValueError.
    with pytest.raises(ConfigError, match="distance must be one of 'manhattan', 'euclidean'"):
        load_scenario("reach2d-obstacles").replace(distance=value)


def test_2d_config_round_trips_through_dict():
    from hybridnav.config import from_mapping

    cfg = load_scenario("reach2d-obstacles")
    assert from_mapping(cfg.to_dict()) == cfg
