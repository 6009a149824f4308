"""Native environments for other libraries' APIs, each importing its library on import:
``torchrl`` (a batched TorchRL ``EnvBase``) and ``benchmarl`` (a BenchMARL task family)."""
