"""Run the VO front-end on a sequence; with no argument, on the built-in synthetic one.

    python examples/run_sequence.py [SEQ] [--tracker klt|transformer] [--max-frames N]
                                    [--no-rerun] [--out DIR] [--overwrite]

The same program as the ``vo-front`` console script (see ``vo_front/cli.py``).
"""

import sys

from vo_front.cli import main

if __name__ == "__main__":
    sys.exit(main())
