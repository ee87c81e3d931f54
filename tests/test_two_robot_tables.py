"""Tables 2-4 (``matsm.experiments.two_robot``): the planning cost, the cooperative objective,
host episodes that end at the fall, the gauges and the tables' rows; the whole pipeline runs
in the demo (tests/test_cli.py)."""

import dataclasses
import json
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from matsm.envs.two_robot import PushCost, TwoRobotConfig, TwoRobotHost
from matsm.experiments import two_robot
from matsm.planning.episode import Episode, host_episode
from matsm.planning.mpc import shared, zero_sum
from tests.test_two_robot import place


def features(obj, hands=((0.0, 0.0), (0.0, 0.0))):
    """Both agents' features [T, 21] with the object at obj [T, 2] and each own hand at hands[a]."""
    obj = np.atleast_2d(obj)
    out = np.zeros((2, len(obj), 21), np.float32)
    out[:, :, 16:18] = obj
    for a in (0, 1):
        out[a, :, 12:14] = hands[a]
    return jnp.asarray(out[0]), jnp.asarray(out[1])


def test_push_cost_is_the_objects_distance_from_falling_off():
    """0.3 at the centre (the nearer, long edges are 0.3 away), 0.05 from 5 cm inside a
    short edge, 0 past any edge; ``reach`` adds the mean of the pushers' hand distances."""
    cost = PushCost.of(TwoRobotConfig())
    obj = [(0.0, 0.0), (0.45, 0.0), (-0.1, 0.28), (0.0, -0.35), (0.6, 0.1)]
    np.testing.assert_allclose(cost(*features(obj)), [0.3, 0.05, 0.02, 0.0, 0.0], atol=1e-6)
    hands = ((0.3, 0.4), (0.0, 0.1))  # 0.5 and 0.1 from an object at the centre
    coop = PushCost.of(TwoRobotConfig(), reach=2.0)
    np.testing.assert_allclose(coop(*features([(0.0, 0.0)], hands)), [0.3 + 2.0 * 0.3], atol=1e-5)
    pusher = PushCost.of(TwoRobotConfig(task="push_keep"), reach=2.0)  # the pusher's hand alone
    np.testing.assert_allclose(pusher(*features([(0.0, 0.0)], hands)), [0.3 + 2.0 * 0.5], atol=1e-5)


def test_push_cost_gradient_points_the_object_to_the_nearest_edge():
    cost = PushCost.of(TwoRobotConfig())
    first, second = features([(0.1, 0.2)])
    g = jax.grad(lambda f: jnp.sum(cost(f, second)))(first)
    np.testing.assert_allclose(g[0, 16:18], [0.0, -0.5], atol=1e-6)  # the +y edge, 0.1 away; half from each agent


def test_shared_objective_is_both_agents_and_zero_sum_negates_it():
    cost = PushCost.of(TwoRobotConfig())
    f0, f1 = features([(0.1, 0.0), (0.2, 0.1)])
    total = float(jnp.sum(cost(f0, f1)))
    assert float(shared(cost, 0)(f0, (f1,))) == pytest.approx(total)
    assert float(shared(cost, 1)(f1, (f0,))) == pytest.approx(total)  # agent 1's own features first
    assert float(zero_sum(cost, 1)(f1, (f0,))) == pytest.approx(-total)


@struct.dataclass
class Sweep:
    """The left shoulder at full torque, every step (tests/test_two_robot.py's scripted push)."""

    torque: float = struct.field(pytree_node=False, default=-1.0)
    steps = 1

    def init(self, key):
        return None

    def act(self, key, state, agent, past, now):
        return jnp.array([[self.torque if agent == 0 else 0.0, 0.0]]), state, None


def test_a_host_episode_ends_on_the_step_the_object_falls():
    """The sweep carries the object off in about a second: the episode stops on that step,
    its return the paper's -0.005 per step before it and +1 on it, in both tasks."""
    for task, sign in (("coop", 1.0), ("push_keep", -1.0)):
        host = TwoRobotHost(TwoRobotConfig(task=task, max_steps=400))
        place(host.env, 0, (-0.25, 0.1))
        host._obs = host.env.obs()
        ep = host_episode(host, (Sweep(), Sweep()), jax.random.PRNGKey(0), horizon=20)
        n = ep.actions.shape[0]
        assert 10 < n < 400 and host.done and host.env.fell[0]
        assert ep.features.shape[0] == n + 1 and len(host.trace) == n + 1
        np.testing.assert_allclose(host.returns, [1 - 0.005 * (n - 1), sign * (1 - 0.005 * (n - 1))], atol=1e-9)


