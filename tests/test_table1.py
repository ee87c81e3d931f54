"""Table 1's experiment: its statistics, its verdict and its outputs, on tiny untrained models."""

import csv
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from matsm.data import collect
from matsm.experiments import table1
from matsm.experiments.stats import Paired, jsonable
from matsm.models.kinds import SingleStepModel, TSMModel
from matsm.models.single_step import SingleStepConfig
from matsm.models.tsm import TSMConfig
from matsm.planning import PlannerConfig


def tiny_models():
    data = collect("predator_prey", 2, 20, 0, progress=False)
    zeros = jnp.zeros((1, 10, 8))
    tsm_model = TSMModel(TSMConfig(latent=2, encoder_channels=(4, 4), decoder_channels=(4, 4, 4), unroll=False),
                         8, (0, 1))  # rolled: compiling, not planning, takes the time
    ss_model = SingleStepModel(SingleStepConfig(hidden=(8, 8)), 8, (0, 1))
    return (tsm_model, tsm_model.init(jax.random.PRNGKey(0), zeros, zeros),
            ss_model, ss_model.init(jax.random.PRNGKey(1), zeros, zeros), data)


def test_claim_is_decided_by_the_paired_interval_against_the_papers_difference():
    """Paper: ours - single step = -0.20 (same side), -0.31 (different sides); ours - random
    -0.83, -0.77. Ours is claimed below each baseline."""
    def vs(lo, hi):
        return Paired(30, diff_ci=(lo, hi))
    comparisons = {"same_side": {"single_step": vs(-0.3, -0.1), "random": vs(-0.2, 0.1)},
                   "different_sides": {"single_step": vs(-0.4, 0.05), "random": vs(-0.6, -0.45)}}
    assert table1.claim(comparisons) == {"same_side": {"single_step": "holds", "random": "fails"},
                                         "different_sides": {"single_step": "undecided", "random": "holds, smaller"}}


def test_fidelity_compares_each_plan_with_the_steps_it_predicted():
    """A plan whose step h is the state h steps after the decision, exactly, has error 0;
    shifted by (0.3, 0.4) it has error 0.5."""
    from matsm.planning.episode import Episode

    r, s, h, k = 2, 3, 4, 2
    pos = jax.random.normal(jax.random.PRNGKey(0), (r, s * h + 1, 2, 2))
    actions = jnp.full((r, s * h, 2, 2), 0.6).at[..., 1].set(0.8)  # magnitude 1
    planned = pos[:, :-1, 0].reshape(r, s, h, 2)
    predicted = jnp.concatenate([planned, jnp.zeros((r, s, (k - 1) * h, 2))], 2)  # k segments planned
    channels = jnp.concatenate([predicted, jnp.zeros((r, s, k * h, 6))], -1)
    features = jnp.concatenate([pos, jnp.zeros_like(pos)], -1)
    exact = Episode(features=features, past=jnp.zeros((r, h, 2, 8)), actions=actions, rewards=None,
                    predicted=(channels, None), against=((channels,), None))
    f = table1.fidelity([exact])
    np.testing.assert_allclose([f["first_segment_error"], f["action_magnitude"]], [0.0, 1.0], atol=1e-6)
    shifted = exact.replace(predicted=(channels.at[:, :, :, :2].add(jnp.array([0.3, 0.4])), None))
    np.testing.assert_allclose(table1.fidelity([shifted])["first_segment_error"], 0.5, rtol=1e-5)


def test_config_rejects_what_cannot_be_run():
    for bad in ({"rollouts": 1}, {"prey": ("evader", "evader")}, {"prey": ("wolf",)}, {"prey": ()},
                {"planner": PlannerConfig(aggregate="best")}, {"columns": ("single_step", "random")},
                {"columns": ("ours", "oracle")}, {"columns": ("ours", "ours")}):
        with pytest.raises(ValueError):
            table1.Table1Config(**bad)


