"""Campaign spec files (TOML, docs/campaigns.md): which scenarios, how many runs, what varies.

A spec is checked where it enters, like a scenario file: every error names the spec file, the
dotted key (``vary."physics.mu_sheet_desk".uniform``), the value and what is accepted. The
scenario files it names are read here too, once, so that workers receive only text.

Each ``[vary]`` key is a dotted scenario key; its value is applied to the scenario's TOML data
*before* the data is parsed by :mod:`mobipulator.scenario`, so a varied value is validated by the
same code as a value typed into a scenario file. At load time every key is tried at its nominal
value (a uniform's midpoint, a normal's mean, no jitter, a choice's first value) on every
scenario: an unknown key or a value of the wrong kind is refused before any run starts.
"""

from __future__ import annotations

import copy
import glob
import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator.errors import InvalidValueError, is_finite_number
from mobipulator.inputs import load_toml, parse_toml, read_text
from mobipulator.scenario import (
    DEFAULT_SCENARIO_NAME,
    MAX_SCENARIO_BYTES,
    SCENARIO_FILE,
    default_scenario_text,
    scenario_from_dict,
)

#: The ways a plan can be run, in the order the results table lists them.
#:   ideal: the exact no-slip simulator (what the planner predicts);
#:   open-loop: the plan's wheel commands through the scenario's Physics (``[physics]`` table);
#:   closed-loop: the executor (mobipulator.control) planning for itself and correcting from
#:   the simulated camera of the scenario's [sensing] table, on the scenario's Physics.
MODES = ("ideal", "open-loop", "closed-loop")

DISTRIBUTIONS = ("uniform", "normal", "jitter", "choice")
_TOP_KEYS = {
    "name",
    "description",
    "scenarios",
    "runs",
    "seed",
    "planner",
    "mode",
    "time_budget",
    "retries",
    "time_limit",
    "vary",
}
DEFAULT_TIME_BUDGET = 10.0
#: What a spec file is, for error messages.
SPEC_FILE = "a UTF-8 TOML campaign spec (docs/campaigns.md)"
DEFAULT_RETRIES = 2
# Limits on the work a spec implies, checked before any task is built (docs/campaigns.md).
#: Rows of one campaign (scenarios x runs x modes): a million rows is a 200 MB table.
MAX_ROWS = 1_000_000
#: Scenarios of one campaign.
MAX_SCENARIOS = 1000
#: Numbers drawn per varied key (``size``), and values of one ``choice``.
MAX_VARY_SIZE = 1000
#: Varied keys.
MAX_VARIED_KEYS = 100
#: Retries of a run whose worker died.
MAX_RETRIES = 10
#: Planning budget of each run [s].
MAX_TIME_BUDGET = 3600.0
#: [s] wall-clock limit of one run (all its modes) unless the spec says otherwise: a run takes
#: seconds; one that is stuck (a native loop, a deadlock) must not hold its worker for good.
DEFAULT_TIME_LIMIT = 600.0
#: [s] the longest per-run time limit a spec may ask for.
MAX_TIME_LIMIT = 86400.0


class CampaignSpecError(InvalidValueError):
    """A campaign spec file is malformed."""


