"""The thesis's claims per experiment, declared once, and the comparison table of ours beside them.

Each :class:`Claim` names a quantity, the thesis's value with its source (table, figure and the line
of the thesis text, ``../shared/seeds/000_7a31776d23c94beb.txt``), the metric of ours it is compared
with (a dotted path into that experiment's ``report.json`` metrics, e.g. ``imp_pct.vy``) and a
:class:`Rule` that gives the verdict: ``reproduced``, ``better``, ``worse`` or ``not comparable``,
with a "why". :func:`comparison` builds the table of a report (``report.json`` ``comparison``,
written by :meth:`ExperimentResult.save`); a claim whose metric the report does not have raises
:class:`ClaimError` naming the experiment, the claim and the missing metric, so that a renamed
metric cannot silently drop a comparison.

The tables of docs/experiments.md are generated (scripts/gen_docs.py) from these declarations and
the numbers of a stated run (seed 0) stored in ``windhover/experiments/data/thesis_results.json``
(:mod:`windhover.experiments.thesis_results` regenerates it).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

VERDICTS = ("reproduced", "better", "worse", "not comparable")
THESIS_TEXT = "../shared/seeds/000_7a31776d23c94beb.txt"


class ClaimError(RuntimeError):
    """A claim names a metric the report does not have (the message names both)."""

    def __str__(self) -> str:
        return str(self.args[0])


@dataclass(frozen=True)
class Rule:
    """How ours is judged against the thesis's value.

    ``kind``:

    * ``"within"``: reproduced if |ours - thesis| <= ``tol``, else ``better`` or ``worse`` by
      ``better`` ("higher" or "lower" is better);
    * ``"holds"``: the thesis states a property of the result (``op`` ``limit``: ``<``, ``>``, or on
      the magnitude ``|<|``, ``|>|``); ours satisfying it is ``if_holds`` (default reproduced),
      otherwise ``if_not`` (default worse);
    * ``"not comparable"``: always that verdict (the why says why).
    """

    kind: str
    tol: float = 0.0
    better: str = "higher"
    op: str = "<"
    limit: float = 0.0
    if_holds: str = "reproduced"
    if_not: str = "worse"

    def __post_init__(self) -> None:
        if self.kind not in ("within", "holds", "not comparable"):
            raise ValueError(f"Rule.kind {self.kind!r}: allowed within, holds, not comparable")
        if self.better not in ("higher", "lower"):
            raise ValueError(f"Rule.better {self.better!r}: allowed higher, lower")
        if self.op not in ("<", ">", "|<|", "|>|"):
            raise ValueError(f"Rule.op {self.op!r}: allowed <, >, |<|, |>|")
        for name in ("if_holds", "if_not"):
            if getattr(self, name) not in VERDICTS:
                raise ValueError(f"Rule.{name} {getattr(self, name)!r}: allowed {', '.join(VERDICTS)}")
        if not (math.isfinite(self.tol) and self.tol >= 0.0):
            raise ValueError(f"Rule.tol {self.tol!r}: must be a finite number >= 0")

    def verdict(self, ours: float, thesis: float | None) -> tuple[str, str]:
        """(verdict, the rule's reading of the numbers)."""
        if self.kind == "not comparable":
            return "not comparable", "not comparable by declaration"
        if self.kind == "within":
            if thesis is None:
                raise ValueError("Rule 'within' needs a numeric thesis value")
            d = ours - thesis
            if abs(d) <= self.tol:
                return "reproduced", f"|ours - thesis| = {abs(d):.3g} <= {self.tol:g}"
            up = (d > 0) == (self.better == "higher")
            return ("better" if up else "worse"), (f"ours {'above' if d > 0 else 'below'} the thesis by "
                                                  f"{abs(d):.3g} (> {self.tol:g}; {self.better} is better)")
        v = abs(ours) if self.op.startswith("|") else ours
        holds = v < self.limit if self.op in ("<", "|<|") else v > self.limit
        shown = f"|ours| = {abs(ours):.3g}" if self.op.startswith("|") else f"ours = {ours:.3g}"
        sym = self.op.strip("|")
        return ((self.if_holds, f"{shown} {sym} {self.limit:g}") if holds
                else (self.if_not, f"{shown}, not {sym} {self.limit:g}"))


def within(tol: float, better: str = "higher") -> Rule:
    return Rule("within", tol=tol, better=better)


def holds(op: str, limit: float, if_holds: str = "reproduced", if_not: str = "worse") -> Rule:
    return Rule("holds", op=op, limit=limit, if_holds=if_holds, if_not=if_not)


NOT_COMPARABLE = Rule("not comparable")


@dataclass(frozen=True)
class Claim:
    """One thesis claim and the metric of ours it is compared with."""

    quantity: str
    thesis: float | str         # the thesis's number, or what it states (text)
    source: str                 # table / figure and the thesis text's line
    metric: str                 # dotted path into the report's metrics
    rule: Rule
    why: str
    unit: str = ""
    compare: str | None = None  # the comparison (--compare / -o compare) the claim needs; None: any

    def thesis_number(self) -> float | None:
        return float(self.thesis) if isinstance(self.thesis, (int, float)) else None


def lookup(metrics: Mapping[str, Any], path: str, experiment: str = "", quantity: str = "") -> float:
    """The number at dotted ``path`` in ``metrics``; ClaimError naming the missing part."""
    node: Any = metrics
    done: list[str] = []
    for part in path.split("."):
        if not isinstance(node, Mapping) or part not in node:
            have = ", ".join(sorted(node)) if isinstance(node, Mapping) else type(node).__name__
            raise ClaimError(f"experiment {experiment!r}, claim {quantity!r}: metric {path!r} missing in the report "
                             f"(no {part!r} under {'.'.join(done) or 'metrics'}; there: {have}); update "
                             "windhover/experiments/thesis_claims.py with the renamed metric")
        node = node[part]
        done.append(part)
    if isinstance(node, bool) or not isinstance(node, (int, float)):
        raise ClaimError(f"experiment {experiment!r}, claim {quantity!r}: metric {path!r} is "
                         f"{type(node).__name__}, not a number")
    return float(node)


# --------------------------------------------------------------------------- the declarations

_FIG_LINE = {10: 584, 12: 592, 14: 600, 16: 608, 18: 616, 20: 624}


def _a(fig: int) -> str:
    return f"Table 5.2 (line 646), Fig. 5.{fig} (line {_FIG_LINE[fig]})"

_A_MODEL = ("the thesis's model (ref. [11]), LQR weights and roof record are not published; "
            "docs/experiments.md, 'Paper A explained'")

# adapt_on's x and y: Fig. 10.5 rests on Prop. 6, whose gain inequalities our gains violate (docs/experiments.md)
IM_WHY = ("on the seed's plant; Prop. 6's gain conditions do not hold for these gains, the +-30 % box is the "
          "campaign's (docs/experiments.md, paper-f)")

CLAIMS: dict[str, tuple[Claim, ...]] = {
    "paper-a": tuple(dataclasses.replace(c, compare="ff") for c in (
        Claim("Imp x (eq. 5.7)", 17.0, _a(10), "imp_pct.x", within(15.0), "the x wind's own axis: "
              "feedforward improves x in both; ours is within the spread of the sensitivity table", "%"),
        Claim("Imp y", 1.0, _a(12), "imp_pct.y", NOT_COMPARABLE,
              "y moves only through the model's lateral coupling to an x wind: " + _A_MODEL, "%"),
        Claim("Imp z", 32.0, _a(14), "imp_pct.z", NOT_COMPARABLE,
              "ours: translational lift makes the fb-only helicopter climb and the collective feedforward "
              "removes it almost exactly; the size of that effect is the unpublished model's", "%"),
        Claim("Imp v_x", 15.0, _a(16), "imp_pct.vx", within(15.0), "as x", "%"),
        Claim("Imp v_y", -3.0, _a(18), "imp_pct.vy", NOT_COMPARABLE,
              "opposite sign; see the sensitivity table: " + _A_MODEL, "%"),
        Claim("Imp v_z", -25.0, _a(20), "imp_pct.vz", NOT_COMPARABLE,
              "opposite sign; see the sensitivity table: " + _A_MODEL, "%"),
        Claim("peak-to-peak change x", 21.0, "Table 5.3 (line 656)", "p2p_change_pct.x", within(15.0),
              "as Imp x", "%"),
        Claim("peak-to-peak change v_x", 18.0, "Table 5.3 (line 656)", "p2p_change_pct.vx", within(15.0),
              "as Imp x", "%"),
        Claim("surrogate error, collective", 0.0087, "Table 5.1 (line 644)", "surrogate_err_pct.collective",
              within(0.001, "lower"), "a smooth 1-D trim curve fitted by LM, trims solved to 1e-10", "% of range"),
        Claim("surrogate error, tail", 0.0082, "Table 5.1 (line 644)", "surrogate_err_pct.tail",
              within(0.001, "lower"), "as collective", "% of range"),
    )),
    "paper-b": (
        Claim("with feedforward the disturbance is eliminated completely", "eliminated (angle = disturbance-free)",
              "Figs 6.5, 6.8 (line 846)", "max_angle_diff_rad", holds("|<|", 1e-9),
              "the plant is affine in control and disturbance: (6.8) cancels h(theta) D exactly"),
        Claim("feedforward u_ff equals the closed form (6.8)", "(6.8)", "eq. (6.8) (line 821)", "uff_closed_form_err",
              holds("|<|", 1e-9), "the numeric disturbance-effect feedforward solved against (6.8) on 1001 points"),
        Claim("feedback alone: rectangular disturbance asymptotically controlled", "angle -> ~0",
              "Fig. 6.5 (line 844)", "rectangular.final_angle_fb_only_rad", holds("|<|", 0.005),
              "the PID's integral absorbs a constant disturbance", "rad"),
        Claim("feedback alone inadequate for the sinusoidal disturbance", "angle keeps oscillating",
              "Fig. 6.8 (line 844)", "sinusoidal.final_angle_fb_only_rad", holds("|>|", 0.005),
              "a PID cannot cancel a persistent sinusoid", "rad"),
    ),
    "paper-c": (
        Claim("state feedback, d = 0: robustly s-stabilizing", "states to a neighbourhood of 0",
              "Fig. 7.1 (line 1241)", "cases.feedback_d0.tail_max_norm", holds("<", 0.1),
              "measurement errors in [-0.1, 0.1] keep the state near, not at, the origin"),
        Claim("state feedback, d != 0: capability diminished", "no longer near 0",
              "Fig. 7.2 (line 1241)", "cases.feedback_d.tail_max_norm", holds(">", 0.5),
              "the disturbance shifts the equilibrium"),
        Claim("feedback + feedforward, d != 0: stabilized (Theorem 1)", "states to a neighbourhood of 0",
              "Fig. 7.3 (line 1241)", "cases.feedback_ff_d.tail_max_norm", holds("<", 0.1),
              "l(d) cancels the measured disturbance up to its measurement error"),
    ),
    "paper-e-gust": tuple(dataclasses.replace(c, compare="ff") for c in (
        Claim("feedforward significantly reduces the gust deviation (peak)", "significantly reduced",
              "Fig. 9.4 (line 1922)", "reduction_pct.peak", holds(">", 20.0),
              "fb vs ff over the gust window; the thesis gives no number, 'significantly' read as > 20 %", "%"),
        Claim("feedforward reduces the gust deviation (rms)", "reduced", "Fig. 9.4 (line 1922)",
              "reduction_pct.rms", holds(">", 20.0), "as peak", "%"),
    )),
    "paper-e-crosswind": tuple(dataclasses.replace(c, compare="ff") for c in (
        Claim("feedforward reduces the cross-wind response (peak)", "reduced", "Fig. 9.6 (line 1932)",
              "reduction_pct.peak", holds(">", 0.0), "fb vs ff over the crossing; no number in the thesis", "%"),
        Claim("feedforward reduces the cross-wind response (rms)", "reduced", "Fig. 9.6 (line 1932)",
              "reduction_pct.rms", holds(">", 0.0), "as peak", "%"),
    )),
    "paper-f": (
        Claim("disturbance measured, nominal plant: z offset", "poor z, slight offset (no integral action)",
              "Fig. 10.3 (line 2490)", "measured.rms_last30_m.z", holds("<", 0.02, if_holds="better",
                                                                        if_not="reproduced"),
              "ours holds z within 2 cm rms over the last 30 s", "m", compare="adapt"),
        Claim("adaptation off: x not stabilized", "x, y not stabilized", "Fig. 10.4 (line 2472)",
              "adapt_off.rms_last30_m.x", holds(">", 0.1),
              "bounded but not near the origin (the exosystem's sinusoids pass through)", "m", compare="adapt"),
        Claim("adaptation off: z converges fairly close to zero", "z close to 0", "Fig. 10.4 (line 2472)",
              "adapt_off.rms_last30_m.z", holds("<", 0.1), "T_M's other terms (10.40) stabilise z", "m",
              compare="adapt"),
        Claim("adaptation on: x, y to a small neighbourhood (x)", "small neighbourhood", "Fig. 10.5 (line 2490)",
              "adapt_on.max_last30_m.x", holds("<", 0.2), IM_WHY, "m", compare="adapt"),
        Claim("adaptation on: x, y to a small neighbourhood (y)", "small neighbourhood", "Fig. 10.5 (line 2490)",
              "adapt_on.max_last30_m.y", holds("<", 0.2), IM_WHY, "m", compare="adapt"),
        Claim("adaptation on: z converges to zero", "z -> 0", "Fig. 10.5 (line 2490)", "adapt_on.rms_last30_m.z",
              holds("<", 0.02), "the vertical internal model", "m", compare="adapt"),
    ),
}


def claims(experiment: str) -> tuple[Claim, ...]:
    return CLAIMS.get(experiment, ())


def comparison(experiment: str, metrics: Mapping[str, Any], compare: str | None = None) -> list[dict[str, Any]]:
    """The comparison rows of a report: quantity, thesis (value, source), ours (metric, value), verdict, why.

    A claim of a flown experiment needs its comparison (``Claim.compare``): a report flown with another
    one, or as a single case (``compare`` None), gets 'not comparable' rows (why says so, ours None);
    otherwise a missing metric raises ClaimError."""
    rows = []
    for c in claims(experiment):
        ours: float | None
        if c.compare is not None and compare != c.compare:
            # Another comparison's cases (or a single case): the claim's metric need not exist.
            ours, verdict = None, "not comparable"
            reading = f"flown with compare {compare!r}; the thesis's cases are comparison {c.compare!r}"
        else:
            ours = lookup(metrics, c.metric, experiment, c.quantity)
            verdict, reading = c.rule.verdict(ours, c.thesis_number())
        rows.append({"quantity": c.quantity, "unit": c.unit, "thesis": c.thesis, "source": c.source,
                     "metric": c.metric, "ours": ours, "verdict": verdict, "why": f"{reading}; {c.why}"})
    return rows


def _fmt(v: Any) -> str:
    """A markdown table cell: numbers to 3 digits, the cell separator escaped."""
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v).replace("|", "\\|")


def markdown(experiment: str, metrics: Mapping[str, Any], compare: str | None = None) -> str:
    rows = comparison(experiment, metrics, compare)
    out = ["| quantity | thesis | source | ours | metric | verdict | why |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        unit = f" {r['unit']}" if r["unit"] else ""
        t_unit = "" if isinstance(r["thesis"], str) else unit
        o_unit = "" if r["ours"] is None else unit
        out.append(f"| {_fmt(r['quantity'])} | {_fmt(r['thesis'])}{t_unit} | {r['source']} | {_fmt(r['ours'])}{o_unit} "
                   f"| `{r['metric']}` | {r['verdict']} | {_fmt(r['why'])} |")
    return "\n".join(out)
