"""``--teacher allocation`` (``train.ppo.teacher``): the privileged teacher's labels against an
independent solve and Proposition 1's exact ring, the target against the deployed residual's
own operations, the fit on a known linear map, the student's peer independence, and the run's
record, resume and refused options."""

import json
from dataclasses import replace

import numpy as np
import pytest

from baselines.centralised import joint_mixing
from baselines.residual import ResidualPolicy, load_actor_and_options, policy_actor
from cotransport_env.config import load_config
from cotransport_env.control.observation import OBS_DIM, OBS_SLICES
from cotransport_env.control.policy import thrust_to_action
from cotransport_env.envs.task import TransportTask
from train.ppo import teacher as T
from train.ppo.options import Args, switches
from train.ppo.run import base_gains

LAYOUT, ARM, YAW = "x", 0.1, 0.01  # rotor layout, moment arm (m), yaw coefficient (m)


def _policy(cfg, actor=None, **extra):
    options = dict(base=base_gains("observer"), features=Args().features) | switches(Args())
    return ResidualPolicy(actor, cfg, **(options | extra))


def _task(cfg, copies=2, seed=0):
    task = TransportTask(replace(cfg, env=replace(cfg.env, action_mode="thrust")), copies)
    obs = task.reset([np.random.default_rng(seed + k) for k in range(copies)])
    return task, obs


def test_the_teacher_realises_the_mean_wrench_by_the_least_correction():
    """``f* = f_b + A^+ (w - A f_b)`` on random layouts: the team realises the robots' mean
    command exactly, and the correction is the minimum-norm one, here from the KKT system
    ``[[I, A^T], [A, 0]] [x; mu] = [0; e]`` (no pseudo-inverse)."""
    rng = np.random.default_rng(0)
    B, N = 3, 5
    d, alpha = rng.uniform(0.3, 0.8, (B, N)), rng.uniform(-np.pi, np.pi, (B, N))
    A = joint_mixing(d, alpha, LAYOUT, ARM, YAW)
    f_base, wrench = rng.uniform(0, 0.9, (B, N, 4)), rng.normal(0, 1, (B, N, 4))
    wrench[..., 0] += 15.0
    f = T.teacher_thrusts(A, np.linalg.pinv(A), f_base, wrench)
    np.testing.assert_allclose(np.einsum("bim,bm->bi", A, f.reshape(B, -1)), wrench.mean(1),
                               atol=1e-9)
    for b in range(B):
        e = wrench[b].mean(0) - A[b] @ f_base[b].ravel()
        M = 4 * N
        kkt = np.block([[np.eye(M), A[b].T], [A[b], np.zeros((4, 4))]])
        x = np.linalg.solve(kkt, np.r_[np.zeros(M), e])[:M]
        np.testing.assert_allclose(f[b].ravel() - f_base[b].ravel(), x, atol=1e-9)


def test_on_the_exact_ring_the_teacher_agrees_with_the_decentralised_allocation():
    """Proposition 1: on the centro-symmetric ring of ``paper_8quad`` (true = nominal
    attachments) every robot's allocation realises its share, so the shares add up to the
    mean command and the teacher's thrusts are the base's: every label is zero, step after
    step of a noisy flight."""
    cfg = load_config("paper_8quad")
    task, obs = _task(cfg)
    pol = _policy(cfg)
    teacher = T.AllocationTeacher([task.sim], pol)
    pol.reset()
    rng = np.random.default_rng(1)
    for _ in range(20):
        f_base, fallback, _ = pol.base_and_features(obs)
        target, labelled = teacher.targets(obs, f_base, fallback)
        assert labelled.all() and not fallback.any()
        np.testing.assert_allclose(target, 0.0, atol=1e-9)
        kick = rng.normal(0, 0.02, f_base.shape)
        f_max = pol.controller.f_max
        obs = task.step(thrust_to_action(np.clip(f_base + kick, 0, f_max), f_max)).obs


