"""The results tables of the README and of docs/results.md, made from a suite run's
``results.json``.

    python train/evaluate.py --policy controller integral_tuned observer residual \\
        centralised centralised_observer --no-plots \\
        --overwrite --out cotransport_env/data/models/residual_eval
    python train/readme_table.py cotransport_env/data/models/residual_eval/results.json \\
        --update README.md docs/results.md

The full table (:func:`table`, docs/results.md):

One row per suite cell: whole-episode / steady-state (last half) RMS position error in mm of
the controller, the tuned integral, the wrench observer (when the run flew it) and the learned
policy; the learned policy's paired difference to the better of these baselines (per metric,
mean [95 % t interval over every
episode], as issue 9 asks); the learned policy's success rate [Wilson 95 % interval]; the
verdict (:func:`verdict`): ``win`` when both intervals lie below zero (on ``paper_8quad``,
which has no randomness: both means within +5 % of the better baseline) and the success rate
is no lower than that baseline's (issue 18: a crash never wins); then the better of the
centralised rows (``baselines.centralised``: the limit with communication) and the learned
policy's share of the gap closed between the better baseline and it (n/a where the gap is not
positive).
The README's short table (:func:`summary`) has the paper suite's cells (the same baselines'
columns) and the count of cells won per suite.  With ``--update`` each file's tables are
replaced between their markers (``<!-- results-table -->`` for the full table,
``<!-- results-summary -->`` for the short one), so both show exactly what the suite command
measured (``tests/test_readme_table.py`` checks it).

``--against-start START POLICY...`` makes instead the README's SB3 table (:func:`start_table`,
``<!-- against-start -->``): learned runs against the policy they started from, on the
held-out run of ``cotransport_env/data/models/residual_teacher_heldout``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from cotransport_env.files import one_line_errors, write_text
from cotransport_env.package_data import data_relative
from train.evaluation.options import DEFAULT_MODEL

START, END = "<!-- results-table:start -->", "<!-- results-table:end -->"
SUMMARY = ("<!-- results-summary:start -->", "<!-- results-summary:end -->")
AGAINST_START = ("<!-- against-start:start -->", "<!-- against-start:end -->")
TABLE = (START, END)
BASELINES = ("controller", "integral_tuned", "observer")
"""The analytic rows the learned policy is held against: the better of those a run flew (the
observer, ``baselines.observer``, joined later: a run without it compares with the other two
and its table has no observer column)."""
REQUIRED = BASELINES[:2]
METRICS = ("rms_pos", "ss_rms_pos")
DETERMINISTIC_TOLERANCE = 0.05  # paper_8quad: within +5 % of the better baseline


def _num(x: float | None) -> float:
    """A JSON number (``null``: not finite) as a float."""
    return math.nan if x is None else float(x)


def _mm(x: float | None) -> str:
    return f"{1e3 * _num(x):.3g}" if math.isfinite(_num(x)) else "n/a"


def _pair(summary: dict) -> str:
    return " / ".join(_mm(summary[m]["mean"]) for m in METRICS)


def rate(s: dict) -> str:
    """A rate's ``{mean, lo, hi}`` (``metrics.summarise``) as ``percent [Wilson 95 %
    interval]`` in whole percents."""
    if not math.isfinite(_num(s["mean"])):
        return "n/a"
    return f"{100 * s['mean']:.0f} [{100 * s['lo']:.0f}, {100 * s['hi']:.0f}]"


def verdict(cell: str, compare: dict) -> str:
    """``win``/``loss``/``not apart`` of the learned policy against the better baseline, per
    metric ``compare[m]`` (a paired difference with ``success_difference``, the policy's
    success rate minus that baseline's, and ``deterministic``: both rows without randomness,
    :func:`against_best`).  A lower success rate is a loss whatever the errors.  A zero-width
    interval alone is not "no randomness": two bit-identical rows of a noisy cell differ by
    exactly zero in every episode, and are not apart."""
    if any(compare[m]["success_difference"] < 0 for m in METRICS):
        return "loss (success)"
    if all(compare[m].get("deterministic", False) for m in METRICS):
        ok = all(compare[m]["relative"] <= DETERMINISTIC_TOLERANCE for m in METRICS)
        return "win (within +5 %)" if ok else "loss (over +5 %)"
    if all(compare[m]["hi"] < 0 for m in METRICS):
        return "win"
    if any(compare[m]["lo"] > 0 for m in METRICS):
        return "loss"
    return "not apart"


MATERIAL_GAP = 0.05
"""Smallest gap between the better baseline and the better centralised row, as a share of the
baseline's mean, for which the gap closed is shown: where the centralised row is no better
than the decentralised one (``hard``, ``wind``: the observer on the fused stream is within
0.3 % of the observer), any difference of the policy is a share of thousands of percent."""


def material_gap(res: dict, gap: dict, metric: str) -> bool:
    """Whether a cell's gap in ``metric`` (``gap = gap_closed[policy][metric]``,
    ``train.evaluation.scoring.gap_table``) is real: the centralised row beats the baseline by at
    least :data:`MATERIAL_GAP` of the baseline's mean, with the paired interval below zero."""
    b, c = _num(gap["baseline_mean"]), _num(gap["reference_mean"])
    paired = res["compare"].get(f"{gap['reference']} - {gap['baseline']}", {}).get(metric)
    return b - c >= MATERIAL_GAP * b and paired is not None and _num(paired["hi"]) < 0


