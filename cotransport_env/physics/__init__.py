"""Physics of the payload assembly: SO(3) helpers (``so3``), rotor and attachment geometry
(``geometry``, eqs. 1, 2, 13), the assembly's state and parameters and their lane layout
(``state``) and the batched rigid-body dynamics (``dynamics``, eqs. 3-6)."""
