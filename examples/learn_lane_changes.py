"""Learn the CAVs' lane changes with the cross-entropy method on the vector environment,
and compare the learning curve with the MOBIL and NEO policies (docs/gym.md).

    python examples/learn_lane_changes.py [--generations 12] [--population 16] [--seeds 4]
        [--horizon 300] [--out docs/figures/gym_learning_curve.png]

The policy is linear in the observation (numpy, no deep-learning framework): for each CAV,
scores of left and right = w . features + b (keep scores 0; features: the row's first
N_FEATURES, gym.observation.FEATURES), the CAV requests the best
(the environment makes it only when safe). The cross-entropy method draws ``population``
weight vectors from a Gaussian, evaluates each on the same ``seeds`` runs (common random
numbers: one vector-env batch of population x seeds runs per generation), and refits the
Gaussian to the best quarter. Fitness: the mean per-step reward, the mean speed of all
vehicles [m/s] (gym.reward.MeanSpeedReward). Baselines on the same seeds: MOBILPolicy
(CAVs drive as humans) and NEOPolicy. The final mean policy is also scored on held-out
seeds. Scenario: discretionary, stopped incident, 1400 veh/h/lane, 20% CAVs. Writes the
figure and its numbers (the same name, .json).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from neolane import scenarios
from neolane.gym import LaneChangeVectorEnv, MOBILPolicy, NEOPolicy
from neolane.gym.observation import FEATURES, N_FEATURES

SETTINGS = {"inflow": 1400.0, "penetration": 0.2}
K = 96  # agent rows per run
N_PARAMS = 2 * (N_FEATURES + 1)


def feature_scale(spec) -> np.ndarray:
    """Divisors bringing each feature to about [-1, 1] (m by the road length or the view,
    m/s by v0)."""
    scale = np.ones(N_FEATURES, np.float32)
    for j, name in enumerate(FEATURES):
        if "speed" in name or "v_avg" in name:
            scale[j] = spec.idm.v0
        elif "gap" in name:
            scale[j] = 200.0
        elif name in ("pos", "ramp_distance", "head_distance", "tail_distance"):
            scale[j] = spec.road.length
        elif name == "lane":
            scale[j] = spec.road.n_lanes - 1
    return scale


def linear_actions(theta: np.ndarray, obs: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Action codes [R, K] of the linear policies theta [R, N_PARAMS] (one per run)."""
    w = theta[:, :2 * N_FEATURES].reshape(-1, N_FEATURES, 2)
    b = theta[:, 2 * N_FEATURES:]
    feats = obs[..., :N_FEATURES] / scale  # FEATURES: the row's first N_FEATURES
    score = np.einsum("rkf,rfa->rka", feats, w) + b[:, None, :]  # left, right
    best = score.argmax(axis=2)
    return np.where(score.max(axis=2) > 0.0, best + 1, 0)


def episode_return(env, act, seeds) -> np.ndarray:
    """Mean reward per step of each run of one episode, actions from act(obs)."""
    obs, _ = env.reset(seed=None if seeds is None else [int(s) for s in seeds])
    total = np.zeros(env.num_envs)
    steps = np.zeros(env.num_envs)
    running = np.ones(env.num_envs, bool)
    while running.any():
        obs, reward, _, truncated, _ = env.step(act(obs))
        total += np.where(running, reward, 0.0)
        steps += running
        running &= ~truncated
    return total / steps


def interval(values) -> list[float]:
    """[mean, half-width of the 95% confidence interval (normal approximation)]."""
    v = np.asarray(values, float)
    return [float(v.mean()), float(1.96 * v.std(ddof=1) / np.sqrt(len(v)))]


