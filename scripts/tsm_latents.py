"""How a trained predator-prey TSM decodes held-out pasts from different latents.

    .venv/bin/python scripts/tsm_latents.py RUN [--episodes 100] [--seed 999]

For held-out exploration windows (a seed the run was not trained on) it decodes the
future segment from the true past with the encoder's mean latent, with z = 0 and with a
prior sample, and prints the mean position error of the first predicted step (which the
past determines: the truth moves at most 0.1 per step) and of the last, and the share of
decoded segments that go deeper into the wall than any true segment. Used in issue 4's
note to show why planning in the prior fails on our models.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from matsm.data import Segments
from matsm.envs import make_from_dict
from matsm.experiments.prediction import held_out
from matsm.models.run import Run
from matsm.models.tsm import TSM


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=999)
    args = p.parse_args()
    model, params, data = Run.open(args.run).model_and_params()
    env = make_from_dict(data.meta["env"], data.meta["env_config"])
    seg = Segments(held_out(data.meta, args.episodes, data.steps, args.seed), model.horizon)
    idx = jnp.arange(0, len(seg.windows), 3)
    past, future = seg.batch(idx)
    w = seg.windows[idx]
    origin = jnp.asarray(seg.steps)[w[:, 0], w[:, 1], w[:, 2], :2][:, None]  # each window's offset
    truth = future[:, :, :2] + origin
    deepest = float(jnp.max(env.wall_depth(truth)))
    mean, _ = model.module.apply(params, future, method=TSM.encode)
    print(f"{args.run}: {len(idx)} held-out windows (seed {args.seed}); deepest true step in the wall {deepest:.3f}")
    for name, z in (("encoder", mean), ("z = 0", jnp.zeros_like(mean)),
                    ("prior", jax.random.normal(jax.random.PRNGKey(args.seed), mean.shape))):
        pred = model.module.apply(params, past, z, method=TSM.decode)[:, :, :2] + origin
        err = np.asarray(jnp.linalg.norm(pred - truth, axis=-1))
        through = np.mean(np.asarray(jnp.max(env.wall_depth(pred), -1)) > deepest)
        print(f"  {name:8s} first step error {err[:, 0].mean():.3f}  last step {err[:, -1].mean():.3f}  "
              f"segments deeper in the wall than any true one {through:.1%}")


if __name__ == "__main__":
    main()
