"""Configs of the NetAIF engine: the network, the control law and a whole run, each one frozen
dataclass that validates itself on construction and round-trips to JSON.

Every choice the paper leaves open (what a weight's "associated signal" is, the threshold
and its test interval, the new-weight distribution, output mapping, Ashby's essential
variable test) is a named field here, so a run's summary records exactly what it used.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, Tuple

from envs.config_util import (check_choice, check_positive_int, check_range, fail, from_dict,
                              from_json, replace, to_dict, to_json)
from envs.valve.config import ValveConfig

SIGNAL_RULES = ("carried", "presynaptic", "postsynaptic")
WEIGHT_DISTRIBUTIONS = ("uniform", "gaussian", "uniselector")
OUTPUT_MAPPINGS = ("clip", "tanh", "none")
ESSENTIAL_TESTS = ("none", "network", "channel")
REDRAWS = ("on", "essential", "off")
INIT_ASSIGNMENTS = ("own_index", "best_per_shape", "best", "sample_per_shape")
RELEASE_READS = ("observed", "law")
INIT_MODES = ("frozen", "adaptive", "online")


class _Config:
    def to_dict(self) -> dict:
        return to_dict(self)

    def to_json(self) -> str:
        return to_json(self)

    @classmethod
    def from_dict(cls, data):
        return from_dict(cls, data)

    @classmethod
    def from_json(cls, text: str):
        return from_json(cls, text)

    def replace(self, **changes):
        return replace(self, **changes)


@dataclasses.dataclass(frozen=True)
class NetworkConfig(_Config):
    """Topology and the open choices of Algorithm 1.

    signal_rule, the "associated signal" of a weight w from node i to node j:
      carried: |w * x_i|, the signal the weight carries (Algorithm 1 read literally);
      presynaptic: |x_i|; postsynaptic: |x_j| at the previous step (Ashby: a unit out of
      bounds steps all its input weights).
    test_interval: after a weight is redrawn it is not tested again for this many
      iterations (Ashby's uniselector waits); 0 tests every iteration.
    essential_test: Ashby's essential-variable test on top of Algorithm 1. Every
      essential_interval iterations, if |error| has not shrunk by essential_shrink and is
      still above essential_floor: "network" redraws every weight; "channel" redraws the
      weights leaving that error input and entering the matching output.
    essential_shrink_max: caps the progress the interval test asks for (see the field).
    essential_growth: a second, every-iteration essential test (0: off). A channel whose |error|
      rises above (1 + essential_growth) x its smallest |error| since its last essential redraw (and
      above essential_floor) is redrawn at once: a configuration that drives an error away is
      thrown out within a few iterations, before it pulls the grip off the handle, instead of
      at the next interval test.
    essential_patience: how many essential tests in a row a channel (or, for "network", the
      whole error) must fail before its weights are redrawn. 1 is Ashby's immediate step;
      more lets a configuration that already holds its errors near their floor ride out a
      test or two of contact noise instead of being thrown away.
    """

    # Defaults: the 2026-12-13 GPU sweep's best (docs/sweep_best_config.json), with the essential
    # test tightened by issue 24's native reliability search (docs/reliability/README.md): a
    # growth bound of 2% (was 30%) throws a draw that drives a joint the wrong way out before it
    # pulls the grip off the handle, and a floor of 0.003 (was 0.01) keeps testing the wrist
    # channel down to ~0.2 deg of valve error. On tuning seeds 100000+ it converged 1,056 / 1,056
    # envs of the Table 4 grid, against 1,049 at the old floor. The second search capped the
    # progress the interval test asks for (essential_shrink_max 0.02): far targets and every
    # case at deviation 0.9 went from 98.9% to 99.8% of its 1,848 tuning envs. One hidden
    # layer of 14 in per-channel blocks.
    hidden_widths: Tuple[int, ...] = (14,)
    strides: Tuple[int, ...] = (7, 7)        # input->h1, h1->h2, ..., hL->output (or one for all)
    feedback: bool = False                   # backward links between hidden layers + recurrence within
    padded_hidden: int = 0                   # pad the hidden block to this many nodes (0: exact)
    signal_rule: str = "carried"
    threshold: float = 2.3869126169996964
    test_interval: int = 19
    weight_distribution: str = "uniform"
    weight_scale: float = 1.8094038092220617  # U(-s, s), N(0, s^2) or a uniselector table within [-s, s]
    uniselector_positions: int = 25
    output_gain: float = 3.123661707029161
    output_mapping: str = "clip"             # motor command = clip/tanh(gain * output) in [-1, 1]
    # Bound on each motor command (clip: +-limit; tanh: limit * tanh); 1 is the env's own range.
    # A redraw then can move a joint target at most limit x action_scale_rad per step: the
    # wrist, which saturates while it turns, turns slower, so the arm's position channels keep
    # the grip on the handle instead of trailing it.
    command_limit: float = 1.0
    hidden_clip: float = 10.0                # bound on hidden signals (0: none, the literal linear net)
    essential_test: str = "channel"
    essential_interval: int = 20
    essential_shrink: float = 0.052009261874424006
    essential_floor: float = 0.003           # errors below this count as fine (control-law units)
    # 5 failed interval tests in a row before a redraw (was 1), chosen by issue 40's search on
    # tuning seeds (docs/reliability/README.md, "The full task at deviation 0.9"): a slipping
    # circle at a tenth of its friction makes progress in fits, and redrawing its wrist at the
    # first slow interval left 19% of 80-degree full-task circles unconverged. The every-iteration
    # growth bound, which keeps grasps, still redraws at once.
    essential_patience: int = 5              # failed tests in a row before a redraw
    essential_growth: float = 0.02           # every-iteration bound on error growth (0: off)
    # Cap on the progress the interval test asks for (control-law units per essential_interval;
    # 0: none): a channel passes once |error| fell by min(essential_shrink x reference, this).
    # A relative bound alone asks a large error for more progress than a saturated command can
    # make (a 90 deg turn's wrist error needs 0.06 per 20 iterations, 63% of full speed), so a
    # working configuration is thrown out at every test while a far target is turned.
    essential_shrink_max: float = 0.02
    # The essential tests under sensor noise (network.essential_noise; both off at 0, the tests
    # then read the raw error): the tests read an exponentially smoothed error (factor alpha in
    # [0, 1); the slow part of the error, as the valve turns), and a test fails only by more
    # than essential_noise_margin x the tested error's noise sd, estimated per channel online
    # over about essential_noise_window iterations. Without them, 2 deg of orientation noise
    # redraws a working network every few iterations until the grasp is lost (issue 31).
    essential_smoothing: float = 0.0
    essential_noise_margin: float = 0.0
    essential_noise_window: int = 50
    # Which of Algorithm 1's redraws run: "on" (the threshold rule and the essential test, the
    # online learner), "essential" (the essential-variable test alone) or "off" (none: the
    # weights stay as they start, a frozen network). A trained start (RunConfig.init) sets it
    # from its mode; from random weights anything but "on" is a fixed random controller.
    redraws: str = "on"

    def __post_init__(self):
        if not isinstance(self.hidden_widths, tuple) or len(self.hidden_widths) == 0:
            fail("network.hidden_widths", self.hidden_widths,
                 "needs at least one hidden layer (a non-empty list of widths)")
        for k, width in enumerate(self.hidden_widths):
            check_positive_int(f"network.hidden_widths[{k}]", width)
        if isinstance(self.strides, tuple) and len(self.strides) == 1:
            # One stride for every connection: lets a sweep vary the layer count alone.
            object.__setattr__(self, "strides", self.strides * (len(self.hidden_widths) + 1))
        if not isinstance(self.strides, tuple) or len(self.strides) != len(self.hidden_widths) + 1:
            fail("network.strides", self.strides,
                 f"needs one stride per connection: {len(self.hidden_widths) + 1} for "
                 f"{len(self.hidden_widths)} hidden layers (input->h1, ..., hL->output), "
                 "or a single stride for all")
        for k, stride in enumerate(self.strides):
            check_positive_int(f"network.strides[{k}]", stride)
        if not isinstance(self.feedback, bool):
            fail("network.feedback", self.feedback, "must be true or false")
        if self.padded_hidden and self.padded_hidden < sum(self.hidden_widths):
            fail("network.padded_hidden", self.padded_hidden,
                 f"must be 0 or at least the hidden node count {sum(self.hidden_widths)}")
        check_choice("network.signal_rule", self.signal_rule, SIGNAL_RULES)
        check_range("network.threshold", self.threshold, 0.0, low_inclusive=False)
        check_positive_int("network.test_interval", self.test_interval, minimum=0)
        check_choice("network.weight_distribution", self.weight_distribution, WEIGHT_DISTRIBUTIONS)
        check_range("network.weight_scale", self.weight_scale, 0.0, low_inclusive=False)
        check_positive_int("network.uniselector_positions", self.uniselector_positions, minimum=2)
        check_range("network.output_gain", self.output_gain, 0.0, low_inclusive=False)
        check_choice("network.output_mapping", self.output_mapping, OUTPUT_MAPPINGS)
        check_range("network.command_limit", self.command_limit, 0.0, 1.0, low_inclusive=False)
        check_range("network.hidden_clip", self.hidden_clip, 0.0)
        check_choice("network.essential_test", self.essential_test, ESSENTIAL_TESTS)
        check_positive_int("network.essential_interval", self.essential_interval)
        check_range("network.essential_shrink", self.essential_shrink, -1.0, 1.0)
        check_range("network.essential_floor", self.essential_floor, 0.0)
        check_positive_int("network.essential_patience", self.essential_patience)
        check_range("network.essential_growth", self.essential_growth, 0.0)
        check_range("network.essential_shrink_max", self.essential_shrink_max, 0.0)
        check_range("network.essential_smoothing", self.essential_smoothing, 0.0, 1.0, high_inclusive=False)
        check_range("network.essential_noise_margin", self.essential_noise_margin, 0.0)
        check_positive_int("network.essential_noise_window", self.essential_noise_window)
        check_choice("network.redraws", self.redraws, REDRAWS)


@dataclasses.dataclass(frozen=True)
class ControlLawConfig(_Config):
    """Gains and switching thresholds of the task control laws (control_laws.py).

    The control law is the only task knowledge NetAIF gets: it turns the observed state
    into desired-minus-current errors, one per action channel. The same error vector
    drives the PD baseline, and RL agents observe the same goal (target angle and error).
    """

    angle_gain: float = 1.0          # scales the valve angle error (rad)
    position_gain: float = 1.0       # scales the grip-to-handle position error (m) before IK
    damping: float = 0.05            # damped least squares regulariser of the arm Jacobian
    gripper_gain: float = 20.0       # scales the gripper opening error (m)
    approach_height_m: float = 0.06  # full task: pre-grasp point above the handle
    reach_tolerance_m: float = 0.005
    align_tolerance_deg: float = 3.0
    # Full task: a grip farther than this from the handle after the grasp sends the law back to
    # its first sub-goal (open, reach above, descend, grasp again). 0: never (monotone switching).
    regrasp_distance_m: float = 0.02
    # Turn: the angle error the law passes on is clipped to this (rad; 0: never). A far target
    # then asks for the same twist as a near one until it is this close: a 90 deg turn starts
    # like a 45 deg one instead of with twice the joint errors, which is what the redraw tests
    # and the grasp see. A reference governor; the goal itself is unchanged.
    max_angle_error_rad: float = 0.0
    # Once the grasp holds (turn: from the start; full task: in its turn phase), trust the arm's
    # own kinematics over a noisy valve sensor: the handle the law aims the grip at is blended
    # toward the grip site (position, 1: no position correction from the sensor at all), and
    # the valve axis it aligns to and twists about toward the tool's own axis (1: the tool axis).
    # 0 (the default): the observed pose alone, as before. A moving valve needs the sensor (a
    # grip that trusts itself does not follow it); sensor noise is what the trust is for.
    grasp_position_trust: float = 0.0
    grasp_axis_trust: float = 0.0
    # Once the grasp holds, estimate the sensor's *offset* from the arm instead of trusting
    # the sensor or the arm alone (control_laws.held_estimate): the handle is taken at the grip
    # site + a smoothed (observed handle - grip) offset, and the valve angle at the tool's
    # twist about the valve axis + a smoothed (observed angle - twist) offset. The offset is
    # constant while the grasp holds, so smoothing it removes sensor noise without lagging a
    # moving valve, and a slow slip is still corrected. The numbers are the smoothing time
    # constants in seconds; 0 (the default): off, the observed values as before.
    held_position_time_s: float = 0.0
    # With held_position_time_s on: offsets smaller than this (m) are not corrected at all, larger
    # ones only by their excess (0: every offset is corrected).
    held_position_deadband_m: float = 0.0
    held_angle_time_s: float = 0.0
    # Feed-forward for a moving valve (control_laws.led_pose): aim at the observed pose
    # extrapolated this many seconds ahead along its observed rate. 0 (the default): off.
    lead_time_s: float = 0.0

    def __post_init__(self):
        for name in ("grasp_position_trust", "grasp_axis_trust"):
            check_range(f"control_law.{name}", getattr(self, name), 0.0, 1.0)
        for name in ("held_position_time_s", "held_angle_time_s"):
            check_range(f"control_law.{name}", getattr(self, name), 0.0, 600.0)
        check_range("control_law.held_position_deadband_m", self.held_position_deadband_m, 0.0, 0.05)
        check_range("control_law.lead_time_s", self.lead_time_s, 0.0, 5.0)
        for name in ("angle_gain", "position_gain", "gripper_gain"):
            check_range(f"control_law.{name}", getattr(self, name), 0.0, low_inclusive=False)
        check_range("control_law.damping", self.damping, 0.0)
        check_range("control_law.approach_height_m", self.approach_height_m, 0.0, 0.3)
        check_range("control_law.reach_tolerance_m", self.reach_tolerance_m, 0.0, low_inclusive=False)
        check_range("control_law.align_tolerance_deg", self.align_tolerance_deg, 0.0, low_inclusive=False)
        check_range("control_law.regrasp_distance_m", self.regrasp_distance_m, 0.0, 0.5)
        check_range("control_law.max_angle_error_rad", self.max_angle_error_rad, 0.0, 3.2)


# The network fields a trained start keeps from its source: they decide what the stored weights
# mean (wiring, signal scale, command mapping), so a run that starts from them must share them.
TRAINED_NETWORK_FIELDS = ("hidden_widths", "strides", "feedback", "padded_hidden", "signal_rule",
                          "weight_distribution", "weight_scale", "uniselector_positions", "output_gain",
                          "output_mapping", "command_limit", "hidden_clip")


@dataclasses.dataclass(frozen=True)
class InitConfig(_Config):
    """Where a run's networks start: random weights (path empty, the online learner of the
    paper's Algorithm 1), or the trained weights of an earlier run (the paper's Section 4: the
    stored network, deployed "without requiring retraining").

    path: a run folder with checkpoints (`netaif run --checkpoint-every`) or a controller file
      (`netaif export`). assignment, which stored network each env gets: "own_index" (env i
      the network of source env i mod the source's envs), "best_per_shape" (every env the
      lowest-final-error network of its handle shape), "best" (one network for all),
      "sample_per_shape" (the envs of a shape get distinct converged networks of that shape, a
      permutation by the run's seed: a row's n then counts distinct networks). A
      controller file holds one network: every env gets it. networks: the stored networks
      (indices) the assignment picks from; empty: all.
    mode, what Algorithm 1 does after the start (resolve_init sets network.redraws and the
      essential test from it): "frozen" (no redraws: a fixed feedback controller), "online"
      (the rule as configured, as from random weights), "adaptive" (no threshold redraws;
      the essential-variable test alone, reading a smoothed error and redrawing a channel only
      when it stays outside its noise band: adaptive_patience failed tests in a row, each
      adaptive_interval iterations apart, with |error| above max(adaptive_floor,
      adaptive_noise_margin x its noise sd) and not shrunk by adaptive_shrink).
    source: what the start came from, filled in when the run loads it (the training run's
      config, seed, envs and iterations, and the networks chosen): recorded, never read.
    """

    path: str = ""
    # Defaults chosen by a rule written before its runs (docs/robustness/README.md, issue 37):
    # on tuning seeds frozen best_per_shape held 5 of the ten Table 5-6 rows at 95% accuracy,
    # frozen own_index 4, adaptive own_index 3, all 100% converged undisturbed.
    assignment: str = "best_per_shape"
    mode: str = "frozen"
    # The adaptive test: a channel is redrawn after 10 failed tests in a row, 100 iterations
    # apart (1,000 iterations with its smoothed error above max(0.03, 5 noise sd) and not
    # shrinking 5% per test). Chosen by a rule written before the runs (docs/robustness/
    # README.md): patience 3 (floor 0.01 / 0.03 / 0.1) redrew under noise and valve motion and
    # lost rows; patience 10 held as many rows as frozen with the best mean accuracy.
    adaptive_smoothing: float = 0.95
    adaptive_noise_margin: float = 5.0
    adaptive_interval: int = 100
    adaptive_patience: int = 10
    adaptive_shrink: float = 0.05
    adaptive_floor: float = 0.03
    # The stored networks the assignment may pick from (indices into the trained run's envs;
    # empty: all of them). A validation step that picked networks names them here
    # (scripts/experiment3/select_networks.py), so the run's config says which networks it deployed.
    networks: Tuple[int, ...] = ()
    # Empty networks with this on: the networks the trained folder's deployment.json names (the
    # choice of a validation, with its record; trained.DEPLOYMENT_FILE), resolved into
    # init.networks before the run starts (trained.resolve_networks), so config.json says which
    # ran. False, or a folder without the file: all stored networks.
    networks_from_deployment: bool = True
    # A trained start takes the control law chosen for the filter it runs with, so a user who
    # sets a Table 6 row's filter gets that row's law without knowing the option: under
    # Kalman + low-pass (filter case C), CASE_C_LAW (grasp trust 1, 1 and angle gain 0.35), each
    # chosen on tuning seeds by a rule written before its runs (docs/robustness/README.md); cases
    # A and B keep the default law. A trust set by hand (non-zero) keeps the whole law as set;
    # False: the law as set.
    law_by_filter: bool = True
    # The lead (control_law.lead_time_s, s) a frozen start takes under the robot's speed limit
    # (env.arm_speed_limit_rad_s > 0) where the law sets none (0). 0.1 s, chosen by round 9's
    # rule, written before its runs (docs/robustness/README.md, "Round 9"): it held 8 of the ten
    # Tables 5-6 rows at 95% or PD's level (no lead 7, 0.2 s 7) and kept Table 4 at 100%. 0: none.
    speed_limit_lead_time_s: float = 0.1
    # The bound on a frozen start's motor commands under the robot's speed limit (action units,
    # as env.arm_action_limit; deployed_command_limit): min(this, the arm's own limit). 3.1,
    # half the Lite6's 6.2 (1.55 rad/s), chosen by round 12's rule, written before its runs
    # (docs/robustness/README.md, "Round 12"): it held 9 of the twelve motion and noise rows at
    # 95% or PD's level (the arm's limit 8, 1.5 8) and kept Table 4 at 100%. 0: the arm's limit.
    speed_limit_command_cap: float = 3.1
    # Letting go of a valve out of reach (issue 47, round 14): a frozen start whose observed
    # grip-to-handle distance (observed handle position - grip site, m) has stayed above
    # release_distance_m for release_after_s (s) while it holds the grasp commands zero for the
    # rest of the episode: its position actuators keep the arm where it is, so a valve that
    # drifted away is left alone rather than knocked about in the chase. 5 cm, chosen by round
    # 14's rule, written before its runs (docs/robustness/README.md, "Round 14"): it held 10 of
    # the twelve motion and noise rows at 95% or PD's level (off 8, 10 cm 9), lost none, and
    # kept Table 4 at 100%; after 0.2 s, round 15's (R 11 against 10 at 0.5 s). 0: off (the
    # program without it). Only a frozen trained start lets go: the online learner and
    # adaptive starts redraw instead, whatever this says.
    release_distance_m: float = 0.05
    release_after_s: float = 0.2
    # Which distance the release reads: "observed" (the observed handle position - grip site) or
    # "law" (the law's own estimate of the handle, control_laws.held_pose's grasp-trust blend:
    # (1 - grasp_position_trust) x the observed distance, so case C's law, which trusts the grip,
    # never lets go on sensor noise alone). "law", chosen by round 16's rule, written before its
    # runs (docs/robustness/README.md, "Round 16"): the same rows held, and location noise C back
    # at 100.0% (57.9% reading the observed distance).
    release_reads: str = "law"
    source: Dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.networks_from_deployment, bool):
            fail("init.networks_from_deployment", self.networks_from_deployment, "must be true or false")
        if not isinstance(self.law_by_filter, bool):
            fail("init.law_by_filter", self.law_by_filter, "must be true or false")
        if not isinstance(self.path, str):
            fail("init.path", self.path, "must be a path (a run folder or a controller file) or empty")
        check_choice("init.assignment", self.assignment, INIT_ASSIGNMENTS)
        check_choice("init.mode", self.mode, INIT_MODES)
        check_range("init.adaptive_smoothing", self.adaptive_smoothing, 0.0, 1.0, high_inclusive=False)
        check_range("init.adaptive_noise_margin", self.adaptive_noise_margin, 0.0)
        check_positive_int("init.adaptive_interval", self.adaptive_interval)
        check_positive_int("init.adaptive_patience", self.adaptive_patience)
        check_range("init.adaptive_shrink", self.adaptive_shrink, -1.0, 1.0)
        check_range("init.adaptive_floor", self.adaptive_floor, 0.0)
        check_range("init.speed_limit_lead_time_s", self.speed_limit_lead_time_s, 0.0, 5.0)
        check_range("init.speed_limit_command_cap", self.speed_limit_command_cap, 0.0, 100.0)
        check_range("init.release_distance_m", self.release_distance_m, 0.0, 1.0)
        check_range("init.release_after_s", self.release_after_s, 0.0, 60.0)
        check_choice("init.release_reads", self.release_reads, RELEASE_READS)
        if isinstance(self.networks, list):
            object.__setattr__(self, "networks", tuple(self.networks))
        if not isinstance(self.networks, tuple) or not all(
                isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in self.networks):
            fail("init.networks", self.networks, "must be a list of stored network indices (integers >= 0), "
                 "or empty for all")
        if self.networks and not self.path:
            fail("init.networks", self.networks, "needs init.path: there are no stored networks to pick from")
        if not isinstance(self.source, dict):
            fail("init.source", self.source, "must be a mapping (filled in by the run)")


# The law a trained start takes under filter case C (Kalman + low-pass), as control_law fields:
# full grasp trust (position, axis), chosen on tuning seeds by a rule written before its runs
# (docs/robustness/README.md, "The case-C law's outcome"), and a lower angle gain, chosen by round
# 11's rule (the same file): 0.35 held orientation noise C at 97.0% where 0.772 gave 94.8%.
CASE_C_LAW = {"grasp_position_trust": 1.0, "grasp_axis_trust": 1.0, "angle_gain": 0.35}


def law_by_filter_applies(run: "RunConfig") -> bool:
    """Whether `run`'s law follows its filter case (init.law_by_filter): a trained start whose
    grasp trusts were not set by hand. Under case C it then takes CASE_C_LAW: resolve_init
    where the run's filter is env.filter.kind, the Tables 5-6 grid per env (its filter is data)."""
    law = run.control_law
    return bool(run.init.path and run.init.law_by_filter
                and law.grasp_position_trust == 0.0 and law.grasp_axis_trust == 0.0)


