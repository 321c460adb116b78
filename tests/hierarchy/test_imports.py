"""What importing wbqp loads, and what building a solver loads (fresh processes)."""

from __future__ import annotations

import subprocess
import sys

CHECK = (
    "import sys, wbqp.control, wbqp.simulation; "
    "before = 'scipy.optimize' in sys.modules; "
    "from wbqp.hierarchy import HierarchySolver; HierarchySolver(); "
    "print(before, 'scipy.optimize' in sys.modules)"
)


def test_scipy_optimize_is_loaded_by_the_solver_not_by_the_import():
    """Importing wbqp does not load scipy.optimize (0.2 s); a ``HierarchySolver`` does, so
    that the first solve whose QP's binding rows need its ``nnls`` does not pay it."""
    out = subprocess.run(
        [sys.executable, "-c", CHECK], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.split() == ["False", "True"]
