"""A batch of runs of one scenario stepped together, with the CAVs' lane changes decided
from outside: the stepping API under the environments (no Gymnasium dependency).

Usage: ``b = RunBatch(spec, n_runs); b.reset(seeds); while not b.done.all():
b.step(actions)``; ``b.obs`` [R, K, n_features] (observation.features(spec)), ``b.slots``
[R, K] (the CAV ids of the rows, -1 empty), ``b.outcome`` [R, K] (observation.NONE...:
what became of the last step's actions, by the rows they answered, whose ids are
``b.acted``),
``b.raw`` [R, N_METRICS] (layout.py accumulators, updated each step), ``b.final``
(the engine's raw rows of ended runs: metrics.run_metrics reads them). On a corridor road
the batch steps with the road's compiled geometry and the arrivals' off-ramps, as the
engine does (engine.simulate); so it does with the engine's incident table (incidents
with a lifetime, several incidents: engine.incidents) and the per-vehicle reception of
the broadcast (controller.reception; reception_path).
"""

from __future__ import annotations

import numba
import numpy as np

from neolane.arrivals import schedule
from neolane.codes import CAV
from neolane.controller import reception
from neolane.controller.phase import OVERRIDE_FREE
from neolane.controller.record import pack_weights, run_record
from neolane.engine import arrival_arrays, put_arrivals, road_key
from neolane.engine.incidents import incident_table
from neolane.engine.kernel import batch_steps
from neolane.engine.notice import GYM_SECONDS, before_call
from neolane.gym import stepping
from neolane.gym.observation import ACTIONS, features
from neolane.layout import N_METRICS
from neolane.settings import ParamError, RunSpec, Weights


def check_count(name: str, value, low: int = 1, high: int = 1_000_000) -> int:
    """An integer setting of the environments in [low, high], or a ParamError."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not (
            low <= value <= high):
        raise ParamError(f"{name}: must be an integer in [{low}, {high}], got {value!r}")
    return int(value)


def reception_path(spec: RunSpec, n_arrivals: int) -> tuple | None:
    """The batch's reception path (the kernel's ``v2x``) for n_arrivals arrivals: the
    engine's (controller.reception.pack), and also where no class reads the broadcast but
    its reception is per vehicle (a reception that is not ideal, or several blockages),
    with the CAVs always among the readers: the agents observe what they receive. A class
    that does not read the broadcast decides the same whatever it holds (its downstream
    and realign terms are off), so the runs stay the engine's. None on the shared path."""
    n_blk = reception.n_blockages(spec)
    if n_blk == 0 or (spec.detection.ideal and n_blk == 1):
        return None
    blk, reads = reception.pack(spec, n_arrivals, force=True)
    reads[CAV] = 1
    return blk, reads


