"""Compiled kernels for the per-step hot path (Numba), mirroring the NumPy reference modules.

``AVAILABLE`` is False when Numba cannot be imported; callers then use the NumPy reference.
"""

try:
    import numba  # noqa: F401

    AVAILABLE = True
except ImportError:  # pragma: no cover - numba is a declared dependency
    AVAILABLE = False
