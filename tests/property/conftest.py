"""Hypothesis settings of the property tests (issue 17, item 5).

One profile, ``wbqp``, loaded for the folder: ``derandomize=True`` draws the same examples
on every run (CI reproducible, no example database), 50 examples per property unless a
test asks for fewer (the costly ones: finite differences over a 3-D grasp), no deadline
(the first example of a test pays for imports and caches). ``WBQP_HYPOTHESIS_PROFILE=explore``
draws fresh random examples, 500 per property, for a local search (not for CI).
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("wbqp", derandomize=True, max_examples=50, deadline=None, database=None)
settings.register_profile("explore", max_examples=500, deadline=None, database=None)
settings.load_profile(os.environ.get("WBQP_HYPOTHESIS_PROFILE", "wbqp"))