def test_gauges_of_a_prediction_that_comes_true_are_zero():
    """Predicted steps equal to the executed ones: no object or hand error, and the predicted
    cost is the achieved one; a plan 0.1 off in the object's x shows 0.1."""
    rng = np.random.default_rng(0)
    real = rng.uniform(-0.3, 0.3, (41, 2, 21)).astype(np.float32)  # 40 steps, 2 decisions of 20
    actions = rng.uniform(-1, 1, (40, 2, 2)).astype(np.float32)
    steps = np.concatenate([real[:-1], actions], -1)  # [40, 2, 23]
    plans = steps.reshape(2, 20, 2, 23)
    own, other = jnp.asarray(plans[:, :, 0]), jnp.asarray(plans[:, :, 1])
    ep = Episode(features=jnp.asarray(real), past=None, actions=jnp.asarray(actions), rewards=None,
                 predicted=(own, None), against=((other,), None))
    cost = PushCost.of(TwoRobotConfig(), reach=1.0)
    g = two_robot.decision_gauges(cost, "shared", 0, ep, 20)
    np.testing.assert_allclose(g["predicted_cost"], g["achieved_cost"], rtol=1e-6)
    np.testing.assert_allclose(g["object_error"] + g["hand_error"], 0.0, atol=1e-7)
    off = dataclasses.replace(ep, predicted=(own.at[..., 16].add(0.1), None))
    np.testing.assert_allclose(two_robot.decision_gauges(cost, "shared", 0, off, 20)["object_error"], 0.1, atol=1e-6)


def test_the_tables_have_the_papers_rows():
    cfg = two_robot.TwoRobotTablesConfig()
    for table in two_robot.TABLES:
        got = {}
        for cell in two_robot.cells(cfg, table):
            got.setdefault(cell.group, []).append(cell.row)
        assert {g: sorted(r) for g, r in got.items()} == {g: sorted(r) for g, r in two_robot.PAPER[table].items()}
    keep = [c for c in two_robot.cells(cfg, "table3") if c.group == "keep"]
    assert {c.scored for c in keep} == {1}  # the keeper's score
    p = two_robot.planner_config(cfg, "gradient_no_opt", True)
    assert (p.restarts, p.iterations, p.aggregate) == (20, 0, "best")
    assert two_robot.planner_config(cfg, "mi_no_restarts", False).restarts == 1


def test_t_tests_are_scipys():
    from scipy import stats

    a, b = [-1.0, -0.5, -0.7, -1.2], [0.2, -0.1, 0.4, 0.0, 0.1]
    s = two_robot.cell_stats(a, b)
    assert s.vs is None  # unequal counts: no pairs
    paired = two_robot.cell_stats(a, b[:4]).vs
    assert paired.diff == pytest.approx(np.mean(np.subtract(a, b[:4])))
    assert paired.p_t == pytest.approx(stats.ttest_rel(a, b[:4]).pvalue)
    assert s.welch_p == pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue)
    assert s.student_p == pytest.approx(stats.ttest_ind(a, b).pvalue)
    assert (s.mean, s.n) == (pytest.approx(np.mean(a)), 4) and s.std == pytest.approx(np.std(a, ddof=1))


