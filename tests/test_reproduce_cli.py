"""The two reproduce commands answer ``--help`` without the numerical core (issue 22 item 3),
as the train commands do (``tests/test_cli.py``): each parses its options in a module of the
standard library and imports its work (``reproduce_run``) afterwards."""

import importlib
import subprocess
import sys

import pytest

from tests.test_cli import HEAVY, ROOT, _env, imported_modules

COMMANDS = ("cotransport_env.report.reproduce", "cotransport_env.trajectory.fig5_7")


@pytest.mark.parametrize("module", COMMANDS)
def test_help_answers_without_the_numerical_core(module):
    out = subprocess.run([sys.executable, "-X", "importtime", "-m", module, "--help"],
                         cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("usage:") and "--out" in out.stdout
    loaded = imported_modules(out.stderr)
    assert "argparse" in loaded  # the report was read
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


@pytest.mark.parametrize("module", COMMANDS)
def test_every_option_has_a_description(module):
    parser = importlib.import_module(module).parser()
    for action in parser._actions:
        assert action.help, (module, action.option_strings)
