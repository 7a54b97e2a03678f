"""NetAIF's network: params and state as pytree dataclasses, and Algorithm 1's pure step.

Shapes are for one network; every function vmaps over a leading batch axis B unchanged.
Numeric hyperparameters (threshold, scales, gains) live in `NetworkParams` as arrays, so a
sweep can vmap over them; categorical choices (`Choices`) are static and pick the program.
This module must stay free of env knowledge: its input is an error vector, its output a
motor command in [-1, 1].
"""

from __future__ import annotations

from typing import NamedTuple, Tuple

import jax
import jax.numpy as jnp
from flax import struct

from netaif_jax.config import NetworkConfig
from netaif_jax.topology import Topology


class Choices(NamedTuple):
    """The static (program-defining) options of a NetworkConfig."""

    signal_rule: str
    weight_distribution: str
    output_mapping: str
    essential_test: str
    uniselector_positions: int
    redraws: str = "on"           # NetworkConfig.redraws: which of Algorithm 1's redraws run

    @classmethod
    def of(cls, config: NetworkConfig) -> "Choices":
        return cls(config.signal_rule, config.weight_distribution, config.output_mapping,
                   config.essential_test, config.uniselector_positions, config.redraws)


@struct.dataclass
class NetworkParams:
    """Fixed during a run. Masks: mask_ih [I, H], mask_hh [H, H], mask_ho [H, O] (0/1)."""

    mask_ih: jax.Array
    mask_hh: jax.Array
    mask_ho: jax.Array
    threshold: jax.Array          # []
    weight_scale: jax.Array       # []
    output_gain: jax.Array        # []
    command_limit: jax.Array      # [] bound on |motor command| (clip and tanh mappings)
    hidden_clip: jax.Array        # [] (0: unbounded)
    test_interval: jax.Array      # [] int32
    essential_interval: jax.Array  # [] int32
    essential_shrink: jax.Array   # []
    essential_floor: jax.Array    # []
    essential_patience: jax.Array  # [] int32
    essential_growth: jax.Array   # [] (0: the every-iteration growth test is off)
    essential_shrink_max: jax.Array  # [] cap on the progress an interval test asks for (0: none)
    essential_smoothing: jax.Array  # [] EMA factor of the error the essential tests read (0: the raw error)
    essential_noise_margin: jax.Array  # [] k: |error| within k x its noise sd counts as noise (0: off)
    essential_noise_rate: jax.Array  # [] EMA rate of the noise-variance estimate (1 / essential_noise_window)
    uniselector_table: jax.Array  # [U] values a uniselector steps through


@struct.dataclass
class NetworkState:
    """Everything that changes: the weights themselves (redrawn by resets), signals, clocks."""

    w_ih: jax.Array               # [I, H]
    w_hh: jax.Array               # [H, H]
    w_ho: jax.Array               # [H, O]
    position_ih: jax.Array        # int32, uniselector positions (unused by other distributions)
    position_hh: jax.Array
    position_ho: jax.Array
    refractory_ih: jax.Array      # int32 iterations until a weight may be tested again
    refractory_hh: jax.Array
    refractory_ho: jax.Array
    hidden: jax.Array             # [H] hidden signals of the previous iteration
    output: jax.Array             # [O] outputs of the previous iteration
    essential_reference: jax.Array  # [I] |error| at the last essential-variable check
    essential_strikes: jax.Array  # [I] int32, essential tests failed in a row per channel
    essential_best: jax.Array     # [I] smallest |error| per channel since its last essential redraw
    essential_smoothed: jax.Array  # [I] the smoothed error the essential tests read (essential_smoothing)
    error_previous: jax.Array     # [I] the raw error of the last two iterations, for the noise estimate
    error_before_previous: jax.Array  # [I]
    noise_variance: jax.Array     # [I] running estimate of each error channel's white-noise variance
    iteration: jax.Array          # [] int32
    key: jax.Array                # this network's own PRNG key; step t uses fold_in(key, t)
    resets_total: jax.Array       # [] int32, weights redrawn so far
    resets_last: jax.Array        # [] int32, weights redrawn at the last iteration