def _limit(res: dict, policy: str) -> tuple[str, str]:
    """The better centralised row (whole / steady, mm) and the policy's share of the gap
    closed (``res["gap_closed"]``, see ``train.evaluation.scoring.gap_table``; ``no gap`` where
    the gap is not material, :func:`material_gap`)."""
    gap = res.get("gap_closed", {}).get(policy)
    if not gap:
        return "n/a", "n/a"
    limit = " / ".join(_mm(gap[m]["reference_mean"]) for m in METRICS)
    share = " / ".join("n/a" if not math.isfinite(_num(gap[m]["share"])) else
                       "no gap" if not material_gap(res, gap[m], m) else
                       f"{100 * gap[m]['share']:.0f} %" for m in METRICS)
    return limit, share


def _success_difference(res: dict, policy: str, baseline: str) -> float:
    """Success rate of ``policy`` minus that of ``baseline`` in a cell (same episodes)."""
    s = res["summary"]
    return _num(s[policy]["success"]["mean"]) - _num(s[baseline]["success"]["mean"])


ROUNDING = 1e-6
"""Relative width of an interval that is zero but for rounding: the standard deviation of 50
equal values comes out at 1e-20, not 0, so ``paper_8quad``'s bounds differ in the last digit,
and an SB3 student's float32 network flies its 50 equal episodes within 2e-7 of their mean
(its sums' order follows the batch it is evaluated in); a noisy cell's interval is at least
1e-3 of its mean wide."""


def deterministic(res: dict, policy: str, baseline: str, metric: str) -> bool:
    """Whether both rows' own intervals of ``metric`` have zero width (up to
    :data:`ROUNDING`): every episode of the cell flew alike (``paper_8quad``), the case of
    :data:`DETERMINISTIC_TOLERANCE`."""
    def zero_width(row: dict) -> bool:
        lo, hi = row.get("lo"), row.get("hi")
        return lo is not None and hi is not None and \
            abs(_num(hi) - _num(lo)) <= ROUNDING * max(abs(_num(lo)), abs(_num(hi)))

    return all(zero_width(res["summary"][n][metric]) for n in (policy, baseline))


def against_best(res: dict, policy: str) -> dict:
    """Per metric, the paired difference of ``policy`` to the better (lower mean) of
    :data:`BASELINES` in this cell (``compare["<policy> - <baseline>"]``), with ``baseline``
    and ``success_difference`` (:func:`verdict`)."""
    s, out = res["summary"], {}
    for m in METRICS:
        b = min(flown_baselines(res), key=lambda n: _num(s[n][m]["mean"]))
        out[m] = res["compare"][f"{policy} - {b}"][m] | {
            "baseline": b, "success_difference": _success_difference(res, policy, b),
            "deterministic": deterministic(res, policy, b, m)}
    return out


def flown_baselines(res: dict) -> tuple[str, ...]:
    """The :data:`BASELINES` a cell's results hold."""
    return tuple(n for n in BASELINES if n in res["summary"])


def against_all(res: dict, policy: str) -> dict:
    """Per metric, ``compare["<policy> - best"]`` (the better of every baseline run, named in
    its ``baseline``) with ``success_difference`` (:func:`verdict`)."""
    c = res["compare"][f"{policy} - best"]
    return {m: c[m] | {"success_difference": _success_difference(res, policy, c[m]["baseline"]),
                       "deterministic": deterministic(res, policy, c[m]["baseline"], m)}
            for m in METRICS}


def observer_flown(results: dict) -> bool:
    """Whether every cell of ``results`` flew the observer (its column is shown then)."""
    return all("observer" in r["summary"] for r in results.values())


