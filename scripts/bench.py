"""Run a registered benchmark: ``python scripts/bench.py NAME [--quick] [--json FILE] [--write-md]``.

The same as ``mpjax bench``; see ``mpjax/host/bench.py`` for the timing rules and
``benchmarks/`` for the registered benchmarks.
"""

import sys

from mpjax.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
