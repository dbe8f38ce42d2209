"""Fixtures: the `uavnes` binary of this checkout (the CLI the package must agree with) and a
short trained run made with it."""

from __future__ import annotations

import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def cli() -> pathlib.Path:
    """target/release/uavnes, built if this checkout has not built it yet."""
    exe = ROOT / "target" / "release" / "uavnes"
    if not exe.exists():
        subprocess.run(["cargo", "build", "--release", "-p", "uavnes"], cwd=ROOT, check=True)
    return exe


def run_cli(cli: pathlib.Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([os.fspath(cli), *args], capture_output=True, text=True, cwd=ROOT)


@pytest.fixture(scope="session")
def trained_run(cli, tmp_path_factory) -> pathlib.Path:
    """120 episodes of MADDPG in-process (about 1 300 updates, a few seconds)."""
    out = tmp_path_factory.mktemp("run") / "r"
    p = run_cli(
        cli, "train", "--in-process", "--episodes", "120", "--seed", "2", "--out", os.fspath(out),
        "--set", "train.eval_episodes=2",
    )
    assert p.returncode == 0, p.stderr
    return out
