"""LaneChangeVectorEnv: a batch of runs of one scenario as a Gymnasium VectorEnv.

Each step is one compiled, parallel call over the whole batch (gym.stepping.step_runs);
observations, actions and info as LaneChangeEnv's, stacked over the runs. Autoreset:
NEXT_STEP (a run that ended at one step is restarted, with a seed drawn from the env's
generator, at the next; its actions there are ignored and its reward is 0).
"""

from __future__ import annotations

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from neolane.gym.batch import RunBatch
from neolane.gym.common import make_spec, run_spaces
from neolane.gym.reward import MeanSpeedReward
from neolane.settings import ParamError


class LaneChangeVectorEnv(VectorEnv):
    """``num_envs`` runs of ``scenario`` (or of ``spec``); other arguments as
    LaneChangeEnv. reset(seed=s) seeds run r with s + r; info: "outcome", "acted", "ids"
    [R, K], "n_agents" [R], "time" [R] [s], "ended" [R] (runs that ended at this step) and
    "final" [R, N_METRICS] (the engine's raw rows of the runs that ended, NaN elsewhere:
    metrics.run_metrics reads a row)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, scenario: str = "discretionary", num_envs: int = 256,
                 incident: str | None = None, model: str = "human", max_agents: int = 128,
                 view: float = 200.0, reward=None, spec=None, copy: bool = True, **settings):
        self.run_spec = make_spec(scenario, incident, model, spec, settings)
        self.batch = RunBatch(self.run_spec, num_envs, max_agents, view)
        self.num_envs = self.batch.n_runs
        self.reward_fn = reward if reward is not None else MeanSpeedReward()
        self.copy = copy
        self.single_observation_space, self.single_action_space = run_spaces(
            self.run_spec, view, max_agents)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, bool)

    def reset(self, *, seed=None, options=None):
        """seed: None (drawn), an int s (run r gets s + r) or one int per run; the env's
        generator (the autoresets' seeds) is seeded with s or the first of the list."""
        listed = seed is not None and not isinstance(seed, (int, np.integer))
        super().reset(seed=int(seed[0]) if listed else seed)
        n = self.num_envs
        if seed is None:
            seeds = self.np_random.integers(2**31, size=n)
        elif isinstance(seed, (int, np.integer)):
            seeds = np.arange(n) + int(seed)
        else:
            seeds = np.asarray(seed, np.int64)
            if seeds.shape != (n,):
                raise ParamError(f"seed: must be None, an integer or {n} integers")
        self.batch.reset(seeds)
        self._autoreset[:] = False
        return self._obs(), self._info(np.zeros(n, bool))

    def step(self, actions):
        b = self.batch
        before = b.raw.copy()
        restart = self._autoreset.copy()
        if restart.any():
            b.reset(self.np_random.integers(2**31, size=self.num_envs), which=restart)
        b.step(actions, which=~restart)
        rewards = np.where(restart, 0.0, self.reward_fn(before, b.raw))
        ended = b.done & ~restart
        self._autoreset = ended
        return (self._obs(), rewards, np.zeros(self.num_envs, bool), ended.copy(),
                self._info(ended))

    def model_actions(self, cav):
        """The actions [R, K] a CAV lane-change section decides (RunBatch.model_actions)."""
        return self.batch.model_actions(cav)

    def _obs(self) -> np.ndarray:
        return self.batch.obs.copy() if self.copy else self.batch.obs

    def _info(self, ended: np.ndarray) -> dict:
        b = self.batch
        return {"outcome": b.outcome.copy(), "acted": b.acted.copy(), "ids": b.slots.copy(),
                "n_agents": b.n_slots.copy(),
                "time": b.times, "ended": ended,
                "final": np.where(ended[:, None], b.final, np.nan)}
