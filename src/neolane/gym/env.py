"""LaneChangeEnv: one run of a scenario as a Gymnasium environment.

One step is one engine step (sim.dt). Observation: Box [max_agents, n_features] float32,
row k the k-th CAV on the road by arrival (observation.features(spec); empty rows zero).
Action: MultiDiscrete [max_agents] of observation.ACTIONS (keep / left / right; rows
without a CAV, not ready, or asking for a lane that does not exist at the CAV's position
are ignored: observation.action_mask). A requested change is made only when safe
(info["outcome"]). Any road: the paper's or a corridor road (on-ramps, off-ramps,
closures).
The episode is truncated when the run ends (its horizon, the incident's exit when the
run stops there, or the drain); it never terminates.
"""

from __future__ import annotations

import gymnasium

from neolane.gym.batch import RunBatch
from neolane.gym.common import make_spec, run_spaces
from neolane.gym.reward import MeanSpeedReward
from neolane.metrics import run_metrics


class LaneChangeEnv(gymnasium.Env):
    """The CAVs' lane changes of one run of ``scenario`` (or of ``spec``) decided by the
    agent; other arguments as RunBatch; ``reward(before, after)`` as gym.reward;
    ``settings``: any run setting (scenarios.build), e.g. penetration=0.2.

    info: "outcome" [K] (observation.NONE / EXECUTED / REFUSED / IGNORED: what became of
    the action of each row, the rows' vehicle ids in "acted"), "ids" [K] (the new rows'
    vehicle ids, -1 empty), "n_agents", "time" [s]; at the end "metrics"
    (metrics.run_metrics of the run, as the engine reports it)."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: str = "discretionary", incident: str | None = None,
                 model: str = "human", max_agents: int = 128, view: float = 200.0,
                 reward=None, spec=None, **settings):
        self.run_spec = make_spec(scenario, incident, model, spec, settings)
        self.batch = RunBatch(self.run_spec, 1, max_agents, view)
        self.reward_fn = reward if reward is not None else MeanSpeedReward()
        self.observation_space, self.action_space = run_spaces(self.run_spec, view, max_agents)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        run_seed = seed if seed is not None else int(self.np_random.integers(2**31))
        self.batch.reset([run_seed])
        return self.batch.obs[0].copy(), self._info()

    def step(self, action):
        b = self.batch
        before = b.raw.copy()
        b.step(action[None])
        reward = float(self.reward_fn(before, b.raw)[0])
        return b.obs[0].copy(), reward, False, bool(b.done[0]), self._info()

    def model_actions(self, cav):
        """The actions [K] a CAV lane-change section decides (RunBatch.model_actions)."""
        return self.batch.model_actions(cav)[0]

    def _info(self) -> dict:
        b = self.batch
        info = {"outcome": b.outcome[0].copy(), "acted": b.acted[0].copy(),
                "ids": b.slots[0].copy(),
                "n_agents": int(b.n_slots[0]),
                "time": float(b.times[0])}
        if b.done[0]:
            info["metrics"] = run_metrics(b.final[0], self.run_spec.road.n_lanes)
        return info
