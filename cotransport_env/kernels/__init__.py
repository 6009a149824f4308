"""Compiled kernels for the per-step hot path (Numba), mirroring the NumPy reference modules.

``AVAILABLE`` is False when Numba cannot be imported; callers then use the NumPy reference.

The kernels are compiled on first use and cached (``cache=True``) in this folder's
``__pycache__``.  Numba checks a cached kernel against its own source file only: after editing
a kernel that a kernel in another file calls (``control._attitude``, ``control._allocate``;
``fused.task_step_kernel`` calls the kernels of every other file here), delete
``cotransport_env/kernels/__pycache__`` so the callers are recompiled.  A fresh clone
(and so CI) always compiles from source.
"""

try:
    import numba  # noqa: F401

    AVAILABLE = True
except ImportError:  # pragma: no cover - numba is a declared dependency
    AVAILABLE = False
