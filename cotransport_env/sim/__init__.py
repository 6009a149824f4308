"""The batched simulator: the broadcast reference (``broadcast``), per-robot observations
(``observation``), per-environment noise streams (``streams``), what each episode draws
(``layouts``, ``episodes``) and the simulator that owns the true state and advances it
(``simulator``)."""
