"""Sweep specs: a typed model of a sweep file, and the list of runs it stands for.

A spec names a base scenario, the controllers, grid axes and random draws over any dotted
scenario key, and repetitions; :func:`load_spec` reads it from TOML (or a dict) and
:meth:`SweepSpec.plan` resolves every run into a typed, checked
:class:`~coopctrl.scenario.Scenario` before any of them starts. Each run's id is a
readable label plus a hash of its resolved scenario (canonical form), its controller,
its seed, its length and the coopctrl version: the same run, the same id, anywhere.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import sys
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import numpy as np

from .control import CONTROLLERS
from .errors import ScenarioError, SweepSpecError, SweepSpecFileError
from .keys import Number
from .scenario import Scenario, load_scenario

#: Random draws: the parameters each distribution takes.
DISTRIBUTIONS = {
    "uniform": ("low", "high"),
    "normal": ("mean", "std"),
    "log-uniform": ("low", "high"),
}
#: The scenario key that receives a repetition's seed, when the scenario model has it.
SEED_KEY = "uncertainty.seed"
SWEEP_DIR = Path(__file__).resolve().parent / "sweeps"  # the shipped example specs
MAX_RUNS = 1_000_000  # a spec resolving to more runs is refused before anything is made
_TOP = (
    "name",
    "description",
    "scenario",
    "controllers",
    "seed",
    "repetitions",
    "duration",
    "set",
    "grid",
    "random",
    "case",
)
_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]+")


@dataclass(frozen=True)
class Draw:
    """Random values of one numeric scenario key: ``distribution`` with its two parameters."""

    key: str
    distribution: str
    a: float  # low (uniform, log-uniform) or mean (normal)
    b: float  # high, or the standard deviation

    def sample(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """``count`` values drawn from ``rng``."""
        if self.distribution == "uniform":
            return rng.uniform(self.a, self.b, count)
        if self.distribution == "normal":
            return rng.normal(self.a, self.b, count)
        return np.exp(rng.uniform(math.log(self.a), math.log(self.b), count))


@dataclass(frozen=True)
class Case:
    """A named set of overrides, optionally on another base scenario."""

    label: str
    scenario: str | None = None
    overrides: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class PlannedRun:
    """One resolved run of a sweep: its id, its scenario, controller and where it came from."""

    id: str
    label: str
    controller: str
    scenario: Scenario
    overrides: tuple[tuple[str, Any], ...]  # what the spec set, in the row
    case: str
    draw: int | None
    repetition: int
    seed: int
    duration: float | None


@dataclass(frozen=True)
class SweepSpec:
    """A sweep, typed and checked (see the module docstring and :func:`load_spec`)."""

    name: str
    scenario: str
    controllers: tuple[str, ...]
    seed: int = 0
    repetitions: int = 1
    duration: float | None = None  # [s] each run stops after this much motion
    overrides: tuple[tuple[str, Any], ...] = ()
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    draws: int = 0
    random: tuple[Draw, ...] = ()
    cases: tuple[Case, ...] = ()
    description: str = ""
    folder: Path = field(default_factory=Path.cwd)  # relative scenario paths start here
    where: str = "sweep spec"

    def axes(self) -> list[str]:
        """The grid's keys, in order."""
        return [name for name, _ in self.grid]

    def plan(self) -> list[PlannedRun]:
        """Every run, resolved and checked, sorted by id; a bad one raises before any runs."""
        version = _version()
        bases: dict[str, Scenario] = {}
        runs: dict[str, PlannedRun] = {}
        seeded = SEED_KEY in {name for name, _, _ in Scenario.all_keys()}
        for case, point, draw, values in self._points():
            name = case.scenario or self.scenario
            if name not in bases:
                bases[name] = self._base(name)
            for repetition in range(self.repetitions):
                seed = derive_seed(self.seed, case.label, values, repetition)
                changes = dict(values) | ({SEED_KEY: seed} if seeded else {})
                label = _label(bases[name].name, case, point, draw, repetition, self.repetitions)
                try:
                    scenario = bases[name].override(changes) if changes else bases[name]
                except ScenarioError as error:
                    raise _locate(error, f"{self.where}: run '{label}'") from None
                for controller in self.controllers:
                    run = PlannedRun(
                        run_id(
                            f"{label}-{controller}",
                            scenario,
                            controller,
                            seed,
                            self.duration,
                            version,
                        ),
                        label,
                        controller,
                        scenario,
                        tuple(values.items()),
                        case.label,
                        draw,
                        repetition,
                        seed,
                        self.duration,
                    )
                    runs[run.id] = run
        self._warn_if_beyond(runs.values())
        return [runs[key] for key in sorted(runs)]

    def _warn_if_beyond(self, runs) -> None:
        """Say once, as ``coopctrl run --until`` does for one run, when ``duration`` is
        beyond some runs' scenarios (they run their scenario's duration)."""
        if self.duration is None:
            return
        short = [r.scenario.duration for r in runs if r.scenario.duration < self.duration]
        if short:
            lengths = ", ".join(f"{length:g} s" for length in sorted(set(short)))
            warnings.warn(
                f"{self.where}: duration {self.duration:g} s is beyond the scenario's for"
                f" {len(short)} run(s); they run the scenario's ({lengths})",
                UserWarning,
                stacklevel=3,
            )

    def _base(self, name: str) -> Scenario:
        path = self.folder / name
        source = path if path.suffix == ".toml" and path.is_file() else name
        try:
            return load_scenario(source)
        except ScenarioError as error:
            raise _locate(error, self.where) from None

    def _points(self):
        """(case, grid point, draw index, overrides) of every point, before repetitions."""
        names = [name for name, _ in self.grid]
        products = list(itertools.product(*(values for _, values in self.grid)))
        draws = self._draw_values()
        for case in self.cases or (Case(""),):
            for point in products:
                for index, drawn in draws:
                    values = dict(self.overrides) | dict(case.overrides)
                    values |= dict(zip(names, point, strict=True)) | drawn
                    yield case, dict(zip(names, point, strict=True)), index, values

    def _draw_values(self) -> list[tuple[int | None, dict[str, Any]]]:
        """The random draws, from one generator seeded with the spec's seed (keys sorted)."""
        if not self.draws:
            return [(None, {})]
        rng = np.random.default_rng(self.seed)
        integer = _integer_keys()
        columns = {}
        for draw in sorted(self.random, key=lambda d: d.key):
            values = draw.sample(rng, self.draws)
            columns[draw.key] = [
                int(np.rint(v)) if _pattern(draw.key) in integer else float(v) for v in values
            ]
        return [(i, {key: column[i] for key, column in columns.items()}) for i in range(self.draws)]

    def count(self) -> int:
        """How many runs the spec stands for (before identical ones merge)."""
        grid = math.prod(len(values) for _, values in self.grid)
        cases = max(1, len(self.cases))
        return cases * grid * max(1, self.draws) * self.repetitions * len(self.controllers)

    def as_dict(self) -> dict[str, Any]:
        """The spec as JSON-ready data (written beside the table)."""
        return {
            "name": self.name,
            "description": self.description,
            "scenario": self.scenario,
            "controllers": list(self.controllers),
            "seed": self.seed,
            "repetitions": self.repetitions,
            "duration": self.duration,
            "set": dict(self.overrides),
            "grid": {name: list(values) for name, values in self.grid},
            "random": {
                "draws": self.draws,
                "keys": {
                    d.key: {"distribution": d.distribution}
                    | dict(zip(DISTRIBUTIONS[d.distribution], (d.a, d.b), strict=True))
                    for d in self.random
                },
            },
            "case": [
                {"label": c.label, "scenario": c.scenario, "set": dict(c.overrides)}
                for c in self.cases
            ],
        }


