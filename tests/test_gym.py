"""neolane.gym: the environments step the engine's own runs (scripted policies reproduce
its metrics bit for bit, also with incidents that clear, several incidents and a V2X
reception), keep safety in the engine, and follow the Gymnasium / PettingZoo APIs."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from neolane import engine, layout as L, metrics, scenarios
from neolane.controller.idm import idm_accel
from neolane.engine.kernel import State, batch_of, new_state, state_at
from neolane.gym import (LaneChangeEnv, LaneChangeParallelEnv, LaneChangeVectorEnv,
                         MeanSpeedReward, MOBILPolicy, NEOPolicy, RunBatch)
from neolane.gym import observation as O
from neolane.settings import ParamError

pytest.importorskip("gymnasium")
SHORT = {"penetration": 0.3, "horizon": 150.0}


def hex_metrics(raw, n_lanes=3):
    return {k: float(v).hex() for k, v in metrics.run_metrics(raw, n_lanes).items()}


def play(env, policy, seed):
    obs, info = env.reset(seed=seed)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        done = terminated or truncated
    return info["metrics"]


# the realistic rules: keep-right dwell and accumulated speed gain (memory held between
# steps); the policy's CAV weights get the same driving style
STYLE = {"lc_model": "mobil-keep-right", "keep_right_time": 5.0}
HOLDING = {"lc.speed_gain_threshold": 0.2,
           **{f"{c}.{k}": v for c in ("human", "cav") for k, v in STYLE.items()}}


@pytest.mark.parametrize("scenario, incident, policy, model, rules", [
    ("discretionary", "stopped", MOBILPolicy, "human", {}),
    ("discretionary", "stopped", NEOPolicy, "neo", {}),
    ("mandatory", None, NEOPolicy, "neo", {}),
    ("discretionary", "stopped", MOBILPolicy, "human", HOLDING),
    ("mandatory", None, NEOPolicy, "neo", HOLDING),
])
def test_scripted_policies_are_the_engine_bit_for_bit(scenario, incident, policy, model,
                                                       rules):
    spec = scenarios.build(scenario, incident, model=model, **SHORT, **rules)
    env = LaneChangeEnv(spec=spec, max_agents=400)
    got = play(env, policy(env, **(STYLE if rules else {})), seed=7)
    raw = engine.simulate([spec], [7])[0]
    want = metrics.run_metrics(raw, 3)
    assert got["lane_changes_cav"] > 0  # the policy did decide lane changes
    assert {k: float(v).hex() for k, v in got.items()} == hex_metrics(raw)
    assert want["entered_all"] > 0


def test_vector_env_batch_is_the_engine_bit_for_bit():
    spec = scenarios.build("mandatory", model="neo", **SHORT)
    env = LaneChangeVectorEnv(spec=spec, num_envs=3, max_agents=400)
    policy = NEOPolicy(env)
    obs, _ = env.reset(seed=11)
    final = np.full((3, L.N_METRICS), np.nan)
    while np.isnan(final[:, 0]).any():
        obs, _, _, truncated, info = env.step(policy(obs))
        final[truncated] = info["final"][truncated]
    raw = engine.simulate([spec] * 3, [11, 12, 13])
    for r in range(3):
        assert hex_metrics(final[r]) == hex_metrics(raw[r])


def test_keep_actions_mean_no_cav_lane_change_while_humans_change():
    env = LaneChangeEnv("discretionary", "stopped", max_agents=400, **SHORT)
    m = play(env, lambda obs: np.zeros(400, np.int64), seed=3)
    assert m["lane_changes_cav"] == 0.0
    assert m["lane_changes_human"] > 0


def new_follower_accel(row, side, spec):
    """The new follower's IDM acceleration behind the CAV after a change to ``side``
    (observation features), or None when its gap is beyond the view."""
    c = O.SIDE0 + side * len(O.PER_SIDE)
    i = spec.idm
    if row[c + O.FOLLOW_GAP] >= 199.0:
        return None
    return idm_accel(float(row[c + O.FOLLOW_GAP]), float(row[c + O.FOLLOW_SPEED]),
                     float(row[O.SPEED]), i.v0, i.T, i.a, i.b, i.delta, i.s0)


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**20), p_change=st.floats(0.05, 0.9))
def test_random_requests_stay_safe_and_counted(seed, p_change):
    """Requested changes are made only when MOBIL's safety criterion holds on the state
    the request answered (recomputed from the observation), a refused or ignored request
    leaves the lane unchanged, and every made change is counted by the engine."""
    spec = scenarios.build("discretionary", "stopped", penetration=0.4, horizon=100.0)
    env = LaneChangeEnv(spec=spec, max_agents=400)
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    made = 0
    b_safe = spec.lc.b_safe
    done = False
    while not done:
        act = np.where(rng.random(400) < p_change, rng.integers(1, 3, 400), 0)
        new_obs, _, _, done, info = env.step(act)
        for k in np.flatnonzero(info["outcome"] == O.EXECUTED):
            made += 1
            side = 2 if act[k] == 1 else 0
            assert obs[k, O.READY] == 1.0
            c = O.SIDE0 + side * len(O.PER_SIDE)
            assert obs[k, c + O.EXISTS] == 1.0
            assert obs[k, c + O.LEAD_GAP] > -1e-3 and obs[k, c + O.FOLLOW_GAP] > -1e-3
            a_n = new_follower_accel(obs[k], side, spec)
            assert a_n is None or a_n >= -b_safe - 1e-3
        for k in np.flatnonzero(info["outcome"] == O.IGNORED):
            side = 2 if act[k] == 1 else 0
            assert obs[k, O.READY] == 0.0 or obs[k, O.SIDE0 + side * len(O.PER_SIDE)] == 0.0
        obs = new_obs
    assert made == info["metrics"]["lane_changes_cav"]


def test_mean_speed_reward_by_hand():
    before = np.zeros((2, L.N_METRICS))
    after = before.copy()
    h, c = L.HUMAN * L.N_PER_CLASS, L.CAV * L.N_PER_CLASS
    after[0, [h + L.SPEED_SUM, h + L.VEH_STEPS, c + L.SPEED_SUM, c + L.VEH_STEPS]] = (
        60.0, 3.0, 10.0, 1.0)  # four vehicles: 20, 20, 20 and 10 m/s
    after[0, c + L.FAILURES] = 1.0
    r = MeanSpeedReward(failure_penalty=5.0)(before, after)
    assert r[0] == pytest.approx(70.0 / 4.0 - 5.0)
    assert r[1] == 0.0  # an empty road


def test_vector_run_r_is_the_single_env_seeded_s_plus_r():
    kw = dict(scenario="discretionary", incident="stopped", max_agents=64, **SHORT)
    vec = LaneChangeVectorEnv(num_envs=2, **kw)
    single = LaneChangeEnv(**kw)
    sobs, _ = single.reset(seed=21)
    assert np.array_equal(vec.reset(seed=20)[0][1], sobs)  # int seed s: run r gets s + r
    vobs, _ = vec.reset(seed=[99, 21])  # or one seed per run
    rng = np.random.default_rng(0)
    for _ in range(300):
        act = rng.integers(0, 3, (2, 64))
        vobs, vr, _, _, _ = vec.step(act)
        sobs, sr, _, _, _ = single.step(act[1])
        assert np.array_equal(vobs[1], sobs) and vr[1] == sr


def test_vector_env_autoresets_at_the_next_step():
    env = LaneChangeVectorEnv("discretionary", num_envs=2, max_agents=16, horizon=2.0)
    env.reset(seed=0)
    steps = round(2.0 / env.run_spec.sim.dt)
    zeros = np.zeros((2, 16), np.int64)
    for _ in range(steps - 1):
        assert not env.step(zeros)[3].any()
    _, _, _, truncated, info = env.step(zeros)
    assert truncated.all() and np.isfinite(info["final"]).all()
    obs, reward, _, truncated, info = env.step(zeros)
    assert not truncated.any() and (reward == 0.0).all()
    assert (info["time"] == 0.0).all()  # back at t = 0 (after the insertion at t = 0)


def test_gymnasium_check_env():
    from gymnasium.utils.env_checker import check_env

    check_env(LaneChangeEnv("mandatory", max_agents=32, horizon=20.0), skip_render_check=True)


REGISTERED = {"scenario": "mandatory", "preset": "realistic", "penetration": 0.3,
              "horizon": 20.0, "lc.x_safe": 150.0, "cav": {"lambda_p": 0.5}}


def test_registered_env_takes_every_run_setting_as_keyword():
    import gymnasium as gym

    from neolane.gym.registration import ENV_ID
    from neolane.settings import resolve

    env = gym.make(ENV_ID, max_agents=32, **REGISTERED)
    want = resolve.resolve(resolve.layer({"model": "human", **REGISTERED}))[0]
    assert env.unwrapped.run_spec == want and want.lc.merge_distance == 300.0  # realistic
    assert env.spec.id == ENV_ID and env.spec.kwargs["lc.x_safe"] == 150.0
    with pytest.raises(ParamError, match=r"^seeds: not an option here \(allowed: scenario, "):
        gym.make(ENV_ID, seeds=3)


def test_registered_env_passes_check_env_through_gym_make():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    from neolane.gym.registration import ENV_ID

    check_env(gym.make(ENV_ID, max_agents=32, horizon=20.0).unwrapped, skip_render_check=True)
    with pytest.warns(UserWarning, match="different from the unwrapped version"):
        check_env(gym.make(ENV_ID, max_agents=32, horizon=20.0), skip_render_check=True)


@pytest.mark.parametrize("mode", [None, "vector_entry_point", "sync"])
def test_make_vec_steps_the_registered_env(mode):
    import gymnasium as gym

    from neolane.gym.registration import ENV_ID

    envs = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode=mode, max_agents=8,
                        horizon=10.0, penetration=0.5, **{"idm.T": 1.4})
    assert isinstance(envs, LaneChangeVectorEnv) == (mode != "sync")
    obs, _ = envs.reset(seed=2)
    assert obs.shape == (3, 8, O.N_FEATURES + len(O.AGE)) and envs.num_envs == 3
    for _ in range(5):
        obs, reward, terminated, truncated, _ = envs.step(envs.action_space.sample())
    assert reward.shape == (3,) and not (terminated | truncated).any()
    assert envs.spec.kwargs["idm.T"] == 1.4
    envs.close()


def test_registration_needs_no_gymnasium_at_import_neolane_and_no_import_in_the_id():
    import subprocess
    import sys

    code = ("import sys, neolane, neolane.settings, neolane.engine; "
            "assert 'gymnasium' not in sys.modules; "
            "import gymnasium as gym; assert 'neolane/LaneChange-v0' not in gym.registry; "
            "env = gym.make('neolane.gym:neolane/LaneChange-v0', horizon=5.0); "
            "print(type(env.unwrapped).__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "LaneChangeEnv"


def test_register_envs_again_is_nothing():
    import gymnasium as gym

    from neolane.gym.registration import ENV_ID, register_envs

    spec = gym.spec(ENV_ID)
    register_envs()
    assert gym.spec(ENV_ID) is spec


def test_pettingzoo_parallel_api():
    from pettingzoo.test import parallel_api_test

    parallel_api_test(LaneChangeParallelEnv("discretionary", penetration=0.5, horizon=30.0),
                      num_cycles=400)


def test_parallel_env_agents_are_the_cavs_on_the_road():
    env = LaneChangeParallelEnv("discretionary", penetration=0.5, horizon=30.0)
    obs, _ = env.reset(seed=5)
    seen = 0
    while True:
        previous = set(env.agents)
        obs, rew, term, trunc, info = env.step({a: 0 for a in env.agents})
        b = env.batch
        assert set(obs) == previous | set(env.agents) and len(set(rew.values())) <= 1
        if b.done[0]:  # the run's end: every agent on the road truncated, none left
            assert env.agents == [] and any(trunc.values())
            assert all(trunc[a] != term[a] for a in obs)
            break
        ids = {int(a.split("_")[1]) for a in env.agents}
        order, cnt = b.state.order[0], b.state.cnt[0]
        on_road = {int(i) for ln in range(3) for i in order[ln, 1:cnt[ln] + 1]}
        assert ids == {i for i in on_road if b.state.cls[0, i] == L.CAV}
        assert {a for a in previous if term[a]} == {a for a in previous if a not in env.agents}
        seen |= len(ids) > 0
    assert seen


def test_state_at_views_every_field():
    spec = scenarios.build("discretionary")
    from neolane.controller.record import pack_run

    batch = batch_of(new_state(pack_run(spec)[()], 10, L.N_METRICS, None), 3)
    view = state_at(batch, 2)
    assert view._fields == State._fields
    for name in State._fields:
        assert np.shares_memory(getattr(view, name), getattr(batch, name)[2]), name


def test_bad_input_is_a_one_line_param_error():
    spec = scenarios.build("discretionary")
    with pytest.raises(ParamError, match=r"max_agents: must be an integer in \[1, "):
        RunBatch(spec, 2, max_agents=0)
    with pytest.raises(ParamError, match=r"num_envs: must be an integer"):
        RunBatch(spec, -1)
    b = RunBatch(spec, 2, max_agents=4)
    b.reset([0, 1])
    with pytest.raises(ParamError, match=r"actions: must be an integer array of shape \(2, 4\)"):
        b.step(np.full((2, 4), 3))


# corridor roads (docs/model.md, "Corridor roads"): onramp, lane-closure, corridor

def own_model(env):
    """The env's own CAV model as a scripted policy (exact under any preset's holding
    rules: the persistence memory is the engine's)."""
    return lambda obs: env.model_actions(env.run_spec.cav)


