"""Every command once, to success, through the CLI, on the main job's tiny models (conftest.py's
demo): each checks a result against ground truth, an episode's states or the main job's own
numbers for the same inputs."""

import json
from pathlib import Path

import numpy as np
import pytest

from matsm.cli import main
from matsm.envs.two_robot import FALL_REWARD, STEP_REWARD, TwoRobot, fell_off

ROOT = Path(__file__).resolve().parents[1]


def test_eval_model_gives_the_main_jobs_table_for_its_runs_and_seed(demo, tmp_path):
    """The demo evaluated its models on 10 held-out episodes at seed 0 + 12345 (its default)."""
    args = ["eval-model", str(demo / "tsm"), str(demo / "single_step"), "--episodes", "10", "--out", str(tmp_path)]
    assert main(args) == 0
    now, then = (json.loads((d / "prediction_error.json").read_text()) for d in (tmp_path, demo / "eval"))
    for key in ("per_step", "held_out", "gauges"):
        assert now[key] == then[key]


def test_eval_disentanglement_gives_the_main_jobs_measures_for_its_runs_and_seed(demo, tmp_path):
    runs = [str(demo / "box_bumper" / m) for m in ("conditional", "disentangled")]
    assert main(["eval-disentanglement", *runs, "--episodes", "10", "--seed", "4321", "--out", str(tmp_path),
                 "--quiet"]) == 0
    now, then = (json.loads((d / "disentanglement.json").read_text())["models"]
                 for d in (tmp_path, demo / "box_bumper"))
    keys = ("cross_U", "cross_W", "freeze", "heldout_recon")
    for a, b in zip(now, then):
        assert {k: a[k] for k in keys} == {k: b[k] for k in keys}


def test_reproduce_table4_plays_the_ablations_and_scores_each_episode_by_its_states(demo, tmp_path):
    """Table 4 on the demo's MADDPG run and model (its Table 2's rows, replayed: the same episodes),
    and the ablations: every score is the paper's reward of the episode's states (-0.005 a step,
    +1 instead on the step the object left the platform, read from the last state)."""
    configs = demo / "two_robot" / "configs"
    (tmp_path / "t4.toml").write_text(
        f'base = "{ROOT / "configs" / "two_robot_tables_small.toml"}"\nout = "{tmp_path / "t4"}"\n'
        f'maddpg = "{configs / "maddpg_two_robot_coop_small.toml"}"\nmi = ["{configs / "small_two_robot_mi.toml"}"]\n'
        'table4_kinds = ["mi"]\n')
    assert main(["reproduce", "table4", "--config", str(tmp_path / "t4.toml"), "--quiet"]) == 0
    result = json.loads((tmp_path / "t4" / "table4.json").read_text())
    saved = np.load(tmp_path / "t4" / "table4_episodes.npz")
    table2 = json.loads((demo / "two_robot" / "table2.json").read_text())["groups"]["short"]
    rows = result["groups"]["short"]
    assert set(rows) == {"maddpg", "mi", "mi_no_opt", "mi_no_restarts"}
    adr = TwoRobot(scenes=1, seed=0).object_adr
    for row, cell in rows.items():
        for e, (score, n) in enumerate(zip(cell["scores"], cell["lengths"])):
            qpos = saved[f"short/{row}/{e}/qpos"]
            fell = bool(fell_off(qpos[-1, adr:adr + 3]))
            assert qpos.shape[0] == n + 1 and fell == cell["fell"][e]
            assert score == pytest.approx(STEP_REWARD * (n - 1) + (FALL_REWARD if fell else STEP_REWARD))
        if row in table2:
            assert cell["scores"] == table2[row]["scores"]
    assert "mi - mi_no_opt" in result["claim"]["short"]


def test_reproduce_table3_trains_the_push_keep_run_and_its_model_and_scores_each_role(demo, tmp_path):
    """Table 3 on small runs of its own: the pusher's and the keeper's scores are each other's
    negatives (the push/keep task is zero-sum: -0.005 a step to the pusher, +0.005 to the keeper,
    +1 and -1 on the step the object leaves the platform), read from each episode's states."""
    configs = demo / "two_robot" / "configs"
    (tmp_path / "pk.toml").write_text(f'base = "{ROOT / "configs" / "maddpg_two_robot_push_keep_small.toml"}"\n'
                                      f'out = "{tmp_path / "pk"}"\n')
    (tmp_path / "comp.toml").write_text(f'base = "{ROOT / "configs" / "small_two_robot_comp.toml"}"\n'
                                        f'out = "{tmp_path / "comp"}"\n[data]\nfile = "{tmp_path / "comp.npz"}"\n')
    (tmp_path / "t3.toml").write_text(
        f'base = "{ROOT / "configs" / "two_robot_tables_small.toml"}"\nout = "{tmp_path / "t3"}"\n'
        f'maddpg = "{configs / "maddpg_two_robot_coop_small.toml"}"\nmi = ["{configs / "small_two_robot_mi.toml"}"]\n'
        f'maddpg_push_keep = "{tmp_path / "pk.toml"}"\ncomp = "{tmp_path / "comp.toml"}"\n')
    assert main(["reproduce", "table3", "--config", str(tmp_path / "t3.toml"), "--quiet"]) == 0
    result = json.loads((tmp_path / "t3" / "table3.json").read_text())
    saved = np.load(tmp_path / "t3" / "table3_episodes.npz")
    adr = TwoRobot(scenes=1, seed=0).object_adr
    assert set(result["groups"]) == {"push", "keep"}
    for group, rows in result["groups"].items():
        sign = 1.0 if group == "push" else -1.0
        for row, cell in rows.items():
            for e, (score, n) in enumerate(zip(cell["scores"], cell["lengths"])):
                fell = bool(fell_off(saved[f"{group}/{row}/{e}/qpos"][-1, adr:adr + 3]))
                assert score == pytest.approx(sign * (STEP_REWARD * (n - 1) + (FALL_REWARD if fell else STEP_REWARD)))


