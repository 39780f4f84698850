"""LaneChangeParallelEnv: one run of a scenario as a PettingZoo ParallelEnv, one agent per
CAV on the road.

Agent "cav_<id>" (the vehicle id: arrival i is id i + 1) appears when the CAV enters,
observes its row (observation.features(spec)) and acts with Discrete(3)
(observation.ACTIONS); it is terminated at the step it leaves the road (its last
observation is the one before), truncated at the run's end. Every agent receives the same
(team) reward, the env's reward of the step; info[agent]: "outcome" (observation.NONE...),
"id".
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from neolane.arrivals import schedule
from neolane.engine import max_on_road
from neolane.gym.batch import RunBatch
from neolane.gym.common import make_spec, row_space
from neolane.gym.observation import ACTIONS
from neolane.gym.reward import MeanSpeedReward


class LaneChangeParallelEnv(ParallelEnv):
    """The CAVs of one run of ``scenario`` (or of ``spec``) as agents; arguments as
    LaneChangeEnv (every CAV is an agent: no max_agents)."""

    metadata = {"name": "neolane_lane_change_v0", "render_modes": []}

    def __init__(self, scenario: str = "discretionary", incident: str | None = None,
                 model: str = "human", view: float = 200.0, reward=None, spec=None,
                 **settings):
        self.run_spec = make_spec(scenario, incident, model, spec, settings)
        self.batch = RunBatch(self.run_spec, 1, max_on_road(self.run_spec), view)
        self.reward_fn = reward if reward is not None else MeanSpeedReward()
        self.possible_agents = [f"cav_{i}" for i in range(1, len(schedule(self.run_spec, 0)) + 1)]
        self._observation_space = row_space(self.run_spec, view)
        self._action_space = spaces.Discrete(len(ACTIONS))
        self._rng = np.random.default_rng()
        self.agents = []
        self._last = {}
        self._row = {}

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        return self._observation_space

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return self._action_space

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        run_seed = seed if seed is not None else int(self._rng.integers(2**31))
        self.batch.reset([run_seed])
        self._observe()
        return dict(self._last), {a: {"id": int(a.split("_")[1]), "outcome": 0}
                                  for a in self.agents}

    def step(self, actions):
        b = self.batch
        rows = np.zeros((1, b.max_agents), np.int64)
        for k in range(b.n_slots[0]):
            rows[0, k] = actions.get(f"cav_{b.slots[0, k]}", 0)
        before = b.raw.copy()
        previous = list(self.agents)
        acted = dict(self._row)
        last = dict(self._last)
        b.step(rows)
        reward = float(self.reward_fn(before, b.raw)[0])
        self._observe()
        ended = bool(b.done[0])
        present = set(self.agents)
        names = previous + [a for a in self.agents if a not in set(previous)]
        obs = {a: self._last.get(a, last.get(a)) for a in names}
        rewards = dict.fromkeys(names, reward)
        terminated = {a: a not in present for a in names}
        truncated = {a: ended and a in present for a in names}
        infos = {a: {"id": int(a.split("_")[1]),
                     "outcome": int(b.outcome[0, acted[a]]) if a in acted else 0}
                 for a in names}
        if ended:
            self.agents = []
        return obs, rewards, terminated, truncated, infos

    def model_actions(self, cav) -> dict:
        """{agent: action} a CAV lane-change section decides (RunBatch.model_actions)."""
        b = self.batch
        a = b.model_actions(cav)[0]
        return {f"cav_{i}": int(a[k]) for k, i in enumerate(b.slots[0, :b.n_slots[0]])}

    def _observe(self) -> None:
        b = self.batch
        n = b.n_slots[0]
        self.agents = [f"cav_{i}" for i in b.slots[0, :n]]
        self._last = {a: b.obs[0, k].copy() for k, a in enumerate(self.agents)}
        self._row = {a: k for k, a in enumerate(self.agents)}