@pytest.mark.parametrize("scenario, model, preset, scripted, horizon", [
    ("onramp", "neo", "paper", NEOPolicy, 120.0),
    ("lane-closure", "human", "realistic", None, 120.0),
    ("corridor", "neo", "realistic", None, 150.0),
])
def test_corridor_roads_step_as_the_engine_bit_for_bit(scenario, model, preset, scripted,
                                                       horizon):
    env = LaneChangeEnv(scenario, model=model, max_agents=400, preset=preset,
                        penetration=0.3, horizon=horizon)
    assert env.observation_space.shape == (400, O.N_FEATURES + len(O.AGE) + len(O.CORRIDOR))
    got = play(env, scripted(env) if scripted else own_model(env), seed=5)
    raw = engine.simulate([env.run_spec], [5])[0]
    assert got["lane_changes_cav"] > 0 and got["entered_all"] > 0
    assert {k: float(v).hex() for k, v in got.items()} == hex_metrics(raw)


def test_corridor_keep_actions_are_the_engine_without_cav_changes():
    """No CAV (penetration 0): the environment is the engine's run whatever it is asked;
    with CAVs that only keep their lane, none changes."""
    spec = scenarios.build("corridor", horizon=120.0)
    got = play(LaneChangeEnv(spec=spec), lambda obs: np.zeros(128, np.int64), seed=2)
    assert {k: float(v).hex() for k, v in got.items()} == hex_metrics(
        engine.simulate([spec], [2])[0])
    env = LaneChangeEnv("onramp", max_agents=400, penetration=0.5, horizon=120.0)
    m = play(env, lambda obs: np.zeros(400, np.int64), seed=2)
    assert m["lane_changes_cav"] == 0.0 and m["lane_changes_human"] > 0
    assert m["onramp_stops_cav"] > 0  # CAVs kept in the acceleration lane wait at its end


