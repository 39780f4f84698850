"""Learning lane-change policies: the CAVs' lane changes decided by a policy, humans and
physics the engine's (docs/gym.md).

- ``LaneChangeEnv``: a Gymnasium environment over one run of a scenario;
- ``LaneChangeVectorEnv``: a Gymnasium VectorEnv stepping a batch of runs in one compiled
  call per step;
- ``LaneChangeParallelEnv``: a PettingZoo ParallelEnv, one agent per CAV on the road;
- ``MOBILPolicy``, ``NEOPolicy``: scripted policies reproducing the engine's ``human`` and
  ``neo`` runs;
- ``RunBatch``: the stepping API under them (no Gymnasium needed).

Needs the ``rl`` extra (``pip install 'neolane[rl]'``) for the environments. Importing this
package registers ``neolane/LaneChange-v0`` with Gymnasium when it is installed
(gym.registration).
"""

from neolane.gym.batch import RunBatch
from neolane.gym.registration import register_envs

register_envs()

__all__ = ["RunBatch", "LaneChangeEnv", "LaneChangeVectorEnv", "LaneChangeParallelEnv",
           "MOBILPolicy", "NEOPolicy", "MeanSpeedReward"]


def __getattr__(name):  # the environments import gymnasium / pettingzoo on first use
    if name == "LaneChangeEnv":
        from neolane.gym.env import LaneChangeEnv
        return LaneChangeEnv
    if name == "LaneChangeVectorEnv":
        from neolane.gym.vector import LaneChangeVectorEnv
        return LaneChangeVectorEnv
    if name == "LaneChangeParallelEnv":
        from neolane.gym.parallel import LaneChangeParallelEnv
        return LaneChangeParallelEnv
    if name in ("MOBILPolicy", "NEOPolicy"):
        from neolane.gym import policies
        return getattr(policies, name)
    if name == "MeanSpeedReward":
        from neolane.gym.reward import MeanSpeedReward
        return MeanSpeedReward
    raise AttributeError(f"module 'neolane.gym' has no attribute {name!r}")
