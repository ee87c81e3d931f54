"""Any env by name (issue 44): `matsm evaluate` from configs only on every registered JAX env and
on JaxMARL envs without a task cost (the env's own reward, learned), teams read by name and
checked, and an env of the user's own module known to every command (``--plugin`` and the
``matsm.envs`` entry point)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from matsm.cli import main
from matsm.data import collect
from matsm.envs import entry, names
from matsm.envs.config import PredatorPreyConfig
from matsm.envs.predator_prey import PredatorPrey
from matsm.envs.registry import Entry, jaxmarl_entry
from matsm.models.reward import fit

TESTS = Path(__file__).parent
WITH_COST = [n for n in names(host=False) if entry(n).cost is not None]
WITHOUT_COST = ["jaxmarl:MPE_simple_v3", "jaxmarl:MPE_simple_push_v3",  # one agent; two teams by roles
                "jaxmarl:MPE_simple_speaker_listener_v4"]  # action sizes 3 and 5


def configs(tmp: Path, env: str, rollouts: int = 2, iterations: int = 2, episodes: int = 30, extra: str = "",
            reward_steps: int = 300) -> Path:
    """A single-step run config of ``env`` and an evaluate config over it, written in ``tmp`` (a
    learned reward fit in ``reward_steps`` updates: the checks of a command's run need no more)."""
    steps = 25 if env.startswith("jaxmarl:") or env == "line" else 50
    (tmp / "ss.toml").write_text(f'out = "{tmp / "ss"}"\nmodel = "single_step"\n[data]\nenv = "{env}"\n'
                                 f'episodes = {episodes}\nsteps = {steps}\n[single_step]\nhidden = [32, 32]\n'
                                 '[train]\nepochs = 2\nbatch_size = 64\ncheckpoint_every = 2\n')
    (tmp / "eval.toml").write_text(f'out = "{tmp / "eval"}"\nours = "{tmp / "ss.toml"}"\nrollouts = {rollouts}\n'
                                   f'horizon = 5\nceilings = false\nreward_steps = {reward_steps}\n{extra}'
                                   '[planner]\nrestarts = 2\nopponent_samples = 2\nsegments = 1\n'
                                   f'iterations = {iterations}\n')
    return tmp / "eval.toml"


@pytest.mark.parametrize("env", WITH_COST + WITHOUT_COST)
def test_matsm_evaluate_runs_from_configs_on_every_registered_jax_env_and_on_jaxmarl_envs_without_a_cost(env, tmp_path):
    """It looks the entry up by the name the env was made by (it crashed on every built-in
    particle env, whose class names are not registry names); an entry without a cost plans on
    the env's own reward, learned from ours' data, and the table's header says so."""
    assert main(["evaluate", str(configs(tmp_path, env)), "--quiet"]) == 0
    result = json.loads((tmp_path / "eval" / "evaluate.json").read_text())
    e = entry(env)
    assert result["env"] == env and result["team"] == list(e.teams[0])
    assert {len(c["values"]) for c in result["cells"].values()} == {2}
    assert ("learned from the data" in result["cost"]) == (e.cost is None)
    assert result["cost"] in (tmp_path / "eval" / "evaluate.md").read_text()


def test_a_run_config_that_cannot_be_evaluated_is_refused_before_any_model_trains(tmp_path):
    cfg = configs(tmp_path, "predator_prey")
    cfg.write_text(cfg.read_text().replace("horizon = 5\n", ""))  # ours is single step: it needs one
    assert main(["evaluate", str(cfg)]) == 2
    assert main(["evaluate", str(configs(tmp_path, "predator_prey",
                                         extra='maddpg = "configs/maddpg_simple_spread.toml"\n'))]) == 2
    assert main(["evaluate", str(configs(tmp_path, "predator_prey", extra='opponent = "maddpg"\n'))]) == 2
    assert not (tmp_path / "ss").exists()


def test_the_learned_reward_predicts_held_out_episodes():
    """Held-out R^2 of the reward head on exploration data: exact where the reward is a
    smooth function of the features (predator-prey's distance; the line's gap), partial on
    simple spread's nearest-agent coverage (measured 0.73 at 2,000 episodes, 0.55 without
    weight decay)."""
    sys.path.insert(0, str(TESTS))
    import line_env  # noqa: F401  (registers "line")

    assert fit(collect("line", episodes=200, steps=25, seed=0, progress=False), (0, 1), steps=1000).r2 > 0.99
    assert fit(collect("predator_prey", episodes=200, steps=25, seed=0, progress=False), (0,), steps=1000).r2 > 0.99
    spread = fit(collect("jaxmarl:MPE_simple_spread_v3", episodes=500, steps=25, seed=0, progress=False), (0, 1, 2))
    assert 0.4 < spread.r2 < 0.95, spread.r2


def test_teams_are_read_by_name_and_checked():
    """The first team listed plans, wherever its agents sit in the env's order; a team list that
    names an agent twice, misses one or names a stranger is refused; JaxMARL's own roles group
    an unregistered env (adversaries against good agents; one team where it has none)."""
    prey_first = Entry(PredatorPrey, PredatorPreyConfig, teams=(("prey",), ("predator",)))
    assert prey_first.team_of(["predator", "prey"]) == (1,)
    for teams, why in (((("predator", "predator"), ("prey",)), "named twice predator"),
                       (((("predator",),)), "not named prey"), (((("predator", "cat"), ("prey",))), "not agents cat")):
        with pytest.raises(ValueError, match=why):
            Entry(PredatorPrey, PredatorPreyConfig, teams=teams).team_of(["predator", "prey"])
    assert jaxmarl_entry("jaxmarl:MPE_simple_adversary_v3").teams == (("adversary_0",), ("agent_0", "agent_1"))
    assert jaxmarl_entry("jaxmarl:MPE_simple_spread_v3").teams == (("agent_0", "agent_1", "agent_2"),)
    assert len(jaxmarl_entry("jaxmarl:MPE_simple_reference_v3").teams) == 1


def cli(*args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-m", "matsm.cli", *args], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, cwd=cwd)


def test_an_env_of_ones_own_module_is_known_to_every_command(tmp_path):
    """``--plugin MODULE`` imports it before the command line is read; an installed package's
    ``matsm.envs`` entry point needs no flag. From configs only, its planners, on its reward
    learned from the data, meet far better than its exploration on the same starts."""
    path = {"PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    r = cli("collect", "line", "--episodes", "4", "--steps", "25", "--out", str(tmp_path / "a.npz"), env=path)
    assert r.returncode == 2 and "unknown environment 'line'" in r.stderr and "add_your_environment" in r.stderr
    r = cli("--plugin", "line_env", "collect", "line", "--episodes", "4", "--steps", "25", "--out",
            str(tmp_path / "a.npz"), env=path)
    assert r.returncode == 0, r.stderr
    r = cli("--plugin", "no_such_module", "info", str(tmp_path / "a.npz"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "no_such_module" in r.stderr

    site = tmp_path / "site"  # an installed package's metadata, naming its module as an entry point
    (site / "line_env-1.0.dist-info").mkdir(parents=True)
    (site / "line_env-1.0.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: line-env\nVersion: 1.0\n")
    (site / "line_env-1.0.dist-info" / "entry_points.txt").write_text("[matsm.envs]\nline = line_env\n")
    installed = {"PYTHONPATH": os.pathsep.join([str(site), path["PYTHONPATH"]])}
    r = cli("collect", "line", "--episodes", "4", "--steps", "25", "--out", str(tmp_path / "b.npz"), env=installed)
    assert r.returncode == 0, r.stderr

    cfg = configs(tmp_path, "line", rollouts=20, iterations=10, episodes=200, reward_steps=1000)
    r = cli("evaluate", str(cfg), "--quiet", env=installed)
    assert r.returncode == 0, r.stderr
    result = json.loads((tmp_path / "eval" / "evaluate.json").read_text())
    d = result["ours_minus"]["random"]
    assert d["diff"] > 1.0 and d["diff_ci"][0] > 0, d
    assert np.isfinite(result["cells"]["ours"]["mean"]) and "R^2 1.00" in result["cost"]


def test_agents_of_different_action_sizes_collect_train_and_plan(tmp_path):
    """line_wide: agent a pushes with one component, b with two (padded to two for a). The
    padding is zero in the data and in every action executed, by the planners and the
    warm-up alike, and both agents, planning on the single-step model, meet better than their
    exploration does on the same starts."""
    import jax

    sys.path.insert(0, str(TESTS))
    import line_env  # noqa: F401  (registers "line_wide")

    from matsm.envs import make
    from matsm.experiments import evaluate
    from matsm.planning.episode import play

    data = collect("line_wide", episodes=20, steps=25, seed=0, progress=False)
    assert np.all(data.actions[:, 0, 1] == 0) and np.abs(data.actions[:, 1, 1]).max() > 0.5
    cfg = evaluate.load(configs(tmp_path, "line_wide", rollouts=20, iterations=10, episodes=200, reward_steps=1000))
    result = evaluate.run(cfg, progress=False)
    d = result["ours_minus"]["random"]
    assert d.diff > 1.0 and d.diff_ci[0] > 0, d
    env, columns, _ = evaluate.policies(cfg, progress=False)
    keys = jax.random.split(jax.random.PRNGKey(1), 4)
    states = jax.vmap(lambda k: env.reset(k)[1])(keys)
    ep = play(env, (columns["ours"],) * 2, keys, states, True, columns["random"].policy, 5)
    assert np.all(np.asarray(ep.actions)[..., 0, 1] == 0) and np.all(np.asarray(ep.past)[..., 0, -1] == 0)
    assert np.all(np.asarray(ep.predicted[0])[..., -1] == 0)  # a's plans search its own component alone
    assert np.abs(np.asarray(ep.actions)[..., 1, 1]).max() > 0.1
    assert make("line_wide").spec.action_mask == ((1.0, 0.0), (1.0, 1.0))
