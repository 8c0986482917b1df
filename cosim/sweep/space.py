"""Parameter spaces of a sweep: grid axes, distributions for random sampling, constants.

A *space* is a mapping ``name -> entry``:

* a list or tuple of values: a **grid axis** (every combination of all axes is run);
* a :class:`Distribution` (:class:`Uniform`, :class:`LogUniform`, :class:`Normal`,
  :class:`IntUniform`, :class:`Choice`, :class:`Seed`): a **random** parameter, drawn
  ``n`` times per grid point;
* a plain scalar (float, int, str, bool): a **constant** given to every run.

Values are JSON scalars (finite floats, ints, strings, booleans), so that a run's
parameters can be written to and read back from its result file exactly.

Determinism. The draw of random parameter ``name`` for sample ``j`` comes from its own
stream ``SeedSequence(seed, spawn_key=(j, crc32(name)))``: it depends on the sweep seed,
the sample index and the parameter's name only - not on the number of samples, the
other parameters, the grid point (common random numbers: sample j of every grid point
sees the same draws, so differences between grid points are not masked by sampling
noise), the worker count or the order in which runs finish.

Run identity. A run is (function, sweep seed, grid point, sample index, drawn values);
its id is the first 16 hex digits of the SHA-256 of the canonical JSON of these (the
sample index is left out for sample 0, so that raising n from 1 keeps the first runs).
Editing anything else (the number of samples, other grid values, the executor, the
output folder) keeps the ids of the runs that stay, so a rerun skips them; changing a
value, a distribution or the seed changes the ids of the runs concerned. Each run gets its own
``numpy.random.SeedSequence(seed, spawn_key=(int(run_id, 16),))`` for noise.
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import hashlib
import itertools
import json
import math
import zlib
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = [
    "Distribution", "Uniform", "LogUniform", "Normal", "IntUniform", "Choice", "Seed",
    "RunSpec", "Space", "run_id_of", "canonical_json", "DISTRIBUTIONS",
]

_SCALARS = (bool, int, float, str)


def _check_scalar(name: str, value: Any, where: str) -> Any:
    """A JSON scalar (numpy scalars converted); raises naming the parameter otherwise."""
    if isinstance(value, np.generic):
        value = value.item()
    if not isinstance(value, _SCALARS):
        raise TypeError(f"{where} {name!r}: values must be numbers, strings or booleans, "
                        f"got {type(value).__name__} {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where} {name!r}: values must be finite, got {value!r}")
    return value


def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and no whitespace (floats as Python's shortest repr)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def run_id_of(function: str, seed: int, params: Mapping[str, Any], sample: int = 0) -> str:
    """The stable id of a run (16 hex digits), see the module docstring."""
    key = {"function": function, "seed": int(seed), "params": dict(params)}
    if sample:  # sample 0 is keyed by its parameters alone: going from n = 1 to n > 1 keeps it
        key["sample"] = int(sample)
    return hashlib.sha256(canonical_json(key).encode()).hexdigest()[:16]


# ---- distributions ---------------------------------------------------------------------
class Distribution(ABC):
    """A random parameter: ``sample(rng)`` returns one JSON scalar."""

    kind: str = ""
    #: constructor keys of the spec form {dist = kind, ...} -> required?
    keys: dict[str, bool] = {}

    @abstractmethod
    def sample(self, rng: np.random.Generator) -> Any:
        """One draw from ``rng``."""

    def spec(self) -> dict:
        """The TOML/JSON form: ``{"dist": kind, key: value, ...}``."""
        out = {"dist": self.kind}
        for k in self.keys:
            v = getattr(self, k)
            if v is not None:
                out[k] = list(v) if isinstance(v, tuple) else v
        return out

    def __repr__(self):
        args = ", ".join(f"{k}={getattr(self, k)!r}" for k in self.keys if getattr(self, k) is not None)
        return f"{type(self).__name__}({args})"

    def __eq__(self, other):
        return type(self) is type(other) and self.spec() == other.spec()

    def __hash__(self):
        return hash(canonical_json(self.spec()))


def _finite(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    return float(v)


class Uniform(Distribution):
    """Uniform on [low, high)."""

    kind = "uniform"
    keys = {"low": True, "high": True}

    def __init__(self, low: float, high: float):
        self.low, self.high = _finite("low", low), _finite("high", high)
        if not self.high > self.low:
            raise ValueError(f"Uniform: high ({high}) must be greater than low ({low})")

    def sample(self, rng):
        return float(rng.uniform(self.low, self.high))


class LogUniform(Distribution):
    """Log-uniform on [low, high), 0 < low < high (scale factors over decades)."""

    kind = "loguniform"
    keys = {"low": True, "high": True}

    def __init__(self, low: float, high: float):
        self.low, self.high = _finite("low", low), _finite("high", high)
        if not (0.0 < self.low < self.high):
            raise ValueError(f"LogUniform: need 0 < low < high, got low={low}, high={high}")

    def sample(self, rng):
        return float(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))


class Normal(Distribution):
    """Normal(mean, std), optionally truncated to [low, high] (by rejection)."""

    kind = "normal"
    keys = {"mean": True, "std": True, "low": False, "high": False}

    def __init__(self, mean: float, std: float, low: float | None = None, high: float | None = None):
        self.mean, self.std = _finite("mean", mean), _finite("std", std)
        if not self.std > 0.0:
            raise ValueError(f"Normal: std must be positive, got {std}")
        self.low = None if low is None else _finite("low", low)
        self.high = None if high is None else _finite("high", high)
        lo = -math.inf if self.low is None else self.low
        hi = math.inf if self.high is None else self.high
        if not lo < hi:
            raise ValueError(f"Normal: low ({low}) must be below high ({high})")
        # probability mass inside [lo, hi]: refuse truncations that would loop for long
        cdf = lambda x: 0.5 * math.erfc(-(x - self.mean) / (self.std * math.sqrt(2.0)))
        if cdf(hi) - cdf(lo) < 1e-3:
            raise ValueError(f"Normal({mean}, {std}) truncated to [{low}, {high}] keeps less "
                             f"than 0.1 % of the mass")

    def sample(self, rng):
        while True:
            x = float(rng.normal(self.mean, self.std))
            if (self.low is None or x >= self.low) and (self.high is None or x <= self.high):
                return x


class IntUniform(Distribution):
    """Integer uniform on low..high (both included)."""

    kind = "int"
    keys = {"low": True, "high": True}

    def __init__(self, low: int, high: int):
        if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in (low, high)):
            raise TypeError(f"IntUniform: low and high must be integers, got {low!r}, {high!r}")
        self.low, self.high = int(low), int(high)
        if not self.high >= self.low:
            raise ValueError(f"IntUniform: high ({high}) must be >= low ({low})")

    def sample(self, rng):
        return int(rng.integers(self.low, self.high, endpoint=True))


class Choice(Distribution):
    """One of ``values`` (optionally with probabilities ``p``)."""

    kind = "choice"
    keys = {"values": True, "p": False}

    def __init__(self, values: Sequence[Any], p: Sequence[float] | None = None):
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) or len(values) == 0:
            raise ValueError(f"Choice: values must be a non-empty list, got {values!r}")
        self.values = tuple(_check_scalar(f"[{i}]", v, "Choice value") for i, v in enumerate(values))
        if p is not None:
            p = tuple(float(x) for x in p)
            if len(p) != len(self.values) or any(x < 0 or not math.isfinite(x) for x in p) \
                    or abs(sum(p) - 1.0) > 1e-9:
                raise ValueError(f"Choice: p must be {len(self.values)} non-negative "
                                 f"probabilities summing to 1, got {p!r}")
        self.p = p

    def sample(self, rng):
        k = int(rng.choice(len(self.values), p=self.p))
        return self.values[k]


class Seed(Distribution):
    """An integer seed in [0, 2**31 - 1] for a run's own random generators (noise)."""

    kind = "seed"
    keys = {}

    def sample(self, rng):
        return int(rng.integers(0, 2 ** 31 - 1))