@dataclass(frozen=True)
class Distribution:
    """How one scenario key varies from run to run.

    Attributes:
        key: dotted scenario key (``physics.mu_sheet_desk``, ``robot.start``).
        kind: one of :data:`DISTRIBUTIONS`.
        args: the distribution's numbers: ``uniform`` [low, high], ``normal`` [mean, std],
            ``jitter`` the standard deviation of each component of a normal offset added to
            the scenario's own value (one number for a scalar key), ``choice`` the values.
        size: for ``uniform`` and ``normal``: None for a number, n for a list of n numbers
            drawn independently.
    """

    key: str
    kind: str
    args: tuple[Any, ...]
    size: int | None = None

    def sample(self, rng: np.random.Generator) -> Any:
        """One draw: a float, a list of floats, or one of the choices (jitter: the offset)."""
        if self.kind == "uniform":
            lo, hi = self.args
            return _plain(rng.uniform(lo, hi, self.size))
        if self.kind == "normal":
            mean, std = self.args
            return _plain(rng.normal(mean, std, self.size))
        if self.kind == "jitter":
            std = np.asarray(self.args, dtype=float)
            offset = rng.normal(0.0, 1.0, std.shape) * std
            return _plain(offset) if len(self.args) > 1 else float(offset[0])
        return copy.deepcopy(self.args[int(rng.integers(len(self.args)))])

    def nominal(self) -> Any:
        """The value tried at load time: the middle of the distribution."""
        if self.kind in ("uniform", "normal"):
            mid = 0.5 * (self.args[0] + self.args[1]) if self.kind == "uniform" else self.args[0]
            return float(mid) if self.size is None else [float(mid)] * self.size
        if self.kind == "jitter":
            return 0.0 if len(self.args) == 1 else [0.0] * len(self.args)
        return copy.deepcopy(self.args[0])

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {self.kind: list(self.args)}
        if self.size is not None:
            d["size"] = self.size
        return d


def _plain(x: Any) -> Any:
    """numpy draws as plain Python floats (lists for arrays), for TOML data and the table."""
    if isinstance(x, np.ndarray):
        return [float(v) for v in x]
    return float(x)


@dataclass(frozen=True)
class ScenarioSource:
    """A scenario of the campaign.

    Attributes:
        label: how the results table names it: the path as written relative to the spec's
            folder, or ``default`` for the embedded scenario.
        text: the TOML text (what workers receive).
    """

    label: str
    text: str


@dataclass(frozen=True)
class CampaignSpec:
    """A parsed, checked campaign spec.

    Attributes:
        name: the campaign's name.
        scenarios: in order; a scenario's index in this tuple seeds its runs.
        runs: runs per scenario.
        seed: the campaign seed: run ``j`` of scenario ``i`` samples its parameters from
            ``numpy.random.default_rng([seed, i, j])``.
        planner: a registered planner (``search`` or ``seed``).
        modes: the modes every run is executed in (same sampled parameters for each mode).
        time_budget: [s] planning budget of each run, planned as that many seconds' worth of
            work units (:mod:`mobipulator.planning.budget`): the same plans, hence the same
            table, on every machine at any load.
        retries: how many times a run whose worker died is started again before it is
            recorded as an error.
        time_limit: [s] wall-clock limit of one run (all its modes): past it the run is a
            ``timeout`` row (like ``retries``, not part of the fingerprint: it changes no
            finished run's row).
        vary: the varied keys, in sorted key order (the order they are drawn in).
        description: free text.
        source: the spec file.
    """

    name: str
    scenarios: tuple[ScenarioSource, ...]
    runs: int
    seed: int
    planner: str
    modes: tuple[str, ...]
    time_budget: float = DEFAULT_TIME_BUDGET
    retries: int = DEFAULT_RETRIES
    time_limit: float = DEFAULT_TIME_LIMIT
    vary: tuple[Distribution, ...] = ()
    description: str = ""
    source: str = "<spec>"

    @property
    def total_runs(self) -> int:
        """Rows the results table has when the campaign is complete."""
        return len(self.scenarios) * self.runs * len(self.modes)

    def fingerprint(self) -> str:
        """A hash of everything that determines the results (not the description or source).

        A results file written for another fingerprint is not resumed.
        """
        content = {
            "name": self.name,
            "scenarios": [[s.label, s.text] for s in self.scenarios],
            "runs": self.runs,
            "seed": self.seed,
            "planner": self.planner,
            "modes": list(self.modes),
            "time_budget": self.time_budget,
            "vary": {d.key: d.to_dict() for d in self.vary},
        }
        blob = json.dumps(content, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


# ------------------------------------------------------------------------------------------
# Applying parameters to scenario data


def apply_parameters(
    data: Mapping[str, Any], parameters: Sequence[tuple[str, str, Any]]
) -> dict[str, Any]:
    """A deep copy of scenario TOML ``data`` with ``parameters`` applied.

    Args:
        data: parsed scenario TOML.
        parameters: (key, kind, value) triples; ``kind`` ``jitter`` adds ``value`` to the
            scenario's own value at ``key``, any other kind sets it. Missing tables on the way
            to a key are created (``physics.mu_sheet_desk`` on a scenario without [physics]).

    Raises:
        InvalidValueError: a key runs through a value that is not a table, or a jitter whose
            key the scenario does not set, or whose length differs from the scenario's value.
    """
    out = copy.deepcopy(dict(data))
    for key, kind, value in parameters:
        parts = key.split(".")
        table: dict[str, Any] = out
        for i, part in enumerate(parts[:-1]):
            nxt = table.setdefault(part, {})
            if not isinstance(nxt, dict):
                where = ".".join(parts[: i + 1])
                raise InvalidValueError(key, nxt, f"a key inside a table ({where} is not one)")
            table = nxt
        last = parts[-1]
        if kind != "jitter":
            table[last] = copy.deepcopy(value)
            continue
        base = table.get(last)
        if base is None:
            raise InvalidValueError(key, None, "a key the scenario sets (jitter adds to it)")
        if isinstance(value, list):
            ok = (
                isinstance(base, list)
                and len(base) == len(value)
                and all(is_finite_number(b) for b in base)
            )
            if not ok:
                raise InvalidValueError(
                    key, base, f"a list of {len(value)} numbers to add a jitter of that length to"
                )
            table[last] = [float(b) + v for b, v in zip(base, value, strict=True)]
        else:
            if not is_finite_number(base):
                raise InvalidValueError(key, base, "a number to add a one-number jitter to")
            table[last] = float(base) + value
    return out


# ------------------------------------------------------------------------------------------
# Parsing


class _Reader:
    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, key: str, value: Any, accepted: str) -> CampaignSpecError:
        return CampaignSpecError(key, value, accepted, self.source)

    def integer(
        self,
        data: Mapping[str, Any],
        key: str,
        low: int,
        default: int | None,
        high: int = 2**63 - 1,
    ) -> int:
        accepted = f"an integer >= {low}" if high >= 2**63 - 1 else f"an integer {low}..{high}"
        if key not in data:
            if default is None:
                raise self.error(key, None, f"{accepted} (missing)")
            return default
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
            raise self.error(key, v, accepted)
        return v


