"""Claims as data (mpjax/host/claims.py): band kinds, pass/fail, NaN, orderings, the runner's errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpjax.host.claims import (
    AS_STATED,
    REST,
    AtLeast,
    AtMost,
    Claim,
    ClaimSpec,
    Holds,
    Ordering,
    Spread,
    Within,
    evaluate,
    markdown_table,
    table,
)

NAN = float("nan")


def judge(check, value, paper=1.0, **spec) -> Claim:
    """The one claim of a one-row table whose ours is ``value``."""
    return evaluate([ClaimSpec("c", "a claim", paper, check, ours="x", **spec)], {"x": value})[0]


@pytest.mark.parametrize(
    "check, paper, ours, band, passed",
    [
        (Within(rel=0.15, abs=0.1e-2), -0.4e-2, -0.0047, "±15% relative or ±0.001 absolute (tolerance 0.001)", True),
        (Within(rel=0.15, abs=0.1e-2), 0.051, 0.0433, "±15% relative or ±0.001 absolute (tolerance 0.00765)", False),
        (Within(rel=0.5), 451.0, 676.0, "±50% relative (tolerance 226)", True),
        (Within(abs=5), 33, 38.0, "±5 absolute (tolerance 5)", True),
        (Within(), 1.0, 1.0, " (tolerance 0)", True),
        (Within(), 1.0, 3.0, " (tolerance 0)", False),
        (AtMost(0.10, fmt=".2f"), "comparable", 0.1, "≤ 0.10", True),
        (AtMost(27.8, unit="s"), 27.8, 42.0, "≤ 27.8 s", False),
        (AtLeast(10.0, note="an order of magnitude"), 21.5, 10.0, "≥ 10 (an order of magnitude)", True),
        (AtLeast(10.0, strict=True), 21.5, 10.0, "> 10", False),
        (AtMost(0.5, strict=True), 0.0, 0.4, "< 0.5", True),
        (Holds(AtLeast(2)), "several", 2, AS_STATED, True),
        (Holds(AtLeast(500.0, strict=True)), "always falls", math.inf, AS_STATED, True),
    ],
)
def test_numeric_bands_print_and_pass_as_stated(check, paper, ours, band, passed):
    claim = judge(check, ours, paper)
    assert (claim.band, claim.passed, claim.ours) == (band, passed, float(ours))
    assert isinstance(claim.ours, float) and claim.to_json()["pass"] is passed


@pytest.mark.parametrize(
    "check, value",
    [
        (Within(rel=1.0, abs=1.0), NAN),
        (Within(abs=1e300), math.inf),  # Within asks for a finite ours
        (AtLeast(0.0), NAN),
        (AtMost(1.0), NAN),
        (Holds(AtLeast(-1.0)), NAN),
        (Ordering(("a", "b")), {"a": NAN, "b": 0.0}),
        (Ordering(("a", "b"), "<="), {"a": 0.0, "b": NAN}),
    ],
)
def test_nan_ours_fails(check, value):
    assert not judge(check, value).passed


def test_ordering_chains_groups_rest_relation_factor():
    first50 = {"CGB": 0.90, "UCBC": 0.72, "Zooming": 0.70, "CAB1": 0.69}
    chain = Ordering(("CGB", "UCBC", "Zooming", "CAB1"), fmt=".2f")
    claim = judge(chain, first50, "0.9 > 0.6")
    assert claim.passed and claim.band == AS_STATED and claim.ours == "CGB 0.90, UCBC 0.72, Zooming 0.70, CAB1 0.69"
    assert not judge(chain, first50 | {"CAB1": 0.71}).passed
    assert judge(Ordering(("CGB", REST)), first50).passed  # the first above every other
    assert not judge(Ordering(("UCBC", REST)), first50).passed
    assert judge(Ordering((("a", "c"), "b"), ">"), {"a": 3, "b": 1, "c": 2}).passed  # b below both a and c
    assert judge(Ordering(("a", "b"), ">="), {"a": 1.0, "b": 1.0}).passed
    assert not judge(Ordering(("a", "b"), ">"), {"a": 1.0, "b": 1.0}).passed
    assert judge(Ordering(("lwr", "known"), "<=", factor=1.25), {"lwr": 125.0, "known": 100.0}).passed
    assert not judge(Ordering(("lwr", "known"), "<=", factor=1.25), {"lwr": 126.0, "known": 100.0}).passed
    assert judge(Ordering(("LAWER", REST), "<"), {"LAWER": 0.1, "CE-Tree": 2.0, "CE-Net": 1.0}).passed


def test_holds_a_predicate_and_rows_read_paths_templates_functions_and_when():
    margin = Holds(lambda v: v["LAWER"] - v["CE-Tree"] > 0.1 * abs(v["LAWER"]), fmt=".1f")
    results = {"final": {"LAWER": -47.6, "CE-Tree": -137.5}, "n": {"both": 3, "two": 4}, "nested": {0.005: [1.0, 2.0]}}
    rows = table(
        ClaimSpec("margin", "by 10 %", "LAWER ≫ CE-Tree", margin, ours="final"),
        ClaimSpec(
            "peaks",
            lambda r: f"{len(r['n'])} counts",
            "several",
            Holds(AtLeast(2)),
            ours=("n", "both"),
            shown="{n[both]} of {n[two]}",
        ),
        (
            ClaimSpec(f"path-{i}", "a key path", 1.0, Within(abs=1.0), ours=("nested", 0.005, i), shown=lambda r: "x")
            for i in range(2)
        ),
        ClaimSpec("skipped", "does not apply", 1.0, Within(), ours="missing", when=lambda r: "missing" in r),
    )
    claims = evaluate(rows, results)
    assert [c.id for c in claims] == ["margin", "peaks", "path-0", "path-1"]
    assert (claims[0].ours, claims[0].passed) == ("LAWER -47.6, CE-Tree -137.5", True)
    assert (claims[1].description, claims[1].ours, claims[1].passed) == ("2 counts", "3 of 4", True)
    assert [c.passed for c in claims[2:]] == [True, True] and claims[2].ours == "x"
    lines = markdown_table(claims)
    assert lines[0] == "| claim | description | paper | ours | band | pass | why it misses |"
    assert lines[4] == "| path-0 | a key path | 1 | x | ±1 absolute (tolerance 1) | ✅ |  |"


@pytest.mark.parametrize(
    "make, match",
    [
        (
            lambda: table(ClaimSpec("a", "", 1.0, Within(), ours="x"), ClaimSpec("a", "", 2.0, Within(), ours="y")),
            "twice",
        ),
        (lambda: table(ClaimSpec("a", "", 1.0, Within(), ours="x"), "b"), "not a ClaimSpec"),
        (lambda: ClaimSpec("a", "", "high", Within(), ours="x"), "paper"),
        (lambda: ClaimSpec("a", "", 1.0, "±10 %", ours="x"), "not a check"),
        (lambda: ClaimSpec("a", "", 1.0, Within(), ours=3), "ours"),
        (lambda: ClaimSpec("", "", 1.0, Within(), ours="x"), "id"),
        (lambda: Within(rel=-0.1), "Within.rel"),
        (lambda: AtLeast(math.nan), "AtLeast.bound"),
        (lambda: Ordering(("a",)), "at least 2"),
        (lambda: Ordering(("a", "b"), "≫"), "Ordering.relation"),
        (lambda: Ordering((REST, "a", REST)), "REST"),
        (lambda: Holds("positive"), "Holds.test"),
    ],
)
def test_a_bad_table_or_check_raises(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize(
    "check, results, shown, match",
    [
        (Within(), {"y": 1.0}, None, r"claim 'c': ours='x' cannot be computed.*'y'"),
        (Within(), {"x": "fast"}, None, "must be a real number"),
        (Within(), {"x": np.ones(2)}, None, "must be a real number"),
        (Ordering(("a", "b")), {"x": 1.0}, None, "must be a mapping"),
        (Ordering(("a", "b")), {"x": {"a": 1.0}}, None, "no 'b'"),
        (Ordering(("a", REST)), {"x": {"a": 1.0}}, None, "REST"),
        (AtLeast(1.0), {"x": 2.0}, "{z:.1f}", "shown="),
    ],
)
def test_a_claim_that_cannot_be_evaluated_raises(check, results, shown, match):
    with pytest.raises(ValueError, match=match):
        evaluate([ClaimSpec("c", "", 1.0, check, ours="x", shown=shown)], results)


def test_spread_interval_is_student_t_and_converts_ddof():
    from scipy import stats

    draws = np.array([1.0, 2.0, 4.0, 7.0])
    sp = Spread.of(draws)
    half = stats.t.ppf(0.975, 3) * draws.std(ddof=1) / 2.0
    assert sp.interval() == pytest.approx((draws.mean() - half, draws.mean() + half))
    # the same draws summarised as NumPy's default (ddof = 0) std give the same interval
    assert Spread(draws.mean(), draws.std(), 4).interval() == pytest.approx(sp.interval())
    assert Spread(3.0, 9.0, 1).interval() == (3.0, 3.0)  # one draw: no interval
    assert "95% CI, n = 4" in sp.text()
    for bad, match in (
        (lambda: Spread(1.0, 1.0, 0), "Spread.n"),
        (lambda: Spread(1.0, -1.0, 3), "Spread.std"),
        (lambda: Spread.of([]), "empty"),
    ):
        with pytest.raises(ValueError, match=match):
            bad()


def test_spreads_pass_on_the_whole_interval_and_flag_seed_sensitive_verdicts():
    tight, wide = Spread(1189.0, 30.0, 15, ddof=1), Spread(1189.0, 300.0, 15, ddof=1)
    assert judge(AtMost(1250.0), tight).passed  # [1172, 1206] ≤ 1250
    claim = judge(AtMost(1250.0), wide)  # [1023, 1355] straddles 1250: the mean alone would pass
    assert not claim.passed and claim.seed_sensitive and "seed-sensitive" in claim.reason
    assert claim.to_json()["seed_sensitive"] is True and "CI" in claim.ours
    far = judge(AtMost(500.0), tight)
    assert not far.passed and not far.seed_sensitive and far.reason == ""
    assert judge(Within(rel=0.15), tight, paper=1173.0).passed
    inside_mean = judge(Within(rel=0.15), wide, paper=1173.0)
    assert not inside_mean.passed and inside_mean.seed_sensitive
    assert judge(Holds(AtLeast(1000.0)), tight).passed
    # orderings of spreads: the intervals must be ordered; overlapping ones with ordered means are seed-sensitive
    order = Ordering(("PMP", "DMP"), "<")
    assert judge(order, {"PMP": tight, "DMP": Spread(1500.0, 30.0, 15, ddof=1)}).passed
    overlap = judge(order, {"PMP": wide, "DMP": Spread(1300.0, 300.0, 15, ddof=1)})
    assert not overlap.passed and overlap.seed_sensitive and overlap.ours.startswith("PMP 1189 [")
    assert not judge(Within(abs=1.0), Spread(float("nan"), 1.0, 5), paper=0.0).passed


def test_miss_reason_is_shown_only_when_the_claim_misses():
    spec = dict(miss_reason="the budget: {budget} episodes of the thesis' 2000")
    missed = evaluate([ClaimSpec("c", "d", 1.0, AtMost(1.0), ours="x", **spec)], {"x": 2.0, "budget": 200})[0]
    assert missed.reason == "the budget: 200 episodes of the thesis' 2000"
    assert missed.to_json()["reason"] == missed.reason
    passed = evaluate([ClaimSpec("c", "d", 1.0, AtMost(1.0), ours="x", **spec)], {"x": 0.5, "budget": 200})[0]
    assert passed.reason == "" and "reason" not in passed.to_json()
    assert markdown_table([missed])[2].endswith("| ❌ miss | the budget: 200 episodes of the thesis' 2000 |")
    with pytest.raises(ValueError, match="miss_reason"):
        ClaimSpec("c", "d", 1.0, AtMost(1.0), ours="x", miss_reason=3)
