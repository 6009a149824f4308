"""SB3 zips read without unpickling: their ``data`` entry as checked JSON, and ``PPO.load``
for training.

Why: SB3 unpickles the ``:serialized:`` entries of a zip's ``data`` on ``PPO.load``, and pickle
can run any code (``baselines.model_file``).  Training from a zip (``--resume``) needs the
whole model: :func:`load_ppo` reads ``data`` as JSON first.  Each ``:serialized:`` entry a PPO
model of this project has is rebuilt from the readable fields SB3 writes beside it (spaces
from their bounds, schedules from their ``ConstantSchedule(val=...)`` text, the policy and
buffer classes by name, ``policy_kwargs`` from its fields with the activation from an
allow-list) and handed to SB3 as ``custom_objects``, so SB3 skips it.  Any other serialized
entry is refused before SB3 runs, and SB3's unpickler is replaced by one that raises for the
duration of the load, so nothing is unpickled.  SB3 reads the ``.pth`` tensors with
``torch.load(weights_only=True)``.  The actor alone, without torch or SB3:
``baselines.zip_actor``.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import zipfile
import zlib
from collections.abc import Iterator

import numpy as np

from baselines.model_file import (
    ACTION_DIM,
    MAX_DATA_BYTES,
    ModelBytes,
    ModelFileError,
    actor_inputs,
    open_archive,
)

TORCH_ACTIVATIONS = {"<class 'torch.nn.modules.activation.Tanh'>": "tanh",
                     "<class 'torch.nn.modules.activation.ReLU'>": "relu"}
NOT_NEEDED = ("_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer",
              "ep_success_buffer")  # run-time buffers SB3 rebuilds when they are None
POLICY_KWARGS = ("net_arch", "activation_fn", "log_std_init", "ortho_init")


DAMAGED = (zipfile.BadZipFile, zlib.error, EOFError)
"""What reading an entry of a damaged archive raises (a bad CRC, a broken deflate stream)."""


def read_zip_data(model: ModelBytes) -> dict:
    """The ``data`` JSON of an SB3 zip (read as JSON only; nothing is unpickled)."""
    where = f"model {str(model.path)!r}"
    try:
        with open_archive(model, "a residual policy .npz or an SB3 PPO .zip") as z:
            size = z.getinfo("data").file_size
            if size > MAX_DATA_BYTES:
                raise ModelFileError(f"{where}: its 'data' entry is {size} bytes; allowed: at "
                                     f"most {MAX_DATA_BYTES} (baselines.model_file."
                                     f"MAX_DATA_BYTES)")
            data = json.loads(z.read("data"))
    except KeyError:
        raise ModelFileError(f"{where}: a zip without SB3's 'data' entry; allowed: an SB3 PPO "
                             f".zip") from None
    except DAMAGED as err:
        raise ModelFileError(f"{where}: a damaged zip ({type(err).__name__}: {err})") from None
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as err:
        raise ModelFileError(f"{where}: its 'data' entry is not JSON ({err})") from None
    if not isinstance(data, dict):
        raise ModelFileError(f"{where}: its 'data' entry is not a JSON object")
    return data


def serialized_keys(data: dict) -> list[str]:
    """The entries of ``data`` that SB3 would unpickle."""
    return [k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v]


def _class_name(item: dict) -> str:
    """``ActorCriticPolicy`` from SB3's readable ``__init__`` field of a serialized class."""
    m = re.match(r"<function (\w+)\.__init__ at", str(item.get("__init__", "")))
    return f"{item.get('__module__')}.{m.group(1) if m else '?'}"


def _box_shape(item: dict, key: str, where: str) -> tuple[int, ...]:
    """The shape of a serialized ``Box`` space from its readable ``_shape`` field."""
    if item.get(":type:") != "<class 'gymnasium.spaces.box.Box'>":
        raise ModelFileError(f"{where}: {key} is {item.get(':type:')}; allowed: a Box")
    try:
        return tuple(int(n) for n in item["_shape"])
    except (KeyError, TypeError, ValueError) as err:
        raise ModelFileError(f"{where}: {key} has an unreadable shape ({err})") from None


def check_spaces(data: dict, where: str) -> None:
    """A :class:`ModelFileError` unless the zip's spaces are a residual model's: 54 features
    (times the frames of its recorded history) in, 4 actions out (read from their readable
    fields)."""
    obs, act = (_box_shape(data[k], k, where) if isinstance(data.get(k), dict) else None
                for k in ("observation_space", "action_space"))
    inputs = actor_inputs(data.get("residual_base"), where)
    if obs != (inputs,) or act != (ACTION_DIM,):
        raise ModelFileError(f"{where} takes observations {obs} and gives actions {act}; a "
                             f"residual policy takes ({inputs},) features and gives "
                             f"({ACTION_DIM},) actions (is it a model of another task?)")


def _box(item: dict, key: str, where: str) -> object:
    import gymnasium as gym

    shape = _box_shape(item, key, where)
    try:
        dtype = np.dtype(item["dtype"])
        low, high = (np.array(str(item[b]).strip("[]").split(), float).astype(dtype)
                     for b in ("low", "high"))
        return gym.spaces.Box(low.reshape(shape), high.reshape(shape), shape, dtype)
    except (KeyError, TypeError, ValueError) as err:
        raise ModelFileError(f"{where}: {key} has unreadable bounds ({err})") from None


