"""Random mutations of suite and training-mixture YAML (issue 19) and of a shipped policy file
(issue 31): a valid object or a one-line ConfigError or ModelFileError that names the file (and
the part mutated), never another exception."""

import copy
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from cotransport_env.config import ConfigError
from cotransport_env.package_data import CONFIG_DIR, MODEL_DIR
from tests.extremes import extreme

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
VALUES = [-1, 0, 1, 2, 2.7, 7, 10**6, 10**300, 1e300, -1e300, math.nan, math.inf, "x", "",
          "paper_robust", "1.0e3", True, None, [], [1, 2], [[0.5, 0.0]], {}, {"a": 1},
          {"base": "hard"}]
KEYS = ["colour", "validaton", "episodez", "base", "overrides", "references", "copies", "name",
        "description", "episodes", "steady_fraction", "payload.mass", "attachments",
        "obstacles", "reference", "num_quadrotors", "payload.mass.x", "reference.seed",
        "initial.position_error", "gains.kp", 1, ""]


def _paths(node, prefix=()):
    items = node.items() if isinstance(node, dict) else enumerate(node) \
        if isinstance(node, list) else ()
    out = []
    for k, v in items:
        out += [prefix + (k,)] + _paths(v, prefix + (k,))
    return out


def _pick(rng, pool):
    return copy.deepcopy(pool[rng.integers(len(pool))])


def mutate(rng, data):
    """One random edit of a parsed YAML tree: replace, delete, add or rename a node.
    Returns the new tree and the path of the edit (for a rename or an addition: both keys)."""
    data = copy.deepcopy(data)
    path = _paths(data)[rng.integers(len(_paths(data)))]
    parent = data
    for k in path[:-1]:
        parent = parent[k]
    key, op = path[-1], ("replace", "delete", "add", "rename")[rng.integers(4)]
    if op == "replace":
        parent[key] = _pick(rng, VALUES)
    elif op == "delete":
        del parent[key]
    elif op == "add":
        target, where = (parent[key], path) if isinstance(parent[key], (dict, list)) \
            else (parent, path[:-1])
        if isinstance(target, list):
            target.append(_pick(rng, VALUES))
            path = where + (len(target) - 1,)
        else:
            new = _pick(rng, KEYS)
            target[new] = _pick(rng, VALUES)
            path = where + (new, key) if where == path[:-1] else where + (new,)
    elif isinstance(parent, dict):
        new = _pick(rng, KEYS)
        parent[new] = parent.pop(key)
        path = path[:-1] + (new, key)
    return data, path


def mutate_text(rng, text):
    """One random edit of the text: a line deleted, doubled or moved, a character inserted,
    or the text cut short."""
    lines = text.splitlines(keepends=True)
    k = int(rng.integers(len(lines)))
    op = rng.integers(5)
    if op == 0:
        del lines[k]
    elif op == 1:
        lines.insert(k, lines[k])
    elif op == 2:
        lines.insert(int(rng.integers(len(lines))), lines.pop(k))
    elif op == 3:
        at = int(rng.integers(len(lines[k]) + 1))
        lines[k] = lines[k][:at] + ":[{-# \t'\"&*!"[rng.integers(12)] + lines[k][at:]
    else:
        return text[:rng.integers(len(text))]
    return "".join(lines)


def suite_anchors(path):
    """What an error must name after an edit at ``path`` of a suite file."""
    if path[0] == "cells" and len(path) > 1:
        return {repr(path[1])}
    return {str(k) for k in path[:2]}


def mixture_anchors(path):
    """What an error must name after an edit at ``path`` of a mixture file."""
    top = str(path[0])
    if top in ("copies", "validation") and len(path) > 1 and isinstance(path[1], int):
        return {f"{top}[{path[1]}]", f"{top}[0]", f"{top}:", f"'{top}'"}
    if top == "overrides":  # applied to every copy
        return {"overrides", "copies["} | {str(k) for k in path[1:2]}
    return {str(k) for k in path[:2]}


