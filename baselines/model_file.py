"""Residual policy files: a weights-only format that cannot run code.

Why: SB3 stores several attributes of a model in its zip as base64 cloudpickle (the ``:serialized:``
entries of ``data``) and unpickles them on ``PPO.load``.  Pickle can run any code, so a model file
from elsewhere was a program: a copy of ``cotransport_env/data/models/residual.zip`` with one added
entry ran ``os.system`` under ``ResidualPolicy.load``.

## The policy file (``.npz``, what ``cotransport_env/data/models/`` ships)
A NumPy archive read with ``allow_pickle=False`` (strings and numbers only):

| key          | dtype   | shape                 | meaning                                      |
|--------------|---------|-----------------------|----------------------------------------------|
| ``format``   | str     | ()                    | ``FORMAT``                                   |
| ``options``  | str     | ()                    | JSON: the ``residual_base`` record of the    |
|              |         |                       | model (``baselines.residual.base_record``)   |
| ``activation`` | str   | ()                    | hidden-layer activation, one of ACTIVATIONS  |
| ``weight_k`` | float32 | (out_k, in_k)         | layer k, ``k = 0 .. L``; ``in_0 = D K``      |
| ``bias_k``   | float32 | (out_k,)              | ``out_L = 4`` (the four rotor residuals)     |

``K`` is the record's history (``baselines.history``: 1 without one), ``D`` the width of its
feature kind (``baselines.features.feature_dim``: 54, or 114 for ``"wrench"``).  The actor is
``a = W_L h_L + b_L`` with ``h_0 = x`` (the features, or their history) and ``h_{k+1} =
act(W_k h_k + b_k)``: the deterministic output of SB3's ``ActorCriticPolicy`` (mean action,
before clipping).  Every array is checked at load (names, shapes chaining from D K to 4,
finiteness), and so is every gain of the record (``baselines.integral.IntegralGains``: the
ranges of the tuned-gains YAML).  ``baselines.zip_actor.export_npz`` writes one from an SB3 zip.

## Sizes (checked before anything is decompressed)
A model file, and the sum of the uncompressed sizes its archive declares, are at most
:data:`MAX_MODEL_BYTES`; a zip's ``data`` entry at most :data:`MAX_DATA_BYTES`; an array's
declared shape must fit in the bytes its entry declares.  Python's ``zipfile`` never expands
an entry beyond its declared size, so these bound the memory and time of a load.

## SB3 zips (training checkpoints; ``--resume``, ``--init``, older models)
Read without unpickling: ``baselines.sb3_zip`` reads and checks their ``data`` entry as JSON
and loads a whole model for training (``load_ppo``); ``baselines.zip_actor`` reads their actor
without torch or SB3, and either kind of file (``read_actor_and_record``).
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from baselines.features import FEATURE_DIM, feature_dim
from baselines.history import history_from_record

FORMAT = "cotransport_env.residual_policy.v1"
ACTION_DIM = 4  # rotor residuals
ACTIVATIONS = ("tanh", "relu")


MAX_MODEL_BYTES = 64 * 2**20
"""Largest model file, and largest sum of the uncompressed sizes of its archive's entries
(bytes).  A residual MLP of 16 M float32 parameters fits; the shipped files are under 0.3 MB,
and a 0.88 MB ``.npz`` that declared a (4, 56 623 104) array took 2 GB and 61 s to refuse."""
MAX_DATA_BYTES = 4 * 2**20
"""Largest ``data`` entry of an SB3 zip (the JSON of the model's attributes; the shipped ones
are under 0.14 MB)."""


class ModelFileError(ValueError):
    """A model file that cannot be used; the message names the file and what is wrong."""


@dataclass(frozen=True)
class ModelBytes:
    """The bytes of a model file as read once: what is loaded and what results record.

    Attributes:
        path: the file.
        data: its contents.
    """

    path: Path
    data: bytes

    @property
    def sha256(self) -> str:
        """Hex sha256 of exactly the bytes loaded."""
        return hashlib.sha256(self.data).hexdigest()

    @classmethod
    def read(cls, path: str | Path) -> ModelBytes:
        """Read ``path`` (a missing file is a :class:`ModelFileError` naming it)."""
        p = Path(path)
        if not p.is_file():
            raise ModelFileError(f"model {str(path)!r}: no such file; allowed: a residual "
                                 f"policy .npz or an SB3 PPO .zip")
        size = p.stat().st_size
        if size > MAX_MODEL_BYTES:
            raise ModelFileError(f"model {str(path)!r}: {size} bytes; allowed: at most "
                                 f"{MAX_MODEL_BYTES} (baselines.model_file.MAX_MODEL_BYTES)")
        return cls(p, p.read_bytes())


@dataclass(frozen=True)
class NumpyActor:
    """The deterministic residual actor as NumPy arrays (see the module table).

    Attributes:
        weights: ``W_k`` (out_k, in_k) float32.
        biases: ``b_k`` (out_k,) float32.
        activation: hidden-layer activation (one of :data:`ACTIVATIONS`).
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activation: str = "tanh"

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Actions (n, 4) float32 of features (n, 54)."""
        act = np.tanh if self.activation == "tanh" else (lambda v: np.maximum(v, 0.0))
        h = np.asarray(x, np.float32)
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w.T + b
            if k < len(self.weights) - 1:
                h = act(h)
        return h

    def arrays(self) -> dict[str, np.ndarray]:
        """The ``weight_k`` and ``bias_k`` entries of the policy file."""
        out = {}
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            out[f"weight_{k}"], out[f"bias_{k}"] = w, b
        return out


def actor_inputs(record: dict | None, where: str) -> int:
    """The actor's input width of a ``residual_base`` record: the width of its feature kind
    (``baselines.features.feature_dim``: 54, 114 for ``"wrench"``) times its history's frames
    (``baselines.history``)."""
    kind = record.get("features", "own") if isinstance(record, dict) else "own"
    try:
        return feature_dim(kind) * history_from_record(record)[0]
    except ValueError as err:
        raise ModelFileError(f"{where}: {err}") from None


def check_actor(actor: NumpyActor, where: str, inputs: int = FEATURE_DIM) -> NumpyActor:
    """``actor`` if its layers chain from ``inputs`` (54 features, or 54 K of a history) to
    4 actions and are finite."""
    if actor.activation not in ACTIVATIONS:
        raise ModelFileError(f"{where}: activation {actor.activation!r}; allowed: "
                             f"{ACTIVATIONS}")
    width = inputs
    for k, (w, b) in enumerate(zip(actor.weights, actor.biases, strict=True)):
        if w.ndim != 2 or w.shape[1] != width or b.shape != (w.shape[0],):
            raise ModelFileError(
                f"{where}: weight_{k} {w.shape} and bias_{k} {b.shape}; allowed: (n, {width}) "
                f"and (n,) (layers chain from {inputs} inputs to {ACTION_DIM} actions)")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise ModelFileError(f"{where}: weight_{k} or bias_{k} is not finite")
        width = w.shape[0]
    if not actor.weights or width != ACTION_DIM:
        raise ModelFileError(f"{where}: the last layer gives {width} actions; allowed: "
                             f"{ACTION_DIM} (is it a model of another task?)")
    return actor


def open_archive(model: ModelBytes, kind: str) -> zipfile.ZipFile:
    """The zip archive of ``model`` (an ``.npz`` is one too), its declared sizes checked
    against :data:`MAX_MODEL_BYTES` before anything is decompressed (``kind``: what the file
    should be, for the message)."""
    where = f"model {str(model.path)!r}"
    try:
        archive = zipfile.ZipFile(io.BytesIO(model.data))
    except zipfile.BadZipFile:
        raise ModelFileError(f"{where}: not a zip archive (truncated, or another kind of file); "
                             f"allowed: {kind}") from None
    declared = sum(info.file_size for info in archive.infolist())
    if declared > MAX_MODEL_BYTES:
        biggest = max(archive.infolist(), key=lambda info: info.file_size)
        raise ModelFileError(f"{where}: its entries expand to {declared} bytes ({biggest.filename}"
                             f": {biggest.file_size}); allowed: at most {MAX_MODEL_BYTES} "
                             f"(baselines.model_file.MAX_MODEL_BYTES)")
    return archive


def check_array_headers(archive: zipfile.ZipFile, where: str) -> None:
    """Every ``.npy`` entry of ``archive`` declares a shape that fits in the bytes the entry
    declares (read from its header alone)."""
    for info in archive.infolist():
        try:
            with archive.open(info) as f:
                version = np.lib.format.read_magic(f)
                shape, _, dtype = (np.lib.format.read_array_header_1_0(f) if version == (1, 0)
                                   else np.lib.format.read_array_header_2_0(f))
        except Exception as err:  # a header that is not one: np.load names it below
            raise ModelFileError(f"{where}: entry {info.filename!r} is not a NumPy array "
                                 f"({type(err).__name__}: {err})") from None
        need = int(np.prod(shape, dtype=object)) * dtype.itemsize
        if need > info.file_size:
            raise ModelFileError(f"{where}: entry {info.filename!r} declares shape {shape} "
                                 f"({dtype}, {need} bytes) but holds {info.file_size} bytes")



def policy_file_bytes(actor: NumpyActor, options: dict) -> bytes:
    """The ``.npz`` policy file of ``actor`` with the ``residual_base`` record ``options``."""
    check_actor(actor, "policy file", actor_inputs(options, "policy file"))
    buf = io.BytesIO()
    np.savez(buf, format=np.array(FORMAT), options=np.array(json.dumps(options, sort_keys=True)),
             activation=np.array(actor.activation),
             **{k: np.asarray(v, np.float32) for k, v in actor.arrays().items()})
    return buf.getvalue()


def read_policy_file(model: ModelBytes) -> tuple[NumpyActor, dict]:
    """The actor and ``residual_base`` record of a ``.npz`` policy file, every entry checked."""
    where = f"model {str(model.path)!r}"
    with open_archive(model, "a residual policy .npz") as archive:
        check_array_headers(archive, where)
    try:
        with np.load(io.BytesIO(model.data), allow_pickle=False) as z:
            entries = {k: z[k] for k in z.files}
    except Exception as err:  # zip, format and pickle refusals alike
        raise ModelFileError(f"{where}: not a readable .npz policy file ({type(err).__name__}: "
                             f"{err})") from None
    if str(entries.get("format", "")) != FORMAT:
        raise ModelFileError(f"{where}: format {str(entries.get('format'))!r}; allowed: "
                             f"{FORMAT!r}")
    n = sum(1 for k in entries if k.startswith("weight_"))
    expected = {"format", "options", "activation"} | {f"{p}_{k}" for k in range(n)
                                                      for p in ("weight", "bias")}
    if set(entries) != expected:
        raise ModelFileError(f"{where}: entries {sorted(entries)}; allowed: exactly "
                             f"{sorted(expected)}")
    try:
        options = json.loads(str(entries["options"]))
    except (json.JSONDecodeError, RecursionError) as err:  # 5000 levels deep: RecursionError
        raise ModelFileError(f"{where}: options is not JSON of a record ({err})") from None
    if not (options is None or isinstance(options, dict)):
        raise ModelFileError(f"{where}: options {options!r}; allowed: a JSON object")
    layers = [(entries[f"weight_{k}"], entries[f"bias_{k}"]) for k in range(n)]
    if any(a.dtype.kind != "f" for layer in layers for a in layer):
        raise ModelFileError(f"{where}: weights must be floating point arrays")
    with np.errstate(over="ignore"):  # beyond float32: inf, which check_actor refuses
        actor = NumpyActor(tuple(w.astype(np.float32) for w, _ in layers),
                           tuple(b.astype(np.float32) for _, b in layers),
                           str(entries["activation"]))
    return check_actor(actor, where, actor_inputs(options, where)), options


def actor_of_policy(policy: object) -> NumpyActor:
    """The deterministic actor of an SB3 ``ActorCriticPolicy`` as arrays (MLP extractor's
    policy net, then the action net)."""
    import torch

    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    activations = {type(m).__name__.lower() for m in policy.mlp_extractor.policy_net
                   if not isinstance(m, torch.nn.Linear)}
    layers = linears + [policy.action_net]
    as_array = lambda t: t.detach().cpu().numpy().astype(np.float32)  # noqa: E731
    return NumpyActor(tuple(as_array(m.weight) for m in layers),
                      tuple(as_array(m.bias) if m.bias is not None else
                            np.zeros(m.out_features, np.float32) for m in layers),
                      activations.pop() if activations else "tanh")