def _version() -> str:
    from .experiment import version

    return version()


def run_id(
    label: str,
    scenario: Scenario,
    controller: str,
    seed: int,
    duration: float | None,
    version: str,
) -> str:
    """``label-HASH``: HASH is 12 hex digits of SHA-256 of what makes the run what it is."""
    identity = {
        "scenario": scenario.canonical(),
        "controller": controller,
        "seed": seed,
        "duration": duration,
        "coopctrl": version,
    }
    digest = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()
    return f"{_UNSAFE.sub('_', label)[:80]}-{digest[:12]}"


def derive_seed(seed: int, case: str, values: Mapping[str, Any], repetition: int) -> int:
    """A repetition's seed, from the spec's seed and the run's overrides (not its position),
    so that adding a grid value leaves the other runs' seeds and ids as they were."""
    text = json.dumps([seed, case, sorted(values.items()), repetition], default=str)
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "big") & 0x7FFFFFFF


def _label(scenario, case: Case, point, draw, repetition: int, repetitions: int) -> str:
    """A readable label: scenario, case, the grid's values, draw and repetition."""
    parts = [scenario] + ([case.label] if case.label else [])
    parts += [f"{name.rsplit('.', 1)[-1]}={_short(value)}" for name, value in point.items()]
    if draw is not None:
        parts.append(f"draw{draw}")
    if repetitions > 1:
        parts.append(f"rep{repetition}")
    return _UNSAFE.sub("_", "_".join(parts))