def fuzz(rng, text, load, source, anchors, count):
    """``count`` tree edits and ``count // 2`` text edits of ``text``; returns how many
    loaded and how many were refused."""
    tree = yaml.safe_load(text)
    outcome = {"loaded": 0, "refused": 0}
    cases = [mutate(rng, tree) for _ in range(count)]
    cases = [(yaml.safe_dump(d, sort_keys=False), p) for d, p in cases]
    cases += [(mutate_text(rng, text), None) for _ in range(count // 2)]
    for mutated, path in cases:
        try:
            load(mutated)
        except ConfigError as err:  # a ValueError
            msg = str(err)
            assert msg.startswith(source) and "\n" not in msg, (mutated, msg)
            at_line = msg.startswith(f"{source}, line ")  # a YAML error: line and column
            assert path is None or at_line or any(a in msg for a in anchors(path)), (path, msg)
            outcome["refused"] += 1
        else:
            outcome["loaded"] += 1
    return outcome


def test_random_suite_files_load_or_name_the_field(tmp_path):
    sys.path.insert(0, str(ROOT))
    from train.evaluation.suite import Suite, load_suite

    gen = yaml.safe_load((CONFIG_DIR / "suites" / "generalisation.yaml").read_text())
    gen["cells"] = {k: gen["cells"][k] for k in ("n6", "waypoints", "random")}
    rng = np.random.default_rng(19)
    path = tmp_path / "s.yaml"

    def load(text):
        path.write_text(text)
        suite = load_suite(path)
        assert isinstance(suite, Suite) and suite.cells and suite.episodes >= 1
        assert all(c.config().name for c in suite.cells)

    totals = [fuzz(rng, text, load, f"suite file {path}", suite_anchors, 80) for text in (
        (CONFIG_DIR / "suites" / "paper.yaml").read_text(), yaml.safe_dump(gen, sort_keys=False))]
    assert all(t["loaded"] >= 10 and t["refused"] >= 40 for t in totals), totals


def test_random_mixture_files_load_or_name_the_field():
    sys.path.insert(0, str(ROOT))
    pytest.importorskip("stable_baselines3")
    from train.runs.scenario_mix import Mixture, parse_mixture

    mix = yaml.safe_load((CONFIG_DIR / "train" / "residual_mix.yaml").read_text())
    mix["copies"] = mix["copies"][:3] + mix["copies"][-1:]
    rng = np.random.default_rng(20)

    def load(text):
        m = parse_mixture(text, "m.yaml")
        assert isinstance(m, Mixture) and len(m.configs) == len(m.copies) >= 1

    t = fuzz(rng, yaml.safe_dump(mix, sort_keys=False), load, "m.yaml", mixture_anchors, 120)
    assert t["loaded"] >= 10 and t["refused"] >= 60, t


def _npy_bytes(array):
    import io

    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


def _mutated_arrays(rng, entries):
    """One random edit of a policy file's arrays: a shape cut or grown, a value made extreme, a
    dtype changed, a layer dropped, or an array header that declares a huge shape."""
    entries = dict(entries)
    layers = [k for k in entries if k.startswith(("weight_", "bias_"))]
    name = layers[rng.integers(len(layers))]
    a, op = entries[name], rng.integers(6)
    if op == 0:
        entries[name] = a[..., : max(0, a.shape[-1] - int(rng.integers(1, 4)))]
    elif op == 1:
        entries[name] = np.concatenate([a, a[..., :1]], axis=-1)
    elif op == 2:
        entries[name] = np.where(rng.random(a.shape) < 0.01, extreme(rng, a.shape), a)
    elif op == 3:
        entries[name] = a.astype(rng.choice([np.int8, np.float16, np.complex64, np.bool_]))
    elif op == 4:
        del entries[name]
    else:
        return entries, name  # the header of this one lies (see _policy_file)
    return entries, None


def _policy_file(path, entries, lying=None):
    import io
    import zipfile

    files = {f"{k}.npy": _npy_bytes(v) for k, v in entries.items()}
    if lying is not None:
        header = io.BytesIO()
        np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": False,
                                                      "shape": (4, 56_623_104)})
        files[f"{lying}.npy"] = header.getvalue() + b"\0" * 256
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, content in files.items():
            z.writestr(name, content)
    return path


def test_random_policy_files_load_or_name_the_fault(tmp_path):
    """Random edits of a shipped policy file (its gains and switches, its arrays' shapes,
    values and dtypes, array headers that declare 0.9 GB, the bytes cut short or flipped): a
    policy with finite gains and actions, or a one-line ModelFileError naming the file, never
    another exception (issue 31)."""
    import json

    sys.path.insert(0, str(ROOT))
    from baselines.model_file import ModelFileError
    from baselines.residual import load_actor_and_options

    with np.load(MODEL_DIR / "residual_stress.npz", allow_pickle=False) as z:
        shipped = {k: z[k] for k in z.files}
    record = json.loads(str(shipped["options"]))
    rng = np.random.default_rng(31)
    probe = rng.standard_normal((16, 54)).astype(np.float32)
    outcome = {"loaded": 0, "refused": 0}
    for case in range(300):
        kind, path = case % 3, tmp_path / f"m{case}.npz"
        if kind == 0:
            options = mutate(rng, record)[0]
            _policy_file(path, shipped | {"options": np.array(json.dumps(options))})
        elif kind == 1:
            _policy_file(path, *_mutated_arrays(rng, shipped))
        else:
            data = bytearray((MODEL_DIR / "residual_stress.npz").read_bytes())
            if rng.random() < 0.5:
                data = data[: rng.integers(len(data))]
            else:
                for at in rng.integers(len(data), size=int(rng.integers(1, 8))):
                    data[at] ^= 1 << int(rng.integers(8))
            path.write_bytes(bytes(data))
        try:
            actor, options = load_actor_and_options(path)
        except ModelFileError as err:
            msg = str(err)
            assert str(path) in msg and "\n" not in msg, msg
            outcome["refused"] += 1
            continue
        base = options["base"]
        if base is not None:
            assert all(np.isfinite(v) and v > 0 for v in vars(base).values() if v is not None)
        assert np.isfinite(actor(probe)).all()
        outcome["loaded"] += 1
    assert outcome["loaded"] >= 20 and outcome["refused"] >= 100, outcome
