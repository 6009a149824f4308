"""The actor of an SB3 zip without torch or SB3, and the reader of either kind of model file.

Flying a zip needs only its actor: :func:`read_zip_actor` reads ``data`` as JSON (checked as
``baselines.sb3_zip`` checks it) and the policy's ``policy.pth`` with an unpickler that builds
nothing but arrays and dicts (:class:`_StateDictUnpickler`), without torch or SB3, so a zip
loads as fast as its ``.npz`` (milliseconds, against 8-33 s for importing torch and
``PPO.load`` at a load average of 6-12 on 2 cores: ``benchmarks/bench_model_load.py``) and to
the same arrays.  :func:`read_actor_and_record` reads a policy file (``baselines.model_file``)
or a zip; :func:`export_npz` writes the ``.npz`` of a zip.
"""

from __future__ import annotations

import collections
import io
import pickle
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from baselines.features import FEATURE_DIM
from baselines.model_file import (
    ModelBytes,
    ModelFileError,
    NumpyActor,
    actor_inputs,
    check_actor,
    open_archive,
    policy_file_bytes,
    read_policy_file,
)
from baselines.sb3_zip import (
    DAMAGED,
    activation_name,
    check_serialized,
    check_spaces,
    read_zip_data,
)
from cotransport_env.files import atomic_write

TORCH_STORAGES = {"FloatStorage": "f4", "DoubleStorage": "f8", "HalfStorage": "f2"}
"""The tensor storages a policy's ``.pth`` may hold, as NumPy dtypes (byte order apart)."""


def _rebuild_tensor(storage: np.ndarray, offset: int, size: tuple, stride: tuple,
                    *_: object) -> np.ndarray:
    """``torch._utils._rebuild_tensor_v2`` as a NumPy copy (its gradient flag, hooks and
    metadata are dropped), every index checked to lie inside ``storage``."""
    if not isinstance(storage, np.ndarray):
        raise ValueError(f"a tensor on {type(storage).__name__}, not a storage")
    size, stride, offset = tuple(int(n) for n in size), tuple(int(n) for n in stride), int(offset)
    if len(size) != len(stride) or offset < 0 or min(size + stride, default=0) < 0:
        raise ValueError(f"a tensor of size {size}, stride {stride} at offset {offset}")
    if 0 in size:
        return np.zeros(size, storage.dtype)
    if offset + sum((n - 1) * k for n, k in zip(size, stride, strict=True)) >= storage.size:
        raise ValueError(f"a tensor of size {size}, stride {stride} at offset {offset} beyond "
                         f"its storage of {storage.size}")
    return np.lib.stride_tricks.as_strided(
        storage[offset:], size, tuple(k * storage.itemsize for k in stride)).copy()


class _StateDictUnpickler(pickle.Unpickler):
    """Reads the ``data.pkl`` of ``torch.save(state_dict)`` into NumPy arrays without torch:
    the only globals it resolves are ``OrderedDict``, the tensor rebuild
    (:func:`_rebuild_tensor`) and the :data:`TORCH_STORAGES` names (as dtypes), so nothing
    else can be built or called (the restricted unpickler of Python's ``pickle`` docs, and
    what ``torch.load(weights_only=True)`` allows for a state dict)."""

    def __init__(self, data: bytes, storage: Callable[[str, str, int], np.ndarray]):
        super().__init__(io.BytesIO(data))
        self._storage = storage

    def find_class(self, module: str, name: str) -> object:
        if (module, name) == ("collections", "OrderedDict"):
            return collections.OrderedDict
        if (module, name) == ("torch._utils", "_rebuild_tensor_v2"):
            return _rebuild_tensor
        if module == "torch" and name in TORCH_STORAGES:
            return TORCH_STORAGES[name]
        raise pickle.UnpicklingError(f"global {module}.{name} refused (a state dict holds "
                                     f"only tensors)")

    def persistent_load(self, pid: object) -> np.ndarray:
        if not (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage"
                and pid[1] in TORCH_STORAGES.values()):
            raise pickle.UnpicklingError("a persistent id that is not a tensor storage")
        return self._storage(str(pid[2]), pid[1], int(pid[4]))


