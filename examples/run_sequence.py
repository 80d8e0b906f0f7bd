"""Run the VO front-end on a sequence; with no argument, on the built-in synthetic one.

    python examples/run_sequence.py [SEQ] [--tracker transformer|klt] [--config FILE]
                                    [--set KEY=VALUE ...] [--max-frames N]
                                    [--out DIR] [--overwrite] [--no-rerun] [--quiet]

The same program as the ``vo-front`` console script (``vo-front --help`` lists every
option; see ``vo_front/cli.py``).
"""

import sys

from vo_front.cli import main

if __name__ == "__main__":
    sys.exit(main())
