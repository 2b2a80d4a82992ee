"""REPORT.md: every quantitative claim of the paper beside our measurement.

`claims(summaries)` turns the figures' summaries into one `Claim` per claim of the
paper (the numbers of its section IV and the trends of its figures meta3 and meta4),
each judged by the rule `AGREEMENT_RULE`; `write_report` writes the table, the paper
as written, the oracle ratio, the ablation split and the figures.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from uavmeta._io import write_bytes_atomic
from uavmeta.reproduce.stats import interval
from uavmeta.stats import estimate_text, interval_text

__all__ = ["AGREEMENT_RULE", "Claim", "ablation_split", "claims", "write_report"]

AGREEMENT_RULE = (
    "**value agrees**: the paper's number lies inside our 95% confidence interval. "
    "**direction agrees**: our whole 95% interval lies on the paper's side of zero "
    "(a gain or speed-up the paper reports as positive is positive; a trend has the "
    "paper's sign); `n/a` for absolute iteration counts, which have no direction. "
    "Intervals are Student-t intervals over seeds (training) or unseen tasks "
    "(adaptation), of paired per-seed or per-task values where two algorithms are compared; "
    "rows over every N (meta3, meta4) have the unseen task as the unit, n = the tasks "
    "(the sweep adapts on the same tasks for every N); "
    "a gain ('+x% service': the ratio of the mean G, less 1) and a speed-up ('x% "
    "faster': 1 - the ratio of the mean iterations to converge) have Fieller's interval "
    "of that ratio of paired means (none where few units leave it unbounded). "
    "A wide interval (few seeds) agrees with many values, so where our interval also holds "
    "0 (no effect at all) for a claim with a direction, the value is **inconclusive**, not "
    "agreeing: read both columns, and n, together. "
    "A claim of equality ('equal', 'similar') agrees only if our whole interval also lies "
    "within its margin of the paper's value: the smallest difference of that quantity the "
    "paper itself reports as a difference (5.6% for service, meta4; 30.6% for a speed-up, "
    "VDRL3); an interval that holds the value but is wider is **inconclusive**. "
    "A speed-up between two learners neither of which converged on any unit is **not "
    "measured** (every count is the horizon): both columns read `n/a (not measured)`."
)

SERVICE_MARGIN = 0.056
"""Equivalence margin of an equality claim on service (relative gain): meta4's +5.6%,
the smallest service gain the paper reports as a gain."""
SPEEDUP_MARGIN = 0.306
"""Equivalence margin of an equality claim on convergence speed: VDRL3's 30.6%, the
smallest speed-up the paper reports as a speed-up."""


@dataclasses.dataclass(frozen=True)
class Claim:
    """One claim of the paper and our measurement of it."""

    text: str  # the claim, in the paper's words
    figure: str  # our figure that measures it
    paper: float | None  # the paper's number (fractions for percentages), None for a trend
    ours: dict  # `interval` dict: mean, ci95, n
    unit: str  # "%" (fractions shown as percent), "iterations" or a slope's unit
    sign: int | None  # +1 / -1: the direction the paper reports; None: no direction
    note: str = ""  # shown after our measurement (e.g. how many runs converged)
    # An equality claim's equivalence margin (same unit as paper): it agrees only if our
    # whole interval lies within paper -+ margin (`SERVICE_MARGIN`, `SPEEDUP_MARGIN`).
    margin: float | None = None

    def _bounds(self) -> tuple[float, float]:
        lo, hi = self.ours["ci95"]
        return _num(lo), _num(hi)

    def has_interval(self) -> bool:
        """Whether our value has a 95% interval: finite bounds over at least 2 units (one
        unit's [m, m] is no interval, and would read as certain)."""
        lo, hi = self._bounds()
        return math.isfinite(lo) and math.isfinite(hi) and self.ours.get("n", 2) >= 2

    def measured(self) -> bool:
        """False for a speed-up between two learners neither of which converged on any
        unit (``ours["converged"] == [0, 0]``, `paired_speedup`): nothing was measured."""
        return list(self.ours.get("converged", [1])) != [0, 0]

    def value_agrees(self) -> str:
        """`"yes"` if the paper's value lies in our 95% interval (and, for a claim with a
        direction, that interval excludes 0; for an equality claim, with a `margin`, the
        interval lies within paper -+ margin), "inconclusive" if it lies in an interval
        that holds 0 (or, for an equality claim, is wider than the margin), "no" otherwise
        ("no (no interval)" without `has_interval`); "n/a" for a claim without a value,
        "n/a (not measured)" when not `measured`."""
        lo, hi = self._bounds()
        if self.paper is None:
            return "n/a"
        if not self.measured():
            return "n/a (not measured)"
        if not self.has_interval():
            return "no (no interval)"
        if not lo <= self.paper <= hi:
            return "no"
        if self.sign is not None and lo <= 0.0 <= hi:
            return "inconclusive"  # the interval cannot tell the paper's effect from none
        if self.margin is not None and not (
            self.paper - self.margin <= lo and hi <= self.paper + self.margin
        ):
            return "inconclusive"  # too wide to tell equality from a real difference
        return "yes"

    def direction_agrees(self) -> str:
        """`"yes"` if our whole 95% interval has the sign the paper claims, "no" if not
        ("no (no interval)" without `has_interval`), "n/a" for a claim without a
        direction, "n/a (not measured)" when not `measured`."""
        lo, hi = self._bounds()
        if self.sign is None:
            return "n/a"
        if not self.measured():
            return "n/a (not measured)"
        if not self.has_interval():
            return "no (no interval)"
        return "yes" if (lo > 0 if self.sign > 0 else hi < 0) else "no"


def _num(x) -> float:
    """A summary's number as a float (JSON writes NaN as null)."""
    return math.nan if x is None else float(x)


def _fmt(x: float, unit: str) -> str:
    x = _num(x)
    if not math.isfinite(x):
        return "n/a"  # e.g. a quadratic term fitted to two drone counts
    if unit == "%":
        return f"{100 * x:+.1f}%"
    if unit == "iterations":
        return f"{x:.0f}"
    return f"{x:.4g}"


def _ours(c: Claim) -> str:
    lo, hi = c.ours["ci95"]
    note = f"; {c.note}" if c.note else ""
    if not c.measured():
        return f"not measured: neither learner converged on any unit (n={c.ours['n']}{note})"
    interval = interval_text((lo, hi), lambda x: _fmt(x, c.unit))
    return f"{_fmt(c.ours['mean'], c.unit)} {interval} (n={c.ours['n']}{note})"


def _converged(entry: dict, horizon: int) -> str:
    n = entry["convergence_iteration"]["n"]
    return f"{entry['converged']}/{n} converged, the others count as {horizon}"


def claims(s: dict) -> list[Claim]:
    """The claims measured by the figure summaries `s` (figure name -> summary)."""
    cv, mc = s["convergence"], s["meta-convergence"]
    it, sv = s["iterations-vs-drones"], s["service-vs-drones"]
    out = [
        Claim("VD-RL: +53.2% service over IAC", "convergence", 0.532, cv["vdrl_over_iac"], "%", 1),
        Claim(
            "VD-RL: 30.6% faster convergence than QMIX",
            "convergence",
            0.306,
            cv["vdrl_faster_than_qmix"],
            "%",
            1,
        ),
        Claim(
            'VD-RL "has a similar convergence speed to the IAC algorithm" '
            "(speed-up 0, within -+30.6%)",
            "convergence",
            0.0,
            cv["vdrl_faster_than_iac"],
            "%",
            None,
            margin=SPEEDUP_MARGIN,
        ),
        Claim(
            "VD-RL converges in about 1300 iterations",
            "convergence",
            1300.0,
            cv["algorithms"]["vdrl"]["convergence_iteration"],
            "iterations",
            None,
            _converged(cv["algorithms"]["vdrl"], cv["iterations"]),
        ),
        Claim(
            "VD-RL as the paper writes it (step credit, eq. 8-12): +53.2% service over IAC",
            "convergence",
            0.532,
            cv["as_written_over_iac"],
            "%",
            1,
        ),
        Claim(
            "meta-trained VD-RL converges in about 700 iterations",
            "meta-convergence",
            700.0,
            mc["inits"]["meta"]["convergence_iteration"],
            "iterations",
            None,
            _converged(mc["inits"]["meta"], mc["iterations"]),
        ),
        Claim(
            "meta-trained: 53.8% faster than the original VD-RL",
            "meta-convergence",
            0.538,
            mc["meta_faster_than_random"],
            "%",
            1,
        ),
        Claim(
            "meta-trained: 36.4% faster than the pre-trained VD-RL",
            "meta-convergence",
            0.364,
            mc["meta_faster_than_pre"],
            "%",
            1,
        ),
        Claim(
            "meta4 (all N): meta-trained +5.6% service over the original VD-RL",
            "service-vs-drones",
            0.056,
            sv["meta_over_random"],
            "%",
            1,
        ),
        Claim(
            "meta4 (all N): meta-trained +9.2% service over the pre-trained VD-RL",
            "service-vs-drones",
            0.092,
            sv["meta_over_pre"],
            "%",
            1,
        ),
        Claim(
            "meta4 (all N): meta-trained +53.2% service over IAC",
            "service-vs-drones",
            0.532,
            sv["meta_over_iac"],
            "%",
            1,
        ),
        Claim(
            "meta2: the meta-trained VD-RL's service equals the original's (gain 0, within -+5.6%)",
            "meta-convergence",
            0.0,
            mc["meta_over_random"],
            "%",
            None,
            margin=SERVICE_MARGIN,
        ),
        Claim(
            "meta2: meta-trained +9.2% service over the pre-trained VD-RL",
            "meta-convergence",
            0.092,
            mc["meta_over_pre"],
            "%",
            1,
        ),
        Claim(
            "meta2: meta-trained +53.2% service over IAC",
            "meta-convergence",
            0.532,
            mc["meta_over_iac"],
            "%",
            1,
        ),
        Claim(
            "meta3: iterations to converge grow with N (meta-trained VD-RL; slope per DBS)",
            "iterations-vs-drones",
            None,
            it["trend"]["meta"]["slope"],
            "it/DBS",
            1,
        ),
        Claim(
            "meta3: ... and grow ever faster (original VD-RL; quadratic term)",
            "iterations-vs-drones",
            None,
            it["trend"]["random"]["quadratic"],
            "it/DBS^2",
            1,
        ),
        Claim(
            "meta3: IAC's iterations grow faster with N than VD-RL's (slope difference)",
            "iterations-vs-drones",
            None,
            it["iac_minus_vdrl_slope"],
            "it/DBS",
            1,
        ),
        Claim(
            "meta3: the meta-trained VD-RL's iterations grow more slowly than the original's",
            "iterations-vs-drones",
            None,
            it["original_minus_meta_slope"],
            "it/DBS",
            1,
        ),
        Claim(
            'meta3: the pre-trained VD-RL "only slightly improves" the original\'s convergence '
            'speed (tested: speed-up > 0; "only slightly" is not tested)',
            "iterations-vs-drones",
            None,
            it["pre_faster_than_original"],
            "%",
            1,
        ),
        Claim(
            "meta4: served share grows with N (meta-trained; slope per DBS)",
            "service-vs-drones",
            None,
            sv["trend"]["meta"]["slope"],
            "G/DBS",
            1,
        ),
        Claim(
            "meta4: ... at a decreasing rate (meta-trained; quadratic term)",
            "service-vs-drones",
            None,
            sv["trend"]["meta"]["quadratic"],
            "G/DBS^2",
            -1,
        ),
        Claim(
            'VDRL2: V_2(S_0) "at DBS 2 is much larger than" V_1(S_0) "at DBS 1" '
            '(tested: V_2 - V_1 > 0; "much" is not tested)',
            "value-within-iterations",
            None,
            s["value-within-iterations"]["V2_minus_V1_s0"],
            "value",
            1,
        ),
    ]
    return out


def ablation_split(runs: dict, steps) -> list[dict]:
    """Paired differences of final G between ablation rows: runs (row -> final G per
    seed [S]), steps ((what, after, before) triples) -> one dict per step whose rows
    were run: change, after, before, difference interval."""
    out = []
    for what, after, before in steps:
        if after in runs and before in runs:
            d = np.asarray(runs[after]) - np.asarray(runs[before])
            out.append({"change": what, "after": after, "before": before, **interval(d)})
    return out


def _iv(d: dict, digits: int = 3) -> str:
    return estimate_text(d["mean"], d["ci95"], f"{{:.{digits}f}}")


def render(
    summaries: dict,
    ablation: dict,
    *,
    command: str,
    budget,
    wall_s: float,
    parts_s: float,
    figures_dir: str = ".",
    processes: int = 1,
) -> str:
    """REPORT.md text (see the module docstring). wall_s: this invocation's wall time;
    parts_s: the sum of the parts' own computation times (they may come from earlier
    invocations); processes: how many processes computed parts at once."""
    from uavmeta.reproduce.figures import FIGURES

    cl = claims(summaries)
    n_seeds = len(summaries["convergence"]["seeds"])
    lines = [
        "# Reproduction report: Hu et al., JSAC 2021",
        "",
        f"Made by `{command}` ({budget.name} budget, seeds 0-{n_seeds - 1}; this invocation "
        f"took {wall_s / 60:.1f} min, the computation of its parts {parts_s / 60:.1f} min in "
        f"all, compilation included{f', in {processes} processes at once' if processes > 1 else ''}"
        "). docs/reproduce.md describes every figure, the budgets and the parts.",
        "",
        "## Claims",
        "",
        AGREEMENT_RULE,
        "",
        "| claim | our figure | paper | ours: mean [95% CI] | value agrees | direction agrees |",
        "|---|---|---|---|---|---|",
    ]
    for c in cl:
        paper = _fmt(c.paper, c.unit) if c.paper is not None else "trend"
        lines.append(
            f"| {c.text} | [{c.figure}]({figures_dir}/{c.figure}.png) | {paper} | {_ours(c)} | "
            f"{c.value_agrees()} | {c.direction_agrees()} |"
        )
    agree = sum(c.value_agrees() == "yes" for c in cl)
    unsure = sum(c.value_agrees() == "inconclusive" for c in cl)
    unmeasured = sum(not c.measured() for c in cl if c.paper is not None)
    direc = sum(c.direction_agrees() == "yes" for c in cl)
    n_val = sum(c.paper is not None for c in cl)
    n_dir = sum(c.sign is not None for c in cl)
    asides = []  # one parenthesis after the count
    if unsure:
        asides.append(
            f"{unsure} more inconclusive: our interval also holds 0, or is too wide to "
            "show an equality"
        )
    if unmeasured:
        asides.append(f"{unmeasured} not measured")
    lines += [
        "",
        f"Values agree for {agree} of {n_val} numeric claims"
        + (f" ({'; '.join(asides)})" if asides else "")
        + f"; directions for {direc} of {n_dir}.",
        "",
    ]
    cv = summaries["convergence"]
    lines += [
        "## The paper as written, and every algorithm against the oracle",
        "",
        f"{cv['drones']} DBSs, {cv['iterations']} iterations, final G = mean G of the last 10% "
        f"of the iterations; the oracle's G on the same worlds: {_iv(cv['oracle_G'])} "
        "(the best plan the search found within its node limit, the same however loaded "
        "the machine: a lower bound on the optimum).",
        "",
        "| algorithm | final G [95% CI] | G / oracle [95% CI] | iterations to converge "
        "| converged |",
        "|---|---|---|---|---|",
    ]
    from uavmeta.reproduce.figures import LABELS

    for k, a in sorted(cv["algorithms"].items(), key=lambda kv: -kv[1]["final_G"]["mean"]):
        lines.append(
            f"| {LABELS.get(k, k)} | {_iv(a['final_G'])} | {_iv(a['G_over_oracle'])} | "
            f"{_iv(a['convergence_iteration'], 0)} | {a['converged']}/{a['final_G']['n']} |"
        )
    lines += [""]
    if ablation:
        lines += [
            "## The VD-RL - IAC gap, split into its causes",
            "",
            "The main chain of the ablation (docs/learning.md), one change at a time, the same "
            "seeds and step sizes (actor and critic 3e-3); paired differences of final G.",
            "",
            "| change | rows | difference of final G [95% CI] |",
            "|---|---|---|",
        ]
        for r in ablation["steps"]:
            lines.append(f"| {r['change']} | {r['after']} - {r['before']} | {_iv(r)} |")
        lines += ["", "| row | variant | final G [95% CI] |", "|---|---|---|"]
        for key, r in ablation["rows"].items():
            lines.append(f"| {key} | {r['description']} | {_iv(r['final_G'])} |")
        lines += [""]
    lines += ["## Figures", ""]
    for name, (label, _) in FIGURES.items():
        lines += [
            f"### {name} (paper: Fig. {label})",
            "",
            f"![{name}]({figures_dir}/{name}.png)",
            "",
            f"Data: [{name}.csv]({figures_dir}/{name}.csv), summary: "
            f"[{name}.json]({figures_dir}/{name}.json).",
            "",
        ]
    return "\n".join(lines)


def write_report(path: Path, text: str) -> None:
    """Write REPORT.md atomically."""
    write_bytes_atomic(text.encode(), Path(path))
