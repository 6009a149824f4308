"""Float64 extremes (|x| up to 1e300, NaN, inf) for the controller, the allocation API and reset
states (issue 12): no exception except the documented ValueErrors, thrusts finite and in
``[0, f_max]``, the documented degenerate thrusts, fallback solutions that satisfy the box
least-squares optimality conditions, and every episode either finite or cleanly terminated.
Random mutations of suite and training-mixture YAML (issue 19): a valid object or a one-line
ConfigError that names the file and the part mutated, never another exception."""

import copy
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

import cotransport_env
from cotransport_env.config import ConfigError, load_config
from cotransport_env.control.allocation import allocate
from cotransport_env.control.distributed import PARALLEL_MIN_ROWS, DistributedWrenchController
from cotransport_env.control.fallback import fallback_weights
from cotransport_env.control.observation import NUM_QUADROTORS, OBS_FIELDS
from cotransport_env.package_data import CONFIG_DIR, MODEL_DIR
from cotransport_env.physics.geometry import mixing_matrix

pytestmark = pytest.mark.slow

R_ARM, C_YAW, F_MAX = 0.1414, 0.02, 0.9


def extreme(rng, shape, lo=-300, hi=300, special=0.05):
    """Random values with log-uniform magnitudes 10^[lo, hi], random signs, some exact zeros
    and, with probability ``special``, NaN, +inf or -inf."""
    x = rng.choice([-1.0, 1.0], shape) * 10.0 ** rng.uniform(lo, hi, shape)
    x[rng.random(shape) < 0.05] = 0.0
    odd = rng.random(shape) < special
    x[odd] = rng.choice([np.nan, np.inf, -np.inf], odd.sum())
    return x


def fuzzed_observations(rng, base, count):
    """``count`` copies of the real observations ``base`` (k, OBS_DIM), each with a random set
    of fields replaced by extremes."""
    obs = base[rng.integers(len(base), size=count)].copy()
    start = 0
    for _name, width in OBS_FIELDS:
        hit = rng.random(count) < 0.3
        obs[hit, start:start + width] = extreme(rng, (hit.sum(), width))
        start += width
    return obs


