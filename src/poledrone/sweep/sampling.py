"""Random sweep axes (Monte Carlo): ``uniform``, ``normal``, ``lognormal``, ``truncnormal``.

A random axis is drawn once, when the grid is expanded, from the sweep's one
``numpy.random.default_rng(seed)`` (``sweep.seed`` or ``--seed``); axes draw in the order
they are given (the file's ``sweep.grid`` first, then ``--grid``).  The drawn values then
behave like a value list: they are written to ``sweep.yaml``, combined by product or zip,
and each point's id is the hash of its config, so the same seed gives the same points and a
killed sweep resumes.

Forms (``n`` values each):

- ``uniform(low, high, n)``: uniform on [low, high)
- ``normal(mean, std, n)``
- ``lognormal(median, sigma, n)``: ``median * exp(sigma * N(0, 1))`` (sigma of the log)
- ``truncnormal(mean, std, low, high, n)``: the normal restricted to [low, high], drawn
  exactly by inverting its CDF (no rejection loop)
"""

from __future__ import annotations

import math
import re

import numpy as np

from ..config.loader import ConfigError

RANDOM_FORM = re.compile(r"^\s*(uniform|normal|lognormal|truncnormal)\s*\((.*)\)\s*$", re.IGNORECASE | re.DOTALL)
ARGUMENTS = {"uniform": ("low", "high", "n"), "normal": ("mean", "std", "n"),
             "lognormal": ("median", "sigma", "n"), "truncnormal": ("mean", "std", "low", "high", "n")}


def _arguments(where: str, kind: str, args: str) -> tuple[list[float], int]:
    names = ARGUMENTS[kind]
    parts = [p.strip() for p in args.split(",")]
    if len(parts) != len(names) or not all(parts):
        raise ConfigError([f"{where}: {kind} takes {len(names)} numbers ({', '.join(names)})"])
    try:
        nums = [float(p) for p in parts]
    except ValueError:
        raise ConfigError([f"{where}: {kind} arguments must be numbers"]) from None
    if not all(math.isfinite(v) for v in nums):
        raise ConfigError([f"{where}: {kind} arguments must be finite numbers"])
    n = nums[-1]
    if not n.is_integer() or n < 1:
        raise ConfigError([f"{where}: the number of values must be a positive integer (got {n:g})"])
    return nums[:-1], int(n)


def _ndtr(x: np.ndarray) -> np.ndarray:
    from scipy.special import ndtr

    return ndtr(x)


def _ndtri(p: np.ndarray) -> np.ndarray:
    from scipy.special import ndtri

    return ndtri(p)


def draw(where: str, kind: str, args: str, *, rng: np.random.Generator, max_values: int) -> list[float]:
    """Draw the values of one random form.

    Parameters
    ----------
    where : the form as the user wrote it, for messages
    kind : 'uniform', 'normal', 'lognormal' or 'truncnormal'
    args : the text between the parentheses
    rng : the sweep's generator (advanced by the draw)
    max_values : the most values one axis may have

    Returns
    -------
    values : (n,) floats, in draw order

    Raises
    ------
    ConfigError : wrong arguments (count, non-numbers, std < 0, low >= high, an empty window)
    """
    kind = kind.lower()
    params, n = _arguments(where, kind, args)
    if n > max_values:
        raise ConfigError([f"{where}: {n} values, more than the {max_values} allowed per path"])
    if kind == "uniform":
        low, high = params
        if not low < high:
            raise ConfigError([f"{where}: needs low < high (got {low:g}, {high:g})"])
        values = rng.uniform(low, high, n)
    elif kind == "normal":
        mean, std = params
        if std < 0:
            raise ConfigError([f"{where}: std must be >= 0 (got {std:g})"])
        values = rng.normal(mean, std, n)
    elif kind == "lognormal":
        median, sigma = params
        if median <= 0 or sigma < 0:
            raise ConfigError([f"{where}: needs median > 0 and sigma >= 0 (got {median:g}, {sigma:g})"])
        values = median * np.exp(sigma * rng.standard_normal(n))
    else:
        mean, std, low, high = params
        if std <= 0 or not low < high:
            raise ConfigError([f"{where}: needs std > 0 and low < high (got std {std:g}, [{low:g}, {high:g}])"])
        a, b = (low - mean) / std, (high - mean) / std
        flip = a > 0  # a window in the upper tail: draw its mirror in the lower tail, where ndtr keeps its digits
        if flip:
            a, b = -b, -a
        p_lo, p_hi = _ndtr(np.array([a, b]))
        if not (p_hi > p_lo and p_hi - p_lo > 1e-300):
            raise ConfigError([f"{where}: [{low:g}, {high:g}] holds no probability of normal({mean:g}, {std:g})"])
        z = _ndtri(rng.uniform(p_lo, p_hi, n))
        values = np.clip(mean + std * (-z if flip else z), low, high)
    out = [float(v) for v in values]
    if not all(math.isfinite(v) for v in out):
        raise ConfigError([f"{where}: gives values that are not finite numbers"])
    return out
