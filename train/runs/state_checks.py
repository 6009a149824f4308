"""Checks of loaded torch state (policy files, checkpoints) before anything uses it.

``torch.load(weights_only=True)`` refuses code, but not a tensor of the wrong shape or full of
NaN: those load, and fail (or act on NaN) much later.  These checks name the entry and the
tensor in one line, so that a corrupt file is refused when it is loaded.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch


def one_line(err: BaseException) -> str:
    """``Type: message`` of an exception in one line; for torch's multi-paragraph refusal of a
    pickled object under ``weights_only``, its ``WeightsUnpickler error`` line."""
    text = str(err)
    for line in text.splitlines():
        if "WeightsUnpickler error:" in line:
            text = line.split("WeightsUnpickler error:", 1)[1]
            break
    return f"{type(err).__name__}: {' '.join(text.split())}"


def check_tensor(what: str, value: object, shape: tuple[int, ...],
                 positive: bool = False) -> None:
    """ValueError naming ``what`` unless ``value`` is a finite floating tensor of ``shape``
    (and, if ``positive``, every entry > 0)."""
    if not isinstance(value, torch.Tensor) or not value.is_floating_point():
        kind = getattr(value, "dtype", type(value).__name__)
        raise ValueError(f"{what} is a {kind}; expected a float tensor of shape {shape}")
    if tuple(value.shape) != shape:
        raise ValueError(f"tensor {what} has shape {tuple(value.shape)}; expected {shape}")
    if not bool(torch.isfinite(value).all()):
        raise ValueError(f"tensor {what} has non-finite entries; expected finite numbers")
    if positive and not bool((value > 0).all()):
        raise ValueError(f"tensor {what} has entries <= 0 (smallest {float(value.min()):g}); "
                         "expected every entry > 0")


def check_tensors(what: str, given: object, template: Mapping[str, torch.Tensor],
                  context: str = "") -> None:
    """ValueError naming ``what`` and the tensor unless ``given`` is a state dict with exactly
    the keys of ``template``, each a finite floating tensor of the template's shape
    (``context`` ends each message, e.g. ``" (hidden = 64)"``)."""
    if not isinstance(given, Mapping):
        raise ValueError(f"{what} is a {type(given).__name__}; expected a state dict of the "
                         f"tensors {sorted(template)}{context}")
    missing, unknown = sorted(set(template) - set(given)), sorted(set(given) - set(template))
    if missing or unknown:
        raise ValueError(f"{what} lacks the tensors {missing} and has unknown ones {unknown}; "
                         f"expected exactly {sorted(template)}{context}")
    for key, ref in template.items():
        try:
            check_tensor(f"{what}[{key!r}]", given[key], tuple(ref.shape))
        except ValueError as err:
            raise ValueError(f"{err}{context}") from None


def _number(what: str, value: object, low: float, high: float = math.inf,
            open_low: bool = False) -> None:
    ok = (not isinstance(value, bool) and isinstance(value, int | float)
          and math.isfinite(value) and (value > low if open_low else value >= low)
          and value < high)
    if not ok:
        side = "(" if open_low else "["
        raise ValueError(f"{what} = {value!r}; expected a finite number in {side}{low:g}, "
                         f"{high:g})")


def check_adam_state(state: object, optimizer: torch.optim.Optimizer) -> None:
    """ValueError naming the entry unless ``state`` is an Adam state dict for exactly the
    parameters of ``optimizer``: the same groups and parameter indices, ``lr`` and ``eps`` > 0,
    ``betas`` in [0, 1), and per parameter that has state a finite ``step`` >= 0, a finite
    ``exp_avg`` and an ``exp_avg_sq`` >= 0 of the parameter's shape."""
    mine = optimizer.state_dict()
    if not isinstance(state, Mapping) or set(state) != {"state", "param_groups"}:
        raise ValueError("optimizer is not an optimizer state dict (state, param_groups)")
    groups = state["param_groups"]
    if not isinstance(groups, list) or len(groups) != len(mine["param_groups"]):
        raise ValueError(f"optimizer has {len(groups) if isinstance(groups, list) else 'no'} "
                         f"parameter groups; expected {len(mine['param_groups'])}")
    for k, (group, ref) in enumerate(zip(groups, mine["param_groups"], strict=True)):
        what = f"optimizer param_groups[{k}]"
        if not isinstance(group, Mapping) or group.get("params") != ref["params"]:
            raise ValueError(f"{what} does not hold the parameters {ref['params']}")
        _number(f"{what}['lr']", group.get("lr"), 0.0, open_low=True)
        _number(f"{what}['eps']", group.get("eps"), 0.0, open_low=True)
        betas = group.get("betas")
        if not isinstance(betas, tuple | list) or len(betas) != 2:
            raise ValueError(f"{what}['betas'] = {betas!r}; expected two numbers in [0, 1)")
        for j, beta in enumerate(betas):
            _number(f"{what}['betas'][{j}]", beta, 0.0, 1.0)
    per_param = state["state"]
    index = [i for group in mine["param_groups"] for i in group["params"]]
    params = [p for group in optimizer.param_groups for p in group["params"]]
    if not isinstance(per_param, Mapping) or set(per_param) - set(index):
        raise ValueError(f"optimizer state is not a dict over the parameters {index}")
    for i, p in zip(index, params, strict=True):
        if i not in per_param:  # no step taken yet
            continue
        entry, what = per_param[i], f"optimizer state[{i}]"
        if not isinstance(entry, Mapping) or not {"step", "exp_avg", "exp_avg_sq"} <= set(entry):
            raise ValueError(f"{what} is not an Adam state (step, exp_avg, exp_avg_sq)")
        step = entry["step"]
        step = float(step) if isinstance(step, torch.Tensor) and step.numel() == 1 else step
        _number(f"{what}['step']", step, 0.0)
        check_tensor(f"{what}['exp_avg']", entry["exp_avg"], tuple(p.shape))
        check_tensor(f"{what}['exp_avg_sq']", entry["exp_avg_sq"], tuple(p.shape))
        if not bool((entry["exp_avg_sq"] >= 0).all()):
            raise ValueError(f"tensor {what}['exp_avg_sq'] has entries < 0; expected >= 0")


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
