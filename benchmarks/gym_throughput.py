"""Throughput of the vectorised environment (neolane.gym.LaneChangeVectorEnv) in CAV
decisions per second, against the engine alone and highway-env's ``highway-v0`` stepped in
the same run, all on one thread.

    python -m benchmarks.gym_throughput [--batch 256] [--steps 400] [--highway-steps 20]
                                        [--scenario corridor]

A CAV decision is one agent's action consumed by a step (one CAV on the road, any action;
those whose decision is taken at that step, the cooldown over, are counted apart as
"ready"). The vector env steps the paper's discretionary scenario (stopped incident,
1200 veh/h/lane, 20% CAVs; ``--scenario`` another, with its default incident, e.g. the
corridor road) with uniformly random actions, timed after a warm-up of 150 s (the road
filled, the queue at the incident formed); the engine alone runs 32 runs of the same
scenario's horizon (1200 s). highway-v0 (pip install 'neolane[bench]') runs with its
default configuration (50 vehicles, 15 Hz simulation, one action per second), random
actions.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numba
import numpy as np

from benchmarks.engine_throughput import vehicle_steps
from neolane import engine, layout as L, scenarios
from neolane.gym import LaneChangeVectorEnv
from neolane.gym.observation import READY

SETTINGS = {"penetration": 0.2}


def vector_env_rate(scenario: str, batch: int, steps: int, warmup: int) -> dict:
    """Decisions/s (and env steps/s, vehicle-steps/s) of the vector env on ``scenario``
    after ``warmup`` steps, over ``steps`` steps of random actions."""
    env = LaneChangeVectorEnv(scenario, num_envs=batch, max_agents=128, copy=False,
                              **SETTINGS)
    rng = np.random.default_rng(0)
    pool = rng.integers(0, 3, (8, batch, 128))
    obs, _ = env.reset(seed=0)
    for k in range(warmup):
        obs, *_ = env.step(pool[k % 8])
    raw0 = env.batch.raw.copy()
    decisions = ready = 0
    t0 = time.perf_counter()
    for k in range(steps):
        decisions += int(env.batch.n_slots.sum())
        ready += int(obs[:, :, READY].sum())
        obs, *_ = env.step(pool[k % 8])
    wall = time.perf_counter() - t0
    cols = [L.HUMAN * L.N_PER_CLASS + L.VEH_STEPS, L.CAV * L.N_PER_CLASS + L.VEH_STEPS]
    veh_steps = float((env.batch.raw[:, cols] - raw0[:, cols]).sum())
    return {"decisions_per_s": decisions / wall, "ready_decisions_per_s": ready / wall,
            "env_steps_per_s": steps / wall, "vehicle_steps_per_s": veh_steps / wall,
            "cavs_per_run": decisions / steps / batch}


def engine_rate(scenario: str, batch: int) -> float:
    """Vehicle-steps/s of the engine alone on ``scenario`` (its horizon, 1200 s)."""
    spec = scenarios.build(scenario, **SETTINGS)
    engine.simulate([spec], [0])
    t0 = time.perf_counter()
    raw = engine.simulate([spec] * batch, list(range(batch)))  # 1200 s runs
    wall = time.perf_counter() - t0
    return vehicle_steps(raw) / wall


def highway_rate(steps: int) -> dict | None:
    """Env steps/s and vehicle-steps/s of highway-env's highway-v0 (None if missing)."""
    try:
        import gymnasium
        import highway_env  # noqa: F401  (registers highway-v0)
    except ImportError:
        return None
    env = gymnasium.make("highway-v0")
    env.reset(seed=0)
    cfg = env.unwrapped.config
    n_veh = len(env.unwrapped.road.vehicles)
    sim_per_step = cfg["simulation_frequency"] // cfg["policy_frequency"]
    env.step(env.action_space.sample())
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    wall = time.perf_counter() - t0
    return {"env_steps_per_s": steps / wall, "vehicles": n_veh,
            "vehicle_steps_per_s": steps * sim_per_step * n_veh / wall,
            "decisions_per_s": steps / wall,
            "version": __import__("importlib.metadata").metadata.version("highway-env")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="discretionary", choices=scenarios.SCENARIOS)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--warmup", type=int, default=600, help="steps before timing (150 s)")
    parser.add_argument("--highway-steps", type=int, default=20,
                        help="highway-v0 steps to time (0: skip highway-env)")
    args = parser.parse_args()
    numba.set_num_threads(1)
    print(f"machine: {platform.processor() or platform.machine()}, python "
          f"{platform.python_version()}, numba {numba.__version__}, one thread")
    vec = vector_env_rate(args.scenario, args.batch, args.steps, args.warmup)
    eng = engine_rate(args.scenario, min(args.batch, 32))
    hw = highway_rate(args.highway_steps) if args.highway_steps > 0 else None
    result = {"scenario": args.scenario, "vector_env": vec, "engine_vehicle_steps_per_s": eng,
              "highway_v0": hw}
    print(json.dumps(result, indent=2))
    print(f"vector env ({args.scenario}, batch {args.batch}): {vec['decisions_per_s']:.3g} "
          f"CAV decisions/s ({vec['ready_decisions_per_s']:.3g} ready), "
          f"{vec['vehicle_steps_per_s']:.3g} "
          f"vehicle-steps/s = {vec['vehicle_steps_per_s'] / eng:.2f} x the engine alone "
          f"({eng:.3g})")
    if hw:
        print(f"highway-v0 {hw['version']}: {hw['env_steps_per_s']:.3g} steps/s = "
              f"decisions/s, {hw['vehicle_steps_per_s']:.3g} vehicle-steps/s; ratio of "
              f"decisions/s: {vec['decisions_per_s'] / hw['decisions_per_s']:.3g}")


if __name__ == "__main__":
    main()
