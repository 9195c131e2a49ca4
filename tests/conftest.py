"""Suite-wide test settings.

Hypothesis explores new examples on every developer run; in CI (``CI`` set) it is derandomised so
that a red CI always points at a reproducible example and a green one is not luck, and it has no
per-example deadline (CI machines are shared and slow).
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None, print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")
