"""Configs load from YAML, round-trip, and reject bad values with the field and its range."""

import math

import pytest

from cotransport_env.config import CONFIG_DIR, ConfigError, load_config, to_dict


def test_every_shipped_config_loads_and_round_trips():
    names = sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))
    assert "paper_8quad" in names
    for name in names:
        cfg = load_config(name)
        assert load_config(cfg) == cfg
        assert to_dict(cfg)["name"] == cfg.name


def test_paper_numbers_are_configured_directly():
    cfg = load_config()
    assert cfg.payload.mass == 2.0
    assert cfg.payload.inertia == (0.17, 0.17, 0.34)
    assert cfg.quadrotor.f_max == 0.9
    assert cfg.attachments.num_quadrotors == 8 and cfg.attachments.radius == 0.5
    # m and J are not recomputed from the layout when the layout changes
    assert load_config(num_quadrotors=16).payload == cfg.payload


@pytest.mark.parametrize("override, field, allowed", [
    ({"num_quadrotors": 0}, "attachments.num_quadrotors", "[1, 4096]"),
    ({"mass": -1.0}, "payload.mass", "> 0"),
    ({"payload.inertia": [0.17, 0.0, 0.34]}, "payload.inertia[1]", "> 0"),
    ({"payload.inertia": [0.1, 0.2, 0.34]}, "payload.inertia",
     "J_x + J_y >= J_z (here 0.1 + 0.2 < 0.34)"),
    ({"payload.inertia": [0.34, 0.1, 0.2]}, "payload.inertia", "J_y + J_z >= J_x"),
    ({"payload.inertia": [0.1, 0.34, 0.2]}, "payload.inertia", "J_z + J_x >= J_y"),
    ({"f_max": 0.0}, "quadrotor.f_max", "> 0"),
    ({"f_max": 0.5}, "quadrotor.f_max", "m g"),
    ({"num_quadrotors": 5}, "quadrotor.f_max", "with N = 5"),
    ({"payload.mass": math.nan}, "payload.mass", "finite"),
    ({"quadrotor.rotor_layout": "h"}, "quadrotor.rotor_layout", "'x' or '+'"),
    ({"sim.control_dt": math.inf}, "sim.control_dt", "finite"),
    ({"attachments": [(0.5, 4.0)] * 8}, "attachments.points[0].alpha", "[-pi, pi]"),
    ({"noise.position": -0.1}, "noise.position", ">= 0"),
])
def test_invalid_values_name_the_field_and_range(override, field, allowed):
    with pytest.raises(ConfigError) as err:
        load_config(**override)
    assert field in str(err.value) and allowed in str(err.value)


def test_unknown_keys_and_types_are_errors():
    with pytest.raises(ConfigError, match="unknown key"):
        load_config(**{"payload.colour": "red"})
    with pytest.raises(ConfigError, match="sim.max_steps"):
        load_config(max_steps=1.5)
    with pytest.raises(ConfigError, match="not found"):
        load_config("no_such_scenario")


def test_explicit_attachment_override():
    cfg = load_config(attachments=[(0.5, 0.0), (0.4, 3.0), (0.6, -2.0)], f_max=2.0)
    assert cfg.attachments.layout == "explicit"
    assert cfg.attachments.num_quadrotors == 3


def test_scenarios_inherit_from_their_base(tmp_path):
    base, robust = load_config("paper_8quad"), load_config("paper_robust")
    assert robust.name == "paper_robust"
    assert robust.noise.position == 0.02 and robust.attachments.perturbation_radius == 0.05
    assert robust.payload == base.payload and robust.gains == base.gains
    assert load_config("hard").noise == robust.noise
    child = tmp_path / "child.yaml"
    child.write_text("base: paper_8quad\npayload:\n  mass: 2.5\n")
    cfg = load_config(child)
    assert cfg.name == "child" and cfg.payload.mass == 2.5
    assert cfg.payload.inertia == base.payload.inertia
    loop = tmp_path / "loop.yaml"
    loop.write_text(f"base: {loop}\n")
    with pytest.raises(ConfigError, match="loops"):
        load_config(loop)