def test_controller_on_extreme_observations():
    cfg = load_config("paper_8quad")
    ctrl = DistributedWrenchController.from_config(cfg)
    env = cotransport_env.parallel_env(cfg)
    base = np.array(list(env.reset(seed=0)[0].values()), float)
    rng = np.random.default_rng(12)
    obs = fuzzed_observations(rng, base, 4 * PARALLEL_MIN_ROWS)
    f, fallback = ctrl.thrusts_and_fallback(obs)  # the parallel kernel
    assert np.isfinite(f).all() and (f >= 0).all() and (f <= ctrl.f_max).all()
    rows = obs[: PARALLEL_MIN_ROWS // 2]
    np.testing.assert_array_equal(ctrl.thrusts_and_fallback(rows)[0], f[: len(rows)])  # serial
    acts = ctrl.act(obs)
    assert np.isfinite(acts).all() and (np.abs(acts) <= 1).all()
    out = ctrl.compute(obs)  # the batched path over the same rows
    np.testing.assert_array_equal(out.thrusts, f)
    np.testing.assert_array_equal(out.allocation.fallback, fallback)
    # the documented degenerate case: a non-finite share gets the hover share (or zero)
    with np.errstate(all="ignore"):
        share = out.command.wrench * (1.0 / obs[:, [NUM_QUADROTORS]])  # w * (1/N), as computed
    bad = ~np.isfinite(share).all(axis=1)
    assert bad.sum() > 100 and (~bad).sum() > 100  # both kinds are exercised
    hover = np.where(np.isfinite(share[bad, 0]), np.clip(share[bad, 0] / 4, 0, ctrl.f_max), 0.0)
    np.testing.assert_array_equal(f[bad], np.repeat(hover[:, None], 4, axis=1))
    assert fallback[bad].all()


def control_mixing(d, alpha):
    """Eq. (13) ``W_c`` (4, 4) for one robot, written out: rows thrust, control x torque,
    ``d`` times thrust plus control y torque, yaw torque."""
    M = mixing_matrix("x", R_ARM, C_YAW)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array([M[0], ca * M[1] + sa * M[2], d * M[0] - sa * M[1] + ca * M[2], M[3]])


def check_box_lsq_optimality(f, w, d, alpha):
    """KKT conditions of ``min ||S (W_c f - b)||, 0 <= f <= F_MAX`` at ``f`` for the share
    ``w``: the gradient points out of the box at active bounds and vanishes on free entries
    (evaluated scaled by ``max |b|``, so that nothing overflows)."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    S = fallback_weights(R_ARM)
    A = S[:, None] * control_mixing(d, alpha)
    b = S * np.array([w[0], ca * w[1] + sa * w[2], -sa * w[1] + ca * w[2] + d * w[0], w[3]])
    s = max(1.0, np.abs(b).max())
    g = A.T @ (A @ (f / s) - b / s)
    tol = 1e-8 * np.abs(A).max() * (np.abs(A).max() * F_MAX / s + np.abs(b / s).max())
    lower, upper = f <= 1e-12 * F_MAX, f >= F_MAX * (1 - 1e-12)
    assert (g[lower] >= -tol).all() and (g[upper] <= tol).all(), (f, g, w, d, alpha)
    assert (np.abs(g[~lower & ~upper]) <= tol).all(), (f, g, w, d, alpha)


def test_allocation_on_extreme_shares():
    rng = np.random.default_rng(13)
    n = 6000
    w = extreme(rng, (n, 4))
    d = np.where(rng.random(n) < 0.9, rng.uniform(0.05, 2.0, n), extreme(rng, n))
    alpha = np.where(rng.random(n) < 0.9, rng.uniform(-np.pi, np.pi, n), extreme(rng, n))
    res = allocate(w, d, alpha, R_ARM, C_YAW, F_MAX)
    assert np.isfinite(res.thrusts).all()
    assert (res.thrusts >= 0).all() and (res.thrusts <= F_MAX).all()
    finite = np.isfinite(w).all(1) & np.isfinite(d) & np.isfinite(alpha)
    hover = np.where(np.isfinite(w[~finite, 0]), np.clip(w[~finite, 0] / 4, 0, F_MAX), 0.0)
    np.testing.assert_array_equal(res.thrusts[~finite], np.repeat(hover[:, None], 4, 1))
    # sin/cos of |alpha| >~ 1e16 are round-off; |d| <= 2 keeps W_c well scaled
    checked = np.flatnonzero(finite & res.fallback & (np.abs(d) <= 2) & (np.abs(alpha) <= 4))
    assert len(checked) > 1000
    for i in checked:
        check_box_lsq_optimality(res.thrusts[i], w[i], d[i], alpha[i])


def test_allocation_at_moderate_scales_against_the_optimality_conditions():
    """The same certificate where the quadratic term matters (|w| ~ f_max)."""
    rng = np.random.default_rng(14)
    n = 4000
    w = rng.normal(size=(n, 4)) * 10.0 ** rng.uniform(-1, 3, (n, 1))
    d, alpha = rng.uniform(0.05, 2.0, n), rng.uniform(-np.pi, np.pi, n)
    res = allocate(w, d, alpha, R_ARM, C_YAW, F_MAX)
    checked = np.flatnonzero(res.fallback)
    assert len(checked) > 1000
    for i in checked:
        check_box_lsq_optimality(res.thrusts[i], w[i], d[i], alpha[i])


@pytest.mark.parametrize("mode", ["thrust", "residual"])
def test_extreme_reset_states_step_finite_or_terminate_cleanly(mode):
    env = cotransport_env.parallel_env(action_mode=mode)
    rng = np.random.default_rng(15 + (mode == "residual"))
    for trial in range(60):
        x = np.r_[extreme(rng, 6, special=0.0),
                  Rotation.random(random_state=rng.integers(2**31)).as_matrix().ravel(),
                  extreme(rng, 3, special=0.0)]
        obs, info = env.reset(seed=trial, options={"state": x})
        np.testing.assert_array_equal(env.sim.state.to_vector()[0], x)
        assert all(np.isfinite(o).all() for o in obs.values())
        for _ in range(3):
            actions = {a: rng.uniform(-1, 1, 4) for a in env.agents}
            obs, rew, term, trunc, info = env.step(actions)
            assert all(np.isfinite(o).all() for o in obs.values()), x
            assert math.isfinite(rew["quad_0"]), x
            flags = [k for k, v in info["quad_0"].items() if k.startswith("terminated_") and v]
            assert len(flags) == term["quad_0"], (x, flags)
            if not np.isfinite(env.sim.state.to_vector()).all():
                assert flags == ["terminated_nonfinite"], x
            thrust = np.array([i["thrust"] for i in info.values()])
            assert np.isfinite(thrust).all() and (thrust >= 0).all()
            assert (thrust <= env.config.quadrotor.f_max).all()
            if not env.agents:
                break


def test_invalid_reset_states_are_rejected_and_change_nothing():
    env = cotransport_env.parallel_env()
    env.reset(seed=0)
    rng = np.random.default_rng(16)
    before = env.state()
    for _ in range(200):
        x = np.r_[extreme(rng, 6), extreme(rng, 9, special=0.1), extreme(rng, 3)]
        R = x[6:15].reshape(3, 3)
        with np.errstate(all="ignore"):
            proper = (np.isfinite(x).all() and np.abs(R.T @ R - np.eye(3)).max() <= 1e-6
                      and np.linalg.det(R) > 0)
        assert not proper  # random matrices of extreme entries are never rotations
        with pytest.raises(ValueError, match=r"options\['state'\]"):
            env.reset(options={"state": x})
        np.testing.assert_array_equal(env.state(), before)
        assert env.agents == env.possible_agents


# ---------------------------------------------------------------- suite and mixture YAML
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


# ---------------------------------------------------------------- policy files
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
