"""The box-bumper experiment and the disentanglement measures, on the tiny models of the shared demo run."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from matsm.cli import main
from matsm.envs import make_from_dict
from matsm.experiments import box_bumper, disentanglement, stats
from matsm.planning import PlannerConfig


def test_box_bumper_experiment_counts_what_its_episodes_show(demo):
    """The demo's box-bumper output (tiny models, 2 starts): its fractions and counts are
    those of its per-start outcomes, which are those of the trajectories it drew."""
    out = demo / "box_bumper"
    result = json.loads((out / "box_bumper.json").read_text())
    env = make_from_dict("box_bumper", result["env_config"])
    assert env.config.start == "above_wall" and result["config"]["figure_start"] == 0
    for name, r in result["models"].items():
        predicted, executed = (np.array(r["per_start"][k]) for k in ("predicted", "executed"))
        assert predicted.shape == executed.shape == (2,)
        assert r["predicted"] == pytest.approx(predicted.mean()) and r["executed"] == pytest.approx(executed.mean())
        assert r["optimistic"] == int(np.sum(predicted & ~executed))
        assert r["pessimistic"] == int(np.sum(~predicted & executed))
        assert r["p_over_optimistic"] == box_bumper.mcnemar_greater(r["optimistic"], r["pessimistic"])
        f = result["figure5"][name]
        assert np.asarray(f["executed"]).shape == (51, 2, 2) and np.asarray(f["predicted_x"]).shape == (50, 2)
        assert bool(jnp.any(env.reached(jnp.asarray(f["predicted_x"])))) == predicted[0]
        assert bool(jnp.any(env.reached(jnp.asarray(f["executed"])[1:, 0]))) == executed[0]
        depth = jnp.max(env.wall_depth(jnp.asarray(f["executed"])), 0)  # per agent
        assert np.all(np.asarray(r["deepest_executed"]) >= np.asarray(depth) - 1e-6)
        # The figure's start (0) is one of the two whose first plans make through_wall_first: whether
        # that plan goes through the wall is read from its positions, against the deepest executed.
        steps = jnp.stack([jnp.asarray(f["predicted_x"]), jnp.asarray(f["predicted_y"])], 1)
        first = float(jnp.any(env.wall_depth(steps)[:, 0] > r["deepest_executed"][0]))
        assert 2 * r["through_wall_first"] - first in (0.0, 1.0)
        assert 2 * r["executed_vs_exploration"] in (0.0, 1.0, 2.0)  # a share of the two starts
        g = r["gauges"]  # a plan goes through the wall where any of its positions lies inside
        assert (r["through_wall"] > 0) == (g["inside"] > 0) and g["inside"] <= r["through_wall"]
        assert {"predicted_cost", "achieved_cost"} <= set(g)
        s = r["stats"]
        assert s["predicted_ci"][0] <= r["predicted"] <= s["predicted_ci"][1]
        assert s["over_optimism"]["diff"] == pytest.approx(np.mean(predicted.astype(float) - executed))
    reach = stats.Paired(**result["reach_disentangled_vs_conditional"])  # the JSON as the record
    executed = {m: np.array(r["per_start"]["executed"], float) for m, r in result["models"].items()}
    assert reach.diff == pytest.approx(np.mean(executed["disentangled"] - executed["conditional"]))
    assert result["claim"] == box_bumper.claim(result["models"], reach)
    assert tuple(result["models"]) == (*box_bumper.MODELS, *box_bumper.CEILINGS)
    for c in box_bumper.CEILINGS:  # x planning on the true physics: its plans do what they predict
        g = result["models"][c]["gauges"]
        assert g["consistency"] < 1e-4 and g["predicted_cost"] == pytest.approx(g["achieved_cost"], rel=1e-4)
        assert result["models"][c]["through_wall"] == 0.0
        assert result["ceilings"][c]["diff"] == pytest.approx(np.mean(executed[c] - executed["disentangled"]))
    assert "Claim" in (out / "box_bumper.md").read_text()


def test_mcnemar_and_the_claim():
    assert box_bumper.mcnemar_greater(5, 0) == pytest.approx(0.5 ** 5)
    assert box_bumper.mcnemar_greater(0, 0) == 1.0 and box_bumper.mcnemar_greater(2, 6) > 0.9
    over = {"predicted": 1.0, "executed": 0.2, "p_over_optimistic": 0.001}
    fair = {"predicted": 0.3, "executed": 0.3, "p_over_optimistic": 0.6}
    # disentangled minus conditional reach, paired over 40 starts
    more, less = stats.Paired(40, diff_ci=(0.1, 0.4)), stats.Paired(40, diff_ci=(-0.4, -0.1))
    assert box_bumper.claim({"conditional": over, "disentangled": fair}, more) == {
        "conditional_over_optimistic": True, "disentangled_not_over_optimistic": True,
        "conditional_more_optimistic": True, "disentangled_reaches_more": "holds"}
    c = box_bumper.claim({"conditional": fair, "disentangled": over}, less)
    assert not any(v is True for v in c.values()) and c["disentangled_reaches_more"] == "reversed"


def test_experiment_config_is_checked():
    with pytest.raises(ValueError, match="blocker"):
        box_bumper.BoxBumperExperiment(blocker="nobody")
    with pytest.raises(ValueError, match="figure_start"):
        box_bumper.BoxBumperExperiment(starts=3, figure_start=3)
    with pytest.raises(ValueError, match="best"):
        box_bumper.BoxBumperExperiment(planner=PlannerConfig(aggregate="best"))
    for path in ("configs/box_bumper.toml", "configs/box_bumper_small.toml"):
        cfg = box_bumper.load(path)
        assert cfg.planner.restarts == cfg.planner.opponent_samples == 10 and cfg.planner.segments == 5


def test_eval_disentanglement_and_the_conditional_models_structure(demo, tmp_path, capsys):
    """The demo's measures: the conditional model's x decodes from z_x alone, so its cross
    term dU/dz_y and the spread of x's actions and positions with z_x frozen are zero; y's
    are not."""
    out = demo / "box_bumper"
    cond, mi = json.loads((out / "disentanglement.json").read_text())["models"]
    assert cond["cross_U"] == 0.0 and cond["cross_W"] > 0
    assert cond["freeze"]["x"]["actions_x"] < 1e-12 and cond["freeze"]["x"]["positions_x"] < 1e-12  # rounding
    assert cond["freeze"]["x"]["actions_y"] > 0 and cond["freeze"]["y"]["actions_x"] > 0
    # The figure's samples themselves (one episode, 32 samples with z_x frozen): x's positions are one
    # path under the conditional model, y's are not; under the joint one (two epochs: far from
    # disentangled) x's vary too.
    spread = {m["model"]: np.var(np.asarray(m["figure"]["x"]["predicted"]), 0).sum(-1).max(0) for m in (cond, mi)}
    assert np.asarray(cond["figure"]["x"]["predicted"]).shape == (32, 30, 2, 2)
    assert spread["conditional"][0] < 1e-12 < 1e-6 < spread["conditional"][1] and spread["joint"][0] > 1e-6
    assert mi["cross_U"] > 0 and mi["freeze"]["x"]["actions_x"] > 0
    assert (out / "freeze.png").stat().st_size > 10_000 and "cross U" in (out / "disentanglement.md").read_text()

    assert main(["eval-disentanglement", str(tmp_path / "missing")]) == 2
    assert main(["eval-disentanglement", str(demo / "tsm")]) == 2
    assert "models one agent" in capsys.readouterr().err
    assert main(["reproduce", "box-bumper", "--rollouts", "3"]) == 2
    assert "does not apply" in capsys.readouterr().err


def test_disentanglement_measures_match_a_direct_jacobian(demo):
    """cross_ratios of the exact JVP norms equal the ratio computed from jax.jacfwd."""
    import jax

    from matsm.data import Segments
    from matsm.models.disentangle import cross_ratios, jacobian_norms
    from matsm.models.run import Run

    model, params, data = Run.open(demo / "box_bumper" / "disentangled").model_and_params()
    past, _ = Segments(data, model.horizon, joint=True).batch(jnp.arange(5))
    f, blocks = disentanglement.decoded_actions(model, params, past)
    z = jax.random.normal(jax.random.PRNGKey(0), (5, 2 * model.cfg.latent))
    got = cross_ratios(jacobian_norms(f, z, blocks))
    def one(zi, pi):  # one sample: [2l] -> (U [H, 2], W [H, 2])
        u, w = disentanglement.decoded_actions(model, params, pi[None])[0](zi[None])
        return u[0], w[0]

    u, w = (np.asarray(j).reshape(5, -1, z.shape[1]) for j in jax.jit(jax.vmap(jax.jacfwd(one)))(z, past))
    lat = model.cfg.latent
    norm = lambda a: np.linalg.norm(a, axis=(1, 2)).mean()  # noqa: E731
    np.testing.assert_allclose(got["U"], norm(u[..., lat:]) / norm(u[..., :lat]), rtol=1e-4)
    np.testing.assert_allclose(got["W"], norm(w[..., :lat]) / norm(w[..., lat:]), rtol=1e-4)


def test_wall_depth_is_the_depth_inside_the_wall():
    env = make_from_dict("box_bumper", {})
    depth = env.wall_depth(jnp.array([[0.0, -0.4], [0.45, -0.4], [0.0, 0.0], [0.0, -0.35]]))
    np.testing.assert_allclose(depth, [0.08, 0.05, -0.32, 0.03], atol=1e-6)