def test_table1_cells_statistics_and_files(tmp_path):
    cfg = table1.Table1Config(out=str(tmp_path), rollouts=3, steps=20, seed=5, prey=("exploration",),
                              planner=PlannerConfig(restarts=2, opponent_samples=2, segments=2, iterations=1))
    result = table1.run_models(cfg, tiny_models(), progress=False)
    paths = table1.write(result, tmp_path)
    assert {p.name for p in paths} == {"table1.json", "table1.csv", "table1.md", "table1.png", "figure3_chase.png",
                                       "figure3_safe_zone.png"}
    assert json.loads((tmp_path / "table1.json").read_text())["cells"] == json.loads(
        json.dumps(result["cells"], default=jsonable))
    columns = (*table1.COLUMNS, *table1.CEILINGS)
    for prey in cfg.prey:
        for row in table1.ROWS:
            c = result["cells"][prey][row]
            assert tuple(c) == columns
            for col in columns:
                values = np.array(c[col].values)
                assert values.shape == (3,)
                np.testing.assert_allclose(c[col].mean, np.nanmean(values), rtol=1e-6)
            ours = np.array(c["ours"].values)
            for col in columns[1:]:
                other = np.array(c[col].values)
                d = result["comparisons"][prey][row][col]
                keep = ~(np.isnan(ours) | np.isnan(other))
                np.testing.assert_allclose(d.diff, np.mean(ours[keep] - other[keep]), rtol=1e-6)
                np.testing.assert_allclose(d.p_t, stats.ttest_rel(ours[keep], other[keep]).pvalue, rtol=1e-6)
                np.testing.assert_allclose(d.p_welch, stats.ttest_ind(ours[keep], other[keep],
                                                                         equal_var=False).pvalue, rtol=1e-6)
            for col in table1.CEILINGS:
                d = result["comparisons"][prey][row][col]
                np.testing.assert_allclose(d.headroom, c["single_step"].mean - c[col].mean, rtol=1e-6)
    assert result["claim"].keys() == {"same_side", "different_sides"}
    with open(tmp_path / "table1.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(cfg.prey) * len(table1.ROWS) * len(columns)
    first = rows[0]
    assert first["prey"] == "exploration" and first["column"] == "ours" and float(first["paper"]) == 0.7204
    np.testing.assert_allclose(float(first["mean"]), result["cells"]["exploration"]["same_side"]["ours"].mean,
                               rtol=1e-5)
    md = (tmp_path / "table1.md").read_text()
    assert "## Prey: exploration (headline)" in md and "| same side | single step |" in md
    assert "ceiling oracle_actions" in md and "Claim (prey exploration)" in md
    chase = result["figure3"]["chase"]
    assert set(chase) == {"ours", "single_step"}
    assert np.asarray(chase["ours"]["predicted"]).shape == (20, 2)  # k * H predicted steps
    assert np.asarray(chase["ours"]["executed"]).shape == (21, 2, 2)
    assert chase["ours"]["plans"] == 2 * 3 * 2  # rows x rollouts x decisions
    env = table1.table_env(tiny_models()[-1].meta, "random", cfg.steps)
    for name, c in chase.items():
        # The chase is the different-sides row's first rollout: its cell value is Table 1's metric of
        # that episode, the predator's mean distance to the prey over the steps the prey is outside the zone.
        pos = np.asarray(c["executed"])[1:]
        outside = ~np.asarray(env.prey_safe(jnp.asarray(pos[:, 1])))
        metric = np.linalg.norm(pos[:, 0] - pos[:, 1], axis=-1)[outside].mean() if outside.any() else np.nan
        np.testing.assert_allclose(result["cells"]["exploration"]["different_sides"][name].values[0], metric,
                                   rtol=1e-5)
        g = c["gauges"]  # over every plan: a plan goes through the wall where any of its positions lies inside
        assert (g["through_wall"] > 0) == (g["inside"] > 0) and g["inside"] <= g["through_wall"]
        assert c["first_segment_error"] > 0.01  # untrained models do not predict the physics
    # The single-step planner rolls out from its own prediction of the current state, so its plans'
    # first positions miss the true ones, by as much as its (untrained) model errs.
    assert "| ours | 12 |" in md and "achieved cost" in md
    np.testing.assert_allclose(result["figure3"]["start"], chase["ours"]["executed"][0])



def test_the_mirror_prey_plays_each_columns_own_policy(tmp_path):
    """Against the mirror prey each predator meets itself: ours meets ours, as against the
    planner prey (MPC on ours), and random meets the exploration policy, as against the
    exploration prey; the same starts and keys give the same episodes. Only the columns
    asked for are played."""
    cfg = table1.Table1Config(out=str(tmp_path), rollouts=3, steps=20, seed=7, columns=("ours", "random"),
                              prey=("mirror", "planner", "exploration"),
                              planner=PlannerConfig(restarts=2, opponent_samples=2, segments=2, iterations=1))
    cells = table1.run_models(cfg, tiny_models(), progress=False)["cells"]
    for row in table1.ROWS:
        assert tuple(cells["mirror"][row]) == ("ours", "random")
        np.testing.assert_array_equal(cells["mirror"][row]["ours"].values, cells["planner"][row]["ours"].values)
        np.testing.assert_array_equal(cells["mirror"][row]["random"].values,
                                      cells["exploration"][row]["random"].values)
        assert cells["mirror"][row]["ours"].values != cells["exploration"][row]["ours"].values
