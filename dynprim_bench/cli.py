"""The `key=value` command lines of the harness's small CLIs (leaderboard, summary, export_queries,
view): every key known, every value of its default's type, or a BenchmarkError naming it, before
any work. (`evaluate` is Hydra's and checks its own.)"""
from __future__ import annotations

import sys

from omegaconf import OmegaConf

from .errors import BenchmarkError
from .names import suggest


def read_options(argv, defaults: dict) -> dict:
    """The defaults with the command line's `key=value` overrides. A key that is not a default's
    raises with the close name; a value whose default is a bool, int or float must read as one
    (a default of None takes any value)."""
    args = [str(a) for a in (sys.argv[1:] if argv is None else argv)]
    for arg in args:
        if "=" not in arg:
            raise BenchmarkError(f"{arg!r} is not key=value (options: {', '.join(defaults)})")
    try:
        given = OmegaConf.to_container(OmegaConf.from_dotlist(args))
    except Exception as exc:  # omegaconf's grammar errors
        raise BenchmarkError(f"cannot read the options {args}: {str(exc).splitlines()[0]}") from None
    options = dict(defaults)
    for key, value in given.items():
        if key not in defaults:
            raise BenchmarkError(f"unknown option {key!r}{suggest(key, defaults)} (options: {', '.join(defaults)})")
        options[key] = _typed(key, value, defaults[key])
    return options


def _typed(key: str, value, default):
    kind = type(default)
    if default is None or value is None:
        return value
    if kind is str:
        return str(value)
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind is bool and isinstance(value, bool) or kind is int and number and isinstance(value, int):
        return value
    if kind is float and number:
        return float(value)
    raise BenchmarkError(f"{key}={value!r}: expected {kind.__name__} (like {key}={default})")