def test_the_demos_table2_scores_are_its_episodes(demo):
    """The demo's small Table 2: every score is the paper's reward of its episode (-0.005 a
    step, +1 instead on the step the object fell), the saved episodes match the lengths, and
    the planner's gauges cover each of its decisions."""
    import json

    out = demo / "two_robot"
    result = json.loads((out / "table2.json").read_text())
    saved = np.load(out / "table2_episodes.npz")
    for row, cell in result["groups"]["short"].items():
        for e, (score, n, fell) in enumerate(zip(cell["scores"], cell["lengths"], cell["fell"])):
            assert score == pytest.approx(1 - 0.005 * (n - 1) if fell else -0.005 * n)
            assert saved[f"short/{row}/{e}/features"].shape == (n + 1, 2, 21)
            assert saved[f"short/{row}/{e}/qpos"].shape[0] == n + 1
        if row == "mi":
            decisions = sum(-(-n // 20) for n in cell["lengths"])
            assert cell["gauges_summary"]["0/decisions"] == cell["gauges_summary"]["1/decisions"] == decisions
    assert "| short | mi |" in (out / "table2.md").read_text()


def test_a_curve_trains_one_model_per_budget_on_its_own_data(tmp_path):
    """With models_per_budget, each budget's model is the one config's recipe, with its own
    run and replay data file; the budgets' env steps are the MADDPG run's named steps."""
    from matsm.config import ConfigError, to_dict
    from matsm.models.config import load_config

    cfg = two_robot.load("configs/two_robot_tables_small.toml", out=str(tmp_path), budgets=("short", "long"),
                         models_per_budget=True)
    assert two_robot.env_steps(cfg) == {"short": 2_000, "long": 4_000}
    template = to_dict(load_config("configs/small_two_robot_mi.toml"))
    runs = {}
    for cell in two_robot.cells(cfg, "table2"):
        if cell.row == "mi":
            name, maddpg, policy = two_robot.model_config(cfg, cell)
            rc = to_dict(load_config(name))
            assert (maddpg, policy) == (cfg.maddpg, cell.group)
            runs[cell.group] = (rc["out"], rc["data"]["file"])
            rc["data"]["file"], rc["out"] = template["data"]["file"], template["out"]
            assert rc == template
    assert len({o for o, _ in runs.values()}) == len({f for _, f in runs.values()}) == 2
    assert all(str(tmp_path) in o and str(tmp_path) in f for o, f in runs.values())
    bad = dataclasses.replace(cfg, budgets=("short", "1M"))
    with pytest.raises(ConfigError, match="no policy named '1M'"):
        two_robot.env_steps(bad)
    with pytest.raises(ValueError, match="distinct"):
        dataclasses.replace(cfg, budgets=("short", "short"))


def test_table2_of_several_budgets_is_also_a_curve(tmp_path):
    """Table 2's result at two budgets: the markdown names their env steps, and the curve
    (both rows' returns against env steps, the paired difference beneath) is written."""
    from matsm.config import to_dict

    def cell(scores, vs=None):
        s = two_robot.cell_stats(scores, vs)
        return {"stats": s, "fell_share": 0.0, "mean_length": 100.0, "gauges_summary": {}}

    maddpg = {"short": [-1.0, -0.8, -0.9], "long": [-0.6, -0.7, -0.5]}
    result = {"table": "table2", "config": to_dict(two_robot.load("configs/two_robot_tables_small.toml")), "models": {},
              "env_steps": {"short": 650_000, "long": 3_300_000},
              "groups": {g: {"maddpg": cell(m), "mi": cell([x + 0.2 for x in m], m)} for g, m in maddpg.items()}}
    ceiling = [-0.1, 0.0, -0.2]
    for g, m in maddpg.items():
        result["groups"][g]["ceiling"] = cell(ceiling, m)
    result["ceiling"] = {"policy": "best", "env_steps": 5_000_000}
    result["claim"] = two_robot.claim(result)
    paths = two_robot.write(result, tmp_path)
    assert tmp_path / "table2_curve.png" in paths
    md = (tmp_path / "table2.md").read_text()
    assert "short 650,000, long 3,300,000" in md and "MADDPG's best policy (5,000,000 env steps)" in md
    assert result["groups"]["long"]["mi"]["stats"].vs.diff == pytest.approx(0.2)
    short, long = result["claim"]["short"]["mi"], result["claim"]["long"]["mi"]
    # the paper's differences: -0.72 - -1.79 at the short budget, -0.68 - -0.79 at the long one
    assert short.paper == pytest.approx(1.07) and long.paper == pytest.approx(0.11)
    assert short.diff == pytest.approx(0.2) and short.verdict == "undecided"  # 3 pairs: too few to decide
    # the ceiling leaves MADDPG its mean minus MADDPG's; ours closes 0.2 of it
    assert short.headroom == pytest.approx(-0.1 - -0.9) and short.share == pytest.approx(0.2 / 0.8)
    assert set(result["claim"]) == {"short", "long"} and "ceiling" not in result["claim"]["short"]


def test_claims_are_decided_against_the_papers_difference_or_direction():
    """Thirty pairs a cell, ours claimed above MADDPG: 0.11 above holds at the long budget (the
    paper's 0.11), 0.05 below is reversed at the short one, 0.5 above holds smaller than the
    paper's 1.07; a curve's budget that the paper lacks is decided by direction alone: below
    MADDPG is reversed, a tie undecided."""
    rng = np.random.default_rng(0)
    base = rng.normal(-1.0, 0.3, 30)

    def group(diff, noise=None):
        scores = base + diff + (rng.normal(0, 0.01, 30) if noise is None else noise)
        return {"maddpg": {"stats": two_robot.cell_stats(base)}, "mi": {"stats": two_robot.cell_stats(scores, base)}}

    result = {"table": "table2", "groups": {"short": group(-0.05), "long": group(0.11), "50k": group(-0.3),
                                            "100k": group(0.0, np.tile([0.1, -0.1], 15))}}
    c = two_robot.claim(result)
    assert c["long"]["mi"].verdict == "holds" and c["short"]["mi"].verdict == "reversed"
    assert c["50k"]["mi"].paper is None and c["50k"]["mi"].verdict == "reversed"
    assert c["100k"]["mi"].verdict == "undecided"
    result["groups"]["short"] = group(0.5)
    assert two_robot.claim(result)["short"]["mi"].verdict == "holds, smaller"
    # in 500-step episodes the paper's 1.07 of 2,000 steps is 0.27: 0.5 above it is larger, and
    # the verdict against the paper's own number is kept beside it
    scaled = two_robot.claim({**result, "config": {"max_steps": 500}})["short"]["mi"]
    assert scaled.paper_scaled == pytest.approx(1.07 * 0.25, abs=0.01) and scaled.verdict == "holds, larger"
    assert scaled.verdict_unscaled == "holds, smaller"


def test_the_ceiling_is_a_maddpg_policy_played_once_for_every_group():
    """The ceiling row plays the ceiling's MADDPG policy in each cooperative group: the same
    episodes as the MADDPG cell of that budget, where it is one (one cache key), and an
    unknown policy fails in one line."""
    from matsm.config import ConfigError

    cfg = two_robot.load("configs/two_robot_tables_small.toml", budgets=("short", "long"), ceiling="long",
                         models_per_budget=True)
    cells = {(c.group, c.row): c for c in two_robot.cells(cfg, "table2")}
    assert [r for g, r in cells if g == "short"] == ["maddpg", "ceiling", "mi"]
    key = partial(two_robot.cell_key, cfg)
    assert key(cells["short", "ceiling"]) == key(cells["long", "ceiling"]) == key(cells["long", "maddpg"])
    assert key(cells["short", "ceiling"]) != key(cells["short", "maddpg"])
    assert ("short", "ceiling") in {(c.group, c.row) for c in two_robot.cells(cfg, "table4")}
    assert all(c.row != "ceiling" for c in two_robot.cells(cfg, "table3"))
    with pytest.raises(ConfigError, match="no policy named '1M'"):
        two_robot.env_steps(dataclasses.replace(cfg, ceiling="1M"))


def test_a_table_is_rescored_from_its_json_and_table4_decides_each_ablation(tmp_path):
    """A table's JSON with its statistics dropped (as one written before them) scores again to
    the statistics of its cells' scores, paired against its group's MADDPG row; in Table 4 each
    full planner is also decided against its own ablation, claimed above it: ours 0.5 above
    choosing among prior samples holds, larger than the paper's -0.01 (its row without
    optimisation a little better: the claim's side is the claim's, not its number's)."""
    rng = np.random.default_rng(1)
    base = rng.normal(-1.0, 0.3, 30)
    scores = {"maddpg": base, "mi": base + 0.5 + rng.normal(0, 0.05, 30), "mi_no_opt": base + rng.normal(0, 0.05, 30)}
    table = {"table": "table4", "config": {}, "env_steps": {"short": 650_000},
             "groups": {"short": {r: {"scores": s.tolist(), "returns": [[x, x] for x in s.tolist()],
                                      "lengths": [2000] * 30, "fell": [False] * 30} for r, s in scores.items()}}}
    path = tmp_path / "table4.json"
    path.write_text(json.dumps(table))
    result = two_robot.rescore(path)
    short = result["groups"]["short"]
    assert short["maddpg"]["stats"].vs is None
    assert short["mi"]["stats"] == two_robot.cell_stats(scores["mi"], base)
    ablation = result["claim"]["short"]["mi - mi_no_opt"]
    assert ablation.diff == pytest.approx(np.mean(scores["mi"] - scores["mi_no_opt"]))
    assert ablation.paper == pytest.approx(-0.72 - -0.71) and ablation.verdict == "holds, larger"
    # 0.5 above MADDPG: the claim's direction, smaller than the paper's 1.07
    assert result["claim"]["short"]["mi"].verdict == "holds, smaller"
    for bad in ({"table": "table9"}, {"table": "table4", "config": {}}, {**table, "groups": [1]},
                {k: v for k, v in table.items() if k != "config"},
                {**table, "groups": {"short": {"mi": {"scores": 1}}}},
                {**table, "groups": {"short": {"maddpg": {"scores": [1.0, 2.0]}, "mi": {"scores": [1.0, None]}}}},
                {**table, "groups": {"short": {"maddpg": {"scores": [1.0, 2.0]}, "mi": {"scores": [1.0]}}}}):
        path.write_text(json.dumps(bad))
        with pytest.raises(ValueError, match="not a two-robot table|finite number|one entry per score|no maddpg row"):
            two_robot.rescore(path)
