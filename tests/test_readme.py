"""The README's usage example runs as written, and is right for every shipped policy."""

import re
from pathlib import Path

import numpy as np
import pytest

from tests.shipped import NAMES, make_policy

README = Path(__file__).resolve().parent.parent / "README.md"
POLICY_LINE = re.compile(r"^policy = .*$", re.M)
ACT_LINE = "actions = policy.act(obs)"


def _example() -> str:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "the README must show how to use the environment"
    code = blocks[0]
    assert len(POLICY_LINE.findall(code)) == 1 and code.count(ACT_LINE) == 1
    return code


def _run(code: str, scope: dict | None = None) -> dict:
    scope = dict(scope or {})
    exec(compile(code, str(README), "exec"), scope)  # our own README
    return scope


def test_readme_python_example_runs():
    scope = _run(_example())
    assert not scope["env"].agents, "the example flies an episode to its end"
    assert scope["truncations"]["quad_0"], "paper_robust is flown to the time limit"


class _Checked:
    """A shipped policy whose every dict call is compared with a twin fed the stacked rows."""

    def __init__(self, name: str, env: object) -> None:
        self.policy, self.twin = make_policy(name, env.config), make_policy(name, env.config)
        self.env, self.calls = env, 0

    def act(self, obs: dict) -> dict:
        assert list(obs) == self.env.agents
        got = self.policy.act(obs)
        want = self.twin.act(np.stack([obs[a] for a in self.env.agents]))
        np.testing.assert_array_equal(np.stack([got[a] for a in self.env.agents]), want)
        self.calls += 1
        return got


@pytest.mark.parametrize("name", NAMES)
def test_readme_loop_equals_the_stacked_path_for_every_shipped_policy(name):
    code = POLICY_LINE.sub("policy = Checked(NAME, env)", _example())
    scope = _run(code, {"Checked": _Checked, "NAME": name})
    assert scope["policy"].calls == scope["env"].max_steps
    assert scope["truncations"]["quad_0"], f"{name} flies paper_robust to the time limit"


@pytest.mark.parametrize("name", ["integral", "residual"])
def test_robot_by_robot_loop_refuses_a_stateful_policy(name):
    code = POLICY_LINE.sub("policy = make_policy(NAME, env.config)", _example())
    code = code.replace(ACT_LINE, "actions = {a: policy.act(obs[a]) for a in env.agents}")
    with pytest.raises(ValueError, match="now come from another robot"):
        _run(code, {"make_policy": make_policy, "NAME": name})
