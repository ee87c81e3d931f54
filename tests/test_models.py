"""The models against definitions: causality, the KL, reparameterized gradients, fitting."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from matsm.models import tsm
from matsm.models.tsm import TSM, TSMConfig

C = 8
SMALL = TSMConfig(latent=4, encoder_channels=(8, 8), decoder_channels=(8, 8, 8))


def init(cfg=SMALL, batch=3, key=0):
    model = TSM(cfg, C)
    past, future = jax.random.normal(jax.random.PRNGKey(key), (2, batch, cfg.horizon, C))
    params = model.init(jax.random.PRNGKey(1), past, future, jnp.zeros((batch, cfg.latent)))
    return model, params, past, future


@pytest.mark.parametrize("residual", [False, True])
def test_shapes_and_receptive_field(residual):
    cfg = TSMConfig(residual=residual, head=16)
    model, params, past, future = init(cfg)
    pred, mean, logvar = model.apply(params, past, future, jnp.zeros((3, cfg.latent)))
    assert pred.shape == future.shape and mean.shape == logvar.shape == (3, cfg.latent)
    assert cfg.receptive_field >= 2 * cfg.horizon, "every predicted step must see the whole past"


@pytest.mark.parametrize("residual", [False, True])
def test_decoder_is_causal(residual):
    """d output[t] / d input[s] is zero for s > t and for s <= t - receptive field, and
    nonzero inside the receptive field, over a whole (past, future) sequence."""
    cfg = TSMConfig(latent=4, decoder_channels=(8, 8, 8), decoder_dilations=(1, 2, 4), residual=residual)
    model, params, past, future = init(cfg, batch=1)
    z = jax.random.normal(jax.random.PRNGKey(2), (1, cfg.latent))
    seq = jnp.concatenate([past, future], 1)  # [1, 2H, C]
    jac = jax.jit(jax.jacobian(lambda s: model.apply(params, s, z, method=lambda m, s, z: m.decoder.stack(s, z))))(seq)
    dep = np.asarray(jnp.abs(jac[0, :, :, 0]).sum((1, 3)))  # [2H outputs, 2H inputs]
    t, s = np.indices(dep.shape)
    assert np.all(dep[s > t] == 0), "no output depends on a later input"
    assert np.all(dep[(s <= t) & (s > t - cfg.receptive_field)] > 0)
    assert np.all(dep[s <= t - cfg.receptive_field] == 0)
    # the reconstruction reads the future, through the encoder's z (test_the_reconstruction_reads...)
    jac = jax.jit(jax.jacobian(lambda f: model.apply(params, past, f, jnp.zeros((1, cfg.latent)))[0]))(future)
    assert float(jnp.abs(jac).sum()) > 0


def test_the_stack_computes_only_the_steps_asked_for_and_the_same_numbers():
    """stack(seq, z, first) is the whole sequence's stack from step ``first`` on (each layer
    computes only the steps that those outputs see), to float rounding; residual blocks
    whose widths change, and a head (the plain stack: test_planning's plans)."""
    cfg = TSMConfig(latent=4, decoder_channels=(8, 12, 8), decoder_dilations=(1, 3, 9), residual=True, head=16)
    dec = tsm.Decoder(cfg, C)
    seq = jax.random.normal(jax.random.PRNGKey(0), (3, 20, C))
    z = jax.random.normal(jax.random.PRNGKey(1), (3, cfg.latent))
    params = dec.init(jax.random.PRNGKey(2), seq, z, method=tsm.Decoder.stack)
    stack = jax.jit(lambda first: dec.apply(params, seq, z, first, method=tsm.Decoder.stack), static_argnums=0)
    for first in (1, 4, 10, 19):  # no layer pruned; some; the last layers; all but the last step
        np.testing.assert_allclose(stack(first), stack(0)[:, first:], rtol=1e-5, atol=1e-6)


def dynamics_by_whole_passes(dyn, params, past, actions, context=None):
    """The "steps" dynamics as its definition: H passes of the stack over the whole
    sequence, the t-th pass's output at step H - 1 + t giving state t."""
    b, h = past.shape[:2]
    states, prev = jnp.zeros((b, h, dyn.channels)), tsm.split_steps(past[:, -1], dyn.agents)[0]
    for t in range(h):
        seq = jnp.concatenate([past, tsm.merge_steps(states, actions, dyn.agents)], 1)
        seq = seq if context is None else jnp.concatenate([seq, context], -1)
        prev = prev + dyn.apply(params, seq, None, method=tsm.Decoder.stack)[:, h - 1 + t]
        states = states.at[:, t].set(prev)
    return states


def test_step_by_step_generation_equals_whole_passes():
    """The "steps" dynamics decodes from the layers' cache (WaveNet's fast generation): the
    same states as H whole passes, and the same gradients in the actions; with residual
    blocks, a head, two agents and another agent's steps as context (the plain one-agent
    stack: test_planning's plans)."""
    h, agents, context = 6, 2, 5
    cfg = TSMConfig(horizon=h, decoder_channels=(8, 12, 8), residual=True, head=16, dynamics="steps")
    width = 6 * agents
    dyn = tsm.Dynamics(cfg, width - 2 * agents, agents, mode="steps")
    past = jax.random.normal(jax.random.PRNGKey(0), (3, h, width))
    actions = jax.random.uniform(jax.random.PRNGKey(1), (3, h, 2 * agents), minval=-1, maxval=1)
    ctx = jax.random.normal(jax.random.PRNGKey(3), (3, 2 * h, context)) if context else None
    params = dyn.init(jax.random.PRNGKey(2), past, actions, ctx, jnp.zeros((3, h, width - 2 * agents)))
    params = jax.tree.map(lambda w: 0.3 * w, params)  # states of the data's scale, not growing tenfold per step
    fast = jax.jit(lambda a: dyn.apply(params, past, a, ctx))
    slow = jax.jit(lambda a: dynamics_by_whole_passes(dyn, params, past, a, ctx))
    np.testing.assert_allclose(fast(actions), slow(actions), rtol=1e-5, atol=1e-5)

    def grads(f):
        return jax.jit(jax.grad(lambda a: jnp.sum(jnp.sin(f(a)))))(actions)
    np.testing.assert_allclose(grads(fast), grads(slow), rtol=1e-4, atol=1e-5)


def test_the_reconstruction_reads_the_future_only_through_the_encoders_z():
    """The CVAE's prediction of a future is the decoding of the past with z = mean + std eps of
    the encoded future: a corrupted future that encodes to the same z (its encoding fed back)
    changes nothing, and the decoding depends on the past."""
    model, params, past, future = init()
    eps = jax.random.normal(jax.random.PRNGKey(5), (3, SMALL.latent))
    pred, mean, logvar = model.apply(params, past, future, eps)
    z = mean + jnp.exp(0.5 * logvar) * eps
    np.testing.assert_allclose(pred, model.apply(params, past, z, method=TSM.decode), rtol=1e-6, atol=1e-6)
    corrupted = future + 10.0 * jax.random.normal(jax.random.PRNGKey(6), future.shape)
    mean_c, logvar_c = model.apply(params, corrupted, method=TSM.encode)
    eps_c = (z - mean_c) / jnp.exp(0.5 * logvar_c)  # the same z from the corrupted future
    np.testing.assert_allclose(model.apply(params, past, corrupted, eps_c)[0], pred, rtol=1e-4, atol=1e-5)
    dep = jax.jacobian(lambda p: model.apply(params, p, z, method=TSM.decode))(past)
    assert pred.shape == (3, SMALL.horizon, C) and float(jnp.abs(dep).sum()) > 0


def test_delta_decoder_adds_the_last_past_state_to_the_states_only():
    import dataclasses

    cfg = dataclasses.replace(SMALL, delta=True)
    model, params, past, _ = init(cfg)
    z = jax.random.normal(jax.random.PRNGKey(5), (3, cfg.latent))
    plain = model.apply(params, past, z, method=TSM.decode)
    zero = jax.tree.map(jnp.zeros_like, params)  # every layer's output zero: the prediction is the offset
    expected = np.broadcast_to(np.asarray(past[:, -1:]), plain.shape).copy()
    expected[..., -2:] = 0.0
    np.testing.assert_allclose(model.apply(zero, past, z, method=TSM.decode), expected, atol=1e-7)
    no_delta = TSM(SMALL, C).apply(params, past, z, method=TSM.decode)
    np.testing.assert_allclose(plain - no_delta, expected, atol=1e-5)

    # two agents side by side (the joint model): each block's own last two channels are its action
    two = TSM(cfg, 2 * C, agents=2)
    both = jnp.concatenate([past, past[:, ::-1]], -1)
    zero = jax.tree.map(jnp.zeros_like, two.init(jax.random.PRNGKey(0), both, both, z))
    expected = np.broadcast_to(np.asarray(both[:, -1:]), both.shape).copy()
    expected[..., C - 2:C] = expected[..., -2:] = 0.0
    np.testing.assert_allclose(two.apply(zero, both, z, method=TSM.decode), expected, atol=1e-7)


def test_kl_matches_closed_form_and_monte_carlo():
    rng = np.random.default_rng(0)
    mean, logvar = rng.normal(size=(5, 3)), rng.normal(size=(5, 3)) * 0.5
    ours = np.asarray(tsm.kl_standard_normal(jnp.asarray(mean), jnp.asarray(logvar)))
    var = np.exp(logvar)
    closed = np.sum(0.5 * (mean ** 2 + var - 1 - logvar), -1)  # per dimension: log(1/s) + (s^2 + m^2 - 1) / 2
    np.testing.assert_allclose(ours, closed, rtol=1e-5)
    x = mean + np.sqrt(var) * rng.normal(size=(200_000, 5, 3))
    log_q = -0.5 * (np.log(2 * np.pi) + logvar + (x - mean) ** 2 / var)
    log_p = -0.5 * (np.log(2 * np.pi) + x ** 2)
    mc = np.sum(np.mean(log_q - log_p, 0), -1)
    np.testing.assert_allclose(ours, mc, atol=0.02)


def test_reparameterized_gradient_matches_finite_differences():
    """The gradient of the loss (at fixed noise) against central differences, in float64."""
    with jax.enable_x64(True):
        model, params, past, future = init(batch=4)
        params = jax.tree.map(lambda x: x.astype(jnp.float64), params)
        past, future = past.astype(jnp.float64), future.astype(jnp.float64)
        key = jax.random.PRNGKey(7)
        f = jax.jit(lambda p: tsm.loss(model, p, past, future, key)[0])  # compiled once for the 40 differences
        grads = jax.grad(f)(params)
        leaves, tree = jax.tree.flatten(params)
        rng = np.random.default_rng(0)
        checked = 0
        for li, leaf in enumerate(leaves):
            for _ in range(2):
                idx = tuple(rng.integers(0, n) for n in leaf.shape)
                h = 1e-6

                def shifted(d):
                    new = list(leaves)
                    new[li] = leaf.at[idx].add(d)
                    return f(jax.tree.unflatten(tree, new))
                fd = (shifted(h) - shifted(-h)) / (2 * h)
                g = jax.tree.leaves(grads)[li][idx]
                np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-7)
                checked += 1
        assert checked >= 20  # encoder and decoder weights, so through z's reparameterization