def _numbers(v: Any) -> bool:
    return isinstance(v, list) and all(is_finite_number(x) for x in v)


def _distribution(r: _Reader, key: str, table: Any) -> Distribution:
    where = f"vary.{_quote(key)}"
    parts = key.split(".")
    if not key or any(not p for p in parts):
        raise r.error(where, table, "a dotted scenario key such as physics.mu_sheet_desk")
    if not isinstance(table, Mapping):
        raise r.error(where, table, f"a table with one of {list(DISTRIBUTIONS)}")
    unknown = sorted(set(table) - {*DISTRIBUTIONS, "size"})
    if unknown:
        raise r.error(
            f"{where}.{unknown[0]}", table[unknown[0]], f"one of {[*DISTRIBUTIONS, 'size']}"
        )
    kinds = [k for k in DISTRIBUTIONS if k in table]
    if len(kinds) != 1:
        raise r.error(where, dict(table), f"exactly one of {list(DISTRIBUTIONS)}")
    kind = kinds[0]
    args = table[kind]
    at = f"{where}.{kind}"
    size: int | None = None
    if "size" in table:
        size = table["size"]
        if kind not in ("uniform", "normal"):
            raise r.error(f"{where}.size", size, "no size (only uniform and normal take one)")
        if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= MAX_VARY_SIZE:
            raise r.error(f"{where}.size", size, f"an integer 1..{MAX_VARY_SIZE}")
    if kind == "uniform":
        if not (_numbers(args) and len(args) == 2 and args[0] <= args[1]):
            raise r.error(at, args, "[low, high] with finite numbers, low <= high")
    elif kind == "normal":
        if not (_numbers(args) and len(args) == 2 and args[1] >= 0):
            raise r.error(at, args, "[mean, std] with finite numbers, std >= 0")
    elif kind == "jitter":
        if is_finite_number(args):
            args = [args]
        if not (_numbers(args) and 1 <= len(args) <= MAX_VARY_SIZE and all(x >= 0 for x in args)):
            raise r.error(
                at, args, f"a standard deviation >= 0, or a list of 1..{MAX_VARY_SIZE} of them"
            )
    elif not (isinstance(args, list) and 1 <= len(args) <= MAX_VARY_SIZE):
        raise r.error(at, args, f"a list of 1..{MAX_VARY_SIZE} values")
    return Distribution(key, kind, tuple(float(a) if kind != "choice" else a for a in args), size)


