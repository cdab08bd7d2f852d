"""The catalogue: one TOML file per case in ``cases/``.

A case file names its problem family, its parameters (any key of the
family's defaults or of :class:`sphbench.core.Options`), and per dimension
the default resolution and the accuracy gates.  Every key is checked, so a
misspelt parameter is an error, not a silently ignored setting.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from sphbench.core import Options
from sphbench.problems import family
from sphbench.schemes import scheme_options

_OPTION_NAMES = set(Options.names()) - {"ndim", "boundary", "lower", "upper", "gravity",
                                         "potential_centre", "frame_velocity"}


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _family_value(key: str, value, default, number: str = "a finite number"):
    """A family parameter checked against the kind of its default: numbers
    finite (integers where the default is one), strings, booleans, and lists
    of the same length and kinds; ``number`` names what a number must be."""
    def wrong(expected: str):
        return CaseError(f"parameter {key!r} must be {expected}, got {value!r}")

    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise wrong("true or false")
    elif _is_number(default):
        if not (_is_number(value) and math.isfinite(value)):
            raise wrong(number)
        if isinstance(default, int) and value != int(value):
            raise wrong("an integer")
        return type(default)(value)
    elif isinstance(default, str):
        if not isinstance(value, str):
            raise wrong("a string")
    elif isinstance(default, (list, tuple)):
        if not (isinstance(value, (list, tuple)) and len(value) == len(default)):
            raise wrong(f"a list of {len(default)} entries")
        return [_family_value(f"{key}[{i}]", v, d)
                for i, (v, d) in enumerate(zip(value, default, strict=True))]
    return value


class CaseError(ValueError):
    """A malformed case file or an invalid parameter."""


def cases_directory() -> Path:
    """``$SPHBENCH_CASES``, else the repository's cases/, else the installed copy."""
    env = os.environ.get("SPHBENCH_CASES")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parent
    for candidate in (here.parent / "cases", here / "cases"):
        if candidate.is_dir():
            return candidate
    raise CaseError("cannot find the cases directory (set SPHBENCH_CASES)")


@dataclass(frozen=True)
class Gate:
    """metric <= threshold; ``measured`` and ``margin`` record where it came from.

    ``xfail`` names why the scheme is known not to meet it (kept visible as an
    expected failure rather than loosened)."""

    metric: str
    threshold: float
    measured: float | None = None
    margin: str = ""
    xfail: str = ""


@dataclass(frozen=True)
class OrderGate:
    """Fitted convergence order of a metric >= minimum (nightly tier)."""

    metric: str
    minimum: float
    measured: float | None = None
    margin: str = ""
    theory: float | None = None
    xfail: str = ""


@dataclass
class Case:
    name: str
    family: str
    description: str
    parameters: dict
    dims: dict[int, dict] = field(default_factory=dict)
    path: Path | None = None
    regression: dict[str, dict] = field(default_factory=dict)
    """Per metric: the regression tolerance (rtol, atol, direction) overriding
    the defaults of :mod:`sphbench.regress`."""
    tier: str = "quick"
    """The first tier that runs the case: "quick" (every tier) or "nightly"
    (a long run, e.g. 1000 orbits, which the quick tier and CI leave out)."""
    file_parameters: dict = field(default_factory=dict)
    """The parameters as the case file gives them, before the scheme it names
    is resolved: a scheme's options can depend on the dimension."""

    def default_resolution(self, dim: int) -> int:
        return int(self._dim(dim)["resolution"])

    def gates(self, dim: int) -> list[Gate]:
        entries = self._dim(dim).get("gate", {})
        return [Gate(metric=k, threshold=float(v["max"]), measured=v.get("measured"),
                     margin=v.get("margin", ""), xfail=v.get("xfail", ""))
                for k, v in entries.items()]

    def resolutions(self, dim: int) -> list[int]:
        """Resolutions of the convergence study (nightly tier)."""
        return [int(r) for r in self._dim(dim).get("resolutions", [])]

    def order_gates(self, dim: int) -> list[OrderGate]:
        entries = self._dim(dim).get("order", {})
        return [OrderGate(metric=k, minimum=float(v["min"]), measured=v.get("measured"),
                          margin=v.get("margin", ""), theory=v.get("theory"),
                          xfail=v.get("xfail", ""))
                for k, v in entries.items()]

    def _dim(self, dim: int) -> dict:
        if dim not in self.dims:
            known = ", ".join(str(d) for d in sorted(self.dims))
            raise CaseError(f"case {self.name!r} has no {dim}-D setup; it has: {known}")
        return self.dims[dim]

    def with_overrides(self, overrides: dict, dim: int | None = None) -> dict:
        """The case parameters with ``overrides`` applied; unknown keys are errors.

        A ``scheme`` among the overrides first sets its options (see
        sphbench.schemes); the other overrides are applied after it.  With
        ``dim``, the schemes (the case file's and the overrides') give their
        options for that dimension."""
        if dim is None:
            params = dict(self.parameters)
        else:
            params = self._applied(dict(family(self.family).DEFAULTS),
                                   self.file_parameters, dim)
        return self._applied(params, overrides, dim)

    def _applied(self, params: dict, overrides: dict, dim: int | None) -> dict:
        allowed = set(family(self.family).DEFAULTS) | _OPTION_NAMES | {"scheme"}
        if "scheme" in overrides:
            try:
                params.update(scheme_options(overrides["scheme"], dim))
            except ValueError as error:
                raise CaseError(f"case {self.name!r}: {error}") from None
        module = family(self.family)
        defaults = module.DEFAULTS
        for key, value in overrides.items():
            if key not in allowed:
                raise CaseError(
                    f"unknown parameter {key!r} for case {self.name!r}; "
                    f"known: {', '.join(sorted(allowed))}")
            if key in defaults:
                positive = key in getattr(module, "POSITIVE", ())
                non_negative = key in getattr(module, "NON_NEGATIVE", ())
                number = ("a positive number" if positive else
                          "a non-negative number" if non_negative else "a finite number")
                value = _family_value(key, value, defaults[key], number)
                if (positive and not value > 0) or (non_negative and not value >= 0):
                    raise CaseError(f"parameter {key!r} must be {number}, got {value!r}")
            params[key] = value
        return params

    def options(self, params: dict, dim: int) -> Options:
        values = {k: params[k] for k in _OPTION_NAMES if k in params}
        for key, value in values.items():
            default = getattr(Options, key)
            if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
                values[key] = float(value)
            elif type(default) is not type(values[key]):
                raise CaseError(f"parameter {key!r} must be {type(default).__name__}, "
                                f"got {value!r}")
            if isinstance(values[key], float) and not math.isfinite(values[key]):
                raise CaseError(f"parameter {key!r} must be finite, got {value!r}")
        return Options(ndim=dim, **values)