def read_state_dict(model: ModelBytes, entry: str = "policy.pth") -> dict[str, np.ndarray]:
    """The tensors of the ``torch.save`` state dict ``entry`` of an SB3 zip, as NumPy arrays
    (:class:`_StateDictUnpickler`: no torch, nothing but arrays built); the entry's own
    archive is bounded as the model's is (:func:`open_archive`)."""
    where = f"model {str(model.path)!r}"
    with open_archive(model, "an SB3 PPO .zip") as z:
        try:
            inner = ModelBytes(model.path, z.read(entry))
        except KeyError:
            raise ModelFileError(f"{where}: a zip without SB3's {entry!r} entry; allowed: an "
                                 f"SB3 PPO .zip") from None
        except DAMAGED as err:
            raise ModelFileError(f"{where}: a damaged zip ({type(err).__name__}: {err})") \
                from None
    try:
        with open_archive(inner, f"torch's zip format in {entry}") as pth:
            names = pth.namelist()
            pickles = [n for n in names if n.rpartition("/")[2] == "data.pkl"]
            if len(pickles) != 1:
                raise ValueError(f"{len(pickles)} data.pkl entries; allowed: one")
            prefix = pickles[0][:-len("data.pkl")]
            order = pth.read(f"{prefix}byteorder").decode() if f"{prefix}byteorder" in names \
                else "little"
            if order not in ("little", "big"):
                raise ValueError(f"byteorder {order!r}")

            def storage(key: str, dtype: str, count: int) -> np.ndarray:
                raw = pth.read(f"{prefix}data/{key}")
                return np.frombuffer(raw, np.dtype(("<" if order == "little" else ">") + dtype),
                                     count)

            state = _StateDictUnpickler(pth.read(pickles[0]), storage).load()
    except ModelFileError as err:
        raise ModelFileError(f"{where}: {entry} is not torch's zip format ({err})") from None
    except Exception as err:  # refused globals, damaged pickles and storages alike
        text = " ".join(str(err).split())  # one line, however odd the pickle's objects
        raise ModelFileError(f"{where}: {entry} is not a readable state dict "
                             f"({type(err).__name__}: {text[:300]})") from None
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, np.ndarray)
                                              for k, v in state.items()):
        raise ModelFileError(f"{where}: {entry} is not a state dict of named tensors")
    return state


POLICY_NET = re.compile(r"mlp_extractor\.policy_net\.(\d+)\.(weight|bias)")
ACTOR_PARAMETERS = re.compile(r"(mlp_extractor\.policy_net\.\d+|action_net)\.(weight|bias)")
"""The actor's parameters in SB3's ``ActorCriticPolicy`` with an MLP extractor: the policy net,
then the action net (features extractors without weights, as ``FlattenExtractor``)."""
ACTOR_SIDE = re.compile(r"mlp_extractor\.(policy|shared)_net\.|action_net\.|"
                        r"(pi_)?features_extractor\.")
"""Where a parameter could feed the actor; one there that is not an :data:`ACTOR_PARAMETERS`
one (a shared net, a features extractor with weights) is refused rather than misread.  The
critic's parameters (``value_net``, ``mlp_extractor.value_net``, ``vf_features_extractor``)
and ``log_std`` are not read."""


def actor_of_state_dict(state: dict[str, np.ndarray], activation: str, where: str,
                        inputs: int = FEATURE_DIM) -> NumpyActor:
    """The deterministic actor of an ``ActorCriticPolicy``'s state dict: the Linear layers of
    ``mlp_extractor.policy_net`` in order, then ``action_net`` (:func:`actor_of_policy` of
    the same policy, from the arrays alone)."""
    other = sorted(k for k in state if ACTOR_SIDE.match(k) and not ACTOR_PARAMETERS.fullmatch(k))
    if other:
        raise ModelFileError(f"{where}: actor parameters {other[:3]}; allowed: an MLP "
                             f"actor's ({ACTOR_PARAMETERS.pattern})")
    hidden = sorted({int(m.group(1)) for k in state if (m := POLICY_NET.fullmatch(k))})
    layers = [f"mlp_extractor.policy_net.{i}" for i in hidden] + ["action_net"]
    missing = [f"{n}.weight" for n in layers if f"{n}.weight" not in state]
    if missing:
        raise ModelFileError(f"{where}: policy parameters without {missing}")
    weights = tuple(state[f"{n}.weight"].astype(np.float32) for n in layers)
    biases = tuple(state[f"{n}.bias"].astype(np.float32) if f"{n}.bias" in state else
                   np.zeros(w.shape[0], np.float32) for n, w in zip(layers, weights, strict=True))
    return check_actor(NumpyActor(weights, biases, activation), where, inputs)


def read_zip_actor(model: ModelBytes) -> tuple[NumpyActor, dict | None]:
    """The actor and ``residual_base`` record of an SB3 residual zip without torch or SB3:
    its ``data`` read as JSON (checked as :func:`load_ppo` checks it) and its policy's state
    dict as arrays (:func:`read_state_dict`).  The same arrays as ``PPO.load`` then
    :func:`actor_of_policy`, bit for bit (``tests/test_model_files_zip.py``), without importing
    torch (8-33 s of an evaluation's start, issue 29 item 5)."""
    where = f"model {str(model.path)!r}"
    data = read_zip_data(model)
    check_spaces(data, where)
    check_serialized(data, where)
    actor = actor_of_state_dict(read_state_dict(model), activation_name(data, where), where,
                                actor_inputs(data.get("residual_base"), where))
    return actor, data.get("residual_base")


def read_actor_and_record(model: ModelBytes) -> tuple[NumpyActor, dict | None]:
    """The actor and ``residual_base`` record of a policy file (suffix ``.npz``) or else an
    SB3 zip (:func:`read_zip_actor`)."""
    if model.path.suffix == ".npz":
        return read_policy_file(model)
    return read_zip_actor(model)


def export_npz(zip_path: str | Path, npz_path: str | Path) -> Path:
    """Write the ``.npz`` policy file of an SB3 residual zip (atomically); returns its path."""
    actor, record = read_actor_and_record(ModelBytes.read(zip_path))
    data = policy_file_bytes(actor, record or {"name": "controller"})
    return atomic_write(npz_path, lambda f: f.write(data))
