"""A 3D replay of one episode in the browser: the command of ``cotransport_env.report.view``.

    python -m train.view --config cluttered --policy residual    # or: cotransport-view ...

flies one episode with the chosen policy and serves the replay of
:mod:`cotransport_env.report.view` at http://127.0.0.1:8080 until Ctrl-C (or ``--duration``).  The
policies come from ``baselines/``, which the package itself never imports; hence the command
lives here.  Needs the ``view`` extra (docs/viewer.md).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from train.evaluation.options import DEFAULT_MODEL

POLICIES = ("controller", "integral", "residual", "centralised")


def make_policy(name: str, cfg: object, model: str | Path = DEFAULT_MODEL) -> object:
    """The policy ``name`` (one of :data:`POLICIES`) for ``cfg``; ``residual`` loads ``model``
    (``.npz`` or SB3 ``.zip``), ``centralised`` is the privileged reference without integral
    action (``baselines.CentralisedReference``)."""
    from baselines import (
        CentralisedReference,
        DistributedWrenchController,
        IntegralWrenchController,
    )

    if name == "controller":
        return DistributedWrenchController.from_config(cfg)
    if name == "integral":
        return IntegralWrenchController.from_config(cfg)
    if name == "residual":
        from baselines.residual import ResidualPolicy

        return ResidualPolicy.load(model, cfg)
    if name == "centralised":
        return CentralisedReference.from_config(cfg, integral=False)
    raise ValueError(f"--policy {name!r}; allowed: {', '.join(POLICIES)}")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line arguments (module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", default="paper_8quad", help="scenario name or YAML path")
    p.add_argument("--policy", default="controller", choices=POLICIES,
                   help="who flies the episode")
    p.add_argument("--model", default=str(DEFAULT_MODEL),
                   help="residual policy file for --policy residual (.npz or SB3 .zip)")
    p.add_argument("--seed", type=int, default=0, help="episode seed (integer >= 0)")
    p.add_argument("--steps", type=int, default=None,
                   help="control steps to fly (default: the scenario's sim.max_steps)")
    p.add_argument("--every", type=int, default=2, help="keep every k-th control step")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on")
    p.add_argument("--port", type=int, default=8080, help="port to serve on")
    p.add_argument("--fps", type=float, default=25.0, help="replay frames per second (play)")
    p.add_argument("--duration", type=float, default=None,
                   help="stop serving after this many seconds (default: until Ctrl-C)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    """Fly, then serve until Ctrl-C (or ``--duration``)."""
    args = parse_args(argv)
    if args.fps <= 0:
        raise SystemExit(f"--fps {args.fps}; allowed: a number > 0")
    from cotransport_env.config import load_config
    from cotransport_env.report.view import record_replay, serve

    cfg = load_config(args.config)
    policy = make_policy(args.policy, cfg, args.model)
    print(f"flying {args.config} with {args.policy} (seed {args.seed}) ...", flush=True)
    replay = record_replay(cfg, policy, args.seed, args.steps, args.every)
    scene = serve(replay, args.host, args.port)
    print(f"replay of {len(replay.time)} frames ({replay.time[-1]:.2f} s) at "
          f"http://{args.host}:{args.port}  (Ctrl-C to stop)", flush=True)
    end = None if args.duration is None else time.monotonic() + args.duration
    try:
        while end is None or time.monotonic() < end:
            scene.tick(args.fps)
    except KeyboardInterrupt:
        pass
    finally:
        scene.server.stop()


def console() -> None:
    """The ``cotransport-view`` console script."""
    main()


if __name__ == "__main__":
    main()
