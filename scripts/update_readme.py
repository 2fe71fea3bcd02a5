"""Regenerate the README's generated sections from the code and a trial's results.

Usage::

    python scripts/update_readme.py                         # the parameter table
    python scripts/update_readme.py --results results/results.json   # and the results

The README keeps each generated section between two marker comments; ``test/test_readme.py``
fails when a section no longer matches what this script would write.
"""

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from aitsm_control.ros.parameters import parameter_table_markdown  # noqa: E402
from aitsm_control.trials.report import paper_tables_markdown  # noqa: E402

README = REPO / 'README.md'
PARAMS_MARKERS = ('<!-- controller parameter table: aitsm -->',
                  '<!-- end of controller parameter table -->')
RESULTS_MARKERS = ('<!-- results table: offline -->', '<!-- end of results table -->')


def section(text, markers):
    """The text between two marker lines (exclusive)."""
    start = text.index(markers[0]) + len(markers[0]) + 1
    return text[start:text.index(markers[1])]


def replace_section(text, markers, body):
    start = text.index(markers[0]) + len(markers[0]) + 1
    return text[:start] + body + text[text.index(markers[1]):]


def results_section(results):
    """The README's results section from a ``results.json`` mapping."""
    return paper_tables_markdown(results['runs'], level=3, wall_time=False)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--results', type=Path, help='results.json of a full offline trial')
    args = parser.parse_args(argv)
    text = README.read_text()
    text = replace_section(text, PARAMS_MARKERS, parameter_table_markdown('aitsm'))
    if args.results:
        text = replace_section(text, RESULTS_MARKERS,
                               results_section(json.loads(args.results.read_text())))
    README.write_text(text)


if __name__ == '__main__':
    main()