def make_params(config: NetworkConfig, topology: Topology, key: jax.Array) -> NetworkParams:
    """Params of one network; `key` only draws the uniselector table."""
    table = jax.random.uniform(key, (config.uniselector_positions,), minval=-config.weight_scale,
                               maxval=config.weight_scale)
    f32 = lambda v: jnp.asarray(v, jnp.float32)
    return NetworkParams(
        mask_ih=jnp.asarray(topology.input_hidden), mask_hh=jnp.asarray(topology.hidden_hidden),
        mask_ho=jnp.asarray(topology.hidden_output), threshold=f32(config.threshold),
        weight_scale=f32(config.weight_scale), output_gain=f32(config.output_gain),
        command_limit=f32(config.command_limit),
        hidden_clip=f32(config.hidden_clip), test_interval=jnp.asarray(config.test_interval, jnp.int32),
        essential_interval=jnp.asarray(config.essential_interval, jnp.int32),
        essential_shrink=f32(config.essential_shrink), essential_floor=f32(config.essential_floor),
        essential_patience=jnp.asarray(config.essential_patience, jnp.int32),
        essential_growth=f32(config.essential_growth), essential_shrink_max=f32(config.essential_shrink_max),
        essential_smoothing=f32(config.essential_smoothing), essential_noise_margin=f32(config.essential_noise_margin),
        essential_noise_rate=f32(1.0 / config.essential_noise_window),
        uniselector_table=table)


def new_weight_value(key: jax.Array, shape: Tuple[int, ...], params: NetworkParams,
                     positions: jax.Array, choices: Choices) -> Tuple[jax.Array, jax.Array]:
    """Candidate new weights of `shape` (and the uniselector positions they come from).

    uniform: U(-s, s); gaussian: N(0, s^2); uniselector: each weight steps to the next
    position of its network's fixed random table (Ashby's stepping switch).
    """
    if choices.weight_distribution == "uniform":
        value = jax.random.uniform(key, shape, minval=-1.0, maxval=1.0) * params.weight_scale
        return value, positions
    if choices.weight_distribution == "gaussian":
        return jax.random.normal(key, shape) * params.weight_scale, positions
    positions = (positions + 1) % choices.uniselector_positions
    return params.uniselector_table[positions], positions


def init_state(params: NetworkParams, key: jax.Array, choices: Choices) -> NetworkState:
    """Initial weights from new_weight_value (masked), zero signals."""
    k_ih, k_hh, k_ho, k_pos, k_run = jax.random.split(key, 5)
    shapes = (params.mask_ih.shape, params.mask_hh.shape, params.mask_ho.shape)
    pos_keys = jax.random.split(k_pos, 3)
    positions = [jax.random.randint(k, s, 0, choices.uniselector_positions, dtype=jnp.int32)
                 for k, s in zip(pos_keys, shapes)]
    weights = []
    for k, mask, pos in zip((k_ih, k_hh, k_ho), (params.mask_ih, params.mask_hh, params.mask_ho), positions):
        value, _ = new_weight_value(k, mask.shape, params, pos, choices)
        weights.append(value * mask)
    n_in, n_hidden = params.mask_ih.shape
    n_out = params.mask_ho.shape[1]
    zeros_int = lambda s: jnp.zeros(s, jnp.int32)
    return NetworkState(
        w_ih=weights[0], w_hh=weights[1], w_ho=weights[2],
        position_ih=positions[0], position_hh=positions[1], position_ho=positions[2],
        refractory_ih=zeros_int(shapes[0]), refractory_hh=zeros_int(shapes[1]),
        refractory_ho=zeros_int(shapes[2]),
        hidden=jnp.zeros(n_hidden), output=jnp.zeros(n_out), essential_reference=jnp.zeros(n_in),
        essential_strikes=zeros_int(n_in), essential_best=jnp.full(n_in, jnp.inf),
        essential_smoothed=jnp.zeros(n_in), error_previous=jnp.zeros(n_in), error_before_previous=jnp.zeros(n_in),
        noise_variance=jnp.zeros(n_in), iteration=jnp.zeros((), jnp.int32), key=k_run,
        resets_total=jnp.zeros((), jnp.int32), resets_last=jnp.zeros((), jnp.int32))