def resolve_init(run: "RunConfig") -> "RunConfig":
    """`run` with the network fields its trained start's mode decides (no-op from random weights):
    frozen -> network.redraws "off"; adaptive -> "essential" with the init.adaptive_* test (and the
    growth bound off: one noisy iteration must never redraw a trained network); online -> as
    configured; with init.law_by_filter, the law its filter's case takes (CASE_C_LAW
    under Kalman + low-pass); and a frozen start under the speed limit, the lead
    init.speed_limit_lead_time_s where the law sets none. Idempotent, so a config.json it wrote resolves to itself."""
    init = run.init
    if not init.path:
        return run
    if law_by_filter_applies(run) and run.env.filter.kind == "kalman+lowpass":
        run = run.replace(**{f"control_law.{name}": value for name, value in CASE_C_LAW.items()})
    if init.mode == "online":
        return run
    if init.mode == "frozen":
        if (init.speed_limit_lead_time_s > 0 and run.env.arm_speed_limit_rad_s > 0
                and run.control_law.lead_time_s == 0.0):
            run = run.replace(**{"control_law.lead_time_s": init.speed_limit_lead_time_s})
        return run if run.network.redraws == "off" else run.replace(**{"network.redraws": "off"})
    changes = {"network.redraws": "essential", "network.essential_test": "channel",
               "network.essential_smoothing": init.adaptive_smoothing,
               "network.essential_noise_margin": init.adaptive_noise_margin,
               "network.essential_interval": init.adaptive_interval,
               "network.essential_patience": init.adaptive_patience,
               "network.essential_shrink": init.adaptive_shrink,
               "network.essential_floor": init.adaptive_floor,
               "network.essential_growth": 0.0, "network.essential_shrink_max": 0.0}
    if all(getattr(run.network, k.split(".", 1)[1]) == v for k, v in changes.items()):
        return run
    return run.replace(**changes)


