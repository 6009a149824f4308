"""Ray on more than one node: a head and a worker node started on this machine
(``ray.cluster_utils.Cluster``, each node its own raylet with its own resources), and the two
Ray entry points joining it by ``--address`` as they would join a real cluster.

- ``train/rllib_ppo.py``: the head offers no CPU, so both remote env runners can only be
  placed on the worker node; ``state.json`` records the node ids they sampled on.
- ``train/sweep.py``: each node offers one CPU and each trial needs one, so two trials running
  together must take one node each; ``results.csv`` records the node of every trial.

Both need the ``rllib`` extra (its own venv, see docs/rllib.md); without ray they skip.
"""

import csv
import json

import pytest

pytestmark = pytest.mark.slow
pytest.importorskip("ray.rllib")  # the rllib venv only (docs/rllib.md), as the docstring says


def _cluster(head_cpus: int, worker_cpus: int):
    pytest.importorskip("ray.rllib")
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": head_cpus,
                                                            "include_dashboard": False})
    worker = cluster.add_node(num_cpus=worker_cpus)
    cluster.wait_for_nodes()
    return cluster, cluster.head_node.node_id, worker.node_id


def test_rllib_env_runners_sample_on_the_worker_node(tmp_path):
    import ray

    from train import rllib_ppo

    cluster, head, worker = _cluster(head_cpus=0, worker_cpus=2)
    try:
        run_dir = tmp_path / "run"
        rllib_ppo.main(["--address", cluster.address, "--num-env-runners", "2",
                        "--config", "paper_robust", "--max-cycles", "40",
                        "--train-batch-size", "200", "--minibatch-size", "100",
                        "--num-epochs", "1", "--hidden", "16", "--seed", "3",
                        "--total-timesteps", "200", "--run-dir", str(run_dir)])
        state = json.loads((run_dir / "state.json").read_text())
        assert state["iterations"] == 1 and state["env_steps"] >= 200
        assert state["env_runner_nodes"] == [worker] and head != worker
    finally:
        ray.shutdown()
        cluster.shutdown()


def test_sweep_trials_run_on_both_nodes(tmp_path):
    import ray

    from train import sweep

    cluster, head, worker = _cluster(head_cpus=1, worker_cpus=1)
    try:
        out = tmp_path / "sweep"
        rows = sweep.main(["--address", cluster.address, "--seeds", "0",
                           "--learning-rate", "1e-3", "3e-4", "--config", "paper_robust",
                           "--total-timesteps", "256", "--cpus-per-trial", "1",
                           "--out", str(out)])
        with open(out / "results.csv") as f:
            table = list(csv.DictReader(f))
        assert sorted(r["node_id"] for r in rows) == sorted(r["node_id"] for r in table)
        assert sorted(r["node_id"] for r in table) == sorted([head, worker])
    finally:
        ray.shutdown()
        cluster.shutdown()
