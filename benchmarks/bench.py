"""Hierarchy solvers on random and real control problems: the script form of ``wbqp bench``.

Usage: PYTHONPATH=. python benchmarks/bench.py [--quick] [--set NAME] [--solver NAME]
       [--out DIR] [--quiet]

The committed report is ``benchmarks/report/`` (REPORT.md + results.json), written by
``wbqp bench --out benchmarks/report``. The harness lives in ``wbqp.bench``.
"""

from __future__ import annotations

import sys

from wbqp.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