def _schedule(item: dict, key: str, where: str) -> object:
    from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule

    m = re.fullmatch(r"ConstantSchedule\(val=([-+0-9.eE]+|inf)\)",
                     str(item.get("value_schedule", "")))
    if item.get(":type:") != "<class 'stable_baselines3.common.utils.FloatSchedule'>" or not m:
        raise ModelFileError(f"{where}: {key} is {item.get('value_schedule')!r}; allowed: a "
                             f"constant schedule")
    return FloatSchedule(ConstantSchedule(float(m.group(1))))


def activation_name(data: dict, where: str) -> str:
    """The hidden activation (one of :data:`ACTIVATIONS`) of a zip's readable
    ``policy_kwargs`` fields (SB3's default, tanh, without one); a :class:`ModelFileError`
    for keyword arguments a residual PPO model of this project does not have.  Keyword
    arguments that SB3 could write as plain JSON hold no activation class."""
    item = data.get("policy_kwargs")
    if not (isinstance(item, dict) and ":serialized:" in item):
        return "tanh"
    extra = sorted(set(item) - {":type:", ":serialized:"} - set(POLICY_KWARGS))
    if extra or item.get(":type:") != "<class 'dict'>":
        raise ModelFileError(f"{where}: policy_kwargs has {extra or item.get(':type:')}; "
                             f"allowed: {list(POLICY_KWARGS)}")
    if "activation_fn" not in item:
        return "tanh"
    name = TORCH_ACTIVATIONS.get(item["activation_fn"])
    if name is None:
        raise ModelFileError(f"{where}: activation_fn {item['activation_fn']!r}; allowed: "
                             f"{list(TORCH_ACTIVATIONS)}")
    return name


def _policy_kwargs(data: dict, where: str) -> dict:
    import torch

    name = activation_name(data, where)
    out = {k: data["policy_kwargs"][k] for k in POLICY_KWARGS if k in data["policy_kwargs"]}
    if "activation_fn" in out:
        out["activation_fn"] = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[name]
    return out


SB3_CLASSES = {"policy_class": "stable_baselines3.common.policies.ActorCriticPolicy",
               "rollout_buffer_class": "stable_baselines3.common.buffers.RolloutBuffer"}
"""The classes a residual PPO zip names in its serialized entries."""
KNOWN_SERIALIZED = (*SB3_CLASSES, "observation_space", "action_space", "clip_range",
                    "lr_schedule", "policy_kwargs", *NOT_NEEDED)
"""Every serialized entry a PPO model of this project has (each rebuilt from readable fields,
or not needed)."""


def check_serialized(data: dict, where: str) -> None:
    """A :class:`ModelFileError` for any serialized entry of ``data`` that a PPO model of this
    project does not have, and for classes other than SB3's (from readable fields only)."""
    for key in serialized_keys(data):
        if key not in KNOWN_SERIALIZED:
            raise ModelFileError(f"{where}: holds a pickled entry {key!r} that a residual PPO "
                                 f"model does not have; refused (unpickling can run code)")
        if key in SB3_CLASSES and _class_name(data[key]) != SB3_CLASSES[key]:
            raise ModelFileError(f"{where}: {key} is {_class_name(data[key])}; allowed: "
                                 f"{SB3_CLASSES[key]}")


def custom_objects(data: dict, where: str) -> dict:
    """Replacements for every serialized entry of ``data``, rebuilt from readable fields; a
    :class:`ModelFileError` for any entry a PPO model of this project does not have."""
    from stable_baselines3.common.buffers import RolloutBuffer
    from stable_baselines3.common.policies import ActorCriticPolicy

    check_serialized(data, where)
    classes = {"policy_class": ActorCriticPolicy, "rollout_buffer_class": RolloutBuffer}
    out: dict = {}
    for key in serialized_keys(data):
        item = data[key]
        if key in classes:
            out[key] = classes[key]
        elif key in ("observation_space", "action_space"):
            out[key] = _box(item, key, where)
        elif key in ("clip_range", "lr_schedule"):
            out[key] = _schedule(item, key, where)
        elif key == "policy_kwargs":
            out[key] = _policy_kwargs(data, where)
        else:
            out[key] = None
    return out


class _NoUnpickling:
    """Stands in for ``cloudpickle`` in SB3's ``save_util`` during a load."""

    @staticmethod
    def loads(*_: object, **__: object) -> None:
        raise ModelFileError("SB3 tried to unpickle an entry; refused")

    def __getattr__(self, name: str) -> object:
        import cloudpickle

        return getattr(cloudpickle, name)


@contextlib.contextmanager
def no_unpickling() -> Iterator[None]:
    """SB3's ``save_util`` with an unpickler that raises (for the duration of a load)."""
    from stable_baselines3.common import save_util

    saved = save_util.cloudpickle
    save_util.cloudpickle = _NoUnpickling()
    try:
        yield
    finally:
        save_util.cloudpickle = saved


def load_ppo(model: ModelBytes, **kwargs: object) -> object:
    """``PPO.load`` of ``model`` with nothing unpickled (see the module docstring), checked to
    be a residual model (54 features in, 4 actions out); ``kwargs`` go to ``PPO.load``."""
    from stable_baselines3 import PPO

    where = f"model {str(model.path)!r}"
    data = read_zip_data(model)
    check_spaces(data, where)
    objects = custom_objects(data, where) | dict(kwargs.pop("custom_objects", None) or {})
    try:
        with no_unpickling():
            return PPO.load(io.BytesIO(model.data), custom_objects=objects, **kwargs)
    except ModelFileError:
        raise
    except Exception as err:  # torch, zip and SB3 errors alike: not usable
        raise ModelFileError(f"{where}: not a loadable SB3 PPO zip ({type(err).__name__}: "
                             f"{err})") from None