def test_the_target_is_what_the_deployed_residual_turns_into_the_teachers_thrust():
    """``residual_target`` inverts ``ResidualPolicy.combine`` (scale, 8 / N team scale, margin
    clip, saturation gate): flying the target gives the teacher's thrusts where they are in
    reach, and moves no rotor the wrong way where they are not; gated rows carry no label."""
    for name, over in (("paper_robust", {}),
                       ("paper_robust", {"attachments.num_quadrotors": 5, "payload.mass": 1.72,
                                         "payload.inertia": [0.1462, 0.1462, 0.2924]})):
        cfg = load_config(name, **over)
        task, obs = _task(cfg, seed=3)
        pol = _policy(cfg)
        pol.reset()
        f_base, fallback, _ = pol.base_and_features(obs)
        rng = np.random.default_rng(2)
        fallback = rng.random(fallback.shape) < 0.5  # both kinds of row in the saturated team
        f_teacher = np.clip(f_base + rng.normal(0, 0.05, f_base.shape), 0, pol.controller.f_max)
        scale = pol.residual(obs, np.ones(obs.shape[:-1] + (4,)))[..., 0]
        from baselines.integral import saturation_gate

        gate = 1 - saturation_gate(obs, pol.controller.f_max, pol.controller.gravity) * fallback
        a, labelled = T.residual_target(f_teacher, f_base, scale, gate, pol.controller.f_max)
        flown = pol.combine(obs, f_base, fallback, a)
        reach = np.minimum(np.minimum(f_base, pol.controller.f_max - f_base),
                           (scale * gate)[..., None])
        inside = np.abs(f_teacher - f_base) <= reach
        np.testing.assert_allclose(flown[inside & labelled[..., None]],
                                   f_teacher[inside & labelled[..., None]], atol=1e-12)
        moved, wanted = flown - f_base, f_teacher - f_base
        assert np.all(moved * wanted >= 0) and np.all(np.abs(moved) <= np.abs(wanted) + 1e-12)
        np.testing.assert_array_equal(a[~labelled], 0.0)
        assert labelled.all() if not over else (~labelled).any()


def test_the_fit_recovers_a_known_linear_map():
    """``fit_actor`` on ``y = W x`` (a bias-free linear module): R^2 above 0.999 on the
    held-apart rows and the weights within 1 % of W."""
    import torch

    rng = np.random.default_rng(4)
    W = rng.normal(0, 0.3, (4, 12))
    x = rng.normal(0, 1, (20000, 12))
    torch.manual_seed(0)
    module = torch.nn.Linear(12, 4, bias=False)
    fit = T.fit_actor(module, x, x @ W.T, epochs=30, batch=256, lr=3e-3, seed=0)
    assert fit.held_r2 > 0.999 and fit.train_r2 > 0.999
    np.testing.assert_allclose(module.weight.detach().numpy(), W, atol=0.01 * np.abs(W).max())
    assert T.r_squared(x @ W.T, x @ W.T) == 1.0


def _small(run, *extra):
    return ["--mixture", "none", "--num-envs", "1", "--n-steps", "16", "--batch-size", "64",
            "--n-epochs", "1", "--eval-episodes", "1", "--confirm-episodes", "2",
            "--eval-steps", "10", "--critic-warmup", "0", "--teacher", "allocation",
            "--teacher-iterations", "2", "--teacher-steps", "40", "--teacher-keep", "0.5",
            "--teacher-epochs", "2", "--teacher-batch", "64", "--teacher-lr", "0.01",
            "--no-progress-bar", "--run-dir", str(run), *extra]


