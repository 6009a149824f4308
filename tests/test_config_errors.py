"""Configs that cannot be honoured are rejected at load time, naming the field (or file) and the
allowed range: references too fast for the robots or the control rate, YAML pitfalls, conflicting
attachment layouts (issue 12, items 1 and 9)."""

import math
import re
import time

import numpy as np
import pytest

from cotransport_env.config import ConfigError, load_config, parse_yaml
from cotransport_env.config.validation import (
    MAX_EPISODE_SECONDS,
    MAX_OBSTACLES,
    MAX_PHYSICS_SUBSTEPS,
    MAX_QUADROTORS,
    MAX_STEPS,
    MIN_PERIOD_STEPS,
)
from cotransport_env.sim.broadcast import BroadcastReference
from cotransport_env.trajectory import reference_from_config, waypoint_course


def _slowest_circle_period(cfg):
    """Closed form for a flat circle (height 0): its largest acceleration is the cruise
    centripetal ``a = s (2 pi / P)^2`` (the ramps need less, 0.82 a), horizontal, so the nominal
    tilt is ``atan(a / g)`` and ``tilt < tilt_limit`` gives ``P >= 2 pi sqrt(s / (g tan
    tilt_limit))``."""
    a_max = cfg.payload.gravity * math.tan(min(cfg.env.tilt_limit, math.pi / 2))
    return 2 * math.pi * math.sqrt(cfg.reference.scale / a_max)


def _stated_bound(err):
    return float(err.value.args[0].split(">= ")[1].split(" s")[0])


@pytest.mark.parametrize("tilt_limit, scale", [(1.0, 1.0), (0.5, 1.0), (0.2, 3.0)])
def test_fastest_circle_matches_the_closed_form(tilt_limit, scale):
    kw = {"reference": "circle", "reference.height": 0.0, "reference.scale": scale,
          "env.tilt_limit": tilt_limit}
    bound = _slowest_circle_period(load_config(**kw))
    load_config(**kw, **{"reference.period": bound * 1.002})
    with pytest.raises(ConfigError, match=r"reference\.period = .*allowed: >= .* s.*tilts") as err:
        load_config(**kw, **{"reference.period": bound * 0.998})
    assert _stated_bound(err) == pytest.approx(bound, rel=2e-3)


def test_beyond_the_thrust_bounds_is_allowed():
    """Wrench-bound violations are a studied scenario (Sec. IV), not an invalid config: at 3 s
    the figure-eight needs 32 N of the 28.8 N the 8 robots have, yet tilts only 0.98 rad."""
    cfg = load_config(**{"reference.period": 3.0})
    t = np.linspace(0, 4.5, 9001)
    acc = reference_from_config(cfg.reference, 3.0).derivatives(t, 2)[2]
    need = cfg.payload.mass * np.linalg.norm(9.8 * np.array([0, 0, 1.0]) - acc, axis=-1).max()
    assert need > 4 * 8 * cfg.quadrotor.f_max


def test_the_issue_periods_fail_fast_naming_the_field():
    for period in (1e-6, 1e-3, 0.01, 0.1, 1.0):
        start = time.perf_counter()
        with pytest.raises(ConfigError, match=r"reference\.period = .*allowed: >="):
            load_config("paper_8quad", **{"reference.period": period})
        assert time.perf_counter() - start < 1.0
    # below 20 control steps per period even a motionless shape is refused
    with pytest.raises(ConfigError, match=rf">= {MIN_PERIOD_STEPS} control_dt = 0.2 s"):
        load_config(**{"reference.period": 0.19, "reference.scale": 0.0,
                       "reference.height": 0.0})


def test_an_accepted_reference_is_honoured():
    """Just above the bound the yaw integrates over the whole reference and the tilt stays
    under the limit; just below it the perfect tracker would be terminated."""
    with pytest.raises(ConfigError) as err:
        load_config(**{"reference.period": 1.0})
    bound = _stated_bound(err)
    cfg = load_config(**{"reference.period": bound * 1.01})
    ref = BroadcastReference(reference_from_config(cfg.reference, 3 * bound), 9.8)
    s = ref.sample(np.linspace(0, ref.duration, 20001))
    u = 9.8 * np.array([0, 0, 1.0]) - s.acc
    tilt = np.arccos(u[:, 2] / np.linalg.norm(u, axis=-1))
    assert np.all(np.isfinite(s.yaw))
    assert 0.95 * cfg.env.tilt_limit < tilt.max() < cfg.env.tilt_limit


