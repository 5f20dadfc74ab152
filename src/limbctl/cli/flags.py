"""The ``limbctl`` command's argument types: each refuses a bad value with one line naming it
and the allowed range (argparse then exits with status 2)."""

from __future__ import annotations

import argparse
import math


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, without the usage block."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def finite(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return x


def positive(text: str) -> float:
    x = finite(text)
    if not x > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return x


def nonnegative(text: str) -> float:
    x = finite(text)
    if not x >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return x


WN_RANGE_RAD_S = (1e-3, 1e4)
"""Accepted ``--wn`` [rad/s]: a sanity range (time constants from 1000 s to 0.1 ms), not a
stability bound. Far below it the gains ``3 wn^2, 3 wn, wn^3`` describe no controller (1e-300
underflows to 0). Within it, a loop too fast for its ``--dt`` is refused by the stability check
(:mod:`limbctl.stability`, which names both flags)."""


def within(lo: float, hi: float, unit: str):
    """An argparse type: a finite number within ``[lo, hi]`` (``unit`` for the message)."""

    def parse(text: str) -> float:
        x = finite(text)
        if not lo <= x <= hi:
            raise argparse.ArgumentTypeError(f"must be within [{lo:g}, {hi:g}] {unit}, got {text!r}")
        return x

    return parse


def int_within(lo: int, hi: int | None = None):
    """An argparse type: an integer within ``[lo, hi]`` (no upper bound when ``hi`` is None)."""

    def parse(text: str) -> int:
        allowed = f"an integer within [{lo}, {hi}]" if hi is not None else f"an integer >= {lo}"
        try:
            x = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {allowed}, got {text!r}") from None
        if x < lo or (hi is not None and x > hi):
            raise argparse.ArgumentTypeError(f"must be {allowed}, got {text!r}")
        return x

    return parse


def seed(text: str) -> int:
    """A seed for ``numpy.random.SeedSequence``: a non-negative integer."""
    try:
        x = int(text)
    except ValueError:
        x = -1
    if x < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}")
    return x


def path(what: str):
    """An argparse type: a non-empty path (``--out ""`` would write into the working directory)."""

    def parse(text: str) -> str:
        if not text.strip():
            raise argparse.ArgumentTypeError(f"must name a {what}, got {text!r}"
                                             + (" (use . for the working directory)" if what == "directory" else ""))
        return text

    return parse


def enum_type(enum_cls, by_name: bool = False):
    choices = [m.name.lower() if by_name else m.value for m in enum_cls]

    def parse(text: str):
        key = text.strip().lower()
        for m in enum_cls:
            if (m.name.lower() if by_name else m.value) == key:
                return m
        raise argparse.ArgumentTypeError(f"invalid choice {text!r} (choose from {', '.join(choices)})")

    parse.__name__ = enum_cls.__name__
    return parse, choices
