"""Every option of the job is declared three times (a flag of ``segconsist compare``, a keyword
of :func:`segconsist.compare`, a field of the job's Settings): the three must agree in name and
default, or a user of one gets a different run from a user of another."""

from __future__ import annotations

import argparse
import dataclasses
import inspect

import pytest

import segconsist
from segconsist import cli
from segconsist._job.settings import Settings

#: Settings fields that are how to run and what to record, not comparison options; the command
#: sets them itself (cli._OPTIONS leaves out the same ones).
NO_FLAG = {"report", "figures", "progress", "command", "title", "notes"}
#: Flags of the command that are how to run it, not options of the comparison.
COMMAND_ONLY = {"help", "quiet"}


def compare_flags() -> dict[str, object]:
    parser = cli.build_parser()
    (commands,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return {
        action.dest: action.default
        for action in commands.choices["compare"]._actions
        if action.dest not in COMMAND_ONLY
    }


def field_defaults() -> dict[str, object]:
    defaults = {}
    for item in dataclasses.fields(Settings):
        if item.default is not dataclasses.MISSING:
            defaults[item.name] = item.default
        elif item.default_factory is not dataclasses.MISSING:
            defaults[item.name] = item.default_factory()
        else:
            defaults[item.name] = inspect.Parameter.empty
    return defaults


def keyword_defaults() -> dict[str, object]:
    return {n: p.default for n, p in inspect.signature(segconsist.compare).parameters.items()}


def same(x, y) -> bool:
    # argparse's append actions start from [], the Python API from (): both are "none given"
    if isinstance(x, (list, tuple)) and isinstance(y, (list, tuple)):
        return tuple(x) == tuple(y)
    return x == y and type(x) is type(y)


def test_flags_keywords_and_fields_have_the_same_names():
    flags, fields, keywords = compare_flags(), field_defaults(), keyword_defaults()
    assert set(fields) == set(keywords), set(fields) ^ set(keywords)
    assert set(flags) == set(fields) - NO_FLAG, set(flags) ^ (set(fields) - NO_FLAG)
    assert set(cli._OPTIONS) | {"a", "b", "out"} == set(fields) - NO_FLAG


@pytest.mark.parametrize("name", sorted(set(field_defaults()) - NO_FLAG - {"a", "b"}))
def test_flags_keywords_and_fields_have_the_same_defaults(name):
    flag, field, keyword = compare_flags()[name], field_defaults()[name], keyword_defaults()[name]
    assert same(flag, field) and same(field, keyword), (name, flag, field, keyword)


def test_a_field_without_a_flag_is_an_error_not_none(monkeypatch):
    # the command must refuse to run rather than pass None for an option it has no flag for
    monkeypatch.setattr(cli, "_OPTIONS", (*cli._OPTIONS, "not_a_flag"))
    args = cli.build_parser().parse_args(["compare", "a", "b", "--out", "out"])
    with pytest.raises(RuntimeError, match="no flag for not_a_flag"):
        cli._compare_command(args, ["compare", "a", "b", "out"])
