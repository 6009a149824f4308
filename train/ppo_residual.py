"""Train the decentralised residual (one PPO policy shared by all robots) on a base controller.

    python train/ppo_residual.py                   # the default recipe (below)
    python train/ppo_residual.py --init cotransport_env/data/models/residual_stress.npz \
        --teacher none --saturation-gated --residual-scale 0.1 \
        --base integral_stress --mixture ars_stress_mix --learning-rate 1e-4 \
        --log-std-init -3 --total-timesteps 3000000 --eval-freq 200000   # residual_ppo.zip
        # (PPO on the shipped ARS residual: the default recipe until session 11)
    python train/ppo_residual.py --saturation-scheduled --teacher none --saturation-gated \
        --residual-scale 0.1 \
        --init cotransport_env/data/models/residual_stress_observer.npz   # session 12: PPO on
        # the shipped ARS residual's weights on the scheduled observer (no proved gain)
    python train/ppo_residual.py --teacher none --saturation-gated --residual-scale 0.1
        # session 11-12's default
        # (PPO alone: +0.0022 over its start)
    python train/ppo_residual.py --config hard --mixture none --base controller --init none \
        --teacher none --residual-scale 0.1 \
        --actor-layers 0 --reward env --no-team-scaled --no-margin-clipped --features own \
        --no-saturation-gated --gamma 0.99 \
        --learning-rate 1e-3 --batch-size 4096 --eval-freq 400000 --critic-warmup 0 \
        --total-timesteps 12000000                # models/residual_hard.zip (the first recipe)

## The default recipe
A teacher-student stage, then PPO (session 13; ``--teacher allocation``, below): before PPO the
actor is fitted by DAgger onto a privileged teacher that knows the true layout, and the actor
stays a function of the robot's own features.  The residual is not saturation-gated
(``--no-saturation-gated``): the teacher's labels near saturation are the allocation's
correction, and they gain there.  The residual's bound is 0.3 N per rotor (``--residual-scale
0.3``, recorded in the model), three times the scenario's: with the true layout, the teacher
itself needs it in random layouts.  The default run beats its start by +0.1244 [+0.0587,
+0.1900] (11.7 % lower RMS, seed 1; seed 0: +0.1108) in 4 M robot-steps, 321-377 s of CPU
(below).  Everything else is session 11's recipe:
a residual on the decentralised wrench observer (``--base observer``: the tuned observer of
``baselines.observer`` on the tuned integral controller, ``observer_tuned.yaml``, the
``observer`` row of ``train/evaluate.py`` and the strongest analytic row), from a zero start
(``--init none``), so a run starts exactly at that row (``tests/test_ppo_recipe.py``) and
learns only what it misses.
It trains across ``--mixture ppo_observer_mix`` (``cotransport_env/data/configs/train/``):
where the observer is weakest (jittered rings, spread radii, random layouts, heavy teams near
saturation) and enough ring cells that it flies well for the residual to learn to leave them
alone.  The actor is one bias-free tanh layer of ``--hidden`` units on the robot's own
equilibrium features (``--features equilibrium``), its output layer at zero; the residual is
team-scaled and margin-clipped (and saturation-gated with ``--saturation-gated``, session 11's
default), applied through ``ResidualPolicy.combine``,
the function evaluation flies.  For the first ``--critic-warmup`` robot-steps only the critic
learns.  ``gamma = 0.999`` (a 10 s horizon at 100 Hz) with GAE; the reward is ``-log(1 +
(|e_p| / 2 mm)^2)`` per step (``--reward log``, ``train.ppo.recipe``), which weighs a relative
gain in the steady state as much as one in the transient; exploration is gSDE with one noise
draw per team, shared by its robots (``--team-noise``).  Long rollouts and large batches
(512 control steps per sub-env, 4 minibatches of a quarter rollout, GAE lambda 0.99, lr 3e-4):
with rollouts of 128 steps and minibatches of 8192 no run beat its start.  Without the
teacher (``--teacher none --saturation-gated``, the default of sessions 11-12) the run beats its
start by little, +0.0022 [+0.0007, +0.0037]; the runs, the held-out checks and what else was
tried are in ``cotransport_env/data/models/README.md``.

``--init FILE`` starts instead from a bias-free linear policy file on the run's base, features
and switches (the shipped ARS residual with ``--base integral_stress``): the actor is that
linear map plus a ReLU correction whose output layer starts at zero (one bias-free ReLU MLP,
``train.ppo.recipe.passthrough_layers``), so training starts exactly at it; ``--no-train-linear``
keeps the linear part fixed and trains the correction alone.  On the shipped residual no run
beat its start (``cotransport_env/data/models/README.md``).  ``residual_stress_observer.npz``
holds the shipped residual's weights on the default observer base with
``--saturation-scheduled`` (the base's attitude gains raised near saturation): that start beats
the observer row held out in paper_robust, ring_jitter and random_layout, and PPO on it proved
no gain over it (the same README, session 12).

## The result (``train.ppo.callbacks``)
Two stages.  The validation episodes (``--eval-episodes`` per cell, seeds 900 000 + k) choose
the *candidates*: the three checkpoints with the best scores above the start's
(``train.ppo.recipe.CANDIDATES``; ARS's relative score against the base with ``--reward
log``; else the RMS), the first of them the *leader*.  At the end of the run each candidate
flies the confirmation episodes once (``--confirm-episodes`` in all, spread over the cells,
seeds 950 000 + k, which chose nothing), paired with the start on the same episodes; a
candidate is proven if the lower end of the paired t interval of ARS's per-episode score
(``train.ppo.recipe.paired_gain``) is above zero, each interval at the Bonferroni level of all
the updates confirmed in the run folder (97.5 % for two, 98.3 % for three), so that together
they hold at 95 %.  ``best.zip`` is the proven candidate with the largest gain, else the start;
a resumed run confirms its new candidates alongside the update an earlier end proved (which it
keeps if still proven) and counts every test.  The run's last line says which, and by how much,
with the other candidates' intervals and the confirmation flights; the default run's at
``--residual-scale 0.1`` (session 13, run TU of the models README, when only the leader was
confirmed):

    result: runs/x/best.zip is the update at 2390000 robot-steps: it beats its start (the zero
    residual) by +0.1074 [+0.0610, +0.1538] (ARS's relative score: minus the log of the RMS
    ratio, here 10.2 % lower RMS; paired 95 % t interval over 10 fresh validation episodes per
    cell x 7 cells (seeds 950000 + k))

``--privileged-critic``: an asymmetric actor-critic (``train.ppo.privileged``): the critic also
reads the team's true error, disturbance and layout; the actor, exported and flown, reads the
robot's own features only.  So far it trains worse than the plain critic
(``cotransport_env/data/models/README.md``); its run folder's zips take 75 inputs (resume
reads them), its ``.npz`` files the 54 features.

``--history K --history-stride S``: the actor reads the robot's own last K feature vectors, S
control steps apart, newest first (``baselines.history``, ``train.ppo.history``; zero before the
episode's start), so that a robot can infer from its own stream what it cannot see (its
layout, the team's shortfall); still decentralised.  The models record it, and
``ResidualPolicy.load`` and ``train/evaluate.py`` fly the same stack, kept per robot and reset
per episode.  ``--history 1`` (the default) is today's actor.  Measured in
``cotransport_env/data/models/README.md`` (issue 29 item 3, the history).

``--teacher allocation``: before PPO, the actor is fitted by DAgger onto a privileged teacher
(``train.ppo.teacher``): the team's wrench realised with the true layout, by the least correction
of the base's thrusts, as a residual action through the deployed switches.  The student is the
actor on the robot's own inputs, still decentralised; ``--teacher-iterations`` rounds of
``--teacher-steps`` control steps of the mixture (counted in ``--total-timesteps``), the actor
refitted by MSE on all rounds' labels; then PPO continues from it, and the selection (against
the zero start) decides.  ``distilled.zip``/``.npz`` keep the fitted actor.  The default
(with ``--no-saturation-gated --residual-scale 0.3``) beat its start by +0.1108 and +0.1244 in
4 M robot-steps on two seeds and, held out on 50 episodes per cell, the observer in
paper_robust, both saturated teams and random layouts at no lower success rate; ring_spread on
one seed of two (``cotransport_env/data/models/README.md``, session 13).  ``--teacher none``
is PPO alone (needed with ``--base controller`` and ``--privileged-critic``).

Other recipes: ``--actor-layers 0`` makes the zero-start actor linear; ``--base controller``
adds the residual to the plain controller, ``--base integral_tuned`` to the tuned integral
controller (``cotransport_env/data/configs/baselines/integral_tuned.yaml``) without ``kip_z``
and the schedule, ``--base integral_stress`` with them (the shipped ARS residual's base);
``--mixture NAME`` trains across the scenario distribution of
``cotransport_env/data/configs/train/NAME.yaml`` (team sizes, radii, masses, references, wind;
``train/runs/scenario_mix.py``), ``--mixture none`` on ``--config`` alone; ``--features own`` or
``gated`` (``baselines.features.FEATURE_KINDS``), or ``wrench`` (the equilibrium features and the
base's own command, observer estimate, integral terms and thrusts: 114 entries,
``baselines.features.WrenchFeatures``).
With the plain controller, no mixture, own features, no switch and ``--reward env`` the env is
the compiled residual mode (``action_mode="residual"``); otherwise the base runs in Python on
thrust-mode copies (``train.runs.scenario_mix.base_residual_vec_env``).  The saved models record
their base, features, switches and scale (``baselines.residual.base_record``) so that
``ResidualPolicy.load`` rebuilds them; run folders also hold ``base.json`` (and
``mixture.yaml``), which ``--resume`` reads.

Every robot of every environment copy is one SB3 sub-env (``make_sb3_vec_env``, parameter
sharing), and each robot's features come from its own observation stream.  The actor has no
biases, so the residual vanishes with the robot's features; it is bounded by
``--residual-scale`` N per rotor (default 0.3, three times the scenario's ``env.residual_scale``:
measured better held out, session 13; ``--override env.residual_scale`` is refused beside it).
A scale off the scenario's 0.1 is recorded in the model, which then flies it in any scenario
(``ResidualPolicy.load``, ``train/evaluate.py --extra-model``).  gSDE holds its noise for
``--sde-sample-freq`` steps: white noise at 100 Hz barely moves the payload.

Run folder (``--run-dir``, default ``runs/<config>_s<seed>_<YYYYmmdd-HHMMSS>``):
``args.json``, ``config.yaml`` (the full resolved config), ``tb/`` (TensorBoard: the validation
scalars of ``train.runs.scalars``, and SB3's own in ``tb/ppo_<k>``), ``curve.csv``
(validation RMS position error vs timesteps, controller alone alongside), ``last.zip``,
``start.zip``, ``leader.zip``, ``candidate_<robot-steps>.zip`` and ``best.zip`` (each with
its ``.npz`` policy file; ``best`` is the start until the run's end settles it),
``vecnormalize.npz`` and ``state.json`` (its
``result``: the choice and its interval; ``confirmed``: the confirmation errors of every
candidate flown); all checkpoints written atomically.
``--resume RUN_DIR`` continues a run (model, reward-normalisation stats, timestep counter) and
refuses options that disagree with its ``args.json`` (only ``--total-timesteps`` and
``--progress-bar`` may change); an existing ``--run-dir`` is refused unless ``--overwrite``.

Faults: ``state.json`` is written last at every checkpoint, so a run killed at any instant
resumes from the last complete checkpoint (losing at most the steps since) with ``curve.csv``
cut back to it and without duplicate rows; SIGINT and SIGTERM save ``last`` and exit 130 and
143.  ``wall_s`` (``state.json``) and the curve's wall clock add up across resumes.
"""

from __future__ import annotations

from pathlib import Path

from train.common import cli
from train.ppo.options import check_args, given_options, parse_args


def main(argv: list[str] | None = None) -> Path:
    """Train (or resume) and return the run folder (``train.ppo.run.train``); the options are
    parsed and checked before the numerical core is imported."""
    args, given = parse_args(argv, __doc__.split("\n")[0]), given_options(argv)
    check_args(args)
    from train.ppo.run import train

    return train(args, given)


def console() -> None:
    """The command: ``python train/ppo_residual.py`` or its console script (``pyproject.toml``)."""
    cli(main)


if __name__ == "__main__":
    console()
