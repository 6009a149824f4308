"""Shared pieces of the commands in ``train/``: option parsing, usage errors, the seed ranges.

Imports only the standard library, so that every command parses its options (and answers
``--help``) before it loads the numerical core.

Seed ranges (disjoint, so evaluation never sees a training episode):

| use                        | seeds                                      |
|----------------------------|--------------------------------------------|
| evaluation (``evaluate``)  | ``S, S+1, ...`` with S = 100 000 (default) |
| validation during training | ``VALIDATION_SEED + k`` (900 000 + k)      |
| training copies            | ``TRAIN_SEED_BASE + 100 000 seed + m N``   |
| ... after the r-th resume  | the same plus ``1000 r``                   |

Every copy's episodes after the first continue its generator, so all training draws come from
generators seeded at or above ``TRAIN_SEED_BASE`` (the ranges of different run seeds and resumes
stay apart while ``M N < 1000`` and there are fewer than 100 resumes; ARS draws
``train_seed(seed) + E t + e`` for iteration t, below ``SEED_BLOCK`` by its option check).

What a model has seen (:func:`run_seeds`, from the ``args.json`` recorded with it): the rule is
the table's, per run seed ``s``, and holds for every training script of this repository:

| use        | seeds                                                                   |
|------------|-------------------------------------------------------------------------|
| training   | the run seed's block ``train_seed(s) .. train_seed(s) + SEED_BLOCK - 1`` |
| validation | ``VALIDATION_SEED .. TRAIN_SEED_BASE - 1`` (``VALIDATION_SEED + k``)      |

The block covers every copy, resume and iteration of the run; the validation range covers any
number of validation episodes.  Both are supersets of what the run flew: a warning on them may
be about a seed the run never drew, never the other way round.  A model without a record
(no ``args.json``) counts as having seen every seed from ``VALIDATION_SEED`` on.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

SUITE_SEED = 100_000  # first evaluation seed (``train/evaluate.py --seed``, ``evaluation.suite``)
VALIDATION_SEED = 900_000
TRAIN_SEED_BASE = 1_000_000
SEED_BLOCK = 100_000  # training seeds of one run seed: train_seed(s) + [0, SEED_BLOCK)
UNRECORDED = range(VALIDATION_SEED, 2 ** 63)  # what a model without an args record may have seen


class _OneLineErrors(argparse.ArgumentParser):
    """argparse, but a bad option is one line (``prog: error: ...``, exit 2), no usage dump."""

    def error(self, message: str) -> None:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def dataclass_parser(cls: type, description: str, types: dict[str, type] | None = None,
                     list_help: str | None = None, choices: dict[str, tuple] | None = None,
                     ) -> argparse.ArgumentParser:
    """An argument parser with one ``--flag`` per field of the dataclass ``cls`` (CleanRL
    style): booleans as ``--x/--no-x``, lists as ``--x a b`` (the flag may also repeat), other
    fields typed by their default or by ``types`` (for fields whose default is None).  Each
    flag's help is the field's trailing ``# comment`` or its docstring (a string right after
    the field, or a comment line right below it), followed by its default; ``choices`` lists
    the allowed values of the fields that have a fixed set."""
    import ast
    import inspect
    import io
    import textwrap
    import tokenize

    source = textwrap.dedent(inspect.getsource(cls))
    tokens = [tok for tok in tokenize.generate_tokens(io.StringIO(source).readline)
              if tok.type == tokenize.COMMENT]
    comments = {tok.start[0]: tok.string.lstrip("# ").strip() for tok in tokens}
    alone = {tok.start[0] for tok in tokens if tok.line.lstrip().startswith("#")}
    helps: dict[str, str] = {}
    body = ast.parse(source).body[0].body
    for node, after in zip(body, body[1:] + [None], strict=True):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            text, line = comments.get(node.end_lineno, ""), node.end_lineno + 1
            while text and line in alone:  # a comment continued on the lines below
                text, line = f"{text} {comments[line]}", line + 1
            if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant) \
                    and isinstance(after.value.value, str):
                text = " ".join(after.value.value.split())
            helps[node.target.id] = text
    p = _OneLineErrors(description=description)
    for name, default in asdict(cls()).items():
        flag = "--" + name.replace("_", "-")
        text = helps.get(name, "")
        allowed = {"choices": (choices or {})[name]} if name in (choices or {}) else {}
        if isinstance(default, list):
            text = f"{text} ({list_help or 'one or more; the flag may also repeat'})".strip()
        if "default" not in text:  # comments such as "(default runs/...)" say it better
            text = f"{text} (default: %(default)s)".strip()
        if isinstance(default, bool):
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=default,
                           help=text)
        elif isinstance(default, list):
            p.add_argument(flag, nargs="+", action="extend", default=[], help=text, **allowed)
        else:
            p.add_argument(flag, type=(types or {}).get(name, type(default)), default=default,
                           help=text, **allowed)
    return p


class UsageError(ValueError):
    """Bad command-line input or run folder; :func:`cli` prints it as one line and exits 2."""


def explicit_flags(cls: type, argv: list[str] | None, **parser_kwargs: Any) -> set[str]:
    """The fields of ``cls`` whose options ``argv`` actually gives (``{"num_envs"}``), for
    the parser ``dataclass_parser(cls, **parser_kwargs)``."""
    unset = object()
    parser = dataclass_parser(cls, **parser_kwargs)
    parser.set_defaults(**{name: unset for name, v in asdict(cls()).items()
                           if not isinstance(v, list)})
    return {k for k, v in vars(parser.parse_args(argv)).items() if v is not unset and v != []}


def cli(main: Callable[[], Any], prog: str | None = None) -> Any:
    """Run ``main()``; a :class:`UsageError`, a config validation error or a file that could
    not be written (full disk: ``cotransport_env.files.WriteError``) becomes ``<prog>: error:
    <message>`` on one line of stderr and exit status 2 (argparse's convention; ``prog``
    defaults to the command's name, as argparse's does).  Imports nothing itself: an error of
    a module that ``main`` never loaded cannot have happened."""
    prog = prog or Path(sys.argv[0]).name
    try:
        return main()
    except Exception as err:
        usage = [UsageError] + [getattr(sys.modules[module], name)
                                for module, name in (("cotransport_env.config", "ConfigError"),
                                                     ("cotransport_env.files", "WriteError"))
                                if module in sys.modules]
        if not isinstance(err, tuple(usage)):
            raise
        print(f"{prog}: error: {' '.join(str(err).split())}", file=sys.stderr)
        raise SystemExit(2) from None


def parse_overrides(override: list[str]) -> dict:
    """``["payload.mass=2.5"]`` -> ``{"payload.mass": 2.5}``, values read as YAML (the
    ``--override key=value`` of every command; keys are checked when the config is built)."""
    from cotransport_env.config import parse_yaml

    out = {}
    for item in override:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise UsageError(f"--override {item!r} is invalid; allowed: key=value, e.g. "
                             f"payload.mass=2.5 or num_quadrotors=16")
        out[key.strip()] = parse_yaml(value, f"--override {item}")
    return out


def rounding_note(total: int, done: int, n_steps: int, robots: int) -> str:
    """What a trainer will run for ``--total-timesteps total`` robot-steps when ``done`` are
    already done and it collects whole rollouts of ``n_steps`` control steps of ``robots``
    robots (all environment copies together: one control step of the batch is ``robots``
    robot-steps): the number of rollouts and robot-steps, and the rounding if any."""
    rollout = n_steps * robots
    rollouts = max(0, -(-(total - done) // rollout))
    runs = done + rollouts * rollout
    note = (f"--total-timesteps {total} robot-steps: {rollouts} rollouts of {rollout} "
            f"robot-steps ({n_steps} control steps x {robots} robots), "
            f"{rollouts * n_steps} control steps of the batch")
    if done:
        note += f" after the {done} done"
    if runs != max(total, done):
        note += f"; rounded up to whole rollouts: {runs} robot-steps in total"
    return note


def option_error(args: object, name: str, allowed: str, source: str = "") -> UsageError:
    """``<source>--<name> <value> is invalid; allowed: <allowed>`` for the field ``name`` of a
    training script's options ``args`` (``source``: where they came from, if not the command
    line)."""
    return UsageError(f"{source}--{name.replace('_', '-')} {getattr(args, name)!r} is invalid; "
                      f"allowed: {allowed}")


def check_integers(args: object, minima: dict[str, int], source: str = "") -> None:
    """Each field in ``minima`` an integer (not a bool) at least its minimum, else
    :func:`option_error`."""
    for name, low in minima.items():
        v = getattr(args, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise option_error(args, name, f"an integer >= {low}", source)


def train_seed(seed: int) -> int:
    """The VecEnv seed of training run ``seed`` (see the module table)."""
    return TRAIN_SEED_BASE + 100_000 * int(seed)


def run_seeds(args: dict | None) -> dict[str, range]:
    """The seeds a training run may have flown, ``{"training": range, "validation": range}``,
    by the module's rule from its recorded options ``args`` (``args.json``: its ``seed``);
    ``{"any": UNRECORDED}`` for ``None`` (no record)."""
    if args is None:
        return {"any": UNRECORDED}
    seed = args.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"training record: seed = {seed!r}; allowed: an integer >= 0")
    start = train_seed(seed)
    return {"training": range(start, start + SEED_BLOCK),
            "validation": range(VALIDATION_SEED, TRAIN_SEED_BASE)}


def args_record(model: str | Path) -> Path | None:
    """The ``args.json`` recorded with a model file: ``<stem>_args.json`` beside it (the shipped
    models, ``cotransport_env/data/models/residual_args.json``), else ``args.json`` in its folder (a
    run folder's ``best.zip``, ``last.zip``), else None."""
    model = Path(model)
    for path in (model.with_name(f"{model.stem}_args.json"), model.with_name("args.json")):
        if path.is_file():
            return path
    return None


def model_seeds(model: str | Path) -> dict[str, range]:
    """:func:`run_seeds` of the record :func:`args_record` finds for ``model``."""
    path = args_record(model)
    if path is None:
        return run_seeds(None)
    try:
        args = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: not a readable training record ({err})") from None
    if not isinstance(args, dict):
        raise ValueError(f"{path}: a training record must be a JSON object")
    try:
        return run_seeds(args)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