def placed(scenario: str, vehicles, **settings):
    """A RunBatch of one run of ``scenario`` at t = 0 whose road holds exactly
    ``vehicles`` (lane, x [m], v [m/s], off-ramp index or -1 for through traffic), CAVs
    ready to change, with the ids of the last arrivals (not due within the step taken);
    returns it, their ids and their observation rows, in the order given."""
    from neolane.codes import MAIN, RAMP
    from neolane.gym import stepping

    b = RunBatch(scenarios.build(scenario, horizon=20.0, **settings), 1, max_agents=8)
    b.reset([0])
    s = state_at(b.state, 0)
    back = s.x.shape[0] - 1
    ids = [back - 2 - k for k in range(len(vehicles))]  # the last arrivals' ids
    s.cnt[:] = 0
    s.order[:, 1] = back
    for i, (ln, x, v, ramp) in sorted(zip(ids, vehicles), key=lambda iv: -iv[1][1]):
        s.cnt[ln] += 1
        s.order[ln, s.cnt[ln]] = i
        s.order[ln, s.cnt[ln] + 1] = back
        s.lane[i], s.x[i], s.v[i], s.cls[i] = ln, x, v, L.CAV
        s.route[i], s.ramp[i] = (MAIN, 0) if ramp < 0 else (RAMP, ramp)
        s.next_lc[i] = 0.0
        s.controlled[i] = 1
    b.n_slots[0] = stepping.observe(b.rp[0], s, b.seeds[0], b.view, b.obs[0], b.slots[0],
                                    b.geo, b.incs, b.v2x)
    row = {int(i): b.obs[0, k] for k, i in enumerate(b.slots[0, :b.n_slots[0]])}
    return b, ids, [row[i] for i in ids]