def test_reproduce_maddpg_trains_its_runs_and_scores_a_still_spread_by_replaying_it(demo, tmp_path):
    """MADDPG's three checks on runs of seconds (the two-robot one the demo's). The still agents'
    simple-spread distance (the sum over landmarks of the nearest agent's distance, mean over 25
    steps) is that of their episodes replayed here in JaxMARL's env: zero actions from each start."""
    import jax
    import jax.numpy as jnp

    from matsm.envs import make

    tiny = ('steps = 600\nscenes = 4\ncheckpoint_every = 300\nlog_every = 300\n'
            '[maddpg]\nbatch_size = 32\nbuffer = 1000\nlearning_starts = 200\nupdates = 2\n')
    for name in ("simple_spread", "predator_prey"):
        (tmp_path / f"{name}.toml").write_text(f'base = "{ROOT / "configs" / f"maddpg_{name}.toml"}"\n'
                                               f'out = "{tmp_path / name}"\n{tiny}')
    (tmp_path / "checks.toml").write_text(
        f'out = "{tmp_path / "checks"}"\nspread = "{tmp_path / "simple_spread.toml"}"\n'
        f'predator_prey = "{tmp_path / "predator_prey.toml"}"\n'
        f'two_robot = "{demo / "two_robot" / "configs" / "maddpg_two_robot_coop_small.toml"}"\n'
        'episodes = 4\ncurve_episodes = 2\nseed = 1000\n')
    assert main(["reproduce", "maddpg", "--config", str(tmp_path / "checks.toml"), "--quiet"]) == 0
    result = json.loads((tmp_path / "checks" / "maddpg_checks.json").read_text())
    env = make("jaxmarl:MPE_simple_spread_v3")
    n, still = env.num_agents, {a: jnp.zeros(env.action_space(a).shape) for a in env.agents}
    step = jax.jit(lambda k, s: env.step_env(k, s, still)[1])
    replayed = []
    for key in jax.random.split(jax.random.PRNGKey(1000), 4):
        k_reset, k_run = jax.random.split(key)
        state, dist = env.reset(k_reset)[1], []
        for k in jax.random.split(k_run, 25):
            state = step(jax.random.split(k)[1], state)
            pos = np.asarray(state.p_pos)
            dist.append(np.linalg.norm(pos[:n, None] - pos[None, n:], axis=-1).min(0).sum())
        replayed.append(np.mean(dist))
    np.testing.assert_allclose(result["spread"]["still"]["distance"]["values"], replayed, rtol=1e-5)
    assert [p["step"] for p in result["curve"]["policies"]] == [2000, 4000]


