"""Hypothesis profiles.

``ci`` (the default) keeps each test's own example count, small, so the suite stays quick.
``kernel`` draws at least 10,000 examples for each test of the kernel against the numpy
reference (dtypes, layouts, sources, masks, ignore values, threads); run it before and after
touching anything under ``rust/`` (it takes tens of minutes on two cores)::

    HYPOTHESIS_PROFILE=kernel python -m pytest tests/tables/test_overlap.py -k hypothesis \
        --hypothesis-show-statistics
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

KERNEL_EXAMPLES = 10_000

settings.register_profile("ci", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile(
    "kernel",
    parent=settings.get_profile("ci"),
    max_examples=KERNEL_EXAMPLES,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    print_blob=True,
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