def baselines(spec, seeds) -> dict:
    """{policy: [mean, 95% half-width]} of the scripted policies on ``seeds``."""
    env = LaneChangeVectorEnv(spec=spec, num_envs=len(seeds), max_agents=K)
    return {name: interval(episode_return(env, policy(env), seeds))
            for name, policy in (("MOBIL", MOBILPolicy), ("NEO", NEOPolicy))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=12)
    parser.add_argument("--population", type=int, default=16)
    parser.add_argument("--seeds", type=int, default=4, help="training runs per candidate")
    parser.add_argument("--horizon", type=float, default=300.0, help="episode length [s]")
    parser.add_argument("--out", type=Path, default=Path("docs/figures/gym_learning_curve.png"))
    args = parser.parse_args()
    spec = scenarios.build("discretionary", "stopped", horizon=args.horizon, **SETTINGS)
    scale = feature_scale(spec)
    train = np.arange(args.seeds)
    held_out = np.arange(1000, 1000 + 2 * args.seeds)
    env = LaneChangeVectorEnv(spec=spec, num_envs=args.population * args.seeds, max_agents=K)
    rng = np.random.default_rng(0)
    mean, std = np.zeros(N_PARAMS), np.ones(N_PARAMS)
    mean[2 * N_FEATURES:] = -1.0  # start near "keep": changes need a positive score
    n_elite = max(2, args.population // 4)
    history = []
    t0 = time.perf_counter()
    for g in tqdm(range(args.generations), desc="generations", unit="gen"):
        pop = mean + std * rng.standard_normal((args.population, N_PARAMS))
        theta = np.repeat(pop, args.seeds, axis=0)
        ret = episode_return(env, lambda obs: linear_actions(theta, obs, scale),
                             np.tile(train, args.population))
        per_seed = ret.reshape(args.population, args.seeds)
        fitness = per_seed.mean(axis=1)
        elite = pop[np.argsort(fitness)[-n_elite:]]
        mean, std = elite.mean(axis=0), elite.std(axis=0) + 0.05
        history.append({"generation": g, "best": interval(per_seed[fitness.argmax()]),
                        "mean": float(fitness.mean()), "elapsed_s": time.perf_counter() - t0})
    base_train = baselines(spec, train)
    base_held = baselines(spec, held_out)
    env_held = LaneChangeVectorEnv(spec=spec, num_envs=len(held_out), max_agents=K)
    final = np.repeat(mean[None], len(held_out), axis=0)
    learned_held = interval(episode_return(env_held, lambda obs: linear_actions(final, obs, scale),
                                           held_out))
    result = {"history": history, "baselines_train": base_train,
              "baselines_held_out": base_held, "learned_held_out": learned_held,
              "settings": {**SETTINGS, "horizon": args.horizon, "population": args.population,
                           "seeds": args.seeds}}
    print(json.dumps(result, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    plot(result, args.out)


def plot(result: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = result["history"]
    gens = [r["generation"] + 1 for r in h]
    colours = {"MOBIL": "#0072B2", "NEO": "#D55E00", "best": "#009E73", "mean": "#CC79A7"}
    fig, ax = plt.subplots(figsize=(7, 4.2))
    best = np.array([r["best"] for r in h])
    ax.errorbar(gens, best[:, 0], yerr=best[:, 1], fmt="o-", capsize=3,
                color=colours["best"], label="CEM: best candidate (95% CI over seeds)")
    ax.plot(gens, [r["mean"] for r in h], "s--", color=colours["mean"],
            label="CEM: population mean")
    for name in ("MOBIL", "NEO"):
        m, hw = result["baselines_train"][name]
        ax.axhline(m, color=colours[name], lw=1.5, label=f"{name} policy (95% CI band)")
        ax.axhspan(m - hw, m + hw, color=colours[name], alpha=0.12)
    x_held = gens[-1] + 1.5  # held-out seeds, right of the curve
    held = [("learned", result["learned_held_out"])] + list(result["baselines_held_out"].items())
    for dx, (name, (m, hw)) in zip((-0.3, 0.0, 0.3), held):
        ax.errorbar([x_held + dx], [m], yerr=[hw], fmt="D", capsize=3,
                    color=colours["best" if name == "learned" else name])
    ax.annotate("held-out seeds:\nlearned, MOBIL, NEO", (x_held, ax.get_ylim()[0]),
                ha="center", va="bottom", fontsize=7)
    ax.set_xlabel("generation")
    ax.set_ylabel("mean speed of all vehicles [m/s]")
    s = result["settings"]
    ax.set_title(f"Linear lane-change policy learned by CEM (discretionary, stopped incident,\n"
                 f"{s['inflow']:.0f} veh/h/lane, {s['penetration']:.0%} CAVs, "
                 f"{s['horizon']:.0f} s, "
                 f"{s['seeds']} training seeds, population {s['population']})", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