def table(results: dict, policy: str = "residual") -> str:
    """The markdown table (see the module docstring) of ``results`` (``results.json``'s
    ``results``: ``{cell: {summary, compare, gap_closed}}``)."""
    observed = observer_flown(results)
    head = ("| cell | controller | tuned integral | " + ("observer | " if observed else "")
            + "learned residual | residual - best, whole | residual - best, steady | "
            "success % | verdict | communication limit | gap closed |")
    lines = [head, "|---|---|---|---|---|---|---|---|---|---|" + ("---|" if observed else "")]
    for cell, res in results.items():
        s, c = res["summary"], against_best(res, policy)
        diffs = []
        for m in METRICS:
            d = c[m]
            rel = f"{100 * d['relative']:+.0f} %"
            interval = "" if d["lo"] == d["hi"] else \
                f" [{1e3 * d['lo']:+.2g}, {1e3 * d['hi']:+.2g}]"
            diffs.append(f"{1e3 * d['mean']:+.2g}{interval} ({rel}, vs {d['baseline']})")
        limit, share = _limit(res, policy)
        observer = f"{_pair(s['observer'])} | " if observed else ""
        lines.append(f"| {cell} | {_pair(s['controller'])} | {_pair(s['integral_tuned'])} | "
                     f"{observer}{_pair(s[policy])} | {diffs[0]} | {diffs[1]} | "
                     f"{rate(s[policy]['success'])} | {verdict(cell, c)} | "
                     f"{limit} | {share} |")
    strict = [cell for cell, res in results.items()
              if f"{policy} - best" in res["compare"]
              and verdict(cell, against_all(res, policy)).startswith("win")]
    lines.append(f"\nAgainst the better of every baseline run (`- best`): "
                 f"wins in {len(strict)} of {len(results)} cells.")
    return "\n".join(lines)


def summary(run: dict, policy: str = "residual", suite: str = "paper") -> str:
    """The short table of ``run`` (a whole ``results.json``): per cell of ``suite``, the
    whole / steady RMS (mm) of the controller, the tuned integral and ``policy``, its success
    rate and :func:`verdict`; then the cells ``policy`` wins in each suite."""
    results = run["results"]
    observed = observer_flown(results)
    lines = ["| cell | the paper's controller | tuned integral | " + ("observer | " if observed
                                                                    else "")
             + "learned residual | success % | verdict |",
             "|---|---|---|---|---|---|" + ("---|" if observed else "")]
    for cell in run["suites"][suite]["cells"]:
        s = results[cell]["summary"]
        observer = f"{_pair(s['observer'])} | " if observed else ""
        lines.append(f"| {cell} | {_pair(s['controller'])} | {_pair(s['integral_tuned'])} | "
                     f"{observer}{_pair(s[policy])} | {rate(s[policy]['success'])} | "
                     f"{verdict(cell, against_best(results[cell], policy))} |")

    def wins(cells: list[str]) -> int:
        return sum(verdict(c, against_best(results[c], policy)).startswith("win")
                   for c in cells)

    every = list(results)
    per_suite = ", ".join(f"{name} {wins(v['cells'])} of {len(v['cells'])}"
                          for name, v in run["suites"].items())
    against = "the controller, the tuned integral and the observer" if observed else \
        "the two baselines"
    lines.append(f"\nWins in {wins(every)} of {len(every)} cells against the better of {against} "
                 f"({per_suite}); every cell, with its intervals: "
                 "[docs/results.md](docs/results.md).")
    return "\n".join(lines)


def seeds_table(results: dict, policies: list[str]) -> str:
    """Training seeds side by side: per cell and metric the better baseline's mean, each seed's
    mean (mm), their mean (min-max) and how many seeds win (:func:`verdict` per metric)."""
    lines = ["| cell | metric | better baseline | " + " | ".join(policies)
             + " | seeds mean (min-max) | seeds that win |",
             "|---|---|---|" + "---|" * len(policies) + "---|---|"]
    for cell, res in results.items():
        against = {p: against_best(res, p) for p in policies}
        for m, label in zip(METRICS, ("whole", "steady"), strict=True):
            b = against[policies[0]][m]["baseline"]
            v = [_num(res["summary"][p][m]["mean"]) for p in policies]
            wins = sum(verdict(cell, {k: against[p][m] for k in METRICS}).startswith("win")
                       for p in policies)
            lines.append(f"| {cell} | {label} | {_mm(res['summary'][b][m]['mean'])} ({b}) | "
                         + " | ".join(_mm(x) for x in v)
                         + f" | {_mm(sum(v) / len(v))} ({_mm(min(v))}-{_mm(max(v))}) | "
                         f"{wins}/{len(policies)} |")
    return "\n".join(lines)


def _signed(x: float) -> str:
    """A difference in m as signed mm: three significant digits, two decimals below 1 mm."""
    mm = 1e3 * _num(x)
    return f"{mm:+.3g}" if abs(mm) >= 1 else f"{mm:+.2f}"