#: dist name (TOML ``dist = "..."``) -> class
DISTRIBUTIONS: dict[str, type[Distribution]] = {
    c.kind: c for c in (Uniform, LogUniform, Normal, IntUniform, Choice, Seed)}


# ---- runs ------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: ``run_id`` (stable hash), ``index`` (position in the sweep),
    ``sample`` (sample index within its grid point, 0 for a pure grid with n = 1),
    ``params`` (all parameters: constants, grid values, drawn values)."""

    run_id: str
    index: int
    sample: int
    params: dict


class Space:
    """The parameter space of a sweep (see the module docstring).

    ``n``: samples per grid point; required when there are random parameters; for a
    pure grid it defaults to 1, and n > 1 repeats each grid point n times with different
    run seeds (replicates).
    """

    def __init__(self, space: Mapping[str, Any], n: int | None = None):
        if not isinstance(space, Mapping):
            raise TypeError(f"the space must be a mapping name -> values, got {type(space).__name__}")
        self.grid: dict[str, tuple] = {}
        self.random: dict[str, Distribution] = {}
        self.fixed: dict[str, Any] = {}
        for name, entry in space.items():
            if not isinstance(name, str) or not name:
                raise TypeError(f"parameter names must be non-empty strings, got {name!r}")
            if isinstance(entry, Distribution):
                self.random[name] = entry
            elif isinstance(entry, (list, tuple, np.ndarray)):
                values = tuple(_check_scalar(name, v, "grid axis") for v in entry)
                if not values:
                    raise ValueError(f"grid axis {name!r} has no values")
                if len(set(map(canonical_json, values))) != len(values):
                    raise ValueError(f"grid axis {name!r} repeats a value: {list(values)}")
                self.grid[name] = values
            else:
                self.fixed[name] = _check_scalar(name, entry, "constant")
        if n is None:
            if self.random:
                raise ValueError(f"random parameters {sorted(self.random)} need a number of "
                                 f"samples n (per grid point)")
            n = 1
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n (samples per grid point) must be a positive integer, got {n!r}")
        self.n = int(n)

    @property
    def n_grid(self) -> int:
        return math.prod(len(v) for v in self.grid.values())

    def __len__(self) -> int:
        return self.n_grid * self.n

    def draws(self, seed: int, j: int) -> dict:
        """The random parameters of sample ``j``."""
        out = {}
        for name, dist in self.random.items():
            ss = np.random.SeedSequence(int(seed), spawn_key=(int(j), zlib.crc32(name.encode())))
            out[name] = dist.sample(np.random.default_rng(ss))
        return out

    def runs(self, function: str, seed: int) -> list[RunSpec]:
        """All runs, grid point by grid point, samples in order within each."""
        names = list(self.grid)
        draws = [self.draws(seed, j) for j in range(self.n)]
        out = []
        index = 0
        for combo in itertools.product(*(self.grid[k] for k in names)):
            point = dict(zip(names, combo))
            for j in range(self.n):
                params = {**self.fixed, **point, **draws[j]}
                out.append(RunSpec(run_id_of(function, seed, params, j), index, j, params))
                index += 1
        return out

    def describe(self) -> dict:
        """JSON form for the sweep manifest."""
        return {"fixed": dict(self.fixed), "grid": {k: list(v) for k, v in self.grid.items()},
                "random": {k: d.spec() for k, d in self.random.items()}, "n": self.n}
