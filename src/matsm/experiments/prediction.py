"""The paper's first claim: a multi-step model does not accumulate error the way a
single-step model does (Section 5.1).

On held-out exploration episodes (a seed the models were not trained on), both models
predict open loop from the same start: they know the episode up to step H - 1 (the TSM
its last H steps as the past segment, the single-step model the state at H - 1) and
predict steps H .. H + 49. The single-step model is given the true actions; the TSM
predicts states and actions from its latents, taken either from its encoder (the mean of
Q(Z | true future segment), each segment encoded in the frame of its own true past) or
from the prior (for each segment in turn, N samples decoded from the predicted past so
far, keeping the one closest to the true segment: the best of N, segment by segment,
still open loop in the states). The error at a step is the distance between predicted and true positions,
averaged over episodes and agents.
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from matsm.data import Segments, collect, policy_of
from matsm.envs import make_from_dict
from matsm.experiments import report
from matsm.experiments.gauges import GAUGES, depth_limit, gauges, summarize
from matsm.experiments.runs import pair
from matsm.folder import TrainError
from matsm.models import single_step, tsm
from matsm.models.kinds import SingleStepModel, TSMModel
from matsm.models.run import Run
from matsm.models.train import evaluate

STEPS = 50
TABLE_STEPS = (1, 5, 10, 20, 30, 40, 50)


def held_out(data_meta: dict, episodes: int, steps: int, seed: int):
    """Fresh exploration episodes in the training data's environment and config, by its policy.

    Args:
        data_meta: the training data's meta (its env, env config and exploration policy).
        episodes: how many.
        steps: steps per episode.
        seed: the collection's; one the models were not trained on.

    Returns:
        The episodes (``collect``'s dataset).
    """
    name = data_meta["env"]
    cfg = make_from_dict(name, data_meta["env_config"]).config
    overrides = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.name != "max_steps"}
    return collect(name, episodes, steps, seed, policy=policy_of(data_meta), progress=False, **overrides)


@partial(jax.jit, static_argnames=("model", "offset", "samples"))
def tsm_predictions(model: TSMModel, params, seqs, offset, samples: int, key):
    """Predicted positions from the encoder's latents and from the segment-by-segment best of
    ``samples`` prior draws.

    Args:
        model: the TSM.
        params: its parameters.
        seqs: true steps [S, H + 50 + ..., C]: at least (k + 1) H of them, k = ceil(50 / H).
        offset: the channels of the segment frame (the env's ``offset_features``).
        samples: prior draws per segment, N.
        key: the prior draws' key.

    Returns:
        (from the encoder, the best of the prior), [S, 50, 2] each.
    """
    h = model.horizon
    k = math.ceil(STEPS / h)
    module = model.module
    def encode(seq):
        windows = jnp.stack([seq[i * h:(i + 2) * h] for i in range(k)])  # [k, 2H, C]
        frame = tsm.offset_frame(windows[:, 0], offset)
        mean, _ = module.apply(params, (windows - frame[:, None])[:, h:], method=tsm.TSM.encode)
        return mean  # [k, l]

    def roll(seq, z):
        return model.rollout(params, seq[:h], z)[:STEPS, :2]

    def best_of_prior(seq, key):
        def segment(past, xs):
            z, truth = xs  # [N, l], [H, C]
            preds = tsm.in_frame(lambda p: module.apply(params, jnp.broadcast_to(p, (samples, *p.shape)), z,
                                                        method=tsm.TSM.decode), past, offset)
            best = preds[jnp.argmin(jnp.linalg.norm(preds[..., :2] - truth[:, :2], axis=-1).mean(-1))]
            return best, best

        z = jax.random.normal(key, (k, samples, model.cfg.latent))
        truths = seq[h:(k + 1) * h].reshape(k, h, -1)
        return jax.lax.scan(segment, seq[:h], (z, truths))[1].reshape(-1, seq.shape[-1])[:STEPS, :2]

    enc = jax.vmap(roll)(seqs, jax.vmap(encode)(seqs))
    prior = jax.vmap(best_of_prior)(seqs, jax.random.split(key, seqs.shape[0]))
    return enc, prior


def decoding_gauges(model: TSMModel, params, test, env, samples: int, key) -> dict:
    """The physical-consistency gauges (``matsm.experiments.gauges``) of the TSM's decoded
    segments on held-out episodes: from every window of non-overlapping segments of each
    episode and agent, the future decoded from its encoder's mean latent and from
    ``samples`` prior draws, the other agent following its true steps.

    Args:
        model: the TSM.
        params: its parameters.
        test: held-out episodes (``held_out``).
        env: their env.
        samples: prior draws per window.
        key: the prior draws' key.

    Returns:
        {"encoder": gauges, "prior": gauges}, each averaged over agents and windows (and draws), with "windows"
        (how many) and "depth_limit" (per agent, ``gauges.depth_limit`` of the held-out positions).
    """
    h, f = model.horizon, env.model_features
    grid = test.grid()
    obs, actions = jnp.asarray(grid.obs), jnp.asarray(grid.actions)
    steps = jnp.concatenate([obs[:, :-1, :, :f], actions], -1)  # [E, T, A, C]
    limit = depth_limit(env, obs[..., :2])
    starts = np.arange(0, test.steps - 2 * h + 1, h)
    grid = np.stack(np.meshgrid(np.arange(test.episodes), starts, np.arange(len(test.agents)), indexing="ij"),
                    -1).reshape(-1, 3)
    e, t0, a = (jnp.asarray(grid[:, i]) for i in range(3))
    encoder = window_gauges(model, env, params, steps, obs, limit, e, t0, a)
    z = jax.random.normal(key, (samples, len(grid), model.cfg.latent))
    prior = window_gauges(model, env, params, steps, obs, limit, e, t0, a, z)
    return {"encoder": summarize(encoder), "prior": summarize(prior), "windows": len(grid),
            "depth_limit": np.asarray(limit).tolist()}


@partial(jax.jit, static_argnames=("model", "env"))
def window_gauges(model: TSMModel, env, params, steps, obs, limit, e, t0, agent, z=None) -> dict:
    """The gauges of windows: the TSM decodes an agent's next segment from its past; the other
    agent follows its true steps.

    Args:
        model: the TSM.
        env: the particle env.
        params: the TSM's parameters.
        steps: the true steps [E, T, A, C].
        obs: the true observations [E, T + 1, A, O], positions and velocities their first four channels.
        limit: per agent, the deepest a true position lies in a wall [A] (``depth_limit``).
        e: each window's episode [W].
        t0: each window's first past step [W].
        agent: each window's decoded agent [W].
        z: None for the encoder's mean of the true future, or latents [S, W, l], each decoded.

    Returns:
        Each gauge [W] (or [S, W]).
    """
    h, offset, module = model.horizon, env.offset_features, model.module

    def window(e, t0, agent, z):
        def at(x, t, n):  # x[e, t:t + n]
            return jax.lax.dynamic_slice_in_dim(x[e], t, n)
        past, future, truth = at(steps, t0, h)[:, agent], at(steps, t0 + h, h), at(obs, t0 + h, h)
        if z is None:
            frame = tsm.offset_frame(past[0], offset)
            z = module.apply(params, (future[:, agent] - frame)[None], method=tsm.TSM.encode)[0][0]
        pred = tsm.in_frame(lambda p: module.apply(params, p[None], z[None], method=tsm.TSM.decode)[0], past, offset)
        positions = truth[..., :2].at[:, agent].set(pred[:, :2])
        acts = future[..., -2:].at[:, agent].set(pred[:, -2:])
        g = gauges(env, truth[0, :, :2], truth[0, :, 2:4], positions, acts, limit)
        return {k: v[agent] for k, v in g.items()}

    if z is None:
        return jax.vmap(lambda e, t, a: window(e, t, a, None))(e, t0, agent)
    return jax.vmap(jax.vmap(window), (None, None, None, 0))(e, t0, agent, z)


@partial(jax.jit, static_argnames=("model", "h"))
def single_step_predictions(model: SingleStepModel, params, seqs, h: int):
    """From the state at step h - 1 under the true actions, open loop.

    Args:
        model: the single-step model.
        params: its parameters.
        seqs: true steps [S, T, C], states then actions, T >= h + 49.
        h: the TSM's segment length H, so that both predict steps H .. H + 49.

    Returns:
        The predicted positions [S, 50, 2].
    """
    f = model.channels - 2
    x0, actions = seqs[:, h - 1, :f], seqs[:, h - 1:h - 1 + STEPS, f:]
    return jax.vmap(lambda x, u: single_step.rollout(model.module, params, x, u, model.offset))(x0, actions)[..., :2]


def prediction_error(tsm_run: str, single_step_run: str, episodes: int = 200, samples: int = 32,
                     seed: int = 12345) -> dict:
    """Per-step position errors of both models on held-out episodes, and held-out ELBO terms.

    Args:
        tsm_run: the TSM's finished run folder.
        single_step_run: the single-step model's, on the same environment.
        episodes: held-out episodes.
        samples: prior draws per segment (the best of N) and per window (the gauges).
        seed: of the held-out episodes and the draws; not a training data seed of either run.

    Returns:
        {"env", "episodes", "agents", "seed", "samples", "horizon", "per_step": {predictor: the error's mean and
        standard error at each step}, "held_out": the ELBO terms and MSE, "gauges": ``decoding_gauges``', the runs}.
    """
    runs = [Run.open(r) for r in (tsm_run, single_step_run)]
    trained_on = {r.cfg.data.seed for r in runs}
    if seed in trained_on:
        raise TrainError(f"seed {seed} is a training data seed of these runs ({sorted(trained_on)}); "
                         f"held-out episodes need another")
    tsm_model, tsm_params, ss_model, ss_params, data = pair(*runs)
    h = tsm_model.horizon
    k = math.ceil(STEPS / h)
    test = held_out(data.meta, episodes, (k + 1) * h, seed)
    env = make_from_dict(data.meta["env"], data.meta["env_config"])
    f = env.model_features
    grid = test.grid()
    steps = np.concatenate([grid.obs[:, :-1, :, :f], grid.actions], -1)  # [E, T, A, C]
    seqs = jnp.asarray(steps.transpose(0, 2, 1, 3).reshape(-1, steps.shape[1], f + 2))
    truth = seqs[:, h:h + STEPS, :2]
    enc, prior = tsm_predictions(tsm_model, tsm_params, seqs, env.offset_features, samples,
                                 jax.random.PRNGKey(seed))
    ss = single_step_predictions(ss_model, ss_params, seqs, h)
    errors = {name: np.asarray(jnp.linalg.norm(p - truth, axis=-1)) for name, p in
              (("single_step", ss), ("tsm_encoder", enc), (f"tsm_prior_best_of_{samples}_per_segment", prior))}

    decoded = decoding_gauges(tsm_model, tsm_params, test, env, samples, jax.random.PRNGKey(seed + 1))
    seg = Segments(test, h)
    elbo = evaluate(tsm_model, tsm_params, seg.steps, seg.windows, h, seg.offset, False, jax.random.PRNGKey(seed))
    seg1 = Segments(test, 1)
    mse = evaluate(ss_model, ss_params, seg1.steps, seg1.windows, 1, seg1.offset, False, jax.random.PRNGKey(seed))
    return {
        "env": data.meta["env"], "episodes": episodes, "agents": len(test.agents), "seed": seed,
        "samples": samples, "horizon": h,
        "per_step": {name: {"mean": e.mean(0).tolist(), "sem": (e.std(0) / math.sqrt(len(e))).tolist()}
                     for name, e in errors.items()},
        "held_out": {"tsm_recon": float(elbo["recon"]), "tsm_kl": float(elbo["kl"]),
                     "tsm_elbo": -float(elbo["recon"] + elbo["kl"]), "single_step_mse": float(mse["mse"])},
        "gauges": decoded, "tsm_run": str(tsm_run), "single_step_run": str(single_step_run),
    }


def markdown(result: dict) -> str:
    """The page: the errors at ``TABLE_STEPS``, the decoded segments' gauges and the held-out ELBO terms.

    Args:
        result: ``prediction_error``'s result.

    Returns:
        The markdown text.
    """
    names = list(result["per_step"])
    lines = [f"Position error predicting 50 steps open loop in the states, on {result['episodes']} held-out "
             f"{result['env']} episodes x {result['agents']} agents (seed {result['seed']}): mean (standard "
             f"error) at step. The single-step model is given the true actions; the TSM's latents are "
             f"inferred from the true future (its encoder) or chosen by their fit to it (best of N prior "
             f"samples per segment): a test of accumulated model error, not of control.",
             "", "| step | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for s in TABLE_STEPS:
        cells = [f"{result['per_step'][n]['mean'][s - 1]:.4f} ({result['per_step'][n]['sem'][s - 1]:.4f})"
                 for n in names]
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    g = result["gauges"]
    lines += ["", f"Physical consistency of the TSM's decoded segments ({g['windows']} held-out windows; "
              f"`matsm.experiments.gauges`): consistency is the mean distance of the decoded positions from "
              f"where the decoded actions take the agent in the true physics, continuity the first decoded "
              f"position's distance from the true one, then the shares of steps faster than the agent's top "
              f"speed and of positions deeper in the wall than the held-out episodes ever go.", "",
              "| latents | " + " | ".join(GAUGES) + " |", "|---" * (len(GAUGES) + 1) + "|"]
    for name in ("encoder", "prior"):
        lines.append(f"| {name} | " + " | ".join(
            f"{g[name][k]:.1%}" if k in ("overspeed", "inside") else f"{g[name][k]:.4f}" for k in GAUGES) + " |")
    ho = result["held_out"]
    lines += ["", f"Held-out ELBO terms of the TSM (per window, unit-variance Gaussian, constant dropped): "
              f"recon {ho['tsm_recon']:.4f}, KL {ho['tsm_kl']:.4f}; single-step MSE (0.5 sum of squares per "
              f"transition) {ho['single_step_mse']:.5f}."]
    return "\n".join(lines) + "\n"


def write(result: dict, out: str | Path) -> list[Path]:
    """prediction_error.{json,csv,md,png} in out.

    Args:
        result: ``prediction_error``'s result.
        out: the folder.

    Returns:
        The paths written.
    """
    names = list(result["per_step"])
    rows: list[list] = [["step"] + [f"{n}_{s}" for n in names for s in ("mean", "sem")]]
    rows += [[i + 1] + [f"{result['per_step'][n][s][i]:.6f}" for n in names for s in ("mean", "sem")]
             for i in range(STEPS)]
    return report.write(out, "prediction_error", result, markdown(result), rows,
                        (lambda r, o: plot_errors(r, o / "prediction_error.png"),))


__all__ = ["markdown", "prediction_error", "write"]


def plot_errors(result: dict, out) -> Path:
    """Open-loop position error against prediction step, one line per model (+- 1 s.e.).

    Args:
        result: ``prediction_error``'s result.
        out: the PNG's path.

    Returns:
        The path written.
    """
    from matsm.plot import plt, save_figure  # matplotlib only when drawing
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    colors = {"single_step": "tab:orange", "tsm_encoder": "tab:blue"}  # other columns: the TSM's prior
    labels = {"single_step": "single-step MLP (true actions)", "tsm_encoder": "TSM, latents from its encoder"}
    for name, series in result["per_step"].items():
        mean, sem = np.asarray(series["mean"]), np.asarray(series["sem"])
        color, label = colors.get(name, "tab:green"), labels.get(name, name.replace("_", " "))
        steps = np.arange(1, len(mean) + 1)
        line, = ax.plot(steps, mean, color=color, label=label)
        ax.fill_between(steps, mean - sem, mean + sem, color=line.get_color(), alpha=0.2, lw=0)
    for s in range(result["horizon"], len(mean) + 1, result["horizon"]):
        ax.axvline(s + 0.5, color="0.85", lw=0.8, zorder=0)
    ax.set_xlabel("steps predicted open loop")
    ax.set_ylabel("position error")
    ax.set_title(f"{result['env']}: {result['episodes']} held-out episodes x {result['agents']} agents", fontsize=10)
    ax.legend(fontsize=8)
    return save_figure(fig, out)