def start_table(results: dict, start: str, policies: list[str]) -> str:
    """Learned runs against the policy they started from (the README's SB3 table): per cell the
    start's whole-episode mean (mm) and success, then each run's paired whole-episode
    difference to it, mean [95 % t interval] in mm, and the run's success (percent of
    episodes not terminated)."""
    lines = ["| cell | " + start + " | " + " | ".join(policies) + " |",
             "|---|---|" + "---|" * len(policies)]
    for cell, res in results.items():
        s = res["summary"]
        success = 100 * s[start]["success"]["mean"]
        row = [cell, f"{_mm(s[start]['rms_pos']['mean'])} ({success:g} %)"]
        for p in policies:
            d = res["compare"][f"{p} - {start}"]["rms_pos"]
            row.append(f"{_signed(d['mean'])} [{_signed(d['lo'])}, {_signed(d['hi'])}] "
                       f"({100 * s[p]['success']['mean']:g} %)")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def update(readme: Path, text: str, markers: tuple[str, str] = TABLE) -> bool:
    """Replace the text between ``markers`` in ``readme``; True if it changed."""
    start, end = markers
    old = readme.read_text()
    if start not in old or end not in old:
        raise ValueError(f"{readme}: no {start} ... {end} markers")
    head, rest = old.split(start, 1)
    new = f"{head}{start}\n{text}\n{end}{rest.split(end, 1)[1]}"
    write_text(readme, new)
    return new != old


def readme_table(readme: Path, markers: tuple[str, str] = TABLE) -> str:
    """The text now between ``markers`` in ``readme``."""
    start, end = markers
    return readme.read_text().split(start, 1)[1].split(end, 1)[0].strip("\n")


def update_files(paths: list[Path], tables: dict[tuple[str, str], str]) -> None:
    """Write each table of ``tables`` (markers: text) into every file of ``paths`` that has
    its markers; ValueError naming a file that has none of them."""
    for path in paths:
        text = path.read_text()
        present = [m for m in tables if m[0] in text and m[1] in text]
        if not present:
            raise ValueError(f"{path}: none of the markers {[m[0] for m in tables]}")
        for markers in present:
            update(path, tables[markers], markers)


SHIPPED = data_relative(DEFAULT_MODEL)
"""The shipped learned policy's path, as a run records it."""


def shipped_policy(run: dict) -> str:
    """The name under which a ``results.json`` flew :data:`SHIPPED` (``residual`` in a default
    run, the ``--extra-model`` name otherwise), else ``residual``."""
    names = [n for n, m in run.get("models", {}).items() if m.get("path") == SHIPPED]
    return names[0] if names else "residual"


def main(argv: list[str] | None = None) -> str:
    """Print (and with ``--update`` write) the table of a ``results.json``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", help="results.json of train/evaluate.py --suite ...")
    p.add_argument("--policy", help="the learned policy's name (default: the one that flew "
                   f"{SHIPPED})")
    p.add_argument("--update", nargs="+", metavar="FILE", default=[],
                   help="write the tables into these files, between their markers "
                        "(README.md: the short table; docs/results.md: the full one)")
    p.add_argument("--seeds", nargs="+", metavar="POLICY",
                   help="instead: the training-seed table of these policies")
    p.add_argument("--against-start", nargs="+", metavar="NAME",
                   help="instead: START POLICY...: each policy against the start it was "
                        "trained from (the README's SB3 table; --update writes it between "
                        f"{AGAINST_START[0]} markers)")
    a = p.parse_args(argv)
    run = json.loads(Path(a.results).read_text())
    results, a.policy = run["results"], a.policy or shipped_policy(run)
    if a.against_start:
        if len(a.against_start) < 2:
            p.error("--against-start takes the start and at least one policy")
        text = start_table(results, a.against_start[0], a.against_start[1:])
        print(text)
        update_files([Path(f) for f in a.update], {AGAINST_START: text})
        return text
    if a.seeds:
        text = seeds_table(results, a.seeds)
        print(text)
        return text
    missing = [n for n in REQUIRED + (a.policy,)
               if any(n not in r["summary"] for r in results.values())]
    if missing:
        p.error(f"{a.results} has no results for {missing}; run evaluate.py with "
                f"--policy {' --policy '.join(BASELINES)} and the learned policy")
    text = table(results, a.policy)
    print(text)
    update_files([Path(f) for f in a.update], {TABLE: text, SUMMARY: summary(run, a.policy)})
    return text


if __name__ == "__main__":
    one_line_errors(lambda: main(sys.argv[1:]), "readme_table.py")