def associated_signals(state: NetworkState, inputs: jax.Array, choices: Choices):
    """|signal| associated with every weight, per the signal rule: ([I,H], [H,H], [H,O]).

    Signals are those available before this iteration's forward pass (Algorithm 1 resets
    weights first): the current inputs, and the hidden and output signals of the last step.
    """
    hidden, output = state.hidden, state.output
    if choices.signal_rule == "carried":
        return (jnp.abs(inputs[:, None] * state.w_ih), jnp.abs(hidden[:, None] * state.w_hh),
                jnp.abs(hidden[:, None] * state.w_ho))
    if choices.signal_rule == "presynaptic":
        return (jnp.broadcast_to(jnp.abs(inputs)[:, None], state.w_ih.shape),
                jnp.broadcast_to(jnp.abs(hidden)[:, None], state.w_hh.shape),
                jnp.broadcast_to(jnp.abs(hidden)[:, None], state.w_ho.shape))
    return (jnp.broadcast_to(jnp.abs(hidden)[None, :], state.w_ih.shape),
            jnp.broadcast_to(jnp.abs(hidden)[None, :], state.w_hh.shape),
            jnp.broadcast_to(jnp.abs(output)[None, :], state.w_ho.shape))


def _kept_level(params: NetworkParams, reference: jax.Array) -> jax.Array:
    """|error| an interval test must get under: (1 - shrink) x reference, or, with the cap on,
    reference - min(shrink x reference, essential_shrink_max) (written so the cap off is the
    same float as before)."""
    level = (1.0 - params.essential_shrink) * reference
    return jnp.where(params.essential_shrink_max > 0,
                     jnp.maximum(level, reference - params.essential_shrink_max), level)


class EssentialNoise(NamedTuple):
    """What the essential tests read this iteration, and the state that carries it."""

    tested: jax.Array             # [I] the error the tests read: raw, or smoothed
    margin: jax.Array             # [I] k x the tested error's noise sd (zeros when the margin is off)
    smoothed: jax.Array           # [I] new NetworkState.essential_smoothed
    noise_variance: jax.Array     # [I] new NetworkState.noise_variance


def essential_noise(params: NetworkParams, state: NetworkState, inputs: jax.Array) -> EssentialNoise:
    """The error the essential tests read, and the noise margin they allow it.

    Ashby's essential-variable test asks whether an error has shrunk (or grown); on a noisy
    error it answers with the noise, and redraws a working network. Two options, both off at 0:
    - essential_smoothing alpha: the tests read s_t = alpha s_(t-1) + (1 - alpha) e_t (from
      e_0), the error's slow part;
    - essential_noise_margin k: each channel's white-noise sd is estimated online from the
      raw error's second differences (var(e_t - 2 e_(t-1) + e_(t-2)) = 6 sd^2 for white
      noise, which a smooth trend barely moves), scaled to the tested error (the EMA passes
      sqrt((1 - alpha) / (1 + alpha)) of it), and a test fails only by more than k x that sd.
    With both at 0 the tests read exactly the raw error with no margin (the same floats).
    """
    alpha = params.essential_smoothing
    # Off, the state stays exactly the raw error and zero (no rounding of its own to differ).
    smoothed = jnp.where((state.iteration == 0) | (alpha <= 0), inputs,
                         alpha * state.essential_smoothed + (1.0 - alpha) * inputs)
    second_difference = inputs - 2.0 * state.error_previous + state.error_before_previous
    variance = jnp.where((state.iteration >= 2) & (params.essential_noise_margin > 0),
                         state.noise_variance + params.essential_noise_rate * (
                             second_difference ** 2 / 6.0 - state.noise_variance),
                         state.noise_variance)
    passed = jnp.sqrt((1.0 - alpha) / (1.0 + alpha))
    margin = jnp.where(params.essential_noise_margin > 0,
                       params.essential_noise_margin * passed * jnp.sqrt(variance), 0.0)
    tested = jnp.where(alpha > 0, smoothed, inputs)
    return EssentialNoise(tested, margin, smoothed, variance)


