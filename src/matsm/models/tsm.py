"""The Temporal Segment Model (Mishra et al. 2017, as used in the paper's Section 3 and
appendix): a conditional VAE over trajectory segments.

A step of a segment is [model features of x_t, action u_t] (C channels). Shapes:
past (X-, U-) and future (X+, U+) are [B, H, C]; the latent Z is [B, l].

* Encoder Q(Z | X+, U+): dilated causal 1-D convolutions with tanh (paper: 2 layers of 32
  channels), flattened, then a dense layer to the mean and log-variance of Z.
* Decoder D(X-, U-, Z) -> (X+, U+): dilated causal convolutions over the past segment
  followed by the future's H slots (zeros: the future is what it predicts), each layer
  the gated activation tanh(W_f * s + V_f z) * sigmoid(W_g * s + V_g z) (paper: 3 layers
  of 32 channels), then a 1x1 output convolution; its outputs at the future slots are the
  prediction. With ``residual=True`` every layer becomes a residual block of two gated
  convolutions (the paper's two-robot decoder), and ``head`` adds a 1x1 convolution with
  ReLU before the output (two-robot: 128 channels). With ``delta=True`` the outputs at
  the state channels are changes from the last past step (the paper does not say; a step
  that the past determines, such as the first future position, is then near zero output
  rather than a copy through three gated layers).
* With ``dynamics`` "segment" or "steps" (ours, after Mishra et al.'s two models, which the paper merged
  into one CVAE): the decoder predicts only the actions, P(U+ | X-, U-, Z), and a second,
  deterministic network of the same causal stack without Z predicts the states from the
  past and the future's actions, P(X+ | X-, U-, U+). Training feeds it the true U+;
  decoding feeds it the decoded actions (clipped to the action space, as they are
  executed), so decoded states follow decoded actions. The loss below is then exactly the
  factored model's ELBO: the action term, the state term and the KL.
* Loss: the Gaussian negative log-likelihood with unit variance,
  0.5 ||(X+, U+) - D(X-, U-, Z)||^2 summed over the segment (the constant dropped), plus
  beta times KL(Q || N(0, I)) (paper: beta = 0.005).

The paper gives no kernel sizes or dilations; ours (kernel 3, decoder dilations 1, 3, 9)
give the decoder a receptive field of 27 steps, so every predicted step sees the whole
past segment of H = 10 (``TSMConfig.receptive_field``).

An optional ``context`` [B, 2H, Cc] (another agent's past and future steps) is appended to
the channels of the encoder's and decoder's inputs: the conditional model's
P(Y+, W+ | X+, U+) for agents whose dynamics interact. Being causal, y's prediction at a
step sees x's steps up to that one, not x's whole future segment as the paper's
P(Y+ | X+) could: y reacts to what x has done, as a physical agent would.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal, cast

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np


@dataclass(frozen=True)
class TSMConfig:
    horizon: int = 10  # H, steps per segment
    latent: int = 8  # l, size of Z (paper: 8 or 12)
    kernel: int = 3
    encoder_channels: tuple[int, ...] = (32, 32)
    encoder_dilations: tuple[int, ...] = (1, 3)
    decoder_channels: tuple[int, ...] = (32, 32, 32)
    decoder_dilations: tuple[int, ...] = (1, 3, 9)
    residual: bool = False
    head: int = 0  # channels of a 1x1 convolution before the output; 0 for none
    delta: bool = False  # predict the future's states as changes from the last past step (actions as they are)
    dynamics: Literal["none", "segment", "steps"] = "none"  # states from a dynamics network fed the actions
    dynamics_channels: tuple[int, ...] = ()  # its layers' widths (default: decoder_channels); same dilations
    beta: float = 0.005
    # Rollouts unroll their chain of segments: planning faster, compiling k times the code
    # (for runs of few decisions per compilation, such as the demo's, rolled is faster). None:
    # unrolled but with the "steps" dynamics, whose segments are already loops of H steps.
    unroll: bool | None = None

    def __post_init__(self):
        if not self.encoder_channels or not self.decoder_channels:
            raise ValueError("encoder_channels and decoder_channels need at least one layer each")
        if len(self.encoder_channels) != len(self.encoder_dilations):
            raise ValueError("encoder_channels and encoder_dilations must have the same length")
        if len(self.decoder_channels) != len(self.decoder_dilations):
            raise ValueError("decoder_channels and decoder_dilations must have the same length")
        if min(self.horizon, self.latent, self.kernel, *self.encoder_dilations, *self.decoder_dilations,
               *self.encoder_channels, *self.decoder_channels, *self.dynamics_channels) < 1 or self.head < 0:
            raise ValueError("horizon, latent, kernel, channels and dilations must be positive")
        if not 0 <= self.beta < float("inf"):
            raise ValueError(f"beta must be a finite number >= 0, got {self.beta}")
        if self.receptive_field < self.horizon + 1:
            raise ValueError(f"the decoder sees {self.receptive_field} steps; predicting a segment of "
                             f"{self.horizon} from the whole past needs at least {self.horizon + 1}")
        if self.dynamics not in ("none", "segment", "steps"):
            raise ValueError(f"unknown dynamics {self.dynamics!r}: use none, segment or steps")
        if self.dynamics != "none" and self.receptive_field < 2 * self.horizon - 1:
            raise ValueError(f"the dynamics network sees {self.receptive_field} steps; its last state needs "
                             f"the whole past and the future's actions, {2 * self.horizon - 1}")
        if self.dynamics_channels and len(self.dynamics_channels) != len(self.decoder_dilations):
            raise ValueError("dynamics_channels and decoder_dilations must have the same length")
        if self.dynamics != "none" and self.delta:
            raise ValueError("delta applies to decoded states; with dynamics the decoder predicts actions only")

    @property
    def unrolled(self) -> bool:
        """``unroll``, resolved: rolled for the "steps" dynamics, whose segments are loops of H
        steps already, so that unrolling them costs far more compile time than it saves in
        planning (BENCHMARKS.md, "compile time")."""
        return self.dynamics != "steps" if self.unroll is None else self.unroll

    @property
    def receptive_field(self) -> int:
        """Steps of input that one decoder output sees (itself included)."""
        per_layer = 2 if self.residual else 1
        return 1 + per_layer * (self.kernel - 1) * sum(self.decoder_dilations)


class CausalConv(nn.Module):
    """1-D convolution over time [B, T, C] whose output at t sees inputs t - (k-1)d .. t.

    Computed as one matrix product over the k shifted copies of the input side by side
    (XLA's CPU convolution is tens of times slower at these sizes). With ``first`` only
    the outputs at steps first .. T - 1 are computed: [B, T - first, features].
    """

    features: int
    kernel: int
    dilation: int

    @nn.compact
    def __call__(self, x, first: int = 0):
        """The convolution's outputs from step ``first`` on.

        Args:
            x: the input sequence [B, T, C].
            first: the first step whose output is computed.

        Returns:
            The outputs [B, T - first, features].
        """
        t, d = x.shape[1], self.dilation
        padded = jnp.pad(x, ((0, 0), ((self.kernel - 1) * d, 0), (0, 0)))
        taps = [padded[:, first + j * d: j * d + t] for j in range(self.kernel)]
        return nn.Dense(self.features)(jnp.concatenate(taps, -1))


class Gated(nn.Module):
    """tanh(W_f * s + V_f z) * sigmoid(W_g * s + V_g z), both halves from one convolution
    (without the V z terms when z is None); outputs from step ``first`` on."""

    features: int
    kernel: int
    dilation: int

    @nn.compact
    def __call__(self, s, z, first: int = 0):
        """The gated activation of a causal convolution of ``s``, conditioned on ``z``.

        Args:
            s: the input sequence [B, T, C].
            z: the latent [B, l] (V_f z and V_g z, the same at every step), or None.
            first: the first step whose output is computed.

        Returns:
            The outputs [B, T - first, features].
        """
        h = CausalConv(2 * self.features, self.kernel, self.dilation)(s, first)
        if z is not None:
            h = h + nn.Dense(2 * self.features, use_bias=False)(z)[:, None, :]
        f, g = jnp.split(h, 2, axis=-1)
        return jnp.tanh(f) * jax.nn.sigmoid(g)


class Encoder(nn.Module):
    cfg: TSMConfig

    @nn.compact
    def __call__(self, future, context=None):
        """Q(Z | X+, U+): the posterior's statistics from a future segment.

        Args:
            future: the future segment [B, H, C].
            context: another agent's steps over the same segment [B, H, Cc], appended to the channels, or None.

        Returns:
            (mean, logvar) of Z, each [B, l].
        """
        h = future if context is None else jnp.concatenate([future, context], -1)
        for ch, d in zip(self.cfg.encoder_channels, self.cfg.encoder_dilations):
            h = jnp.tanh(CausalConv(ch, self.cfg.kernel, d)(h))
        stats = nn.Dense(2 * self.cfg.latent)(h.reshape(h.shape[0], -1))
        mean, logvar = jnp.split(stats, 2, axis=-1)
        return mean, logvar


class Decoder(nn.Module):
    cfg: TSMConfig
    channels: int  # C, what it predicts per step
    agents: int = 1  # the channels are this many agents' blocks side by side, each ending in its action
    action_dim: int = 2  # the size of an agent's action: the last channels of its block

    def __call__(self, past, z, context=None):
        """D(X-, U-, Z): the future segment predicted from the past and the latent.

        Args:
            past: the past segment [B, H, C].
            z: the latent [B, l].
            context: another agent's past and future steps [B, 2H, Cc], appended to the channels, or None.

        Returns:
            The predicted future [B, H, C] (with ``delta``, its states as the last past step's plus the outputs).
        """
        seq = jnp.concatenate([past, jnp.zeros_like(past)], axis=1)
        if context is not None:
            seq = jnp.concatenate([seq, context], -1)
        pred = self.stack(seq, z, past.shape[1])
        if self.cfg.delta:  # the last channels of each agent's block are its action
            last = past[:, -1:].reshape(*past.shape[:1], 1, self.agents, -1).at[..., -self.action_dim:].set(0.0)
            pred = pred + last.reshape(past[:, -1:].shape)
        return pred

    @nn.compact
    def stack(self, seq, z, first: int = 0, feed=None):
        """The causal stack over a sequence [B, T, C (+ Cc)] -> its outputs at steps first ..
        T - 1, [B, T - first, C]: the output at step t depends on the inputs at steps
        t - receptive_field + 1 .. t only. Every layer computes only the steps that those
        outputs see (``needs``).

        With ``feed = (fn, carry, xs)`` (generation, WaveNet's fast form): ``seq`` holds the
        known first T steps, and one output is generated per element of ``xs`` (leading axis:
        the steps), at steps T - 1, T, ...; after each, fn(carry, output [B, C], x) -> (carry,
        the input at its next step [B, C (+ Cc)], y), and the stack returns the ys [B, steps, ...].
        Each layer computes one new step per output from a cache of the inputs its kernel
        sees, where rerunning the stack over the whole sequence for every output would compute
        all of them; one ``lax.scan`` over the steps, so that tracing and compiling it do not
        grow with them. (Its modules must already hold their parameters: generation is not
        for ``init``.)

        Args:
            seq: the sequence [B, T, C (+ Cc)]; with ``feed``, its known first T steps.
            z: the latent [B, l] every gated layer adds, or None (the dynamics network).
            first: the first step whose output is returned (without ``feed``).
            feed: None, or (fn, carry, xs) to generate step by step.

        Returns:
            The outputs at steps first .. T - 1 [B, T - first, C]; with ``feed``, the ys [B, steps, ...].
        """
        k, width = self.cfg.kernel, seq.shape[-1]
        blocks: list[tuple[int, nn.Dense | None, Gated, Gated | None]] = []
        for ch, d in zip(self.cfg.decoder_channels, self.cfg.decoder_dilations):
            if self.cfg.residual:  # (outer, inner) in the modules' order of creation, which names them
                skip = None if width == ch else nn.Dense(ch, use_bias=False)
                blocks.append((d, skip, Gated(ch, k, d), Gated(ch, k, d)))
            else:
                blocks.append((d, None, Gated(ch, k, d), None))
            width = ch
        head, out = nn.Dense(self.cfg.head) if self.cfg.head else None, nn.Dense(self.channels)

        def output(h):
            return out(nn.relu(head(h)) if head else h)
        if feed is None:
            return output(self.layers(blocks, seq, z, first))
        fn, carry, xs = feed
        inputs: list = []  # every convolution's inputs over seq[:, :-1]
        self.layers(blocks, seq[:, :-1], z, 0, inputs)
        convs = [m for _, _, outer, inner in blocks for m in ((outer,) if inner is None else (inner, outer))]
        # each convolution's last (k - 1) d inputs; zeros before the sequence, as its own padding
        cache = [jnp.pad(x, ((0, 0), ((k - 1) * m.dilation, 0), (0, 0)))[:, x.shape[1]:]
                 for x, m in zip(inputs, convs)]

        def generate(state, x):
            cache, h, carry = state
            new = []

            def conv(c, x):  # convolution c's output at the new step x, from the steps its kernel sees
                window = jnp.concatenate([cache[c], x], 1)
                new.append(window[:, 1:])
                return convs[c](window, z, window.shape[1] - 1)
            c = 0
            for _, skip, _outer, inner in blocks:
                if inner is None:
                    h, c = conv(c, h), c + 1
                else:
                    mid = conv(c, h)
                    h, c = (h if skip is None else skip(h)) + conv(c + 1, mid), c + 2
            carry, nxt, y = fn(carry, output(h)[:, 0], x)
            return (new, nxt[:, None], carry), y

        _, ys = jax.lax.scan(generate, (cache, seq[:, -1:], carry), xs)
        return jnp.moveaxis(ys, 0, 1)

    def layers(self, blocks, seq, z, first: int, cache: list | None = None):
        """The gated layers over seq (outputs from step ``first`` on); ``cache`` collects each
        convolution's input.

        Args:
            blocks: the layers, (dilation, skip projection or None, outer Gated, inner Gated or None) each.
            seq: the input sequence [B, T, C (+ Cc)].
            z: the latent [B, l], or None.
            first: the first step whose output is computed.
            cache: a list to append every convolution's input to (in the modules' order), or None.

        Returns:
            The last layer's outputs [B, T - first, width].
        """
        k, at, h = self.cfg.kernel, 0, seq  # h: the current layer's input at steps at .. T - 1
        conv_inputs = [] if cache is None else cache
        for (d, skip, outer, inner), start in zip(blocks, self.needs(first)):
            if inner is None:
                conv_inputs.append(h)
                h = outer(h, z, start - at)
            else:
                mid = max(0, start - (k - 1) * d)  # the inner convolution's first step
                s = h[:, start - at:]
                inner_out = inner(h, z, mid - at)
                conv_inputs += [h, inner_out]
                h = (s if skip is None else skip(s)) + outer(inner_out, z, start - mid)
            at = start
        return h

    def needs(self, first: int) -> list[int]:
        """The first step each layer's output must have for the stack's outputs from ``first`` on.

        Args:
            first: the first step of the stack's outputs.

        Returns:
            One first step per layer, the last layer's being ``first``.
        """
        starts, k = [first], self.cfg.kernel
        for d in reversed(self.cfg.decoder_dilations[1:]):
            starts.insert(0, max(0, starts[0] - (2 if self.cfg.residual else 1) * (k - 1) * d))
        return starts


class Dynamics(Decoder):
    """P(X+ | X-, U-, U+): the decoder's causal stack without Z, over the past followed by
    the future's steps. The output at step t - 1, which sees the past and the steps before
    t, as physics does, is the change of state from step t - 1 to t. Two ways to see the
    future (``TSMConfig.dynamics``):

    * ``"segment"``: its states zeroed, only its actions given; all H states in one pass,
      the past's last state plus the running sum of the changes (each state's change from
      the past's last one instead gives physically worse segments: docs, "Models").
    * ``"steps"``: its states too, each predicted state fed back before the next (decoding
      generates step by step from the layers' cache; training feeds the true states,
      teacher forcing). A state then sees
      where the agent is relative to the wall at every step, as the single-step model
      does; the segment form must infer it from the past and the actions.
    """

    mode: str = "segment"

    def __call__(self, past, actions, context=None, states=None):
        """P(X+ | X-, U-, U+): the future's states that the past and the future's actions lead to.

        Args:
            past: the past segment [B, H, A * (F + U)].
            actions: the future's actions [B, H, A * U].
            context: another agent's past and future steps [B, 2H, Cc], or None.
            states: the true future states [B, H, A * F], for teacher forcing ("steps" only), or None:
                generated step by step.

        Returns:
            The future's states [B, H, A * F].
        """
        b, h = past.shape[:2]
        last = split_steps(past[:, -1:], self.agents, self.action_dim)[0]

        def run(future_states):
            seq = jnp.concatenate([past, merge_steps(future_states, actions, self.agents, self.action_dim)], axis=1)
            if context is not None:
                seq = jnp.concatenate([seq, context], -1)
            return self.stack(seq, None, h - 1)[:, :h]

        if self.mode == "segment":
            return last + jnp.cumsum(run(jnp.zeros((b, h, self.channels))), axis=1)
        if states is not None:
            return jnp.concatenate([last, states[:, :-1]], 1) + run(states)

        def feed(state, change, x):  # the output at step h - 1 + t is state t's change; state t enters at h + t
            state = state + change
            step = merge_steps(state, x[0], self.agents, self.action_dim)
            return state, step if context is None else jnp.concatenate([step, x[1]], -1), state

        seq = past if context is None else jnp.concatenate([past, context[:, :h]], -1)
        xs = (jnp.moveaxis(actions, 1, 0), None if context is None else jnp.moveaxis(context[:, h:], 1, 0))
        return self.stack(seq, None, feed=(feed, last[:, 0], xs))


def split_steps(steps, agents: int, action_dim: int = 2):
    """Steps -> their states and their actions, every agent's side by side.

    Args:
        steps: the steps [..., A * (F + U)], each agent's block ending in its action.
        agents: A.
        action_dim: U, the size of an agent's action.

    Returns:
        (states [..., A * F], actions [..., A * U]).
    """
    per = steps.reshape(*steps.shape[:-1], agents, -1)
    lead, u = steps.shape[:-1], action_dim
    return per[..., :-u].reshape(*lead, -1), per[..., -u:].reshape(*lead, -1)


def merge_steps(states, actions, agents: int, action_dim: int = 2):
    """The inverse of ``split_steps``.

    Args:
        states: the states [..., A * F].
        actions: the actions [..., A * U].
        agents: A.
        action_dim: U, the size of an agent's action.

    Returns:
        The steps [..., A * (F + U)], each agent's block its states then its action.
    """
    lead = states.shape[:-1]
    per = jnp.concatenate([states.reshape(*lead, agents, -1), actions.reshape(*lead, agents, action_dim)], -1)
    return per.reshape(*lead, -1)


class TSM(nn.Module):
    cfg: TSMConfig
    channels: int
    agents: int = 1  # of the joint model: its steps hold every agent's channels
    action_dim: int = 2  # U, the size of an agent's action

    def setup(self):
        """The encoder and the decoder; with ``dynamics``, a decoder of the actions and the dynamics network."""
        self.encoder = Encoder(self.cfg)
        if self.cfg.dynamics != "none":
            u = self.action_dim * self.agents
            self.decoder = Decoder(self.cfg, u, self.agents, self.action_dim)
            wide = replace(self.cfg, decoder_channels=self.cfg.dynamics_channels or self.cfg.decoder_channels)
            self.dynamics = Dynamics(wide, self.channels - u, self.agents, self.action_dim, self.cfg.dynamics)
        else:
            self.decoder = Decoder(self.cfg, self.channels, self.agents, self.action_dim)

    def __call__(self, past, future, eps, context=None):
        """Reconstruct the future through Q and D with z = mean + std * eps. With ``dynamics`` the
        predicted states follow the true future actions (teacher forcing).

        Args:
            past: the past segment [B, H, C].
            future: the future segment [B, H, C].
            eps: standard normal noise [B, l].
            context: another agent's past and future steps [B, 2H, Cc] (the encoder sees the future half),
                or None.

        Returns:
            (prediction [B, H, C], mean [B, l], logvar [B, l]).
        """
        mean, logvar = self.encode(future, None if context is None else context[:, past.shape[1]:])
        z = mean + jnp.exp(0.5 * logvar) * eps
        if self.cfg.dynamics == "none":
            return self.decode(past, z, context), mean, logvar
        actions = self.decoder(past, z, context)
        states, true_actions = split_steps(future, self.agents, self.action_dim)
        return merge_steps(self.dynamics(past, true_actions, context, states), actions, self.agents,
                           self.action_dim), mean, logvar

    def encode(self, future, context=None):
        """Q(Z | X+, U+), the encoder.

        Args:
            future: the future segment [B, H, C].
            context: another agent's future steps [B, H, Cc], or None.

        Returns:
            (mean, logvar) of Z, each [B, l].
        """
        return self.encoder(future, context)

    def decode(self, past, z, context=None, residual=None):
        """The decoded future; with ``dynamics``, the states that the decoded actions (clipped
        to [-1, 1]) lead to.

        Args:
            past: the past segment [B, H, C].
            z: the latent [B, l].
            context: another agent's past and future steps [B, 2H, Cc], or None.
            residual: [B, H, A * U], added to the decoded actions first (a planner's per-step action
                residual: the states follow it; the sum clipped to [-1, 1]), or None. Used only with ``dynamics``.

        Returns:
            The decoded future [B, H, C].
        """
        if self.cfg.dynamics == "none":
            return self.decoder(past, z, context)
        actions = self.decode_actions(past, z, context)
        if residual is not None:
            actions = jnp.clip(actions + residual, -1.0, 1.0)
        return merge_steps(self.dynamics(past, actions, context), actions, self.agents, self.action_dim)

    def decode_actions(self, past, z, context=None):
        """The decoded future's actions only, every agent's side by side.

        Args:
            past: the past segment [B, H, C].
            z: the latent [B, l].
            context: another agent's past and future steps [B, 2H, Cc], or None.

        Returns:
            The actions [B, H, A * U] (with ``dynamics``, clipped to [-1, 1]).
        """
        if self.cfg.dynamics == "none":
            return split_steps(self.decoder(past, z, context), self.agents, self.action_dim)[1]
        return jnp.clip(self.decoder(past, z, context), -1.0, 1.0)


def kl_standard_normal(mean, logvar):
    """KL(N(mean, exp(logvar)) || N(0, I)), summed over the last axis.

    Args:
        mean: the posterior's means [..., l].
        logvar: its log-variances [..., l].

    Returns:
        The KL divergences [...], in nats.
    """
    return 0.5 * jnp.sum(jnp.square(mean) + jnp.exp(logvar) - 1.0 - logvar, axis=-1)


def elbo_terms(model: TSM, params, past, future, eps, context=None):
    """Batch means of the two ELBO terms, recon = 0.5 ||future - D(past, z)||^2 with
    z = mean + std * eps ~ Q(Z | future) (reparameterized) and kl = KL(Q || N(0, I)); and z.

    Args:
        model: the TSM module.
        params: its parameters.
        past: the past segments [B, H, C].
        future: the future segments [B, H, C].
        eps: standard normal noise [B, l].
        context: other agents' past and future steps [B, 2H, Cc], or None.

    Returns:
        ({"recon", "kl"}, scalars; the posterior sample z [B, l]).
    """
    pred, mean, logvar = cast(tuple, model.apply(params, past, future, eps, context))
    recon = 0.5 * jnp.sum(jnp.square(pred - future), axis=(1, 2))
    z = mean + jnp.exp(0.5 * logvar) * eps
    return {"recon": jnp.mean(recon), "kl": jnp.mean(kl_standard_normal(mean, logvar))}, z


def loss(model: TSM, params, past, future, key, context=None):
    """recon + beta * kl, and the terms.

    Args:
        model: the TSM module (its ``cfg.beta`` and ``cfg.latent``).
        params: its parameters.
        past: the past segments [B, H, C].
        future: the future segments [B, H, C].
        key: the PRNG key of the reparameterization noise.
        context: other agents' past and future steps [B, 2H, Cc], or None.

    Returns:
        (the scalar loss; {"recon", "kl"}, the terms' batch means).
    """
    eps = jax.random.normal(key, (past.shape[0], model.cfg.latent), past.dtype)
    terms, _ = elbo_terms(model, params, past, future, eps, context)
    return terms["recon"] + model.cfg.beta * terms["kl"], terms


def offset_frame(step, offset: tuple[int, ...]):
    """The segment frame of a window starting at ``step``: its position features, zeros
    elsewhere. Subtract it to enter the frame, add it to leave.

    Args:
        step: the window's first step [..., C].
        offset: the indices of the position features (the spec's ``offset_features``).

    Returns:
        The frame [..., C].
    """
    kept = np.isin(np.arange(step.shape[-1]), offset)  # a select, not a scatter: one fused kernel
    return jnp.where(kept, step, 0.0)


def in_frame(decode, past, offset: tuple[int, ...]):
    """Decode in the frame of ``past`` (positions offset by its first step's, as in training)
    and move the prediction back: decode(past in its frame) + the frame.

    Args:
        decode: the past in its frame [H, ...] -> the predicted future [H, ...].
        past: the past segment [H, ...], in the environment's coordinates.
        offset: the indices of the position features.

    Returns:
        The predicted future [H, ...], in the environment's coordinates.
    """
    frame = offset_frame(past[0], offset)
    return decode(past - frame) + frame


def chain(decode, past, xs, offset: tuple[int, ...], unroll: bool = True):
    """k segments, each decoded in its own past's frame and becoming the next past; one
    ``lax.scan``.

    Args:
        decode: (past in its frame [H, ...], x_i) -> the predicted segment [H, ...].
        past: the first past segment [H, ...], in the environment's coordinates.
        xs: each segment's input x_i (a latent, say), a pytree with leading axis k.
        offset: the indices of the position features.
        unroll: whether to unroll the scan (``TSMConfig.unroll``).

    Returns:
        The k segments one after another, [k * H, ...].
    """
    def body(past, x):
        pred = in_frame(lambda p: decode(p, x), past, offset)
        return pred, pred

    _, segments = jax.lax.scan(body, past, xs, unroll=unroll)
    return segments.reshape(-1, *past.shape[1:])


def rollout(model: TSM, params, past, z, offset: tuple[int, ...] = (), context=None, residual=None):
    """k segments of a TSM from k latents (``chain``), differentiable in z.

    Args:
        model: the TSM module.
        params: its parameters.
        past: the past segment [H, C], in the environment's coordinates.
        z: the segments' latents [k, l].
        offset: the indices of the position features.
        context: the conditional model's: [k, 2H, Cc], the other agent's (past, future) windows, each
            already in the frame the training windows used (its own positions offset by its first step:
            ``offset_frame``); or None.
        residual: [k H, U], added to the decoded actions (``TSM.decode``), or None.

    Returns:
        The predicted steps [k * H, C].
    """
    def decode(past, xs):
        z_i, ctx, du = xs
        return model.apply(params, past[None], z_i[None], None if ctx is None else ctx[None],
                           None if du is None else du[None], method=TSM.decode)[0]

    du = None if residual is None else residual.reshape(z.shape[0], -1, residual.shape[-1])
    return chain(decode, past, (z, context, du), offset, model.cfg.unrolled)
