"""Typed configs: YAML and CLI fill them, unknown keys and bad values are rejected by name."""

import pytest

from levelk_sumo.config import DRIVER_PARAM_SETS, EnvConfig, load_config, parse_overrides, save_config
from levelk_sumo.errors import ConfigError


def test_defaults_are_the_papers_numbers():
    c = EnvConfig()
    assert c.sim_step == 0.1 and c.decision_period == 5
    assert c.scene.n_cars == (10, 50) and c.scene.gap == (1.0, 6.0)
    assert (
        c.scene.v0 == (1.0, 2.0)
        and c.scene.lateral_offset == (-0.75, 0.75)
        and c.scene.heading == (-0.1, 0.1)
    )
    assert c.vehicle.kp_lat == 3.0 and c.vehicle.kd_lat == 3.0
    assert c.vehicle.max_steering == 0.5 and c.vehicle.max_steering_rate == 0.4
    assert c.driver_params().time_headway == (3.5, 4.5)
    assert DRIVER_PARAM_SETS["lineage_headway"].time_headway == (1.0, 2.0)


def test_yaml_and_overrides(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("scene:\n  n_cars: [20, 30]\ndriver_set: lineage_headway\n")
    c = load_config(EnvConfig, f, parse_overrides(["task.timeout=30", "observation.n_slots=6"]))
    assert c.scene.n_cars == (20, 30) and c.task.timeout == 30.0 and c.observation.n_slots == 6
    assert c.driver_params().time_headway == (1.0, 2.0)
    out = tmp_path / "resolved.yaml"
    save_config(c, out)
    assert load_config(EnvConfig, out) == c


def test_unknown_key_is_named_with_suggestion():
    with pytest.raises(ConfigError, match=r"unknown config key 'scene.n_car'.*did you mean 'scene.n_cars'"):
        load_config(EnvConfig, None, {"scene.n_car": "[5, 5]"})
    with pytest.raises(ConfigError, match="unknown config key 'sim_stepp'"):
        load_config(EnvConfig, None, {"sim_stepp": "0.2"})


def test_bad_values_are_named(tmp_path):
    with pytest.raises(ConfigError, match="scene.n_cars"):
        load_config(EnvConfig, None, {"scene.n_cars": "[50, 10]"})
    with pytest.raises(ConfigError, match="expected an integer"):
        load_config(EnvConfig, None, {"decision_period": "fast"})
    with pytest.raises(ConfigError, match="unknown driver_set 'papr'"):
        load_config(EnvConfig, None, {"driver_set": "papr"})
    with pytest.raises(ConfigError, match="task.task"):
        load_config(EnvConfig, None, {"task.task": "overtake"})
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(EnvConfig, tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("scene: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(EnvConfig, bad)
    with pytest.raises(ConfigError, match="key=value"):
        parse_overrides(["scene.n_cars"])


def test_yaml_files_layer_key_by_key_then_overrides(tmp_path):
    first, second = tmp_path / "a.yaml", tmp_path / "b.yaml"
    first.write_text("scene:\n  n_cars: [20, 30]\n  v0: [1.5, 1.5]\ntask:\n  timeout: 30.0\n")
    second.write_text("scene:\n  n_cars: [40, 40]\n")  # replaces one key of scene, keeps the others
    config = load_config(EnvConfig, [first, second], {"task.timeout": "25"})
    assert config.scene.n_cars == (40, 40) and config.scene.v0 == (1.5, 1.5) and config.task.timeout == 25.0
    with pytest.raises(ConfigError, match="config file not found: .*missing.yaml"):
        load_config(EnvConfig, [first, tmp_path / "missing.yaml"])
    second.write_text("scene:\n  n_carz: [40, 40]\n")
    with pytest.raises(ConfigError, match="n_carz"):
        load_config(EnvConfig, [first, second])


def test_traffic_and_background_collisions_are_named_with_their_allowed_values():
    assert EnvConfig().traffic == "paper" and EnvConfig().background_collisions == "pass"
    assert load_config(EnvConfig, None, {"traffic": "sumo"}).traffic == "sumo"
    with pytest.raises(ConfigError, match=r"traffic must be one of 'paper', 'sumo', got 'sumo2'"):
        load_config(EnvConfig, None, {"traffic": "sumo2"})
    with pytest.raises(ConfigError, match=r"background_collisions must be one of 'pass', 'stop', got 'halt'"):
        load_config(EnvConfig, None, {"background_collisions": "halt"})
    with pytest.raises(ConfigError, match=r"sumo.partial_intrusions must be one of 'ghost', 'none'"):
        load_config(EnvConfig, None, {"sumo.partial_intrusions": "shadow"})
    with pytest.raises(ConfigError, match="sumo.lateral_resolution"):
        load_config(EnvConfig, None, {"sumo.lateral_resolution": "0"})


def test_paper_traffic_hashes_as_before_the_sumo_fields():
    """Result keys and folder names of paper-traffic configs do not see the fields added with SUMO traffic."""
    from levelk_sumo.config import identity_dict, to_dict

    paper = identity_dict(EnvConfig())
    assert {"traffic", "background_collisions", "sumo"}.isdisjoint(paper)
    added = (
        "traffic",
        "background_collisions",
        "sumo",
        "safety",
        "physics",
    )  # later sections too, at their defaults
    assert paper == {k: v for k, v in to_dict(EnvConfig()).items() if k not in added}
    sumo = identity_dict(load_config(EnvConfig, None, {"traffic": "sumo", "background_collisions": "stop"}))
    assert sumo["traffic"] == "sumo" and sumo["background_collisions"] == "stop" and "sumo" in sumo


def test_a_simulation_step_sumo_cannot_take_is_named():
    """SUMO steps whole milliseconds: a step it would round is refused, not run out of step with the kernels."""
    assert load_config(EnvConfig, None, {"sim_step": "0.05"}).sim_step == 0.05
    for bad in ("0.0125", "0.0005"):
        with pytest.raises(ConfigError, match="sim_step must be a whole number of milliseconds"):
            load_config(EnvConfig, None, {"sim_step": bad})