def test_evaluate_plays_single_step_and_maddpg_against_a_chosen_opponent_in_chunks(tmp_path):
    """matsm evaluate on a built-in zero-sum env (predator-prey: the predator plans), with a
    single-step column, a MADDPG column and the exploration policy as every column's opponent,
    in chunks of 2 rollouts of 3: the MADDPG column's returns are those of its episodes replayed
    here, the actor against the exploration prey from the same starts and keys."""
    import jax

    from matsm.data import policy_of
    from matsm.envs import make_from_dict
    from matsm.experiments.runs import maddpg_actor, trained_model
    from matsm.planning.episode import play, starts
    from matsm.planning.policies import Explore

    ss = ('model = "single_step"\n[data]\nenv = "predator_prey"\nepisodes = 30\nsteps = 50\n'
          '[single_step]\nhidden = [16, 16]\n[train]\nepochs = 2\nbatch_size = 64\ncheckpoint_every = 2\n')
    for name in ("ours", "ss"):
        (tmp_path / f"{name}.toml").write_text(f'out = "{tmp_path / name}"\n{ss}')
    (tmp_path / "maddpg.toml").write_text(
        f'base = "{ROOT / "configs" / "maddpg_predator_prey.toml"}"\nout = "{tmp_path / "maddpg"}"\n'
        'steps = 400\nscenes = 4\ncheckpoint_every = 200\nlog_every = 200\n'
        '[maddpg]\nbatch_size = 32\nbuffer = 1000\nlearning_starts = 100\nupdates = 2\n')
    (tmp_path / "eval.toml").write_text(
        f'out = "{tmp_path / "eval"}"\nours = "{tmp_path / "ours.toml"}"\nsingle_step = "{tmp_path / "ss.toml"}"\n'
        f'maddpg = "{tmp_path / "maddpg.toml"}"\nrollouts = 3\nhorizon = 5\nceilings = false\nopponent = "random"\n'
        'chunk = 2\n[planner]\nrestarts = 2\nopponent_samples = 2\nsegments = 1\niterations = 2\n')
    assert main(["evaluate", str(tmp_path / "eval.toml"), "--quiet"]) == 0
    result = json.loads((tmp_path / "eval" / "evaluate.json").read_text())
    assert list(result["cells"]) == ["ours", "single_step", "random", "maddpg"] and result["team"] == ["predator"]
    data = trained_model(str(tmp_path / "ours.toml"), progress=False)[2]
    env = make_from_dict("predator_prey", data.meta["env_config"])
    states, keys = starts(env, jax.random.PRNGKey(0), 3)
    prey = Explore(policy_of(data.meta))
    ep = play(env, (maddpg_actor(str(tmp_path / "maddpg.toml"), "final"), prey), keys, states,
              True, prey.policy, 5, rewards=True)
    np.testing.assert_allclose(result["cells"]["maddpg"]["values"], np.asarray(ep.rewards[:, :, 0].sum(1)), rtol=1e-5)


def run_config(folder: Path, at: Path) -> str:
    """A run folder's config as a TOML file at ``at`` (a finished run: reproduce trains nothing)."""
    from test_train import to_toml

    from matsm.models.run import Run

    at.write_text(to_toml(Run.open(folder).cfg))
    return str(at)


def test_reproduce_table1_box_bumper_and_table2_give_the_main_jobs_cells_for_its_models(demo, tmp_path):
    """Each experiment through the CLI on the demo's trained models, with the demo's settings
    (conftest.DEMO) and another output folder: the same episodes, so the same values."""
    planner = "[planner]\nrestarts = 2\nopponent_samples = 2\niterations = 3\n"
    (tmp_path / "t1.toml").write_text(
        f'out = "{tmp_path / "t1"}"\ntsm = "{run_config(demo / "tsm", tmp_path / "tsm.toml")}"\n'
        f'single_step = "{run_config(demo / "single_step", tmp_path / "ss.toml")}"\nrollouts = 2\n'
        f'prey = ["exploration"]\n{planner}')
    assert main(["reproduce", "table1", "--config", str(tmp_path / "t1.toml"), "--quiet"]) == 0
    def values(table: dict) -> dict:
        return {p: {r: {c: v["values"] for c, v in cells.items()} for r, cells in rows.items()}
                for p, rows in table["cells"].items()}
    now, then = (json.loads((d / "table1.json").read_text()) for d in (tmp_path / "t1", demo / "table1"))
    assert values(now) == values(then)

    bumper = demo / "box_bumper"
    (tmp_path / "bb.toml").write_text(
        f'out = "{tmp_path / "bb"}"\nconditional = "{run_config(bumper / "conditional", tmp_path / "c.toml")}"\n'
        f'disentangled = "{run_config(bumper / "disentangled", tmp_path / "d.toml")}"\nstarts = 2\n{planner}')
    assert main(["reproduce", "box-bumper", "--config", str(tmp_path / "bb.toml"), "--quiet"]) == 0
    now, then = (json.loads((d / "box_bumper.json").read_text())["models"] for d in (tmp_path / "bb", bumper))
    assert {m: r["per_start"] for m, r in now.items()} == {m: r["per_start"] for m, r in then.items()}

    configs = demo / "two_robot" / "configs"
    (tmp_path / "t2.toml").write_text(
        f'base = "{ROOT / "configs" / "two_robot_tables_small.toml"}"\nout = "{tmp_path / "t2"}"\n'
        f'maddpg = "{configs / "maddpg_two_robot_coop_small.toml"}"\nmi = ["{configs / "small_two_robot_mi.toml"}"]\n')
    assert main(["reproduce", "table2", "--config", str(tmp_path / "t2.toml"), "--quiet"]) == 0
    now, then = (json.loads((d / "table2.json").read_text())["groups"] for d in (tmp_path / "t2", demo / "two_robot"))
    assert {g: {r: c["scores"] for r, c in rows.items()} for g, rows in now.items()} == \
        {g: {r: c["scores"] for r, c in rows.items()} for g, rows in then.items()}
