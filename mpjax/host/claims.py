"""Claims as data: a reproduction's table of checkable statements and the one runner that judges it.

A seed text reports numbers and orderings; a reproduction states each as one row of a table
(DESIGN.md rule 10) and computes a *results* dict; :func:`evaluate` judges every row against the
results and returns the :class:`Claim` records that :mod:`mpjax.host.report` writes to
``results.json`` and prints in ``report.md`` (:func:`markdown_table`).

Notation (one row, :class:`ClaimSpec`):

* ``id``, ``description`` — what the report shows; ids are unique within a table.
* ``paper`` — the seed's value: a number for :class:`Within`, a string or number otherwise.
* ``check`` — the band or ordering that decides ``pass`` (never written by hand):

  ================================  ==============================================================
  ``Within(rel, abs)``              ours finite and |ours − paper| ≤ max(rel·|paper|, abs)
  ``AtLeast(b)`` / ``AtMost(b)``    ours ≥ b / ours ≤ b (``strict=True``: > / <)
  ``Ordering(order, relation, f)``  named values in the stated order: a R f·b for every a of a
                                    group and b of the next group (R one of >, ≥, <, ≤)
  ``Holds(test)``                   a property as stated: a bound (AtLeast, AtMost) or a predicate
  ================================  ==============================================================

* ``ours`` — how our value is computed from the results: a key, a tuple of keys (a path into
  nested dicts) or a function of the results dict.
* ``shown`` — what the report prints as ours where that differs from the value checked (an
  ordering prints its numbers): a ``str.format`` template filled from the results
  (``"{final[PMP]:.0f} vs {final[DMP]:.0f}"``) or a function of the results.
* ``when`` — a predicate of the results: the row applies only when it holds (a sub-experiment
  or a method that a run mode leaves out).

* ``miss_reason`` — one line saying why the claim misses where the cause is known (a template
  or a function of the results, so the reason carries its number); shown only when it fails.

**Spreads** (issue 24, "judge claims by their spread, not one draw"). Where ours is a mean over
trials (or seeds, or noisy rollouts), ``ours`` returns a :class:`Spread` (mean, standard
deviation, number of draws) and the check judges its two-sided 95 % Student-t confidence
interval for the mean, not the mean alone:

* a bound (``AtLeast``/``AtMost``, also inside ``Holds``) passes when the whole interval meets it;
* ``Within`` passes when the whole interval lies inside the band;
* an ``Ordering`` of spreads passes when the intervals are ordered (a's lower end above b's upper
  end for ``>``, with the factor applied to b's interval);
* the claim is **seed-sensitive** when the interval straddles the band's edge (the mean alone
  could pass or fail depending on the draw): it then fails — a verdict that depends on the seed
  is not a reproduction — and the report says so (``Claim.seed_sensitive``).

A plain number is judged as before (a spread of one draw). The interval is printed with ours
(``1189 [1108, 1270] (95% CI, n = 15)``).

A NaN fails every check: comparisons with NaN are false, and ``Within`` asks for a finite ours
(a bound takes ±inf as it compares: an infinite cost is above every bound). Ordering values are
compared as given, not converted, so a R f·b keeps their precision.
Bands print as the reports have always printed them (``±15% relative or ±0.001 absolute
(tolerance 0.001)``, ``≤ 0.10``, ``ordering / property as stated``).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import operator
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from mpjax._checks import check_bool, check_choice, check_float
from mpjax.host.jsonio import json_safe

Results = Mapping[str, Any]
AS_STATED = "ordering / property as stated"  # the band of every qualitative check
REST = ...  # in an Ordering: every named value the order does not list

_RELATIONS = {">": operator.gt, ">=": operator.ge, "<": operator.lt, "<=": operator.le}


@dataclasses.dataclass(frozen=True)
class Claim:
    """One checkable statement of a seed text and what we measured for it (a judged row)."""

    id: str
    description: str
    paper: Any
    ours: Any
    band: str
    passed: bool
    seed_sensitive: bool = False  # a spread straddling the band's edge (the verdict depends on the draw)
    reason: str = ""  # why it misses, where known (ClaimSpec.miss_reason); "" for a pass

    def to_json(self) -> dict:
        out = {
            "id": self.id,
            "description": self.description,
            "paper": json_safe(self.paper),
            "ours": json_safe(self.ours),
            "band": self.band,
            "pass": bool(self.passed),
        }
        if self.seed_sensitive:
            out["seed_sensitive"] = True
        if self.reason:
            out["reason"] = self.reason
        return out


@dataclasses.dataclass(frozen=True)
class Spread:
    """A mean over ``n`` independent draws (trials, seeds, noisy rollouts) and their spread.

    Attributes:
      mean: the sample mean.
      std: the draws' standard deviation (``ddof`` as computed by the experiment; with ``ddof=0``
        it is converted to the unbiased estimate before the interval is formed).
      n: the number of draws (≥ 1; one draw has no interval: it is judged as a plain number).
      ddof: the delta degrees of freedom ``std`` was computed with (NumPy's default is 0).
      level: the interval's confidence level.
    """

    mean: float
    std: float
    n: int
    ddof: int = 0
    level: float = 0.95

    def __post_init__(self) -> None:
        if not isinstance(self.n, int | np.integer) or isinstance(self.n, bool) or self.n < 1:
            raise ValueError(f"Spread.n={self.n!r} must be an integer >= 1")
        if self.ddof not in (0, 1):
            raise ValueError(f"Spread.ddof={self.ddof!r} must be 0 or 1")
        check_float("Spread.level", self.level, 0.0, 1.0)
        object.__setattr__(self, "mean", _number(self.mean, "Spread.mean"))
        object.__setattr__(self, "std", _number(self.std, "Spread.std"))
        if not self.std >= 0:
            raise ValueError(f"Spread.std={self.std!r} must be >= 0")

    @classmethod
    def of(cls, draws: Any, level: float = 0.95) -> Spread:
        """The spread of a 1-D sequence of draws (NaN/inf draws make the mean non-finite)."""
        x = np.asarray(draws, dtype=float).ravel()
        if x.size == 0:
            raise ValueError("Spread.of(draws): draws is empty; give at least one draw")
        return cls(float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else 0.0, int(x.size), ddof=1, level=level)

    def interval(self) -> tuple[float, float]:
        """The two-sided ``level`` Student-t confidence interval for the mean."""
        if self.n == 1 or not math.isfinite(self.mean):
            return self.mean, self.mean
        from scipy import stats  # a dependency of jax; imported on use

        s = self.std * math.sqrt(self.n / (self.n - 1)) if self.ddof == 0 else self.std
        half = float(stats.t.ppf(0.5 + self.level / 2, self.n - 1)) * s / math.sqrt(self.n)
        return self.mean - half, self.mean + half

    def text(self, fmt: str = ".4g") -> str:
        """``"mean [lo, hi] (95% CI, n = N)"``; a single draw prints as its value."""
        if self.n == 1:
            return f"{self.mean:{fmt}}"
        lo, hi = self.interval()
        return f"{self.mean:{fmt}} [{lo:{fmt}}, {hi:{fmt}}] ({self.level:.0%} CI, n = {self.n})"


def _ends(value: Any, what: str = "ours") -> tuple[float, float]:
    """(lower, upper) of ours: a Spread's interval, or a plain number twice."""
    if isinstance(value, Spread):
        return value.interval()
    x = _number(value, what)
    return x, x


def _point(value: Any, what: str = "ours") -> float:
    return value.mean if isinstance(value, Spread) else _number(value, what)


def _shown(value: Any) -> Any:
    """What the report prints as ours: a Spread as its text, a number as a float."""
    return value.text() if isinstance(value, Spread) and value.n > 1 else _point(value)


# ---------------------------------------------------------------------------------------
# Checks: judge(paper, value) -> (ours as recorded, band, passed, seed_sensitive); ValueError if it cannot


def _number(value: Any, what: str = "ours") -> float:
    """``value`` as a float; ValueError unless it is a real number (0-d arrays included)."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{what}={value!r} must be a real number")
    return float(value)


@dataclasses.dataclass(frozen=True)
class Within:
    """|ours − paper| ≤ max(rel·|paper|, abs), ours finite; ``paper`` must be a finite number."""

    rel: float = 0.0
    abs: float = 0.0

    def __post_init__(self) -> None:
        check_float("Within.rel", self.rel, 0.0, low_open=False)
        check_float("Within.abs", self.abs, 0.0, low_open=False)

    def judge(self, paper: Any, value: Any) -> tuple[Any, str, bool, bool]:
        lo, hi = _ends(value)
        tol = max(self.rel * abs(paper), self.abs)
        parts = (f"±{self.rel:.0%} relative" if self.rel else "", f"±{self.abs:g} absolute" if self.abs else "")
        band = " or ".join(b for b in parts if b)
        inside = lambda x: math.isfinite(x) and abs(x - paper) <= tol  # noqa: E731
        passed = inside(lo) and inside(hi)
        # straddling: the interval meets the band but is not inside it
        sensitive = not passed and math.isfinite(lo) and math.isfinite(hi) and lo <= paper + tol and hi >= paper - tol
        return _shown(value), f"{band} (tolerance {tol:.3g})", passed, sensitive


@dataclasses.dataclass(frozen=True)
class _Bound:
    """ours compared with a fixed bound (:class:`AtLeast`, :class:`AtMost`)."""

    bound: float
    strict: bool = False
    fmt: str = "g"  # how the band prints the bound
    unit: str = ""
    note: str = ""  # printed in parentheses after the bound

    _relations: ClassVar[dict] = {}  # strict -> (symbol, test)

    def __post_init__(self) -> None:
        check_float(f"{type(self).__name__}.bound", self.bound, -math.inf, low_open=False)
        check_bool(f"{type(self).__name__}.strict", self.strict)

    def judge(self, paper: Any, value: Any) -> tuple[Any, str, bool, bool]:
        lo, hi = _ends(value)
        symbol, test = self._relations[self.strict]
        band = f"{symbol} {self.bound:{self.fmt}}" + (f" {self.unit}" if self.unit else "")
        band += f" ({self.note})" if self.note else ""
        ok_lo, ok_hi = bool(test(lo, self.bound)), bool(test(hi, self.bound))
        return _shown(value), band, ok_lo and ok_hi, ok_lo != ok_hi


@dataclasses.dataclass(frozen=True)
class AtLeast(_Bound):
    """ours ≥ bound (``strict``: ours > bound); the band prints ``≥ bound[ unit][ (note)]``."""

    _relations: ClassVar[dict] = {True: (">", operator.gt), False: ("≥", operator.ge)}


@dataclasses.dataclass(frozen=True)
class AtMost(_Bound):
    """ours ≤ bound (``strict``: ours < bound); the band prints ``≤ bound[ unit][ (note)]``."""

    _relations: ClassVar[dict] = {True: ("<", operator.lt), False: ("≤", operator.le)}


def _listing(value: Mapping, fmt: str) -> str:
    """``"name v, name v"`` of a mapping, in its order (``fmt``: the values' format spec)."""
    return ", ".join(f"{k} {v:{fmt}}" for k, v in value.items())


@dataclasses.dataclass(frozen=True)
class Ordering:
    """Named values in a stated order; ours is a mapping name → number.

    Attributes:
      order: the names from first to last; an entry is a name, a tuple of names (a group whose
        members all stand in that place) or :data:`REST` (every name of ours not listed).
      relation: how each value relates to every value of the next group: ``>``, ``>=``, ``<``, ``<=``.
      factor: compare a R factor·b (``"<=", factor=1.25``: within 25 % of b).
      fmt: the values' format in the printed ours (``"name v, name v"`` in the mapping's order).
    """

    order: tuple
    relation: str = ">"
    factor: float = 1.0
    fmt: str = "g"

    def __post_init__(self) -> None:
        check_choice("Ordering.relation", self.relation, tuple(_RELATIONS))
        check_float("Ordering.factor", self.factor, 0.0)
        if not isinstance(self.order, tuple) or len(self.order) < 2:
            raise ValueError(f"Ordering.order={self.order!r} must be a tuple of at least 2 names or groups")
        if sum(g is REST for g in self.order) > 1:
            raise ValueError(f"Ordering.order={self.order!r} may hold REST (...) at most once")
        for g in self.order:
            names = g if isinstance(g, tuple) else (g,)
            if g is not REST and not (names and all(isinstance(n, str) for n in names)):
                raise ValueError(f"Ordering.order entry {g!r} must be a name, a tuple of names or REST (...)")

    def groups(self, value: Mapping) -> list[tuple[str, ...]]:
        """The order's groups resolved against the names of ``value``; ValueError for a missing name."""
        listed = {n for g in self.order if g is not REST for n in (g if isinstance(g, tuple) else (g,))}
        missing = sorted(listed - set(value))
        if missing:
            raise ValueError(f"ours has no {', '.join(map(repr, missing))}; it has {', '.join(map(repr, value))}")
        groups = []
        for g in self.order:
            names = tuple(n for n in value if n not in listed) if g is REST else (g if isinstance(g, tuple) else (g,))
            if not names:
                raise ValueError(f"REST (...) of {self.order!r} is empty: ours {list(value)!r} has nothing else")
            groups.append(names)
        return groups

    def judge(self, paper: Any, value: Any) -> tuple[str, str, bool, bool]:
        if not isinstance(value, Mapping):
            raise ValueError(f"ours={value!r} must be a mapping name -> number for an Ordering")
        for name, v in value.items():
            if not isinstance(v, Spread):
                _number(v, f"ours[{name!r}]")
        test = _RELATIONS[self.relation]
        groups = self.groups(value)
        pairs = [(a, b) for first, second in itertools.pairwise(groups) for a in first for b in second]
        if not any(isinstance(v, Spread) for v in value.values()):
            # Values are compared as given (not converted to float): a R factor·b in their own precision.
            passed = all(test(value[a], self.factor * value[b]) for a, b in pairs)
            return _listing(value, self.fmt), AS_STATED, bool(passed), False
        # Spreads: every pair's intervals ordered (the worst ends), seed-sensitive where the means are
        # ordered but the intervals overlap.
        greater = self.relation in (">", ">=")
        worst = [
            test(_ends(value[a])[0 if greater else 1], self.factor * _ends(value[b])[1 if greater else 0])
            for a, b in pairs
        ]
        means = [test(_point(value[a]), self.factor * _point(value[b])) for a, b in pairs]
        passed = all(worst)
        shown = ", ".join(
            f"{k} {_shown(v) if isinstance(v, Spread) else format(v, self.fmt)}" for k, v in value.items()
        )
        return shown, AS_STATED, passed, not passed and all(means)


@dataclasses.dataclass(frozen=True)
class Holds:
    """A property as stated: ``test`` is a bound (``Holds(AtLeast(10))``) or a predicate of ours.

    The band prints as every qualitative claim's (:data:`AS_STATED`); ours prints as the value
    (a mapping as ``"name v, name v"`` with ``fmt``) unless the row says how (``shown``).
    """

    test: AtLeast | AtMost | Callable[[Any], Any]
    fmt: str = "g"

    def __post_init__(self) -> None:
        if not (isinstance(self.test, _Bound) or callable(self.test)):
            raise ValueError(f"Holds.test={self.test!r} must be AtLeast, AtMost or a predicate of ours")

    def judge(self, paper: Any, value: Any) -> tuple[Any, str, bool, bool]:
        if isinstance(self.test, _Bound):
            ours, _, passed, sensitive = self.test.judge(paper, value)
            return ours, AS_STATED, passed, sensitive
        shown = _listing(value, self.fmt) if isinstance(value, Mapping) else value
        return shown, AS_STATED, bool(self.test(value)), False


Check = Within | AtLeast | AtMost | Ordering | Holds


# ---------------------------------------------------------------------------------------
# Rows and the runner


@dataclasses.dataclass(frozen=True)
class ClaimSpec:
    """One row of a claims table (see the module docstring for the fields)."""

    id: str
    description: str | Callable[[Results], str]
    paper: Any
    check: Check
    ours: str | tuple | Callable[[Results], Any]
    shown: str | Callable[[Results], Any] | None = None
    when: Callable[[Results], bool] | None = None
    miss_reason: str | Callable[[Results], str] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise ValueError(f"ClaimSpec.id={self.id!r} must be a non-empty string")
        if not (isinstance(self.description, str) or callable(self.description)):
            raise ValueError(f"claim {self.id!r}: description={self.description!r} must be a string or a function")
        if not isinstance(self.check, Within | AtLeast | AtMost | Ordering | Holds):
            raise ValueError(
                f"claim {self.id!r}: check={self.check!r} is not a check; allowed: Within, AtLeast, AtMost, "
                "Ordering, Holds"
            )
        if isinstance(self.check, Within):
            _number(self.paper, f"claim {self.id!r}: paper")
            if not math.isfinite(self.paper):
                raise ValueError(f"claim {self.id!r}: paper={self.paper!r} must be finite for Within")
        if not (isinstance(self.ours, str | tuple) or callable(self.ours)):
            raise ValueError(f"claim {self.id!r}: ours={self.ours!r} must be a key, a tuple of keys or a function")
        if self.shown is not None and not (isinstance(self.shown, str) or callable(self.shown)):
            raise ValueError(f"claim {self.id!r}: shown={self.shown!r} must be a template string or a function")
        if self.when is not None and not callable(self.when):
            raise ValueError(f"claim {self.id!r}: when={self.when!r} must be a function of the results")
        if self.miss_reason is not None and not (isinstance(self.miss_reason, str) or callable(self.miss_reason)):
            raise ValueError(
                f"claim {self.id!r}: miss_reason={self.miss_reason!r} must be a template string or a function"
            )


def table(*specs: ClaimSpec | Iterable[ClaimSpec]) -> tuple[ClaimSpec, ...]:
    """A claims table: the rows (or nested iterables of rows) in report order, checked for repeated ids.

    Raises:
      ValueError: a row that is not a :class:`ClaimSpec`, or an id that appears twice.
    """
    rows: list[ClaimSpec] = []

    def add(item: Any) -> None:
        if isinstance(item, ClaimSpec):
            rows.append(item)
        elif isinstance(item, Iterable) and not isinstance(item, str | bytes | Mapping):
            for x in item:
                add(x)
        else:
            raise ValueError(f"claims table row {item!r} is not a ClaimSpec")

    add(specs)
    seen: set[str] = set()
    for row in rows:
        if row.id in seen:
            raise ValueError(f"claim id {row.id!r} appears twice in the claims table; ids must be unique")
        seen.add(row.id)
    return tuple(rows)


def evaluate(specs: Sequence[ClaimSpec], results: Results) -> list[Claim]:
    """Judge every applicable row of a claims table against an experiment's results.

    Args:
      specs: the table (:func:`table`, or any sequence of :class:`ClaimSpec`).
      results: the experiment's results dict that the rows' ``ours``/``shown``/``when`` read.

    Returns:
      the :class:`Claim` of each row whose ``when`` holds, in table order.

    Raises:
      ValueError: a repeated id, or a row that cannot be evaluated (a key missing from the
        results, ours of the wrong kind for its check, a template that does not fill).
    """
    claims = []
    for spec in table(*specs):
        if spec.when is not None and not _read(spec, "when", spec.when, results):
            continue
        value = _read(spec, "ours", spec.ours, results)
        try:
            ours, band, passed, sensitive = spec.check.judge(spec.paper, value)
        except ValueError as e:
            raise ValueError(f"claim {spec.id!r}: {type(spec.check).__name__} cannot judge it: {e}") from None
        if spec.shown is not None:
            ours = _read(spec, "shown", spec.shown, results)
            if isinstance(value, Spread) and value.n > 1 and isinstance(ours, str) and "CI" not in ours:
                ours = f"{ours} ({value.text()})"  # a custom text still shows the interval judged
        description = spec.description if isinstance(spec.description, str) else spec.description(results)
        reason = ""
        if not passed:
            if sensitive:
                reason = "seed-sensitive: the 95% interval straddles the band's edge"
            if spec.miss_reason is not None:
                known = _read(spec, "shown", spec.miss_reason, results)  # a template like shown's
                reason = f"{reason}; {known}" if reason else str(known)
        claims.append(Claim(spec.id, description, spec.paper, ours, band, bool(passed), bool(sensitive), reason))
    return claims


def _read(spec: ClaimSpec, name: str, how: Any, results: Results) -> Any:
    """``ours``, ``shown`` or ``when`` of a row: a key path, a template (shown) or a function of the results."""
    try:
        if callable(how):
            return how(results)
        if name == "shown":
            return how.format_map(results)
        value = results
        for k in how if isinstance(how, tuple) else (how,):
            value = value[k]
        return value
    except (KeyError, IndexError, TypeError, AttributeError) as e:
        keys = ", ".join(map(repr, results)) if isinstance(results, Mapping) else type(results).__name__
        raise ValueError(
            f"claim {spec.id!r}: {name}={how!r} cannot be computed from the results ({type(e).__name__}: {e}); "
            f"the results have {keys}"
        ) from e


def markdown_table(claims: Sequence[Claim]) -> list[str]:
    """The claims as the lines of a markdown table (id, description, paper, ours, band, pass, why it misses)."""
    lines = ["| claim | description | paper | ours | band | pass | why it misses |", "|---|---|---|---|---|---|---|"]
    for c in claims:
        j = c.to_json()
        lines.append(
            f"| {j['id']} | {j['description']} | {cell(j['paper'])} | {cell(j['ours'])} | {j['band']} | "
            f"{mark(j)} | {j.get('reason', '')} |"
        )
    return lines


def mark(claim_json: Mapping) -> str:
    """The pass cell of a judged claim (its JSON form): ✅, ❌ miss, or ❌ seed-sensitive."""
    if claim_json["pass"]:
        return "✅"
    return "❌ seed-sensitive" if claim_json.get("seed_sensitive") else "❌ miss"


def cell(v: Any) -> str:
    """A value as a report cell: floats to 4 significant digits, lists element-wise."""
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(cell(x) for x in v) + "]"
    return str(v)