def side(row, k, name):
    """Feature ``name`` (observation.PER_SIDE) of side k (0 right, 1 own, 2 left)."""
    return row[O.SIDE0 + k * len(O.PER_SIDE) + O.PER_SIDE.index(name)]


def test_mandatory_distance_and_lanes_by_hand_on_onramp():
    """onramp: acceleration lane 0 over [800, 1050) m. A CAV at 900 m in it sees its
    lane end 150 m ahead (end - x: nothing subtracted, the lane-end obstacle's rear) and
    must go left; as its own leader the obstacle (gap 150 m, speed 0); no lane to its
    right. One in lane 1 at 700 m has no lane to its right (the acceleration lane starts
    at 800 m) and no mandatory point (the road length, 2000 m); one in lane 1 at 1000 m
    has the acceleration lane to its right, the obstacle 50 m ahead there and the first
    CAV as its follower there (1000 - 5 - 900 = 95 m)."""
    b, ids, (a, c, d) = placed("onramp", [(0, 900.0, 20.0, -1), (1, 700.0, 25.0, -1),
                                          (1, 1000.0, 25.0, -1)])
    assert (a[O.MANDATORY_DISTANCE], a[O.MANDATORY_DIRECTION]) == (150.0, 1.0)
    assert (side(a, 0, "exists"), side(a, 1, "exists"), side(a, 2, "exists")) == (0, 1, 1)
    assert (side(a, 1, "lead_gap"), side(a, 1, "lead_speed")) == (150.0, 0.0)
    assert (c[O.MANDATORY_DISTANCE], c[O.MANDATORY_DIRECTION]) == (2000.0, 0.0)
    assert (side(c, 0, "exists"), side(c, 2, "exists")) == (0, 1)
    assert side(d, 0, "exists") == 1 and (side(d, 0, "lead_gap"), side(d, 0, "lead_speed")) == (
        50.0, 0.0)
    assert side(d, 0, "follow_gap") == 95.0 and side(d, 0, "follow_speed") == 20.0
    assert O.action_mask(np.stack([a, c, d])).tolist() == [
        [True, True, False], [True, True, False], [True, True, True]]
    # requests into a lane that does not exist there are ignored, the CAVs stay
    act = np.zeros((1, 8), np.int64)
    k = {int(i): k for k, i in enumerate(b.slots[0, :b.n_slots[0]])}
    act[0, k[ids[0]]] = act[0, k[ids[1]]] = 2  # right: no lane -1; none at 700 m
    b.step(act)
    assert b.outcome[0, k[ids[0]]] == O.IGNORED and b.outcome[0, k[ids[1]]] == O.IGNORED
    assert b.state.lane[0, ids[0]] == 0 and b.state.lane[0, ids[1]] == 1