def test_a_teacher_run_records_its_stage_resumes_past_it_and_keeps_the_zero_start(tmp_path):
    """``--teacher allocation`` end to end: the start is the zero residual (the line's
    reference), the distilled actor is saved and counted in the robot-steps, the options and
    the stage are recorded, a resume does not repeat the stage, and the distilled student
    flies on its robot's own observation alone."""
    from train import ppo_residual
    from train.common import UsageError

    run = tmp_path / "run"
    ppo_residual.main(_small(run, "--total-timesteps", "160"))
    state = json.loads((run / "state.json").read_text())
    args = json.loads((run / "args.json").read_text())
    assert args["teacher"] == "allocation" and args["teacher_steps"] == 40
    stage = state["teacher"]
    assert stage["robot_steps"] == 2 * 40 * 8 and len(stage["rounds"]) == 2
    assert stage["rounds"][0]["fresh_r2"] is None and stage["rounds"][1]["labels"] > 0
    assert state["start_step"] == 0 and [s for s, _ in state["scores"]][:2] == [0, 640]
    cfg = load_config("paper_robust")
    x = np.random.default_rng(0).normal(0, 1, (6, 54))
    start, _ = load_actor_and_options(run / "start.npz")
    np.testing.assert_array_equal(start(x), 0.0)
    distilled, options = load_actor_and_options(run / "distilled.npz")
    assert np.abs(distilled(x)).max() > 0 and options["base"] == base_gains("observer")
    from baselines.model_file import ModelBytes
    from baselines.sb3_zip import load_ppo

    model = load_ppo(ModelBytes.read(run / "distilled.zip"), device="cpu")
    np.testing.assert_allclose(policy_actor(model.policy)(x), distilled(x), atol=1e-6)
    with pytest.raises(UsageError, match="--teacher-steps 41 does not match"):
        ppo_residual.main(["--resume", str(run), "--teacher-steps", "41"])
    ppo_residual.main(["--resume", str(run), "--total-timesteps", "800", "--no-progress-bar"])
    resumed = json.loads((run / "state.json").read_text())
    assert resumed["teacher"] == stage and resumed["num_timesteps"] >= 800
    task, obs = _task(cfg, copies=1)
    pol, twin = ResidualPolicy.load(run / "distilled.npz", cfg), \
        ResidualPolicy.load(run / "distilled.npz", cfg)
    rng = np.random.default_rng(5)
    for _ in range(10):
        scrambled = obs[0].copy()
        scrambled[1:] += rng.normal(0, 0.05, (len(scrambled) - 1, OBS_DIM))
        for kept in ("num_quadrotors", "attachment"):  # the rows stay the same robots
            scrambled[1:, OBS_SLICES[kept]] = obs[0, 1:, OBS_SLICES[kept]]
        a = pol.act(obs[0])
        np.testing.assert_array_equal(twin.act(scrambled)[0], a[0])
        obs = task.step(a[None]).obs


@pytest.mark.parametrize("argv, match", [
    (["--teacher", "allocation", "--base", "controller"], "--teacher"),
    (["--teacher", "allocation", "--privileged-critic"], "--teacher"),
    (["--teacher-keep", "0"], r"--teacher-keep.*\(0, 1\]"),
    (["--teacher-keep", "1.5"], r"--teacher-keep.*\(0, 1\]"),
    (["--teacher-iterations", "0"], "--teacher-iterations"),
    (["--teacher-steps", "0"], "--teacher-steps"),
    (["--teacher-lr", "0"], "--teacher-lr")])
def test_bad_teacher_options_are_refused_naming_the_field(argv, match):
    from train.common import UsageError
    from train.ppo.options import check_args, parse_args

    with pytest.raises(UsageError, match=match):
        check_args(parse_args(argv))


def test_an_unknown_teacher_is_refused_naming_the_choices(capsys):
    from train.ppo.options import parse_args

    with pytest.raises(SystemExit):
        parse_args(["--teacher", "oracle"])
    assert "allocation" in capsys.readouterr().err


def test_the_allocation_teacher_needs_a_base_whose_wrench_it_can_read():
    cfg = load_config("paper_robust")
    with pytest.raises(ValueError, match="integral or observer base"):
        T.AllocationTeacher([], ResidualPolicy(None, cfg))