def test_a_course_the_robots_cannot_fly_names_the_reference():
    course = waypoint_course("cluttered")
    acc = course.derivatives(np.linspace(0, course.duration, 200_001), 2)[2]
    u = 9.8 * np.array([0, 0, 1.0]) - acc
    tilt = np.arccos(u[:, 2] / np.linalg.norm(u, axis=-1)).max()
    with pytest.raises(ConfigError, match=r"reference\.name = 'cluttered'.*tilts"):
        load_config("cluttered", **{"env.tilt_limit": tilt * 0.995})
    load_config("cluttered", **{"env.tilt_limit": tilt * 1.005})


def test_episode_length_is_bounded():
    with pytest.raises(ConfigError, match=rf"sim.max_steps = 2000000.*\[1, {MAX_STEPS}\]"):
        load_config(max_steps=2_000_000)
    with pytest.raises(ConfigError, match=r"sim.max_steps.*max_steps <= 36000"):
        load_config(max_steps=40_000, **{"sim.control_dt": 0.1, "reference": "hover"})
    cfg = load_config(max_steps=MAX_STEPS, **{"sim.control_dt": 0.01})
    assert cfg.sim.max_steps * cfg.sim.control_dt == MAX_EPISODE_SECONDS


def test_the_work_of_one_step_is_bounded():
    """``sim.physics_substeps`` 10**9 validated; at 10**7 one control step took 8.2 s."""
    for n in (MAX_PHYSICS_SUBSTEPS + 1, 10**9):
        with pytest.raises(ConfigError, match=rf"sim.physics_substeps = {n} is invalid; allowed: "
                                              rf"an integer in \[1, {MAX_PHYSICS_SUBSTEPS}\]"):
            load_config(**{"sim.physics_substeps": n})
    assert load_config(**{"sim.physics_substeps": MAX_PHYSICS_SUBSTEPS}).sim.physics_substeps \
        == MAX_PHYSICS_SUBSTEPS
    far = {"min": [50.0, 50.0, -1.0], "max": [51.0, 51.0, 0.0]}  # clear of every start
    assert len(load_config(obstacles=[far] * MAX_OBSTACLES).obstacles) == MAX_OBSTACLES
    with pytest.raises(ConfigError, match=rf"obstacles = '{MAX_OBSTACLES + 1} boxes' is "
                                          rf"invalid; allowed: at most {MAX_OBSTACLES} boxes"):
        load_config(obstacles=[far] * (MAX_OBSTACLES + 1))


def test_unknown_reference_name():
    with pytest.raises(ConfigError, match=r"reference\.name = 'nope'.*'figure_eight'"):
        load_config(reference="nope")


# --- YAML files -------------------------------------------------------------------------------

def _write(tmp_path, name, text):
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_duplicate_keys_are_errors(tmp_path):
    path = _write(tmp_path, "dup.yaml", "base: paper_8quad\nnoise:\n  position: 0.02\n"
                                        "noise:\n  velocity: 0.01\n")
    with pytest.raises(ConfigError, match=r"dup\.yaml, line 4.*duplicate key 'noise'.*line 2"):
        load_config(path)
    inner = _write(tmp_path, "inner.yaml", "payload:\n  mass: 2.0\n  mass: 3.0\n")
    with pytest.raises(ConfigError, match="duplicate key 'mass'"):
        load_config(inner)


def test_relative_base_resolves_against_the_including_file(tmp_path, monkeypatch):
    _write(tmp_path, "heavy.yaml", "base: paper_8quad\npayload:\n  mass: 2.5\n")
    child = _write(tmp_path, "sub/child.yaml", "base: ../heavy.yaml\nnoise:\n  position: 0.01\n")
    monkeypatch.chdir(tmp_path / "sub")  # "../heavy.yaml" from here does not exist
    (tmp_path / "sub" / "heavy.yaml").write_text("base: paper_8quad\npayload:\n  mass: 9.0\n")
    cfg = load_config(child)
    assert cfg.payload.mass == 2.5 and cfg.noise.position == 0.01 and cfg.name == "child"
    missing = _write(tmp_path, "sub/orphan.yaml", "base: nowhere.yaml\n")
    with pytest.raises(ConfigError, match=r"'nowhere.yaml' not found \(base of .*orphan.yaml\)"):
        load_config(missing)


