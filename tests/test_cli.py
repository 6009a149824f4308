"""The commands' conventions (issue 22 item 3): ``--help`` without the numerical core, a
description for every option and the choices of every option with a fixed set, console
scripts for every command, ``train`` an installed package without ``sys.path`` edits, and the
rollout rounding of ``--total-timesteps`` said out loud."""

import argparse
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numba", "scipy", "torch", "stable_baselines3")
"""What ``--help`` must not import (the compiled core, the solvers, the learners)."""
COMMANDS = {  # name -> the command line before the options
    "evaluate": ["train/evaluate.py"],
    "ppo_residual": ["train/ppo_residual.py"],
    "ars_residual": ["train/ars_residual.py"],
    "ippo": ["train/ippo.py"],
    "mappo": ["train/mappo.py"],
    "rllib_ppo": ["train/rllib_ppo.py"],
    "sweep": ["train/sweep.py"],
    "tune_integral": ["train/tune_integral.py"],
    "tune_observer": ["train/tune_observer.py"],
    "outside": ["train/outside.py"],
    "readme_table": ["train/readme_table.py"],
    "demo": ["-m", "cotransport_env.demo"],
    "precompile": ["-m", "cotransport_env.precompile"],
    "reproduce": ["-m", "train.reproduce"],
}
# the others are train.<name>
MODULES = {"demo": "cotransport_env.demo", "precompile": "cotransport_env.precompile"}


def _env() -> dict:
    return os.environ | {"PYTHONPATH": str(ROOT)}


def imported_modules(stderr: str) -> set[str]:
    """The top-level packages of ``python -X importtime``'s report."""
    names = re.findall(r"^import time:\s+\d+ \|\s+\d+ \|\s*([\w.]+)", stderr, flags=re.M)
    return {n.split(".")[0] for n in names}


