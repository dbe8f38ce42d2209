"""uavnes for Python: the simulated cellular network of the paper (UAVs serving users whose
cells sleep or failed) as a PettingZoo ``ParallelEnv`` and a batched ``VecEnv``, our baselines
as policies, the evaluation table of ``uavnes eval``, and trained actors in PyTorch
(``uavnes.torch``).

Everything runs the Rust crates the ``uavnes`` binary links: one model, not a second one.
"""

from . import _uavnes
from .env import ParallelEnv, parallel_env
from .evaluation import Evaluation, evaluate
from .vec_env import VecEnv
from . import baselines

__all__ = [
    "ParallelEnv",
    "parallel_env",
    "VecEnv",
    "evaluate",
    "Evaluation",
    "baselines",
    "default_config",
]


def default_config() -> str:
    """The embedded default scenario, as TOML (what ``overrides`` keys refer to)."""
    return _uavnes.default_toml()