def test_mandatory_distance_by_hand_on_closure_and_off_ramp():
    """lane-closure: lane 0 closed over [1200, 1600) m: a CAV in lane 0 at 1000 m has 200 m
    to the closure's start, to the left; beside the closure (lane 1 at 1300 m) there is no
    lane to the right. corridor: off-ramp 0 at 3000 m reached from lane 1: a routed CAV in
    lane 2 at 2000 m has its failure point 3000 - fail_offset - 2000 m ahead, to the
    right, and the ramp 1000 m ahead; in lane 1 it has none."""
    _, _, (a, c) = placed("lane-closure", [(0, 1000.0, 20.0, -1), (1, 1300.0, 20.0, -1)])
    assert (a[O.MANDATORY_DISTANCE], a[O.MANDATORY_DIRECTION]) == (200.0, 1.0)
    assert side(c, 0, "exists") == 0 and side(c, 2, "exists") == 1
    assert c[O.MANDATORY_DISTANCE] == 2000.0
    fail = 3000.0 - scenarios.build("corridor").road.fail_offset - 2000.0
    _, _, (a, c) = placed("corridor", [(2, 2000.0, 25.0, 0), (1, 2100.0, 25.0, 0)])
    assert (a[O.MANDATORY_DISTANCE], a[O.MANDATORY_DIRECTION]) == (fail, -1.0)
    assert a[O.ROUTED] == 1.0 and a[O.RAMP_DISTANCE] == 1000.0
    assert (c[O.MANDATORY_DISTANCE], c[O.MANDATORY_DIRECTION]) == (9000.0, 0.0)
    assert side(c, 0, "exists") == 0  # lane 0 is an acceleration lane, not at 2100 m