def test_rollout_chains_segments_and_is_differentiable_in_z():
    model, params, past, _ = init(batch=1)
    z = jax.random.normal(jax.random.PRNGKey(3), (4, SMALL.latent))
    out = tsm.rollout(model, params, past[0], z, offset=(0, 1))
    assert out.shape == (4 * SMALL.horizon, C)
    # segment 2 is the decoding of segment 1 (in its own frame)
    seg1 = out[:SMALL.horizon]
    frame = tsm.offset_frame(seg1[0], (0, 1))
    seg2 = model.apply(params, (seg1 - frame)[None], z[1:2], method=TSM.decode)[0] + frame
    np.testing.assert_allclose(out[SMALL.horizon:2 * SMALL.horizon], seg2, atol=1e-5)
    # a translation of the past translates the whole prediction (positions offset per segment)
    shift = jnp.zeros(C).at[:2].set(jnp.array([0.3, -0.2]))
    moved = tsm.rollout(model, params, past[0] + shift, z, offset=(0, 1))
    np.testing.assert_allclose(moved, out + shift, atol=1e-5)
    g = jax.grad(lambda z: jnp.sum(tsm.rollout(model, params, past[0], z, (0, 1))[-1, :2]))(z)
    assert g.shape == z.shape and float(jnp.abs(g).sum()) > 0
    rolled = TSM(dataclasses.replace(SMALL, unroll=False), C)  # the chain as a loop: the same rollout
    assert SMALL.unrolled and not rolled.cfg.unrolled
    np.testing.assert_allclose(tsm.rollout(rolled, params, past[0], z, offset=(0, 1)), out, rtol=1e-5, atol=1e-6)