def deployed_command_limit(run: "RunConfig") -> float:
    """The bound network.apply puts on each motor command in `run` (NetworkParams.command_limit).

    network.command_limit, except for a frozen trained start (init.path, network.redraws "off")
    deployed under the robot's speed limit (env.arm_speed_limit_rad_s > 0) with the clip mapping:
    then the env's arm limit (env.arm_action_limit, 6.2 at the Lite6's 3.1 rad/s). The cap exists
    so that random redraws cannot fling the arm, and a frozen network redraws nothing; the clip
    leaves every command below the old cap as it was, so the loop gain is the one trained. The
    env still bounds the gripper at 1. (tanh scales every command by the limit, so it keeps its
    own; the online learner and adaptive starts keep theirs: they redraw.) init.speed_limit_command_cap
    > 0 bounds that frozen start by the smaller of it and the arm's limit instead."""
    net = run.network
    if (run.init.path and net.redraws == "off" and net.output_mapping == "clip"
            and run.env.arm_speed_limit_rad_s > 0):
        return frozen_speed_limit_bound(net.command_limit, run.env.arm_action_limit, run.init.speed_limit_command_cap)
    return net.command_limit


def release_steps(run: "RunConfig") -> int:
    """Control steps the observed grip must stay farther than init.release_distance_m from the
    handle before a frozen trained start lets go (init.release_after_s, at least one); 0: the
    run never releases (the program carries no release state): the online learner, adaptive
    and online starts (they redraw instead), and init.release_distance_m 0."""
    init = run.init
    if init.release_distance_m <= 0 or not (init.path and init.mode == "frozen"):
        return 0
    return max(1, int(round(init.release_after_s / run.env.scene.ctrl_dt_s)))