@settings(max_examples=2, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**20))
def test_random_requests_on_onramp_respect_the_lanes(seed):
    """Random requests: every executed change was inside the action mask (the lane existed
    at the CAV's position), every request outside it is ignored, and every CAV is always
    on a lane that exists at its position (start <= x <= end)."""
    from neolane.settings.geometry import Geometry

    env = LaneChangeEnv("onramp", max_agents=200, penetration=0.5, horizon=90.0)
    geo = Geometry.of(env.run_spec)
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    outside = done = 0
    while not done:
        act = np.where(rng.random(200) < 0.3, rng.integers(1, 3, 200), 0)
        mask = O.action_mask(obs)[np.arange(200), act]
        new_obs, _, _, done, info = env.step(act)
        asked = (act > 0) & (obs[:, O.PRESENT] == 1.0)
        assert (info["outcome"][asked & ~mask] == O.IGNORED).all()
        assert mask[info["outcome"] == O.EXECUTED].all()
        outside += int((asked & ~mask & (obs[:, O.READY] == 1.0)).sum())
        for row in new_obs[new_obs[:, O.PRESENT] == 1.0]:
            assert geo.stretch(int(row[O.LANE]), float(row[O.POS])) is not None or (
                geo.lane_end(int(row[O.LANE]), float(row[O.POS]) - 1e-3) == row[O.POS])
        obs = new_obs
    assert outside > 0  # ready CAVs did ask for lanes that do not exist
    assert info["metrics"]["lane_changes_cav"] > 0


def test_corridor_same_seed_same_run():
    """Two environments on corridor, the same seed and actions: the same observations,
    rewards and metrics."""
    def run():
        env = LaneChangeEnv("corridor", max_agents=64, penetration=0.3, horizon=60.0)
        rng = np.random.default_rng(4)
        obs, _ = env.reset(seed=9)
        seen, done = [obs], False
        while not done:
            obs, reward, _, done, info = env.step(rng.integers(0, 3, 64))
            seen.append(obs)
            seen.append(np.float32(reward))
        return seen, {k: float(v).hex() for k, v in info["metrics"].items()}

    (a, ma), (b, mb) = run(), run()
    assert ma == mb and len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))


def test_check_env_on_a_corridor_road():
    from gymnasium.utils.env_checker import check_env

    check_env(LaneChangeEnv("lane-closure", max_agents=32, horizon=20.0),
              skip_render_check=True)
    env = LaneChangeVectorEnv("onramp", num_envs=2, max_agents=16, penetration=0.5,
                              horizon=30.0)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (2, 16, O.N_FEATURES + len(O.AGE) + len(O.CORRIDOR))
    for _ in range(40):
        obs, *_ = env.step(env.action_space.sample())
        assert env.single_observation_space.contains(obs[0])


# incidents with a lifetime, several incidents, V2X reception (docs/model.md, "V2X
# reception", "Incidents with a lifetime"; issue 25)

LOSSY = {"detection.latency": 2.0, "detection.loss": 0.3}
SECOND = {"incident.extra": [{"kind": "stopped", "lane": 2, "pos": 800.0, "start": 30.0,
                              "end": 100.0}]}


def v2x_spec(horizon=120.0, **settings):
    return scenarios.build("discretionary", "stopped", model="neo", penetration=0.3,
                           horizon=horizon, **settings)