def test_conditional_model_lets_y_depend_on_x_and_not_the_reverse():
    from matsm.data import Segments, collect
    from matsm.models.kinds import ConditionalTSM

    data = collect("box_bumper", 4, 25, seed=0, progress=False)
    seg = Segments(data, SMALL.horizon, joint=True)
    past, future = seg.batch(jnp.arange(4))
    model = ConditionalTSM(SMALL, seg.channels)
    params = model.init(jax.random.PRNGKey(0), past, future)
    loss, terms = model.loss(params, past, future, jax.random.PRNGKey(1))
    assert set(terms) == {"recon_x", "kl_x", "recon_y", "kl_y"} and np.isfinite(float(loss))
    z = jnp.zeros((4, SMALL.latent))

    def y_pred(context):
        return model.module.apply(params["y"], past[:, :, 1], z, context, method=TSM.decode)

    context = jnp.concatenate([past[:, :, 0], future[:, :, 0]], 1)
    assert float(jnp.abs(jax.jit(jax.jacobian(y_pred))(context)).sum()) > 0, "y reacts to x"
    first = lambda p: p["params"]["decoder"]["Gated_0"]["CausalConv_0"]["Dense_0"]["kernel"].shape[0]  # noqa: E731
    assert first(params["x"]) == SMALL.kernel * seg.channels, "x's decoder reads only x's own steps"
    assert first(params["y"]) == SMALL.kernel * 2 * seg.channels, "y's reads its own and x's"
    # and a rollout of y conditioned on x's windows runs, one context window per segment
    y = tsm.rollout(model.module, params["y"], past[0, :, 1], jnp.zeros((2, SMALL.latent)), (),
                    jnp.stack([context[0], context[0]]))
    assert y.shape == (2 * SMALL.horizon, seg.channels)


