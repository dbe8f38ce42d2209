"""Evaluation from Python gives the CLI's numbers: the same table for the baselines, and the
PyTorch actors within float rounding of `uavnes eval --checkpoint`."""

from __future__ import annotations

import numpy as np
import pytest

import uavnes
from conftest import run_cli


def test_the_baselines_table_is_the_clis(cli):
    p = run_cli(cli, "eval", "--episodes", "4", "--seed", "5")
    assert p.returncode == 0, p.stderr
    assert str(uavnes.evaluate(None, 4, 5)) == p.stdout


def test_a_scenario_change_is_the_clis_too(cli):
    p = run_cli(cli, "eval", "--episodes", "2", "--seed", "3", "--set", "uav.count=4",
                "--policies", "knn,greedy")
    assert p.returncode == 0, p.stderr
    ev = uavnes.evaluate(["knn", "greedy"], 2, 3, overrides={"uav.count": 4}, baselines=False)
    assert str(ev) == p.stdout


def test_a_bound_baseline_evaluates_as_ours():
    env = uavnes.parallel_env(overrides={"uav.count": 4})
    ev = uavnes.evaluate(uavnes.baselines.knn_fixed(env), 3, 9)
    assert [r["policy"] for r in ev.rows] == ["knn", "random", "greedy", "all-on"]
    ref = uavnes.evaluate("knn", 3, 9, overrides={"uav.count": 4}, baselines=False)
    assert ev["knn"]["coverage_per_episode"] == ref["knn"]["coverage_per_episode"]


def test_a_python_policy_is_a_row_of_the_table():
    hover = lambda obs: {a: np.array([0.0, 0.0, 1.0], np.float32) for a in obs}
    ev = uavnes.evaluate(hover, 3, 1, name="hover")
    assert ev.rows[0]["policy"] == "hover" and ev["hover"]["hover_fraction"] == 1.0
    assert 0.0 <= ev["hover"]["coverage"] <= ev["greedy"]["coverage"]
    assert str(ev).splitlines()[2].startswith("hover")


def test_torch_actors_match_the_rust_forward_pass(trained_run):
    torch = pytest.importorskip("torch")
    import uavnes.torch as ut

    actors = ut.load_actors(trained_run)
    assert len(actors) == 3
    env = uavnes.parallel_env()
    obs, _ = env.reset(seed=0)
    worst = 0.0
    for _ in range(50):
        x = np.stack([obs[a] for a in env.possible_agents])
        rust = uavnes._uavnes.actor_forward(str(trained_run), x)
        with torch.no_grad():
            ours = np.stack([actors[i](torch.from_numpy(x[i : i + 1]))[0].numpy() for i in range(3)])
        worst = max(worst, float(np.abs(rust - ours).max()))
        obs, *_ = env.step(ut.ActorPolicy(actors)(obs))
    assert worst < 1e-5, worst


def test_torch_actors_evaluate_as_the_cli_checkpoint(cli, trained_run):
    pytest.importorskip("torch")
    import uavnes.torch as ut

    p = run_cli(cli, "eval", "--checkpoint", str(trained_run), "--episodes", "3", "--out",
                str(trained_run / "eval3"))
    assert p.returncode == 0, p.stderr
    import csv

    with open(trained_run / "eval3" / "eval_summary.csv") as f:
        cli_rows = {r["policy"]: r for r in csv.DictReader(f)}
    ev = uavnes.evaluate(ut.ActorPolicy(ut.load_actors(trained_run)), episodes=3,
                         checkpoint=trained_run, name="torch")
    native = uavnes.evaluate("maddpg", episodes=3, checkpoint=trained_run, baselines=False)
    for row in (ev["torch"], native["maddpg"]):
        assert row["coverage"] == pytest.approx(float(cli_rows["maddpg"]["coverage_mean"]), abs=1e-6)
        assert row["reward_per_step"] == pytest.approx(float(cli_rows["maddpg"]["reward_per_step"]), abs=1e-5)
    assert ev["knn"]["coverage"] == float(cli_rows["knn"]["coverage_mean"])


def test_onnx_export_runs_as_the_rust_actors(trained_run, tmp_path):
    pytest.importorskip("torch")
    ort = pytest.importorskip("onnxruntime")
    from uavnes.__main__ import main

    assert main(["export", "--onnx", str(trained_run), "--out", str(tmp_path)]) == 0
    env = uavnes.parallel_env()
    obs, _ = env.reset(seed=2)
    x = np.stack([obs[a] for a in env.possible_agents])
    rust = uavnes._uavnes.actor_forward(str(trained_run), x)
    for i in range(3):
        s = ort.InferenceSession(str(tmp_path / f"actor_{i}.onnx"))
        out = s.run(None, {"obs": x[i : i + 1]})[0]
        assert np.abs(out[0] - rust[i]).max() < 1e-5
    assert main(["export", "--onnx", str(tmp_path / "missing")]) == 1
