"""Every `netaif` option's stated default is the one that runs.

For each subcommand and option: the defaults its help text states ("(default 12)", "(default:
the artifact's)", "best_per_shape (default: ...)") are read by `stated_defaults`, and checked
against the argparse default, and, where argparse leaves it to the library (None), against the
config field the option sets (`netaif run` and `netaif env`: RunConfig / ValveConfig, through the
CLI's own FLAG_FIELDS) or the keyword default of the library call the subcommand makes (options
named as that call's parameters). An argparse default must also equal that config field or
keyword default. Nothing is compiled: the parser is built and read.
"""

from __future__ import annotations

import argparse
import functools
import inspect
import re

import pytest

from envs.valve.config import ValveConfig
from experiments.cli import env as cli_env
from experiments.cli import main as cli
from experiments.cli import run as cli_run
from netaif_jax.config import RunConfig

MISSING = object()
_WORD = r"[\w.+-]+"
# "VALUE (default)" or "VALUE (default; why)": a choice list that marks its default, e.g.
# "frozen (default; no redraws), adaptive". ("words (default: X)" is the form below.)
_MARKED = re.compile(rf"({_WORD}) \($")
# "(default VALUE...)", "(default: VALUE...)", "default: VALUE..." up to ; ) or , (a bare
# "default VALUE" outside parentheses is not read: it is refused).
_STATED = re.compile(r"^(?::\s*|\s+)([^\s(;),][^;),]*)")
# Ways of stating a default that the two forms above do not read: each must be rewritten.
_UNREAD = re.compile(r"\bthe (?:[\w-]+ )?default\b|\bby default\b|\bdefaults? (?:is|to)\b", re.IGNORECASE)


def stated_defaults(help_text: str):
    """[(value, literal)] for every default `help_text` states, in order. literal: a value as the
    user would type it ("12", "best_per_shape"); otherwise words that describe where the default
    comes from ("the artifact's", "--seed + 1"). Raises ValueError on a default stated in a form
    this function does not read. A bare "default" that is a list item ("default, A, B or C") is a
    value of the option, not a statement."""
    bad = _UNREAD.search(help_text)
    if bad:
        raise ValueError(f"states a default as {bad.group(0)!r}; write '(default VALUE)' or 'VALUE (default)'")
    found = []
    for match in re.finditer(r"\bdefault\b", help_text):
        before, after = help_text[:match.start()], help_text[match.end():]
        marked = _MARKED.search(before)
        if marked and re.match(r"^[);]", after):
            found.append((marked.group(1), True))
            continue
        if re.match(r"^\s\(default\b", after) or re.search(r"\bdefault:?\s+$", before):
            continue   # the VALUE of a "default (default)" or of a "(default: default)"
        stated = _STATED.match(after) if after.startswith(":") or before.endswith("(") else None
        if stated:
            phrase = stated.group(1).strip()
            value = phrase.split(":")[0].strip()
            found.append((value, True) if re.fullmatch(_WORD, value) and not value.startswith("--")
                         else (phrase, False))
            continue
        if re.match(r"^,|^\s+(?:or|and)\b", after):   # "default, A, B or C": a value in a list
            continue
        raise ValueError(f"mentions 'default' in a form stated_defaults cannot read: {help_text!r}")
    return found


def _same(a, b) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return list(a) == list(b)
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    return a == b


def _empty(value) -> bool:
    return value is None or value is False or (isinstance(value, (list, tuple, str)) and len(value) == 0)


def _matches(stated: str, value) -> bool:
    """A literal the help states against a Python value (typed: 12, 0.5, True, None, [..])."""
    if value is None:
        return stated.lower() == "none"
    if isinstance(value, bool):
        return stated.lower() == str(value).lower()
    if isinstance(value, (int, float)):
        try:
            return float(stated) == float(value)
        except ValueError:
            return False
    if isinstance(value, (list, tuple)):
        return stated.split() == [str(v) for v in value]
    return stated.strip("'\"") == str(value)


def check_option(action: argparse.Action, config_default=MISSING, call_default=MISSING):
    """Problems (strings) of one option: stated defaults against argparse's and the library's."""
    flag = action.option_strings[0] if action.option_strings else action.dest
    try:
        stated = stated_defaults(action.help or "")
    except ValueError as error:
        return [f"{flag}: {error}"]
    problems = []
    library = config_default if config_default is not MISSING else call_default
    if action.default is not None and config_default is not MISSING and not _same(action.default, config_default):
        problems.append(f"{flag}: argparse default {action.default!r} but the config's is {config_default!r}")
    if call_default is not MISSING and not _same(action.default, call_default):
        problems.append(f"{flag}: argparse default {action.default!r} but the library call's is {call_default!r}")
    runs = action.default if action.default is not None or library is MISSING else library
    for value, literal in stated:
        if not literal:   # words, or a list's values ("frozen adaptive")
            if not _empty(action.default) and not _matches(value, action.default):
                problems.append(f"{flag}: describes its default as {value!r}, but argparse holds "
                                f"{action.default!r}; state that")
        elif action.default is None and library is MISSING:
            problems.append(f"{flag}: states default {value!r}, but argparse leaves it None and no config "
                            "field or library parameter holds one")
        elif not _matches(value, runs):
            problems.append(f"{flag}: help says the default is {value!r}; what runs is {runs!r}")
    return problems


