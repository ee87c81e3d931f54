"""Disentanglement, measured: Proposition 1's cross terms and the freeze experiment (Figure 6).

For each trained model of both agents (joint, disentangled or not, and conditional), on
held-out exploration episodes (a seed the models were not trained on):

* **Cross terms.** At held-out past segments and prior latents, the exact Jacobian of the
  decoded actions U (x's) and W (y's) in Z_x and Z_y (``matsm.models.disentangle``):
  mean ||dU/dz_y|| / mean ||dU/dz_x|| and mean ||dW/dz_x|| / mean ||dW/dz_y||.
  Proposition 1 asks for 0. The conditional model has dU/dz_y = 0 by construction, but
  not dW/dz_x: y's segment is decoded from x's.
* **Freeze.** From the first H steps of a held-out episode, fix one agent's latents (one
  prior draw for each of k segments), draw the other's ``samples`` times from the prior
  and decode k segments. The spread of a predicted quantity is its variance over the
  samples, summed over its two components and averaged over steps and episodes. With a
  disentangled model the frozen agent's actions have none; its positions may still
  spread when the other agent pushes it (the agents collide in box bumper).
* **Fit.** The held-out reconstruction term, so that disentanglement is not bought with
  accuracy.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from matsm.data import Segments
from matsm.envs import make_from_dict
from matsm.experiments import report
from matsm.experiments.prediction import held_out
from matsm.folder import TrainError
from matsm.models.disentangle import cross_ratios, jacobian_norms
from matsm.models.run import Run
from matsm.models.train import evaluate

SPREADS = ("actions_x", "actions_y", "positions_x", "positions_y")


def decoded_actions(model, params, past):
    """f(z [B, 2l]) -> (U, W) [B, H, 2] each, from past [B, H, 2, C], and Z_x's and Z_y's blocks.

    Args:
        model: a model of both agents (joint or conditional).
        params: its parameters.
        past: the past segments [B, H, 2, C].

    Returns:
        (f, (Z_x's slice, Z_y's slice) of z's last axis).
    """
    if not model.both_agents:
        raise TypeError(f"a {model.name} model models one agent: no (U, W) to decode")
    lat = model.cfg.latent
    return (lambda z: model.actions(params, past, z)), (slice(0, lat), slice(lat, 2 * lat))


@partial(jax.jit, static_argnames="model")
def cross_terms(model, params, past, z) -> dict:
    """``jacobian_norms`` of the actions decoded from past [B, H, 2, C] at z [B, 2l].

    Args:
        model: a model of both agents (joint or conditional).
        params: its parameters.
        past: the past segments [B, H, 2, C].
        z: the latents [B, 2l], Z_x's then Z_y's.

    Returns:
        {"U/z_x", "U/z_y", "W/z_x", "W/z_y"}: each block's Frobenius norm at each sample [B].
    """
    f, blocks = decoded_actions(model, params, past)
    return jacobian_norms(f, z, blocks)


@partial(jax.jit, static_argnames="model")
def decode_frozen(model, params, pasts, frozen, free, x_frozen):
    """k segments from each past, one agent's latents frozen and the other's drawn; both freezes
    share one program.

    Args:
        model: a model of both agents (joint or conditional).
        params: its parameters.
        pasts: the past segments [E, H, 2, C].
        frozen: the frozen agent's latents [E, k, l].
        free: the other agent's latents, each of S draws decoded [E, S, k, l].
        x_frozen: whether x is the frozen agent (traced, not static).

    Returns:
        The decoded steps [E, S, k H, 2, C].
    """
    def one(past, fixed, drawn):
        return jax.vmap(lambda d: model.rollout(params, past, jnp.where(x_frozen, fixed, d),
                                                jnp.where(x_frozen, d, fixed)))(drawn)
    return jax.vmap(one)(pasts, frozen, free)


def measure(run: str | Path, episodes: int = 200, windows: int = 1024, samples: int = 32, segments: int = 3,
            seed: int = 4321) -> dict:
    """The cross terms, freeze spreads and held-out fit of one run folder.

    Args:
        run: a finished run folder of a joint or conditional model.
        episodes: held-out episodes, each of max(2 H, (segments + 1) H) steps.
        windows: held-out windows the cross terms and the fit are measured on (at most).
        samples: draws of the free agent's latents per episode (the freeze).
        segments: segments decoded per freeze, k.
        seed: of the held-out episodes, the windows' order and the latents; not the models' training seed.

    Returns:
        {"run", "model", "disentangle", "env", "env_config", "horizon", "heldout_recon", "cross_U", "cross_W",
        "norms" (each Jacobian block's mean norm), "freeze": {frozen agent: its four spreads}, "figure": the
        first episode's paths}.
    """
    opened = Run.open(run)
    model, params, data = opened.model_and_params()
    h, lat = model.horizon, model.cfg.latent
    steps = max(2 * h, (segments + 1) * h)
    test = held_out(data.meta, episodes, steps, seed)
    seg = Segments(test, h, joint=True)
    rows = jnp.asarray(seg.order(seed)[:windows])
    past, future = seg.batch(rows)
    key = jax.random.PRNGKey(seed)
    k_z, k_frozen, k_free = jax.random.split(key, 3)
    norms = cross_terms(model, params, past, jax.random.normal(k_z, (past.shape[0], 2 * lat)))
    ratios = cross_ratios(norms)
    terms = evaluate(model, params, seg.steps, seg.windows[rows], h, seg.offset, True, key)
    recon = float(sum(v for k, v in terms.items() if k.startswith("recon")))

    steps_np = np.asarray(seg.steps).reshape(episodes, steps, *seg.steps.shape[1:])  # [E, T, 2, C], absolute
    pasts = jnp.asarray(steps_np[:, :h])
    frozen = jax.random.normal(k_frozen, (episodes, segments, lat))
    free = jax.random.normal(k_free, (episodes, samples, segments, lat))

    freeze, figure = {}, {}
    for frozen_agent, name in enumerate(("x", "y")):
        traj = decode_frozen(model, params, pasts, frozen, free, jnp.asarray(frozen_agent == 0))  # [E, S, k H, 2, C]
        var = jnp.var(traj, axis=1)  # over the samples
        c = traj.shape[-1]
        spread = {"actions_x": var[..., 0, c - 2:], "actions_y": var[..., 1, c - 2:],
                  "positions_x": var[..., 0, :2], "positions_y": var[..., 1, :2]}
        freeze[name] = {k: float(jnp.mean(jnp.sum(v, -1))) for k, v in spread.items()}
        figure[name] = {"predicted": np.asarray(traj[0, ..., :2]).tolist(),  # [S, k H, 2, 2]
                        "original": steps_np[0, :(segments + 1) * h, :, :2].tolist()}
    cfg = opened.cfg
    return {"run": str(run), "model": cfg.model,
            "disentangle": cfg.joint.disentangle if cfg.model == "joint" else "conditioning",
            "env": data.meta["env"], "env_config": data.meta["env_config"], "horizon": h,
            "heldout_recon": recon, "cross_U": float(ratios["U"]), "cross_W": float(ratios["W"]),
            "norms": {k: float(jnp.mean(v)) for k, v in norms.items()}, "freeze": freeze, "figure": figure}


def evaluate_runs(runs: Sequence[str | Path], progress: bool = True, **kwargs) -> dict:
    """``measure`` of each run, every run checked to model both agents before any is measured.

    Args:
        runs: run folders of joint or conditional models.
        progress: show a progress bar over the runs.
        **kwargs: ``measure``'s settings (episodes, windows, samples, segments, seed).

    Returns:
        {"settings": kwargs, "models": each run's ``measure``}.
    """
    from matsm.progress import progress_bar

    for run in runs:  # before the work
        kind = Run.open(run).cfg.model
        if kind not in ("joint", "conditional"):
            raise TrainError(f"{run}: a {kind} model models one agent; disentanglement needs a joint or "
                             f"conditional model")
    results = []
    with progress_bar("disentanglement", total=len(runs), unit="models", enabled=progress) as bar:
        for run in runs:
            results.append(measure(run, **kwargs))
            bar.advance(1, run=Path(run).name)
    return {"settings": kwargs, "models": results}


def markdown(result: dict) -> str:
    """The result's table: per run its cross terms, freeze spreads and held-out recon.

    Args:
        result: ``evaluate_runs``' result.

    Returns:
        The markdown text.
    """
    s = result["settings"]
    lines = ["# Disentanglement on held-out data", "",
             f"{s.get('episodes', 200)} held-out episodes (seed {s.get('seed', 4321)}). Cross terms: mean Jacobian "
             "norms at held-out pasts and prior latents, ||dU/dz_y|| / ||dU/dz_x|| and ||dW/dz_x|| / ||dW/dz_y|| "
             "(Proposition 1 asks for 0). Freeze: one agent's latents fixed, the other's drawn "
             f"{s.get('samples', 32)} times; spread = variance over the draws (actions a, positions p), frozen agent "
             "first. Recon: the held-out reconstruction term.", "",
             "| run | model | cross U | cross W | freeze x: a_x / a_y | p_x / p_y | freeze y: a_y / a_x | "
             "p_y / p_x | recon |",
             "|---|---|---|---|---|---|---|---|---|"]
    for m in result["models"]:
        fx, fy = m["freeze"]["x"], m["freeze"]["y"]
        lines.append(f"| {Path(m['run']).name} | {m['model']} ({m['disentangle']}) | {m['cross_U']:.3f} | "
                     f"{m['cross_W']:.3f} | {fx['actions_x']:.2g} / {fx['actions_y']:.2g} | "
                     f"{fx['positions_x']:.2g} / {fx['positions_y']:.2g} | {fy['actions_y']:.2g} / "
                     f"{fy['actions_x']:.2g} | {fy['positions_y']:.2g} / {fy['positions_x']:.2g} | "
                     f"{m['heldout_recon']:.3f} |")
    return "\n".join(lines) + "\n"


def write(result: dict, out: str | Path) -> list[Path]:
    """disentanglement.{json,md} and freeze.png in out.

    Args:
        result: ``evaluate_runs``' result.
        out: the folder.

    Returns:
        The paths written.
    """
    return report.write(out, "disentanglement", result, markdown(result),
                        figures=(lambda r, o: plot_freeze(r, o / "freeze.png"),))


def plot_freeze(result: dict, out) -> Path:
    """Figure 6: per model, one held-out past with x's latents frozen (left) and y's (right):
    the frozen agent's predictions in blue, the sampled agent's in red, the episode's true
    paths (x magenta, y cyan) for reference.

    Args:
        result: ``evaluate_runs``' result.
        out: the PNG's path.

    Returns:
        The path written.
    """
    from matsm.plot import draw_arena, plt, save_figure  # matplotlib only when drawing
    models = result["models"]
    fig, axes = plt.subplots(len(models), 2, figsize=(8.6, 4.9 * len(models)), squeeze=False)
    for row, m in zip(axes, models):
        env = make_from_dict(m["env"], m["env_config"])
        for ax, frozen in zip(row, ("x", "y")):
            f = m["figure"][frozen]
            draw_arena(ax, env)
            original = np.asarray(f["original"])  # [(k + 1) H, 2, 2]
            start = original[m["horizon"] - 1]  # the last past step: where the predictions start
            for i, color in enumerate(("magenta", "cyan")):
                ax.plot(original[:, i, 0], original[:, i, 1], color=color, lw=1.5, label=f"{env.agents[i]}, true")
            predicted = np.asarray(f["predicted"])  # [S, k H, 2, 2]
            frozen_i = 0 if frozen == "x" else 1
            for s, traj in enumerate(predicted):
                for i in (0, 1):
                    xy = np.concatenate([start[None, i], traj[:, i]])
                    color = "tab:blue" if i == frozen_i else "tab:red"
                    label = (f"{env.agents[i]}, {'frozen' if i == frozen_i else 'sampled'}") if s == 0 else None
                    ax.plot(xy[:, 0], xy[:, 1], color=color, lw=0.8, alpha=0.5, label=label)
            spread = m["freeze"][frozen]
            ax.set_title(f"{Path(m['run']).name}: {frozen} frozen; action spread x {spread['actions_x']:.2g}, "
                         f"y {spread['actions_y']:.2g}", fontsize=8)
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=2, fontsize=7, frameon=False)
    fig.suptitle("Freeze experiment: one agent's latents fixed, the other's drawn from the prior", fontsize=10)
    return save_figure(fig, out)
