"""Markdown table of ``dhal_jax.eval`` results beside the paper's Table III (docs/training.md).

    python -m dhal_jax.experiments.eval_table RESULT_T4.json [RESULT_T2.5.json] [--labels "T=4 s,T=2.5 s"]

One row per scenario of the first file: the paper's real-robot success rate (Table III,
"Ours"), success at the first file's cycle period and, when given, at the second's, then the
first file's metrics (``dhal_jax.eval.summarize``), among them the episodes failed by each
detachment and abrupt-motion criterion (``dhal_jax.criteria``; "-" in files written before
the eval had them). Bad input prints one ``error: ...`` line and exits with status 2.
"""

import json
import sys
from pathlib import Path

from dhal_jax.cli import print_error
from dhal_jax.config_utils import ConfigError, OneLineParser, check
from dhal_jax.criteria import ABRUPT, DETACHMENT
from dhal_jax.eval import SCENARIOS

#: Table III, "Ours" (real robot, success rate).
PAPER_SUCCESS = dict(zip(SCENARIOS, (1.0, 1.0, 1.0, 0.8, 1.0, 0.6)))

#: Short names of the ``dhal_jax.criteria`` criteria in the headers.
CRITERION_LABELS = {"board_tipped": "tipped", "wheels_off": "wheels off", "board_lifted": "lifted",
                    "trunk_far": "trunk far", "off_board": "off board", "angvel_spike": "ang. vel.",
                    "accel_spike": "accel."}
#: Columns of failed episodes (summary key: per-criterion key, criteria), printed as
#: ``total (n / n / ...)``: the criteria overlap, so the total is no sum.
PER_CRITERION = {"detachments": ("detachment_causes", DETACHMENT),
                 "abrupt_motions": ("abrupt_causes", ABRUPT)}

#: (header, summary key, format) of the metric columns.
COLUMNS = (
    ("mean distance (m)", "mean_distance", "{:.2f}"),
    ("mean reach (m)", "mean_reach", "{:.2f}"),
    ("push vel. error (m/s)", "push_vel_tracking_error", "{:.2f}"),
    ("push steps, a right foot off the deck", "push_foot_off_board_frac", "{:.0%}"),
    ("glide steps >= 3 feet on deck", "glide_feet_on_board_frac", "{:.1%}"),
    ("falls", "falls", "{}"),
    (f"detached ({' / '.join(CRITERION_LABELS[c] for c in DETACHMENT)})", "detachments", "{}"),
    (f"abrupt motion ({' / '.join(CRITERION_LABELS[c] for c in ABRUPT)})", "abrupt_motions", "{}"),
    ("board cycles", "mean_board_cycles", "{:.2f}"),
    ("glide steps in glide mode", "mode_alignment_glide", "{:.1%}"),
    ("push steps outside it", "mode_alignment_push", "{:.1%}"),
)


def load_results(path) -> dict:
    """An eval JSON ({scenario: summary}); ConfigError naming a missing or bad file."""
    path = Path(path)
    check(path.is_file(), f"no eval result at {path}")
    try:
        results = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path} is not an eval JSON: {err}") from None
    check(isinstance(results, dict) and results and all(
        s in SCENARIOS and isinstance(v, dict) and "success_rate" in v for s, v in results.items()),
        f"{path} is not an eval JSON (expected {{scenario: summary}} with scenarios from "
        f"{', '.join(SCENARIOS)})")
    return results


def _cell(fmt: str, value) -> str:
    return "-" if value is None else fmt.format(value).replace("%", " %")


def _metric(summary: dict, key: str, fmt: str) -> str:
    """One metric cell; a ``PER_CRITERION`` total with its counts per criterion ("-" in a
    file without them: its ``detachments`` were the FL foot's, which never left the deck)."""
    if key not in PER_CRITERION:
        return _cell(fmt, summary.get(key))
    causes, names = PER_CRITERION[key]
    if causes not in summary:
        return "-"
    return f"{_cell(fmt, summary.get(key))} ({' / '.join(_cell(fmt, summary[causes].get(c)) for c in names)})"


def markdown_table(results: dict, other: dict | None = None, labels=("T=4 s", "T=2.5 s")) -> str:
    """The table as markdown lines (scenarios in ``SCENARIOS`` order); ``labels`` name the
    cycle periods of ``results`` and ``other`` in the success headers."""
    head = ["scenario", "paper (real robot)", f"success {labels[0]}"]
    head += [f"success {labels[1]}"] if other is not None else []
    head += [c[0] for c in COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for scenario in (s for s in SCENARIOS if s in results):
        r = results[scenario]
        row = [scenario, _cell("{:.0%}", PAPER_SUCCESS[scenario]), _cell("{:.0%}", r["success_rate"])]
        if other is not None:
            row.append(_cell("{:.0%}", other.get(scenario, {}).get("success_rate")))
        row += [_metric(r, key, fmt) for _, key, fmt in COLUMNS]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m dhal_jax.experiments.eval_table", description=__doc__.split("\n")[0])
    p.add_argument("results", nargs="+", help="eval JSON at the training cycle period [, at another]")
    p.add_argument("--labels", default="T=4 s,T=2.5 s", help="the two files' cycle periods, for the headers")
    try:
        args = p.parse_args(argv)
        check(len(args.results) <= 2, f"give one or two eval JSON files, got {len(args.results)}")
        labels = tuple(args.labels.split(","))
        check(len(labels) == 2, f"--labels must be two names separated by a comma, got {args.labels!r}")
        results = load_results(args.results[0])
        other = load_results(args.results[1]) if len(args.results) == 2 else None
    except ConfigError as err:
        return print_error(err)
    print(markdown_table(results, other, labels))
    return 0


if __name__ == "__main__":
    sys.exit(main())
