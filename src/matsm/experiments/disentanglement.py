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

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from matsm.data import Segments
from matsm.experiments.prediction import held_out
from matsm.io import atomic_path
from matsm.models.disentangle import cross_ratios, jacobian_norms
from matsm.models.train import evaluate
from matsm.runs import Run, TrainError

SPREADS = ("actions_x", "actions_y", "positions_x", "positions_y")


def decoded_actions(model, params, past):
    """f(z [B, 2l]) -> (U, W) [B, H, 2] each, from past [B, H, 2, C], and Z_x's and Z_y's blocks."""
    if not model.both_agents:
        raise TypeError(f"a {model.name} model models one agent: no (U, W) to decode")
    lat = model.cfg.latent
    return (lambda z: model.actions(params, past, z)), (slice(0, lat), slice(lat, 2 * lat))


def measure(run: str | Path, episodes: int = 200, windows: int = 1024, samples: int = 32, segments: int = 3,
            seed: int = 4321) -> dict:
    """The cross terms, freeze spreads and held-out fit of one run folder."""
    opened = Run.open(run)
    model, params, data = opened.model_and_params()
    h, lat = model.horizon, model.cfg.latent
    steps = max(2 * h, (segments + 1) * h)
    test = held_out(data.meta, episodes, steps, seed)
    seg = Segments(test, h, joint=True)
    rows = jnp.asarray(seg.order(seed)[:windows])
    past, future = seg.batch(rows)
    f, blocks = decoded_actions(model, params, past)
    key = jax.random.PRNGKey(seed)
    k_z, k_frozen, k_free = jax.random.split(key, 3)
    norms = jacobian_norms(f, jax.random.normal(k_z, (past.shape[0], 2 * lat)), blocks)
    ratios = cross_ratios(norms)
    terms = evaluate(model, params, seg.steps, seg.windows[rows], h, seg.offset, True, key)
    recon = float(sum(v for k, v in terms.items() if k.startswith("recon")))

    steps_np = np.asarray(seg.steps)  # [E, T, 2, C], positions absolute
    pasts = jnp.asarray(steps_np[:, :h])
    frozen = jax.random.normal(k_frozen, (episodes, segments, lat))
    free = jax.random.normal(k_free, (episodes, samples, segments, lat))

    @jax.jit
    def decode(x_frozen):  # traced, so both freezes share one compilation
        def one(past, fixed, drawn):  # [H, 2, C], [k, l], [S, k, l] -> [S, k H, 2, C]
            return jax.vmap(lambda d: model.rollout(params, past, jnp.where(x_frozen, fixed, d),
                                                    jnp.where(x_frozen, d, fixed)))(drawn)
        return jax.vmap(one)(pasts, frozen, free)

    freeze, figure = {}, {}
    for frozen_agent, name in enumerate(("x", "y")):
        traj = decode(jnp.asarray(frozen_agent == 0))  # [E, S, k H, 2, C]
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


def evaluate_runs(runs: list[str | Path], progress: bool = True, **kwargs) -> dict:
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
    """disentanglement.{json,md} and freeze.png in out."""
    from matsm.plot import plot_freeze

    out = Path(out)
    with atomic_path(out / "disentanglement.json") as tmp:
        tmp.write_text(json.dumps(result, indent=2))
    with atomic_path(out / "disentanglement.md") as tmp:
        tmp.write_text(markdown(result))
    return [out / "disentanglement.json", out / "disentanglement.md", plot_freeze(result, out / "freeze.png")]