#: Values of a case file's ``tier`` key, the first tier that runs the case.
CASE_TIERS = ("quick", "nightly")


def load_case(name_or_path: str | os.PathLike) -> Case:
    """Read and check one case file (by catalogue name or path)."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = cases_directory() / f"{name_or_path}.toml"
    if not path.is_file():
        raise CaseError(f"no case {str(name_or_path)!r} (looked for {path})")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise CaseError(f"malformed case file {path}: {error}") from None
    unknown = set(data) - {"name", "family", "description", "tier", "parameters", "dim",
                           "regression"}
    if unknown:
        raise CaseError(f"{path}: unknown top-level keys {sorted(unknown)}")
    for key in ("name", "family", "parameters", "dim"):
        if key not in data:
            raise CaseError(f"{path}: missing required key {key!r}")
    try:
        module = family(data["family"])
    except ValueError as error:
        raise CaseError(f"{path}: {error}") from None
    parameters = dict(module.DEFAULTS)
    tier = data.get("tier", "quick")
    if tier not in CASE_TIERS:
        raise CaseError(f"{path}: tier must be one of {', '.join(CASE_TIERS)}, got {tier!r}")
    case = Case(name=str(data["name"]), family=str(data["family"]),
                description=str(data.get("description", "")), parameters=parameters,
                path=path, tier=tier, file_parameters=dict(data["parameters"]))
    case.parameters = case.with_overrides(data["parameters"])
    dims = {}
    for key, entry in data["dim"].items():
        if key not in ("1", "2", "3") or not isinstance(entry, dict):
            raise CaseError(f"{path}: [dim.{key}] must be dim.1, dim.2 or dim.3")
        if not isinstance(entry.get("resolution"), int) or entry["resolution"] < 2:
            raise CaseError(f"{path}: [dim.{key}] needs an integer resolution >= 2")
        unknown = set(entry) - {"resolution", "resolutions", "gate", "order"}
        if unknown:
            raise CaseError(f"{path}: unknown keys {sorted(unknown)} in [dim.{key}]")
        for metric, gate in entry.get("gate", {}).items():
            if not isinstance(gate, dict) or not isinstance(gate.get("max"), (int, float)):
                raise CaseError(f"{path}: gate {metric!r} in dim.{key} needs a numeric 'max'")
        for metric, gate in entry.get("order", {}).items():
            if not isinstance(gate, dict) or not isinstance(gate.get("min"), (int, float)):
                raise CaseError(f"{path}: order gate {metric!r} in dim.{key} needs a numeric 'min'")
        resolutions = entry.get("resolutions", [])
        if not (isinstance(resolutions, list) and all(isinstance(r, int) and r >= 2
                                                      for r in resolutions)):
            raise CaseError(f"{path}: resolutions in dim.{key} must be integers >= 2")
        dims[int(key)] = entry
    case.dims = dims
    case.regression = _regression_tolerances(path, data.get("regression", {}))
    return case


#: Keys of a [regression.METRIC] table and the directions it may name.
REGRESSION_KEYS = {"rtol", "atol", "direction"}
REGRESSION_DIRECTIONS = ("lower", "higher", "either")


def _regression_tolerances(path: Path, table) -> dict[str, dict]:
    """[regression.METRIC] tables: rtol, atol (non-negative numbers), direction."""
    if not isinstance(table, dict):
        raise CaseError(f"{path}: [regression] must be a table of [regression.METRIC] tables")
    out = {}
    for metric, entry in table.items():
        if not isinstance(entry, dict):
            raise CaseError(f"{path}: regression.{metric} must be a table "
                            f"with keys {sorted(REGRESSION_KEYS)}")
        unknown = set(entry) - REGRESSION_KEYS
        if unknown:
            raise CaseError(f"{path}: unknown keys {sorted(unknown)} in [regression.{metric}]; "
                            f"known: {sorted(REGRESSION_KEYS)}")
        for key in ("rtol", "atol"):
            value = entry.get(key, 0.0)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not (math.isfinite(value) and value >= 0):
                raise CaseError(f"{path}: regression.{metric}.{key} must be a non-negative "
                                f"number, got {value!r}")
        if entry.get("direction", "lower") not in REGRESSION_DIRECTIONS:
            raise CaseError(f"{path}: regression.{metric}.direction must be one of "
                            f"{', '.join(REGRESSION_DIRECTIONS)}, got {entry['direction']!r}")
        out[str(metric)] = dict(entry)
    return out


def catalogue() -> list[Case]:
    return [load_case(p) for p in sorted(cases_directory().glob("*.toml"))]