def _short(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return json.dumps(value, separators=(",", ":")) if not isinstance(value, str) else value


def _pattern(key: str) -> str:
    """A dotted key as :meth:`Scenario.all_keys` names it (list indices as ``[]``)."""
    return re.sub(r"\[\d+\]", "[]", key)


def _numeric_keys() -> dict[str, Number]:
    return {
        name: info.kind for name, _, info in Scenario.all_keys() if isinstance(info.kind, Number)
    }


def _integer_keys() -> set[str]:
    return {name for name, kind in _numeric_keys().items() if kind.integer}


def _locate(error: ScenarioError, where: str) -> ScenarioError:
    """``error`` with ``where`` in front of its message, its class and attributes kept."""
    located = error.__class__.__new__(error.__class__)
    located.__dict__.update(error.__dict__)
    located.args = (f"{where}: {error}",)
    return located


# ---------------------------------------------------------------------------- parsing


def load_spec(source: str | Path | Mapping[str, Any]) -> SweepSpec:
    """A :class:`SweepSpec` from a TOML file, a shipped spec's name (``fig2_mass_grid``) or a
    dict of the same shape; checked whole.

    Relative scenario paths are taken from the file's folder. A bad entry raises
    :class:`~coopctrl.errors.SweepSpecError` naming it, the value and what was expected.
    """
    if isinstance(source, Mapping):
        return parse_spec(source, Path.cwd(), "sweep spec")
    path = Path(source)
    if not path.suffix and not path.exists() and (SWEEP_DIR / f"{source}.toml").is_file():
        path = SWEEP_DIR / f"{source}.toml"
    try:
        raw = tomllib.loads(path.read_text())
    except OSError as error:
        shipped = ", ".join(sorted(p.stem for p in SWEEP_DIR.glob("*.toml")))
        raise SweepSpecFileError(
            str(path),
            f"cannot be read ({error.strerror}); give a TOML file or a shipped spec ({shipped})",
        ) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise SweepSpecFileError(str(path), f"is not valid TOML ({error})") from None
    raw.setdefault("name", path.stem)
    return parse_spec(raw, path.resolve().parent, str(path))


def parse_spec(raw: Mapping[str, Any], folder: Path, where: str) -> SweepSpec:
    """The spec of TOML-like data ``raw`` (``where`` names it in messages)."""
    check = _Checker(where)
    for name in raw:
        if name not in _TOP:
            check.fail(name, raw[name], f"one of the sweep keys {', '.join(_TOP)}")
    controllers = raw.get("controllers", ["adaptive-robust"])
    if isinstance(controllers, str):
        controllers = [controllers]
    if (
        not isinstance(controllers, list)
        or not controllers
        or any(c not in CONTROLLERS for c in controllers)
        or len(set(controllers)) != len(controllers)
    ):
        check.fail(
            "controllers", controllers, f"a list of distinct names of {', '.join(CONTROLLERS)}"
        )
    random = raw.get("random", {})
    if not isinstance(random, Mapping):
        check.fail("random", random, "a table (draws, keys)")
    spec = SweepSpec(
        name=check.label("name", raw.get("name", "sweep")),
        description=check.text("description", raw.get("description", "")),
        scenario=check.text("scenario", raw.get("scenario"), required=True),
        controllers=tuple(controllers),
        seed=check.integer("seed", raw.get("seed", 0), 0, 2**63 - 1),
        repetitions=check.integer("repetitions", raw.get("repetitions", 1), 1, MAX_RUNS),
        duration=check.duration(raw.get("duration")),
        overrides=tuple(_flat(check.table("set", raw.get("set", {}))).items()),
        grid=check.grid(raw.get("grid", {})),
        draws=check.integer("random.draws", random.get("draws", 0), 0, MAX_RUNS),
        random=check.draws(random),
        cases=check.cases(raw.get("case", [])),
        folder=folder,
        where=where,
    )
    check.consistent(spec)
    return spec


def _flat(data: Mapping[str, Any], prefix: str = "", stop: str | None = None) -> dict[str, Any]:
    """Nested tables as dotted keys (``{object: {mass: 3}}`` -> ``object.mass``); a table
    holding ``stop`` is a value, not a level."""
    flat: dict[str, Any] = {}
    for name, value in data.items():
        dotted = f"{prefix}{name}"
        if isinstance(value, Mapping) and (stop is None or stop not in value):
            flat.update(_flat(value, f"{dotted}.", stop))
        else:
            flat[dotted] = value
    return flat


@dataclass(frozen=True)
class _Checker:
    """The spec's checks, each raising :class:`SweepSpecError` at ``where``."""

    where: str

    def fail(self, key: str, value: Any, expected: str) -> None:
        raise SweepSpecError(self.where, key, value, expected)

    def text(self, key: str, value: Any, *, required: bool = False) -> str:
        if value is None and required:
            self.fail(key, value, "given: a shipped scenario name or a TOML file")
        if not isinstance(value, str) or (required and not value):
            self.fail(key, value, "a string")
        return value

    def label(self, key: str, value: Any) -> str:
        if not isinstance(value, str) or not value or _UNSAFE.search(value):
            self.fail(key, value, "a label of letters, digits and . _ = + -")
        return value

    def integer(self, key: str, value: Any, low: int, high: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            self.fail(key, value, f"a whole number from {low} to {high}")
        return value

    def duration(self, value: Any) -> float | None:
        if value is None:
            return None
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not 0 < value < math.inf
        ):
            self.fail("duration", value, "a finite time > 0 s")
        return float(value)

    def table(self, key: str, value: Any) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            self.fail(key, value, "a table of scenario keys and values")
        return value

    def grid(self, value: Any) -> tuple[tuple[str, tuple[Any, ...]], ...]:
        axes = []
        for name, values in _flat(self.table("grid", value)).items():
            if not isinstance(values, list) or not values:
                self.fail(f"grid.{name}", values, "a non-empty list of values")
            axes.append((name, tuple(values)))
        return tuple(axes)

    def draws(self, random: Mapping[str, Any]) -> tuple[Draw, ...]:
        for name in random:
            if name not in ("draws", "keys"):
                self.fail(f"random.{name}", random[name], "draws or keys")
        numeric = _numeric_keys()
        found = []
        for name, entry in _flat(
            self.table("random.keys", random.get("keys", {})), stop="distribution"
        ).items():
            key = f"random.keys.{name}"
            if _pattern(name) not in numeric:
                self.fail(
                    key, name, "a numeric scenario key (coopctrl schema --markdown lists them)"
                )
            if not isinstance(entry, Mapping) or entry.get("distribution") not in DISTRIBUTIONS:
                self.fail(
                    key, entry, f"a table with distribution = one of {', '.join(DISTRIBUTIONS)}"
                )
            found.append(self._draw(key, name, entry))
        return tuple(found)

    def _draw(self, key: str, name: str, entry: Mapping[str, Any]) -> Draw:
        kind = entry["distribution"]
        first, second = DISTRIBUTIONS[kind]
        extra = set(entry) - {"distribution", first, second}
        if extra:
            self.fail(
                f"{key}.{sorted(extra)[0]}",
                entry[sorted(extra)[0]],
                f"left out: {kind} takes {first} and {second}",
            )
        a, b = (entry.get(p) for p in (first, second))
        for param, value in ((first, a), (second, b)):
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not math.isfinite(value)
            ):
                self.fail(f"{key}.{param}", value, "a finite number")
        if kind == "normal" and not b > 0:
            self.fail(f"{key}.std", b, "a standard deviation > 0")
        if kind != "normal" and not a < b:
            self.fail(f"{key}.high", b, f"a number above low ({a:g})")
        if kind == "log-uniform" and not a > 0:
            self.fail(f"{key}.low", a, "a number > 0 (log-uniform)")
        return Draw(name, kind, float(a), float(b))

    def cases(self, value: Any) -> tuple[Case, ...]:
        if not isinstance(value, list):
            self.fail("case", value, "a list of tables ([[case]]: label, scenario, set)")
        cases = []
        for index, entry in enumerate(value):
            key = f"case[{index}]"
            entry = self.table(key, entry)
            for name in entry:
                if name not in ("label", "scenario", "set"):
                    self.fail(f"{key}.{name}", entry[name], "one of label, scenario, set")
            scenario = entry.get("scenario")
            cases.append(
                Case(
                    self.label(f"{key}.label", entry.get("label")),
                    None if scenario is None else self.text(f"{key}.scenario", scenario),
                    tuple(_flat(self.table(f"{key}.set", entry.get("set", {}))).items()),
                )
            )
        labels = [case.label for case in cases]
        if len(set(labels)) != len(labels):
            self.fail("case", labels, "cases with distinct labels")
        return tuple(cases)

    def consistent(self, spec: SweepSpec) -> None:
        """Keys given twice, draws without keys (and the reverse), too many runs."""
        grid = set(spec.axes())
        for draw in spec.random:
            if draw.key in grid:
                self.fail(f"random.keys.{draw.key}", draw.key, "a key not also on the grid")
        if bool(spec.draws) != bool(spec.random):
            self.fail("random.draws", spec.draws, "> 0 exactly when random.keys are given")
        if spec.count() > MAX_RUNS:
            self.fail("grid", spec.count(), f"at most {MAX_RUNS} runs in all")


__all__ = [
    "DISTRIBUTIONS",
    "SEED_KEY",
    "SWEEP_DIR",
    "Case",
    "Draw",
    "PlannedRun",
    "SweepSpec",
    "derive_seed",
    "load_spec",
    "parse_spec",
    "run_id",
]