def frozen_speed_limit_bound(command_limit: float, arm_action_limit: float, cap: float = 0.0) -> float:
    """A frozen clip-mapped network's command bound under the robot's speed limit: the arm's
    limit (never below the network's own cap), or min(cap, arm's limit) where cap > 0. The
    NumPy controller (deploy.Controller.deploy_under) computes the same."""
    if cap > 0:
        return float(min(cap, arm_action_limit))
    return float(max(command_limit, arm_action_limit))


def protocol_name(run: "RunConfig") -> str:
    """The protocol a run follows, in words a table can carry: "online" (random weights, the
    paper's Algorithm 1 from scratch) or "trained (frozen|adaptive|online)"."""
    return f"trained ({run.init.mode})" if run.init.path else "online"


@dataclasses.dataclass(frozen=True)
class RunConfig(_Config):
    """One NetAIF experiment: env, network, control law, batch and budget."""

    env: ValveConfig = dataclasses.field(default_factory=ValveConfig)
    network: NetworkConfig = dataclasses.field(default_factory=NetworkConfig)
    # NetAIF's law: the GPU sweep's angle gain (docs/sweep_best_config.json). The neutral
    # ControlLawConfig() (angle gain 1) stays what the PD baseline and its measured numbers use.
    control_law: ControlLawConfig = dataclasses.field(
        default_factory=lambda: ControlLawConfig(angle_gain=0.7715506610215502))
    envs: int = 12
    iterations: int = 2000
    seed: int = 0
    tolerance_deg: float = 0.5        # converged: inside this error, and staying there
    grasp_lost_m: float = 0.02        # failure class "grasp_lost": grip site this far from the handle
    chunk: int = 100                  # iterations per compiled call (progress bar granularity)
    trace_every: int = 20             # keep every n-th iteration of the error trace (0: none)
    devices: int = 0                  # shard envs over this many local devices (0: all there are)
    init: InitConfig = dataclasses.field(default_factory=InitConfig)   # random or trained weights

    def __post_init__(self):
        for name, cls in (("env", ValveConfig), ("network", NetworkConfig), ("control_law", ControlLawConfig),
                          ("init", InitConfig)):
            if not isinstance(getattr(self, name), cls):
                fail(name, getattr(self, name), f"must be a {cls.__name__}")
        check_positive_int("envs", self.envs)
        check_positive_int("iterations", self.iterations)
        check_positive_int("seed", self.seed, minimum=0)
        check_range("tolerance_deg", self.tolerance_deg, 0.0, low_inclusive=False)
        check_range("grasp_lost_m", self.grasp_lost_m, 0.0, 0.5, low_inclusive=False)
        check_positive_int("chunk", self.chunk)
        if self.iterations % min(self.chunk, self.iterations):
            fail("chunk", self.chunk, f"must divide iterations={self.iterations} (one compiled chunk program)")
        check_positive_int("trace_every", self.trace_every, minimum=0)
        check_positive_int("devices", self.devices, minimum=0)