def _essential_redraw(params: NetworkParams, state: NetworkState, noise: EssentialNoise,
                      choices: Choices):
    """Ashby's essential-variable test: which weights to redraw now ([I,H], [H,H], [H,O] bools),
    the new reference [I], strike counts [I] and best |error| since each channel's redraw [I].
    The tests read noise.tested and fail only by more than noise.margin (essential_noise)."""
    n_in, n_hidden = params.mask_ih.shape
    n_out = params.mask_ho.shape[1]
    due = (state.iteration > 0) & (state.iteration % params.essential_interval == 0)
    inputs = noise.tested
    magnitude = jnp.abs(inputs)
    if choices.essential_test == "none":
        no = jnp.zeros((), bool)
        return (jnp.broadcast_to(no, (n_in, n_hidden)), jnp.broadcast_to(no, (n_hidden, n_hidden)),
                jnp.broadcast_to(no, (n_hidden, n_out))), state.essential_reference, state.essential_strikes, \
            state.essential_best
    reference = jnp.where(due, magnitude, state.essential_reference)
    if choices.essential_test == "network":
        margin = jnp.linalg.norm(noise.margin)
    else:
        margin = noise.margin                                                # [I]
    floor = jnp.maximum(params.essential_floor, margin)   # = essential_floor with the margin off
    if choices.essential_test == "network":
        norm = jnp.linalg.norm(inputs)
        failed = (norm > floor) & (norm > _kept_level(params, jnp.linalg.norm(state.essential_reference)) + margin)
        failed = jnp.broadcast_to(failed, (n_in,))
    else:
        failed = (magnitude > floor) & (
            magnitude > _kept_level(params, state.essential_reference) + margin)     # [I]
    # A test that passes clears the strikes; a redraw starts the count again.
    strikes = jnp.where(due, jnp.where(failed, state.essential_strikes + 1, 0), state.essential_strikes)
    bad = due & (strikes >= params.essential_patience)
    # The every-iteration growth bound (essential_growth > 0), against the best since the last redraw.
    if choices.essential_test == "network":
        size, best = jnp.broadcast_to(jnp.linalg.norm(inputs), (n_in,)), state.essential_best
    else:
        size, best = magnitude, state.essential_best
    grew = (params.essential_growth > 0) & (size > floor) & (
        size > (1.0 + params.essential_growth) * best + margin)
    bad = bad | grew
    strikes = jnp.where(bad, 0, strikes)
    best = jnp.where(bad, size, jnp.minimum(best, size))
    if choices.essential_test == "network":
        bad_all = bad[0]
        return (jnp.broadcast_to(bad_all, (n_in, n_hidden)), jnp.broadcast_to(bad_all, (n_hidden, n_hidden)),
                jnp.broadcast_to(bad_all, (n_hidden, n_out))), reference, strikes, best
    # "channel": error input i is the desired change of motor command i.
    bad_out = jnp.zeros(n_out, bool).at[:min(n_in, n_out)].set(bad[:min(n_in, n_out)])
    return (jnp.broadcast_to(bad[:, None], (n_in, n_hidden)), jnp.zeros((n_hidden, n_hidden), bool),
            jnp.broadcast_to(bad_out[None, :], (n_hidden, n_out))), reference, strikes, best


class Candidates(NamedTuple):
    """One iteration's candidate redraws: a value (and uniselector position) for every weight.

    Shapes as the weights: [I, H], [H, H], [H, O]. Only the entries that reset are used.
    """

    w_ih: jax.Array
    w_hh: jax.Array
    w_ho: jax.Array
    position_ih: jax.Array
    position_hh: jax.Array
    position_ho: jax.Array


def draw_candidates(params: NetworkParams, state: NetworkState, choices: Choices) -> Candidates:
    """The random half of an iteration: candidates from fold_in(state.key, state.iteration)."""
    key = jax.random.fold_in(state.key, state.iteration)
    k_ih, k_hh, k_ho = jax.random.split(key, 3)
    drawn_ih = new_weight_value(k_ih, state.w_ih.shape, params, state.position_ih, choices)
    drawn_ho = new_weight_value(k_ho, state.w_ho.shape, params, state.position_ho, choices)
    # A network without hidden feedback (mask_hh all zero) never uses its [H, H] candidates:
    # a weight resets only where its mask is 1. Skip drawing them then (half of all draws at
    # the default width). Where the masks are shared by the batch (one run) the predicate is
    # one boolean and lax.cond stays a branch under vmap; in a sweep (per-env masks) it
    # becomes a select of both, as before. Either way the results are the same.
    drawn_hh = jax.lax.cond(jnp.any(params.mask_hh > 0),
                            lambda: new_weight_value(k_hh, state.w_hh.shape, params, state.position_hh, choices),
                            lambda: (jnp.zeros_like(state.w_hh), state.position_hh))
    return Candidates(drawn_ih[0], drawn_hh[0], drawn_ho[0], drawn_ih[1], drawn_hh[1], drawn_ho[1])