def _subcommands(parser, prefix=()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _subcommands(sub, prefix + (name,))
    if prefix and not any(isinstance(a, argparse._SubParsersAction) for a in parser._actions):
        yield " ".join(prefix), parser


def _config_default(root, dotted: str):
    return functools.reduce(getattr, dotted.split("."), root)


def _library_calls():
    """subcommand -> the library function its options pass through by name."""
    from baselines import api as baselines_api, grid
    from experiments import reproduce, sim_to_sim
    from netaif_jax import api
    from sweeps import api as sweeps_api
    return {"export": api.export_controller, "deploy-check": sim_to_sim.deploy_check,
            "baseline": baselines_api.train, "rl-grid": grid.run, "sweep": sweeps_api.sweep,
            "reproduce": reproduce.reproduce}


def _config_fields():
    """subcommand -> {dest: config default} for the options that set a config field."""
    run, valve = RunConfig(), ValveConfig()
    fields = {"run": {dest: _config_default(run, path) for dest, path in cli_run.FLAG_FIELDS.items()}}
    for name in ("env info", "env check"):
        fields[name] = {dest: _config_default(valve, path) for dest, path in cli_env.FLAG_FIELDS.items()}
    return fields


def cli_help_problems(parser=None):
    """Every stated or argparse default of every `netaif` option that differs from what runs."""
    parser = parser or cli.build_parser()
    calls, fields = _library_calls(), _config_fields()
    problems = []
    for name, sub in _subcommands(parser):
        call = calls.get(name)
        parameters = inspect.signature(call).parameters if call else {}
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            config_default = fields.get(name, {}).get(action.dest, MISSING)
            parameter = parameters.get(action.dest)
            call_default = (parameter.default if parameter is not None
                            and parameter.default is not inspect.Parameter.empty else MISSING)
            problems += [f"netaif {name} {p}" for p in check_option(action, config_default, call_default)]
    return problems


def test_every_cli_help_default_is_the_one_that_runs():
    assert cli_help_problems() == []


def test_every_flag_fields_entry_is_an_option_and_a_config_field():
    parser = cli.build_parser()
    subs = dict(_subcommands(parser))
    for name, mapping, root in (("run", cli_run.FLAG_FIELDS, RunConfig()),
                                ("env check", cli_env.FLAG_FIELDS, ValveConfig())):
        dests = {a.dest for a in subs[name]._actions}
        for dest, path in mapping.items():
            assert dest in dests, (name, dest)
            _config_default(root, path)   # AttributeError: a field that does not exist


def test_init_assignment_help_names_the_configs_default():
    """The defect that prompted the test: --init-assignment said own_index; the config runs best_per_shape."""
    action = next(a for a in dict(_subcommands(cli.build_parser()))["run"]._actions if a.dest == "init_assignment")
    assert stated_defaults(action.help) == [("best_per_shape", True)]
    assert RunConfig().init.assignment == "best_per_shape"


@pytest.mark.parametrize("help_text, expected", [
    ("which network: own_index (default), best_per_shape, best", [("own_index", True)]),
    ("frozen (default; no redraws), adaptive, online", [("frozen", True)]),
    ("a trained start (default: no redraws)", [("no redraws", False)]),
    ("envs in the batch (default 12)", [("12", True)]),
    ("epochs (default 0: brax's num_evals sets the epochs)", [("0", True)]),
    ("checkpoint step (default: the newest)", [("the newest", False)]),
    ("the evaluation seed (default: --seed + 1); report on fresh seeds", [("--seed + 1", False)]),
    ("default, A, B or C (default: default)", [("default", True)]),
    ("preset (default full; --quick = quick)", [("full", True)]),
    ("also evaluate under these cases (default, A, B, C)", []),
    ("nothing stated here", []),
])
def test_stated_defaults_reads_each_form(help_text, expected):
    assert stated_defaults(help_text) == expected


@pytest.mark.parametrize("help_text", ["split over devices (0: all, the default)", "mujoco (the CPU default) or mjx",
                                       "frozen by default", "no default stated here"])
def test_stated_defaults_refuses_a_form_it_cannot_read(help_text):
    with pytest.raises(ValueError, match="default"):
        stated_defaults(help_text)


def test_a_wrong_default_is_caught():
    """The checker can fail: a parser whose help, argparse default or library default disagree."""
    parser = argparse.ArgumentParser()
    wrong_help = parser.add_argument("--init-assignment", default=None, help="own_index (default), best_per_shape")
    right_help = parser.add_argument("--mode", default=None, help="frozen (default; no redraws), online")
    wrong_argparse = parser.add_argument("--envs", type=int, default=6, help="envs (default 6)")
    described = parser.add_argument("--episodes", type=int, default=3, help="episodes (default: the artifact's)")
    unheld = parser.add_argument("--size", default=None, help="preset (default full)")
    assert check_option(wrong_help, config_default="best_per_shape") == [
        "--init-assignment: help says the default is 'own_index'; what runs is 'best_per_shape'"]
    assert check_option(right_help, config_default="frozen") == []
    assert check_option(wrong_argparse, config_default=12) == ["--envs: argparse default 6 but the config's is 12"]
    assert check_option(wrong_argparse, call_default=1) == ["--envs: argparse default 6 but the library call's is 1"]
    assert len(check_option(described)) == 1 and "state that" in check_option(described)[0]
    assert "no config field or library parameter" in check_option(unheld)[0]
    # And the whole-parser walk reports it, named by subcommand.
    root = argparse.ArgumentParser(prog="netaif")
    run = root.add_subparsers(dest="command").add_parser("run")
    run.add_argument("--init-assignment", dest="init_assignment", default=None, help="own_index (default), best")
    assert cli_help_problems(root) == ["netaif run --init-assignment: help says the default is 'own_index'; what "
                                       "runs is 'best_per_shape'"]