def _quote(key: str) -> str:
    return f'"{key}"' if "." in key else key


def _scenarios(r: _Reader, raw: Any, folder: Path) -> tuple[ScenarioSource, ...]:
    if isinstance(raw, str):
        raw = [raw]
    if not isinstance(raw, list) or not raw or not all(isinstance(s, str) for s in raw):
        raise r.error("scenarios", raw, 'a non-empty list of paths, globs or "default"')
    found: list[ScenarioSource] = []
    seen: set[str] = set()
    for i, entry in enumerate(raw):
        if entry in ("default", DEFAULT_SCENARIO_NAME) and not (folder / entry).exists():
            if "default" not in seen:
                seen.add("default")
                found.append(ScenarioSource("default", default_scenario_text()))
            continue
        pattern = entry if Path(entry).is_absolute() else str(folder / entry)
        matches = sorted(glob.glob(pattern)) if glob.has_magic(entry) else [pattern]
        if not matches:
            raise r.error(f"scenarios[{i}]", entry, "a glob that matches at least one file")
        for m in matches:
            p = Path(m)
            label = m if Path(entry).is_absolute() else os.path.relpath(m, folder)
            if label in seen:
                continue
            try:
                text = read_text(p, SCENARIO_FILE, max_bytes=MAX_SCENARIO_BYTES)
            except InvalidValueError as exc:
                raise r.error(f"scenarios[{i}]", entry, exc.accepted) from None
            seen.add(label)
            found.append(ScenarioSource(label, text))
    return tuple(found)