@pytest.mark.parametrize("name", list(COMMANDS))
def test_help_answers_without_the_numerical_core(name):
    """``--help`` exits 0 with the usage, and imports none of :data:`HEAVY` (a timing lives in
    benchmarks/bench_cli.py, not here)."""
    out = subprocess.run([sys.executable, "-X", "importtime", *COMMANDS[name], "--help"],
                         cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("usage:")
    loaded = imported_modules(out.stderr)
    assert "argparse" in loaded  # the report was read
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


class _Parsed(Exception):
    def __init__(self, parser: argparse.ArgumentParser):
        self.parser = parser


def command_parser(name: str, monkeypatch: pytest.MonkeyPatch) -> argparse.ArgumentParser:
    """The parser a command's ``main`` builds, caught at its first ``parse_args``."""
    import importlib

    def catch(self, *args, **kwargs):
        raise _Parsed(self)

    module = importlib.import_module(MODULES.get(name, f"train.{name}"))
    monkeypatch.setattr(argparse.ArgumentParser, "parse_known_args", catch)
    with pytest.raises(_Parsed) as caught:
        module.main([])
    return caught.value.parser


def _choices() -> dict:
    from baselines.features import FEATURE_DIM, FEATURE_KINDS, feature_dim
    from train.marl.options import MODES
    from train.ppo import options as ppo_options
    from train.rllib import options as rllib_options

    return {("ppo_residual", "--base"): ppo_options.BASES,
            ("ppo_residual", "--features"): FEATURE_KINDS,
            ("ppo_residual", "--reward"): ppo_options.REWARDS,
            ("ars_residual", "--features"): tuple(k for k in FEATURE_KINDS
                                                  if feature_dim(k) == FEATURE_DIM),
            ("ippo", "--mode"): MODES, ("mappo", "--mode"): MODES,
            ("rllib_ppo", "--action-mode"): rllib_options.ACTION_MODES}


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_option_has_a_description_and_fixed_sets_their_choices(name, monkeypatch):
    parser = command_parser(name, monkeypatch)
    formatter = parser._get_formatter()
    for action in parser._actions:
        flag = action.option_strings[-1] if action.option_strings else action.dest
        shown = formatter._expand_help(action) if action.help else ""
        text = re.sub(r"\(default:? [^)]*\)", "", shown)
        assert re.search(r"[a-z]{3}", text), f"{name} {flag}: no description ({action.help!r})"
    choices = {flag: allowed for (cmd, flag), allowed in _choices().items() if cmd == name}
    for action in parser._actions:
        for flag in set(action.option_strings) & set(choices):
            assert tuple(action.choices or ()) == tuple(choices[flag]), (name, flag)
            assert f"{{{','.join(choices[flag])}}}" in parser.format_help()
    if name == "evaluate":
        from train.evaluation.options import POLICIES

        policy = next(a for a in parser._actions if "--policy" in a.option_strings)
        assert all(p in policy.help for p in POLICIES), policy.help


def test_every_command_has_a_console_script_that_resolves():
    import importlib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    scripts = project["project"]["scripts"]
    assert {"cotransport-demo", "cotransport-evaluate", "cotransport-train-ars",
            "cotransport-train-ppo", "cotransport-train-ippo", "cotransport-train-mappo",
            "cotransport-train-rllib", "cotransport-reproduce"} <= set(scripts)
    for target in scripts.values():
        module, _, func = target.partition(":")
        assert callable(getattr(importlib.import_module(module), func)), target
    assert "train*" in project["tool"]["setuptools"]["packages"]["find"]["include"]


SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_every_console_script_names_itself_in_its_usage(name):
    """``cotransport-view --help`` said ``usage: python -m train.view`` (issue 35 item 5)."""
    target = SCRIPTS[name]
    module, _, func = target.partition(":")
    code = f"import sys; sys.argv = [{name!r}, '--help']; import {module}; {module}.{func}()"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith(f"usage: {name} "), out.stdout[:200]


def test_train_scripts_edit_no_sys_path():
    for path in sorted((ROOT / "train").rglob("*.py")):
        text = path.read_text()
        assert "sys.path" not in text, path.name
        assert "noqa: E402" not in text, path.name


@pytest.mark.parametrize("name", ["evaluation/report", "common", "ppo/run"])
def test_library_modules_do_not_pretend_to_be_commands(name):
    out = subprocess.run([sys.executable, f"train/{name}.py"], cwd=ROOT, env=_env(),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 1 and "a library module of train/, not a command" in out.stderr


def test_train_is_importable_from_any_folder_once_installed(tmp_path):
    """A fresh clone after the README's ``pip install -e``: ``import train`` from another
    folder, without PYTHONPATH, finds this checkout's ``train`` (docs/marl.md's snippet)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    probe = ("import importlib.util as u; "
             "print(u.find_spec('cotransport_env').origin); s = u.find_spec('train'); "
             "print(s.origin if s else '')")
    out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=60)
    package, train = out.stdout.split("\n")[:2]
    if not Path(package).resolve().is_relative_to(ROOT):
        pytest.skip(f"the installed cotransport_env is another checkout's ({package})")
    assert train and Path(train).resolve() == ROOT / "train" / "__init__.py", out.stdout


def test_rounding_note_says_what_runs():
    from train.common import rounding_note

    # The case: 2048 robot-steps asked, rollouts of 128 steps x 16 copies x 8 robots.
    note = rounding_note(2048, 0, 128, 128)
    assert "1 rollouts of 16384 robot-steps (128 control steps x 128 robots)" in note
    assert "rounded up to whole rollouts: 16384 robot-steps in total" in note
    exact = rounding_note(32768, 0, 128, 128)
    assert "2 rollouts" in exact and "rounded" not in exact
    resumed = rounding_note(20000, 16384, 128, 128)
    assert "1 rollouts" in resumed and "after the 16384 done" in resumed
    assert "32768 robot-steps in total" in resumed
    assert "0 rollouts" in rounding_note(100, 16384, 128, 128)


def test_residual_policy_is_exported_from_baselines():
    """The README names ``ResidualPolicy`` beside the controller: ``from baselines import``."""
    import baselines
    from baselines import ResidualPolicy
    from baselines.residual import ResidualPolicy as defined

    assert ResidualPolicy is defined and "ResidualPolicy" in baselines.__all__
