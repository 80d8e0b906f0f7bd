"""Run the VO front-end on a sequence; with no argument, on the built-in synthetic one.

    python examples/run_sequence.py [SEQ] [OPTIONS]

The same program as the ``vo-front`` console script (``vo_front/cli.py``), with the same
options (``--help`` explains each):

    vo-front [SEQ] [--tracker transformer|klt] [--config FILE] [--set KEY=VALUE ...]
             [--device auto|cpu|cuda|mps] [--max-frames N] [--gt-mode require|trim|ignore]
             [--camera INDEX|URL|FILE --calib camera.yaml [--realtime | --no-realtime]]
             [--out DIR] [--overwrite] [--no-rerun] [--no-plots] [--quiet]
             [--save FILE] [--connect [ADDR]] [--serve]
"""

import sys

from vo_front.cli import main

if __name__ == "__main__":
    sys.exit(main())