class RunBatch:
    """n_runs runs of ``spec``, each with up to ``max_agents`` CAV agents (the first by
    arrival among the CAVs on the road; later ones keep the CAV class's model); gaps in
    the observations are clipped to ``view`` [m]. The broadcast is always detected, and
    on the reception path received by the CAVs (reception_path; the observations carry
    it); decisions of classes that do not read it are unchanged."""

    def __init__(self, spec: RunSpec, n_runs: int, max_agents: int = 128, view: float = 200.0):
        from neolane.engine.kernel import batch_of, new_state

        n = check_count("num_envs", n_runs)
        self.max_agents = check_count("max_agents", max_agents)
        if not (isinstance(view, (int, float)) and 1.0 <= view <= 1e4):
            raise ParamError(f"view: must be a number of metres in [1, 1e4], got {view!r}")
        self.spec = spec
        self.view = float(view)
        road = road_key(spec)
        self.geo = None if road is None else road.compiled()
        run = np.array(run_record(spec))
        run["use_bc"] = 1
        self.rp = np.repeat(run[None], n)
        self.cp = np.repeat(pack_weights(spec)[None], n, axis=0)
        n_arr = len(schedule(spec, 0))  # arrivals at k * headway: the same count per seed
        self.arrivals = arrival_arrays(n, n_arr)
        self.arr_t, self.arr_lane, self.arr_cls, self.arr_route, self.arr_v0, self.arr_ramp = (
            self.arrivals)
        self.incs = incident_table(spec)
        self.v2x = reception_path(spec, n_arr)
        cap = n_arr + (1 if self.incs is None else len(self.incs))
        self.seeds = np.zeros(n, np.int64)
        self.state = batch_of(new_state(run[()], cap, N_METRICS, self.geo, self.incs,
                                        self.v2x), n)
        self.override = np.full((n, cap), OVERRIDE_FREE, np.int64)
        self.raw = np.zeros((n, N_METRICS))
        self.final = np.full((n, N_METRICS), np.nan)
        self.obs = np.zeros((n, self.max_agents, len(features(spec))), np.float32)
        self.slots = np.full((n, self.max_agents), -1, np.int64)
        self.n_slots = np.zeros(n, np.int64)
        self.outcome = np.zeros((n, self.max_agents), np.int8)
        self.acted = np.full((n, self.max_agents), -1, np.int64)
        self.done = np.zeros(n, bool)
        self._keep = np.zeros((n, self.max_agents), np.int64)

    @property
    def n_runs(self) -> int:
        return len(self.seeds)

    @property
    def times(self) -> np.ndarray:
        """The time [s] of each run's state (the start of its next step)."""
        return batch_steps(self.state) * self.spec.sim.dt

    def reset(self, seeds, which=None) -> None:
        """Restart the runs ``which`` (a bool mask; all by default) with ``seeds`` (one per
        run of the batch; the others' entries are unused), through the insertion at t = 0."""
        which = np.ones(self.n_runs, bool) if which is None else np.asarray(which, bool)
        for r in np.flatnonzero(which):
            put_arrivals(self.arrivals, r, schedule(self.spec, int(seeds[r])))
            self.seeds[r] = int(seeds[r])
        self._call(stepping.reset_runs, self.rp, self.arr_cls, self.arr_route, self.arr_v0,
                   self.arr_ramp, self.seeds, self.raw, self.state, which, self.n_slots,
                   self.incs)
        self.final[which] = np.nan
        self.done[which] = False
        self._advance(self._keep, which)

    def step(self, actions, which=None) -> np.ndarray:
        """One step dt of the runs ``which`` (default: those not ended), the CAV of row k
        of run r requesting actions[r, k] (observation.ACTIONS codes); returns ``done``."""
        actions = np.asarray(actions)
        if actions.shape != (self.n_runs, self.max_agents) or not np.isin(
                actions, range(len(ACTIONS))).all():
            raise ParamError(f"actions: must be an integer array of shape "
                             f"{(self.n_runs, self.max_agents)} with codes 0-{len(ACTIONS) - 1}")
        which = ~self.done if which is None else np.asarray(which, bool) & ~self.done
        self._advance(actions.astype(np.int64, copy=False), which)
        return self.done

    def _advance(self, actions: np.ndarray, which: np.ndarray) -> None:
        done = self.done.copy()
        self.acted[which] = self.slots[which]
        self._call(stepping.step_runs, self.rp, self.cp, self.arr_t, self.arr_lane, self.seeds,
                   self.raw, self.state, self.override, actions, which, self.view, self.obs,
                   self.slots, self.n_slots, self.outcome, done, self.geo, self.incs,
                   self.v2x)
        ended = done & ~self.done
        if ended.any():
            self._call(stepping.finish_runs, self.rp, self.state, self.raw, ended, self.final)
        self.done = done

    def model_actions(self, cav: Weights) -> np.ndarray:
        """The action codes [R, K] a CAV lane-change section (settings.Weights, e.g.
        settings.drivers.MODELS["neo"]) decides for the agents at their next step: the
        engine's decision rule on the current state (what the scripted policies play)."""
        from neolane.controller.record import class_row
        from neolane.codes import CAV

        cw = self.cp.copy()
        cw[:, CAV] = class_row(cav)
        actions = np.zeros((self.n_runs, self.max_agents), np.int64)
        self._call(stepping.model_actions, self.rp, cw, self.seeds, self.state, self.slots,
                   self.n_slots, actions, self.geo, self.incs, self.v2x)
        return actions

    def _call(self, compiled, *args):
        """A compiled batch function on at most one thread per run (a parallel launch for
        one run only costs: ~6 ms per call on a loaded 2-core machine, against 0.4 ms)."""
        threads = numba.get_num_threads()
        numba.set_num_threads(max(1, min(threads, self.n_runs)))
        try:
            before_call(compiled, args, "the gym's batch step", GYM_SECONDS)
            return compiled(*args)
        finally:
            numba.set_num_threads(threads)