def spec_from_dict(
    data: Mapping[str, Any], source: str = "<spec>", folder: Path | None = None
) -> CampaignSpec:
    """Build and check a spec from parsed TOML; scenario paths are relative to ``folder``."""
    from mobipulator.planning.registry import PLANNERS

    r = _Reader(source)
    folder = Path(".") if folder is None else folder
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise r.error(unknown[0], data[unknown[0]], f"one of the keys {sorted(_TOP_KEYS)}")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise r.error("name", name, "a non-empty string")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise r.error("description", description, "a string")
    if "scenarios" not in data:
        raise r.error("scenarios", None, 'a list of paths, globs or "default" (missing)')
    runs = r.integer(data, "runs", 1, None, high=MAX_ROWS)
    seed = r.integer(data, "seed", 0, 0, high=2**63 - 1)
    retries = r.integer(data, "retries", 0, DEFAULT_RETRIES, high=MAX_RETRIES)
    planner = data.get("planner", "search")
    if not isinstance(planner, str) or planner not in PLANNERS:
        raise r.error("planner", planner, f"one of {sorted(PLANNERS)}")
    raw_modes = data.get("mode", ["ideal"])
    if isinstance(raw_modes, str):
        raw_modes = [raw_modes]
    if not isinstance(raw_modes, list) or not raw_modes:
        raise r.error("mode", raw_modes, f"a non-empty list of {list(MODES)}")
    for m in raw_modes:
        if not isinstance(m, str) or m not in MODES:
            raise r.error("mode", m, f"one of {list(MODES)}")
    if len(set(raw_modes)) != len(raw_modes):
        raise r.error("mode", raw_modes, "each mode at most once")
    modes = tuple(m for m in MODES if m in raw_modes)
    budget = data.get("time_budget", DEFAULT_TIME_BUDGET)
    if not is_finite_number(budget) or not 0 < budget <= MAX_TIME_BUDGET:
        raise r.error("time_budget", budget, f"a number of seconds > 0 and <= {MAX_TIME_BUDGET:g}")
    limit = data.get("time_limit", DEFAULT_TIME_LIMIT)
    if not is_finite_number(limit) or not 0 < limit <= MAX_TIME_LIMIT:
        raise r.error("time_limit", limit, f"a number of seconds > 0 and <= {MAX_TIME_LIMIT:g}")
    # The rows the spec implies, before a scenario file is read or a task built: the tasks
    # are built up front, so 10 million runs would be gigabytes before the first run.
    raw_scenarios = data["scenarios"]
    entries = len(raw_scenarios) if isinstance(raw_scenarios, list) else 1
    if entries > MAX_SCENARIOS:
        raise r.error("scenarios", f"{entries} entries", f"at most {MAX_SCENARIOS} scenarios")
    _check_rows(r, "runs", runs, entries, len(modes))
    scenarios = _scenarios(r, raw_scenarios, folder)
    if len(scenarios) > MAX_SCENARIOS:
        raise r.error("scenarios", f"{len(scenarios)} files", f"at most {MAX_SCENARIOS} scenarios")
    _check_rows(r, "runs", runs, len(scenarios), len(modes))
    raw_vary = data.get("vary", {})
    if not isinstance(raw_vary, Mapping):
        raise r.error("vary", raw_vary, "a [vary] table of dotted scenario keys")
    if len(raw_vary) > MAX_VARIED_KEYS:
        raise r.error("vary", f"{len(raw_vary)} keys", f"at most {MAX_VARIED_KEYS} varied keys")
    vary = tuple(_distribution(r, k, raw_vary[k]) for k in sorted(raw_vary))
    spec = CampaignSpec(
        name=name,
        scenarios=scenarios,
        runs=runs,
        seed=seed,
        planner=planner,
        modes=modes,
        time_budget=float(budget),
        retries=retries,
        time_limit=float(limit),
        vary=vary,
        description=description,
        source=source,
    )
    _try_nominal(spec)
    return spec


def _check_rows(r: _Reader, key: str, runs: int, scenarios: int, modes: int) -> None:
    rows = runs * scenarios * modes
    if rows > MAX_ROWS:
        raise r.error(
            key,
            runs,
            f"at most {MAX_ROWS} rows in all (runs x {scenarios} scenarios x {modes} modes "
            f"= {rows}): at most {MAX_ROWS // (scenarios * modes)} runs",
        )


def _try_nominal(spec: CampaignSpec) -> None:
    """Apply every varied key at its nominal value to every scenario and parse the result.

    An error here is the spec's: it names the varied key and the scenario it was applied to.
    """
    for sc in spec.scenarios:
        label = sc.label
        data = parse_toml(
            sc.text, f"{spec.source}: scenario {label}", SCENARIO_FILE, CampaignSpecError
        )
        params = [(d.key, d.kind, d.nominal()) for d in spec.vary]
        where = f"{spec.source}: scenario {label}"
        try:
            scenario_from_dict(apply_parameters(data, params), source=where)
        except InvalidValueError as exc:
            f = exc.field
            varied = [
                d.key
                for d in spec.vary
                if f == d.key
                or d.key.startswith(f + ".")
                or f.startswith((d.key + ".", d.key + "["))
            ]
            prefix = f"vary.{_quote(varied[0])} -> " if varied else ""
            raise CampaignSpecError(f"{prefix}{f}", exc.value, exc.accepted, where) from None


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and check a campaign spec file."""
    data = load_toml(path, SPEC_FILE, CampaignSpecError, max_bytes=MAX_SCENARIO_BYTES)
    return spec_from_dict(data, source=str(path), folder=Path(path).parent)


__all__ = [
    "DISTRIBUTIONS",
    "MODES",
    "CampaignSpec",
    "CampaignSpecError",
    "Distribution",
    "ScenarioSource",
    "apply_parameters",
    "load_spec",
    "spec_from_dict",
]