@pytest.mark.parametrize("settings", [
    {"detection.profile": "sidelink"}, LOSSY, {"incident.end": 60.0}, SECOND,
], ids=["sidelink", "latency-loss", "incident-end", "two-incidents"])
def test_v2x_and_incidents_are_the_engine_bit_for_bit(settings):
    spec = v2x_spec(**settings)
    env = LaneChangeEnv(spec=spec, max_agents=400)
    assert (env.batch.incs is not None) == ("incident.end" in settings or settings is SECOND)
    assert (env.batch.v2x is not None) == ("incident.end" not in settings)
    got = play(env, NEOPolicy(env), seed=7)
    assert got["lane_changes_cav"] > 0
    assert {k: float(v).hex() for k, v in got.items()} == hex_metrics(
        engine.simulate([spec], [7])[0])


def test_age_grows_by_dt_and_resets_at_a_delivery():
    """Latency 2 s, loss 0.3: a CAV's information is D dt = 2 s old when an update reaches
    it, and older by dt at every other step (a lost update included)."""
    spec = v2x_spec(horizon=60.0, **LOSSY)
    dt = spec.sim.dt
    every, delay = round(spec.detection.period / dt), round(2.0 / dt)
    env = LaneChangeEnv(spec=spec, max_agents=400)
    obs, info = env.reset(seed=3)
    cap = spec.sim.horizon
    before, resets, kept = {}, 0, 0
    for _ in range(round(60.0 / dt) - 1):
        obs, *_, info = env.step(np.zeros(400, np.int64))
        k = round(info["time"] / dt)
        delivery = k >= delay and (k - delay) % every == 0
        ids = info["ids"][: info["n_agents"]]
        now = {int(i): float(obs[r, O.BC_AGE]) for r, i in enumerate(ids)}
        for i, age in now.items():
            if i not in before or before[i] == cap or age == cap:
                continue
            if age == before[i] + dt:
                kept += delivery
            else:
                assert delivery and age == delay * dt, (k, i, before[i], age)
                resets += 1
        before = now
    assert resets > 0 and kept > 0  # updates received, and updates lost (loss 0.3)


def test_out_of_range_cav_sees_an_invalid_broadcast():
    """Range 200 m: a CAV that has never been within 200 m upstream of the jam tail holds
    nothing (an invalid broadcast, the age at its cap); one that holds a row received it in
    range and has only come nearer since."""
    reach = 200.0
    spec = v2x_spec(horizon=100.0, **{"detection.range": reach})
    env = LaneChangeEnv(spec=spec, max_agents=400)
    obs, info = env.reset(seed=5)
    far = near = 0
    for _ in range(round(100.0 / spec.sim.dt) - 1):
        obs, *_, info = env.step(np.zeros(400, np.int64))
        ids = info["ids"][: info["n_agents"]]
        rows = obs[: len(ids)]
        held = env.batch.state.held_at[0, ids, 0] >= 0
        valid = rows[:, O.BC_VALID] == 1.0
        assert np.all(rows[valid, O.TAIL_DISTANCE] <= reach + 1e-3)
        assert np.all(rows[~valid, O.BC_AGE] == spec.sim.horizon)
        assert np.all(rows[~held, O.BC_VALID] == 0.0)
        far += np.sum(~held)
        near += np.sum(valid)
    assert far > 0 and near > 0


def test_shared_broadcast_age_is_the_time_since_its_update():
    spec = scenarios.build("discretionary", "stopped", penetration=0.3, horizon=20.0)
    env = LaneChangeEnv(spec=spec, max_agents=64)
    obs, info = env.reset(seed=1)
    every = round(spec.detection.period / spec.sim.dt)
    seen = 0
    for _ in range(40):
        obs, *_, info = env.step(np.zeros(64, np.int64))
        k = round(info["time"] / spec.sim.dt)
        rows = obs[: info["n_agents"]]
        assert np.all(rows[:, O.BC_VALID] == 1.0)
        assert np.all(rows[:, O.BC_AGE] == (k % every) * spec.sim.dt)
        seen += len(rows)
    assert seen > 0


def test_two_incidents_same_seed_same_run():
    def run():
        env = LaneChangeEnv(spec=v2x_spec(horizon=60.0, **SECOND), max_agents=64)
        rng = np.random.default_rng(4)
        obs, _ = env.reset(seed=9)
        seen, done = [obs], False
        while not done:
            obs, reward, _, done, info = env.step(rng.integers(0, 3, 64))
            seen += [obs, np.float32(reward)]
        return seen, {k: float(v).hex() for k, v in info["metrics"].items()}

    (a, ma), (b, mb) = run(), run()
    assert ma == mb and len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
