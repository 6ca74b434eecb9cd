"""Compile the numeric core's kernels into their on-disk cache now, not at their first use.

    python scripts/warm_up.py                                  # this checkout's core
    blender --background --python scripts/warm_up.py

Prints one line (kernels, how many compiled / loaded from the cache, wall and CPU seconds); exits 1
with one line on stderr when a call fails (the kernels then compile at their first use instead).
"""

import sys, os; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__))); import _bootstrap  # noqa

from facerecon.core import warm_up

if __name__ == "__main__":
    sys.exit(warm_up.main())