def resolve_backend(run: "RunConfig") -> "RunConfig":
    """`run` with env.backend "auto" replaced by the physics this machine runs (MJX on an
    accelerator, native MuJoCo on a CPU), so a config says what ran; a backend this machine
    cannot run fails here, before anything compiles. Imports jax (to ask for the device)."""
    from envs.valve.physics import resolve_backend as resolve
    backend = resolve(run.env.backend)
    return run if backend == run.env.backend else run.replace(**{"env.backend": backend})


def n_channels() -> int:
    """Error (= action) channels of the valve task: six arm joints and the gripper."""
    from envs.valve.env import ACTION_SIZE
    return ACTION_SIZE


def validate_topology(network: NetworkConfig, n_inputs: int, n_outputs: int) -> None:
    """Strides must fit the layers they connect: no node may be left without a link."""
    sizes = (n_inputs,) + tuple(network.hidden_widths) + (n_outputs,)
    for k, stride in enumerate(network.strides):
        smallest = min(sizes[k], sizes[k + 1])
        if stride > smallest:
            fail(f"network.strides[{k}]", stride,
                 f"must be <= {smallest}, the smaller of the layers it connects "
                 f"({sizes[k]} -> {sizes[k + 1]} nodes)")


def validate_devices(run: RunConfig, n_devices: int) -> None:
    if run.envs % n_devices:
        fail("envs", run.envs, f"must be divisible by the device count {n_devices}")