@pytest.mark.parametrize("mode", ["segment", "steps"])
@pytest.mark.parametrize("agents", [1, 2])
def test_dynamics_states_follow_only_earlier_actions_and_states(mode, agents):
    """With the dynamics network, a predicted state depends on the future's actions (and,
    stepwise, states) before its step only, as physics does; actions come from z alone."""
    import dataclasses

    cfg = dataclasses.replace(SMALL, dynamics=mode)
    model = TSM(cfg, C * agents, agents)
    past, future = jax.random.normal(jax.random.PRNGKey(0), (2, 1, cfg.horizon, C * agents))
    params = model.init(jax.random.PRNGKey(1), past, future, jnp.zeros((1, cfg.latent)))
    jac = jax.jit(jax.jacobian(lambda f: model.apply(params, past, f, jnp.zeros((1, cfg.latent)))[0][0]))(future)
    jac = np.abs(np.asarray(jac[:, :, 0]))  # [H, C', H, C']
    state = [a * C + i for a in range(agents) for i in range(C - 2)]
    action = [a * C + C - 2 + i for a in range(agents) for i in range(2)]
    on_actions, on_states = jac[:, state][:, :, :, action], jac[:, state][:, :, :, state]
    t, s = np.indices((cfg.horizon, cfg.horizon))
    for dep in (on_actions, on_states):
        assert np.all(dep.sum((1, 3))[s >= t] == 0)
    assert np.all(on_actions.sum((1, 3))[s == t - 1] > 0)
    assert (on_states.sum() > 0) == (mode == "steps")


def test_decoded_states_are_what_the_dynamics_makes_of_the_decoded_actions():
    """Decoding feeds the dynamics network the decoded, clipped actions: teacher forcing on
    the decoded segment reproduces its states exactly."""
    import dataclasses

    cfg = dataclasses.replace(SMALL, dynamics="steps")
    model, params, past, future = init(cfg)
    z = 3.0 * jax.random.normal(jax.random.PRNGKey(4), (3, cfg.latent))
    out = model.apply(params, past, z, method=TSM.decode)
    states, actions = tsm.split_steps(out, 1)
    assert float(jnp.max(jnp.abs(actions))) <= 1.0
    again = model.apply(params, past, tsm.merge_steps(states, actions, 1), jnp.zeros((3, cfg.latent)))[0]
    np.testing.assert_allclose(tsm.split_steps(again, 1)[0], states, atol=1e-5)