def step(params: NetworkParams, state: NetworkState, prediction_error: jax.Array,
         choices: Choices) -> Tuple[NetworkState, jax.Array]:
    """One iteration of Algorithm 1. prediction_error: [I]. Returns (new state, motor command [O]).

    = apply(params, state, prediction_error, draw_candidates(params, state, choices), choices).
    With redraws "off" nothing is drawn: a frozen network spends nothing on candidates.
    """
    if choices.redraws == "off":
        unused = Candidates(state.w_ih, state.w_hh, state.w_ho, state.position_ih, state.position_hh,
                            state.position_ho)
        return apply(params, state, prediction_error, unused, choices)
    return apply(params, state, prediction_error, draw_candidates(params, state, choices), choices)


def apply(params: NetworkParams, state: NetworkState, prediction_error: jax.Array,
          candidates: Candidates, choices: Choices) -> Tuple[NetworkState, jax.Array]:
    """The deterministic half of an iteration, given its candidate redraws.

    Lines 3-4: the inputs are the prediction error (desired - current).
    Lines 5-9: every weight whose associated signal exceeds the threshold (and is not in its
    test interval) is set to new_weight_value(); the essential-variable test may add more.
    Lines 10-13: hidden = inputs @ W_ih + hidden_prev @ W_hh.
    Lines 14-16: outputs = hidden @ W_ho become the motor commands (scaled, and bounded by
    command_limit).
    choices.redraws: "on" both redraw rules; "essential" the essential-variable test alone
    (no weight is redrawn for its signal crossing the threshold); "off" none (a frozen network).
    """
    inputs = prediction_error
    signals = associated_signals(state, inputs, choices)
    noise = essential_noise(params, state, inputs)
    essential, reference, strikes, best = _essential_redraw(params, state, noise, choices)

    masks = (params.mask_ih, params.mask_hh, params.mask_ho)
    weights = (state.w_ih, state.w_hh, state.w_ho)
    positions = (state.position_ih, state.position_hh, state.position_ho)
    refractory = (state.refractory_ih, state.refractory_hh, state.refractory_ho)
    values = (candidates.w_ih, candidates.w_hh, candidates.w_ho)
    value_positions = (candidates.position_ih, candidates.position_hh, candidates.position_ho)
    new_w, new_pos, new_ref = [], [], []
    resets = jnp.zeros((), jnp.int32)
    for mask, w, pos, ref, signal, forced, candidate, candidate_pos in zip(
            masks, weights, positions, refractory, signals, essential, values, value_positions):
        if choices.redraws == "off":
            reset = jnp.zeros(mask.shape, bool)
        elif choices.redraws == "essential":
            reset = (mask > 0) & forced
        else:
            reset = (mask > 0) & (((signal > params.threshold) & (ref == 0)) | forced)
        new_w.append(jnp.where(reset, candidate * mask, w))
        new_pos.append(jnp.where(reset, candidate_pos, pos))
        new_ref.append(jnp.where(reset, params.test_interval, jnp.maximum(ref - 1, 0)))
        resets = resets + jnp.sum(reset, dtype=jnp.int32)

    w_ih, w_hh, w_ho = new_w
    hidden = inputs @ w_ih + state.hidden @ w_hh
    hidden = jnp.where(params.hidden_clip > 0, jnp.clip(hidden, -params.hidden_clip, params.hidden_clip),
                       hidden)
    output = hidden @ w_ho
    command = params.output_gain * output
    if choices.output_mapping == "clip":
        command = jnp.clip(command, -params.command_limit, params.command_limit)
    elif choices.output_mapping == "tanh":
        command = params.command_limit * jnp.tanh(command)

    new_state = state.replace(
        w_ih=w_ih, w_hh=w_hh, w_ho=w_ho,
        position_ih=new_pos[0], position_hh=new_pos[1], position_ho=new_pos[2],
        refractory_ih=new_ref[0], refractory_hh=new_ref[1], refractory_ho=new_ref[2],
        hidden=hidden, output=output, essential_reference=reference, essential_strikes=strikes,
        essential_best=best, essential_smoothed=noise.smoothed, error_previous=inputs,
        error_before_previous=state.error_previous, noise_variance=noise.noise_variance,
        iteration=state.iteration + 1, resets_total=state.resets_total + resets, resets_last=resets)
    return new_state, command
