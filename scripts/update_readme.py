"""Regenerate the generated sections of the README and docs/results.md.

Usage::

    python scripts/update_readme.py                         # the parameter tables
    python scripts/update_readme.py --results results/results.json   # and the results
    python scripts/update_readme.py --tuned     # the table of config/*_tuned.yaml

Each generated section sits between two marker comments: in ``README.md`` the controller's
parameter table and the RMSE table (the paper's Table 1), in ``docs/controller.md`` the
table of the loop parameters, in ``docs/results.md`` all of the paper's Tables 1-3 and the
extra metrics per run. ``test/test_readme.py`` fails when a section no longer matches what
this script would write.
"""

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from aitsm_control.core.schema import markdown_table  # noqa: E402
from aitsm_control.nodes.controller_parameters import TIMING_PARAMS  # noqa: E402
from aitsm_control.ros.parameters import parameter_table_markdown  # noqa: E402
from aitsm_control.trials.report import paper_tables_markdown  # noqa: E402

README = REPO / 'README.md'
RESULTS_DOC = REPO / 'docs' / 'results.md'
CONTROLLER_DOC = REPO / 'docs' / 'controller.md'
PARAMS_MARKERS = ('<!-- controller parameter table: aitsm -->',
                  '<!-- end of controller parameter table -->')
LOOP_MARKERS = ('<!-- loop parameter table -->', '<!-- end of loop parameter table -->')
LAW_TABLES_MARKERS = ('<!-- law parameter tables -->', '<!-- end of law parameter tables -->')
RESULTS_MARKERS = ('<!-- results table: offline -->', '<!-- end of results table -->')
RESULTS_DOC_MARKERS = ('<!-- results tables: offline -->', '<!-- end of results tables -->')
TUNED_MARKERS = ('<!-- tuned gains table -->', '<!-- end of tuned gains table -->')
FOUR_LAWS_MARKERS = ('<!-- four laws table -->', '<!-- end of four laws table -->')
#: The four laws, each with its gains from `tune` with the same budget.
FOUR_LAW_SETS = (('aitsm', 'tuned'), ('itsm', 'tuned'), ('pid', 'tuned'), ('tdc', 'tuned'))
#: The gain sets of the README's table of tuned gains, in row order.
TUNED_SETS = (('aitsm', 'tuned'), ('itsm', 'paper'), ('itsm', 'tuned'))


def section(text, markers):
    """The text between two marker lines (exclusive)."""
    start = text.index(markers[0]) + len(markers[0]) + 1
    return text[start:text.index(markers[1])]


def replace_section(text, markers, body):
    start = text.index(markers[0]) + len(markers[0]) + 1
    return text[:start] + body + text[text.index(markers[1]):]


def loop_section():
    """docs/controller.md's table of the loop parameters (executor, timer, real-time)."""
    return markdown_table(TIMING_PARAMS)


def law_tables_section():
    """docs/controller.md's parameter table of every law of the registry."""
    from aitsm_control.core import LAWS

    parts = []
    for kind, law in LAWS.items():
        parts.append(f'### Parameters of `controller_type: {kind}`\n\n'
                     f'{law.label}: generated from its spec table by '
                     f"`aitsm_control.ros.parameters.parameter_table_markdown('{kind}')`. "
                     '`ros2 param describe` shows the same information.\n\n'
                     + parameter_table_markdown(kind))
    return '\n'.join(parts)


def results_doc_section(results):
    """docs/results.md's tables from a ``results.json`` mapping: Tables 1-3 and the extras."""
    return paper_tables_markdown(results['runs'], level=2, wall_time=False)


def results_section(results):
    """The README's results table: Table 1 (RMSE) of :func:`results_doc_section`."""
    lines = paper_tables_markdown(results['runs'], level=3, wall_time=False).splitlines()
    end = next(i for i, line in enumerate(lines) if i > 0 and line.startswith('#'))
    return '\n'.join(lines[:end]).rstrip('\n') + '\n'


def tuned_section():
    """The README's table of tuned gains: the matrix re-run with config/*_tuned.yaml."""
    from aitsm_control.tuning.outputs import (
        COMPARISON_METRICS,
        comparison_markdown,
        shipped_comparison,
    )

    runs = shipped_comparison(REPO / 'config', TUNED_SETS)
    metrics = [m for m in COMPARISON_METRICS if m[0] != 'maxe_deg']  # MAXE: tune's report.md
    return comparison_markdown(runs, level=3, sets=TUNED_SETS, metrics=metrics)


def four_laws_section():
    """The table of the four laws with their tuned params files: RMSE and chattering."""
    from aitsm_control.tuning.outputs import (
        COMPARISON_METRICS,
        comparison_markdown,
        shipped_comparison,
    )

    runs = shipped_comparison(REPO / 'config', FOUR_LAW_SETS)
    metrics = [m for m in COMPARISON_METRICS if m[0] != 'maxe_deg']
    return comparison_markdown(runs, level=3, sets=FOUR_LAW_SETS, metrics=metrics)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--results', type=Path, help='results.json of a full offline trial')
    parser.add_argument('--tuned', action='store_true',
                        help='the tables of the tuned params files (re-runs the matrix)')
    args = parser.parse_args(argv)
    text = README.read_text()
    text = replace_section(text, PARAMS_MARKERS, parameter_table_markdown('aitsm'))
    if args.results:
        try:
            results = json.loads(args.results.read_text())
            results['runs']
        except (OSError, ValueError, KeyError, TypeError) as exc:
            parser.error(f'--results {args.results}: need the results.json of a trial '
                         f'(a JSON object with "runs"): {exc!r}')
        text = replace_section(text, RESULTS_MARKERS, results_section(results))
        doc = RESULTS_DOC.read_text()
        RESULTS_DOC.write_text(replace_section(doc, RESULTS_DOC_MARKERS,
                                               results_doc_section(results)))
    if args.tuned:
        text = replace_section(text, TUNED_MARKERS, tuned_section())
        four = four_laws_section()
        text = replace_section(text, FOUR_LAWS_MARKERS, four)
        doc = RESULTS_DOC.read_text()
        RESULTS_DOC.write_text(replace_section(doc, FOUR_LAWS_MARKERS, four))
    README.write_text(text)
    doc = CONTROLLER_DOC.read_text()
    doc = replace_section(doc, LOOP_MARKERS, loop_section())
    CONTROLLER_DOC.write_text(replace_section(doc, LAW_TABLES_MARKERS, law_tables_section()))


if __name__ == '__main__':
    main()