@pytest.mark.parametrize("text, message", [
    ("base: paper_8quad\npayload: [1, 2\n", r"bad\.yaml, line 3.*invalid YAML"),
    ("base: 5\n", r"bad\.yaml: base = 5 is invalid; allowed: a config name"),
    ("", r"bad\.yaml is empty"),
    ("# only a comment\n", r"bad\.yaml is empty"),
    ("- 1\n- 2\n", r"bad\.yaml must be a mapping of sections"),
    ("base: paper_8quad\npayload:\n  mass: 1.0e6\n",
     r"bad\.yaml, line 3.*1\.0e6 is read by PyYAML \(YAML 1\.1\) as the string.*1\.0e\+6"),
])
def test_file_errors_name_the_file(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_config(_write(tmp_path, "bad.yaml", text))


def test_yaml11_numbers():
    assert parse_yaml("a: 1.0e+6\nb: 2.5e-3\nc: '1e6'\n", "x") == {"a": 1e6, "b": 2.5e-3,
                                                                  "c": "1e6"}
    with pytest.raises(ConfigError, match=r"x, line 1.*2\.0e-3"):
        parse_yaml("a: 2e-3\n", "x")
    with pytest.raises(ConfigError, match=r"payload\.mass = '1\.0e6'.*YAML 1\.1.*1\.0e\+6"):
        load_config(**{"payload.mass": "1.0e6"})
    with pytest.raises(ConfigError, match=r"sim\.max_steps = '2'.*an integer.*a string"):
        load_config(**{"sim.max_steps": "2"})


# --- attachments and allocation ---------------------------------------------------------------

@pytest.mark.parametrize("points, clash", [
    ([(0.5, 0.0), (0.5, 0.0), (0.4, 1.0)], "points[1]"),
    ([(0.5, math.pi), (0.4, 1.0), (0.5, -math.pi)], "points[2]"),  # the same point
    ([(0.0, 0.3), (0.4, 1.0), (0.0, -2.0)], "points[2]"),  # the centre, at any angle
])
def test_coincident_attachment_points(points, clash):
    with pytest.raises(ConfigError, match=rf"attachments\.{re.escape(clash)} .*coincides"):
        load_config(attachments=points, f_max=2.0)


def test_points_with_a_ring_layout(tmp_path):
    path = _write(tmp_path, "ring.yaml", "base: paper_8quad\nattachments:\n  points: "
                  + str([[0.5, 0.1 * k] for k in range(8)]) + "\n")
    with pytest.raises(ConfigError, match=r"attachments\.points = .*layout 'ring'"):
        load_config(path)


def test_num_quadrotors_conflicting_with_points(tmp_path):
    pts = [(0.5, 0.0), (0.4, 3.0), (0.6, -2.0)]
    for key in ("num_quadrotors", "attachments.num_quadrotors"):
        with pytest.raises(ConfigError, match=rf"{key} = 8 conflicts with the 3 attachment"):
            load_config(**{key: 8}, attachments=pts, f_max=2.0)
    assert load_config(num_quadrotors=3, attachments=pts, f_max=2.0).attachments.num_quadrotors == 3
    path = _write(tmp_path, "three.yaml", "base: paper_8quad\nquadrotor:\n  f_max: 2.0\n"
                  "attachments:\n  layout: explicit\n  points: [[0.5, 0.0], [0.4, 3.0], "
                  "[0.6, -2.0]]\n")
    with pytest.raises(ConfigError, match=r"attachments\.points.*exactly num_quadrotors = 8"):
        load_config(path)


def test_unknown_qp_solver():
    with pytest.raises(ConfigError, match=r"allocation\.solver = 'bogus'.*'osqp'"):
        load_config(**{"allocation.solver": "bogus"})


@pytest.mark.parametrize("overrides, match", [  # issue 19: as a suite cell or mixture gives them
    ({"attachments": 5}, r"attachments = 5 is invalid; allowed: a list of \(d_i m, alpha_i"),
    ({"attachments": None}, r"attachments = None is invalid"),
    ({"attachments": ["ab", "cd"]}, r"attachments = \['ab', 'cd'\] is invalid"),
    ({"attachments": [["a", 1]]}, r"attachments = \[\['a', 1\]\] is invalid"),
    ({"obstacles": 5}, r"obstacles = 5 is invalid; allowed: a list of boxes"),
    ({"obstacles": [5]}, r"obstacles\[0\] = 5 is invalid; allowed: a mapping"),
    ({"obstacles": [[1, 2]]}, r"obstacles\[0\] = \[1, 2\] is invalid"),
])
def test_shorthand_overrides_of_the_wrong_shape_are_named(overrides, match):
    with pytest.raises(ConfigError, match=match):
        load_config("paper_8quad", **overrides)
    corners = [[[5.0, 5.0, -1.0], [6.0, 6.0, 0.0]]]  # the accepted forms still load
    assert load_config(obstacles=corners).obstacles[0].min == (5.0, 5.0, -1.0)
    assert load_config(attachments=[(0.5, 0.0), (0.5, 3.0)], f_max=3.0).attachments.points[1] \
        == (0.5, 3.0)


def test_num_quadrotors_is_bounded():
    """Issue 19 item 11: N up to the documented MAX_QUADROTORS (4096) loads, one more is
    refused in one line naming the field and the range (100 000 used to stall the env build)."""
    assert MAX_QUADROTORS == 4096
    assert load_config(num_quadrotors=MAX_QUADROTORS).attachments.num_quadrotors == 4096
    for n in (MAX_QUADROTORS + 1, 100_000, 0):
        with pytest.raises(ConfigError, match=re.escape(
                f"attachments.num_quadrotors = {n} is invalid; allowed: an integer in "
                "[1, 4096]")):
            load_config(num_quadrotors=n)


def test_mass_error_range_boundary_with_ample_thrust():
    """``mass_error`` lies in [0, 1): 1 itself is refused by the range check, not only by the
    hover check (f_max = 1000 N lifts any payload mass error)."""
    strong = {"quadrotor.f_max": 1000.0}
    assert load_config(**strong, **{"disturbances.mass_error": 0.999}).disturbances.mass_error \
        == 0.999
    with pytest.raises(ConfigError, match=r"disturbances\.mass_error.*\[0, 1\)"):
        load_config(**strong, **{"disturbances.mass_error": 1.0})


def test_tilt_limit_pi_is_the_largest_allowed():
    assert load_config(**{"env.tilt_limit": math.pi}).env.tilt_limit == math.pi
    with pytest.raises(ConfigError, match=r"env\.tilt_limit.*\(0, pi\]"):
        load_config(**{"env.tilt_limit": math.nextafter(math.pi, 4.0)})


def test_yaml_nesting_is_bounded_with_the_line_named(tmp_path):
    """5000 levels raised a ``RecursionError``; the limit holds at exactly its depth."""
    from cotransport_env.config import MAX_YAML_DEPTH

    assert parse_yaml("[" * MAX_YAML_DEPTH + "]" * MAX_YAML_DEPTH, "x.yaml") is not None
    with pytest.raises(ConfigError, match=rf"^x.yaml, line 1, column {MAX_YAML_DEPTH + 1}: "
                                          rf"invalid YAML, nested more than {MAX_YAML_DEPTH} "
                                          rf"levels deep"):
        parse_yaml("[" * (MAX_YAML_DEPTH + 1) + "]" * (MAX_YAML_DEPTH + 1), "x.yaml")
    path = tmp_path / "deep.yaml"
    path.write_text("payload:\n  mass: " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ConfigError, match=r"deep.yaml, line 2, .*nested more than"):
        load_config(path)


@pytest.mark.parametrize("text, where", [("1: 2\n", "the config"),
                                         ("payload:\n  mass: 2.0\n  3: 4\n", "payload")])
def test_a_key_that_is_not_a_string_is_named(tmp_path, text, where):
    """``1: 2`` raised ``TypeError: can only concatenate str`` (config.py), also through
    ``evaluate.py --scenario``."""
    from train import evaluate

    path = tmp_path / "int_key.yaml"
    path.write_text(text)
    key = text.split(":")[-2].split()[-1]
    with pytest.raises(ConfigError, match=rf"key {key} \(int\) in {where} is invalid; allowed: "
                                          rf"one of \["):
        load_config(path)
    assert evaluate.cli(["--scenario", str(path), "--out", str(tmp_path / "o")]) == 2


def test_a_base_linked_to_another_file_quotes_only_a_short_prefix(tmp_path):
    """A ``base:`` linked to ``/etc/passwd`` put about 300 characters of it in the message."""
    from cotransport_env.config.validation import SHOWN_CHARACTERS

    secret = tmp_path / "secret.txt"
    secret.write_text("".join(f"user{k}:x:{k}:{k}:/home/user{k}:/bin/sh\n" for k in range(50)))
    (tmp_path / "link.yaml").symlink_to(secret)
    (tmp_path / "s.yaml").write_text("base: link.yaml\n")
    with pytest.raises(ConfigError, match=r"must be a mapping of sections, got str 'user0:x.*"
                                          r"\.\.\. \(\d+ characters\)$") as err:
        load_config(tmp_path / "s.yaml")
    quoted = str(err.value).split(" got str ")[1]
    assert len(quoted) < SHOWN_CHARACTERS + 30 and "user9:" not in quoted
